"""Export a log to a Rerun recording (.rrd) so it can be scrubbed in the Rerun viewer.

Two timelines: ``time`` (seconds from the log start) and ``stride`` (the stride a sample belongs
to). Entities:

- ``telemetry/<column>``: the kinematic and torque time series;
- ``template/vertical/{chi, x1, x2, phase}``, ``template/attitude/{a1, a2}``: template coordinates;
- ``events``: a text log entry at every TD and LO (with the stride number and validity);
- ``strides/<column>``: the stride table, one value per stride on both timelines;
- ``robot``: the planar robot (body, leg to the toe, tail) drawn from telemetry at ``draw_hz``,
  in the world's x-z plane (Rerun's 2-D y axis points down, so z is negated).

:func:`rrd_plan` builds everything as plain arrays (testable without Rerun); :func:`export_rrd`
sends it with Rerun's columnar API.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RrdPlan", "rrd_plan", "export_rrd", "TELEMETRY_SERIES", "STRIDE_SERIES"]

TELEMETRY_SERIES: tuple[str, ...] = (
    "x_m", "z_m", "xdot_mps", "zdot_mps", "phi1_rad", "theta1_rad", "phi2_rad", "tau_hip_nm",
    "tau_tail_nm", "td_angle_cmd_rad", "mode",
)  # fmt: skip
STRIDE_SERIES: tuple[str, ...] = (
    "kappa", "w_tan", "w_rad", "beta_td", "gamma", "apex_z", "speed_mean", "stance_s",
    "flight_s", "a1_td", "a2_td",
)  # fmt: skip
BODY_HALF_LENGTH_M = 0.105  # the drawing's body: 0.21 m long


@dataclass
class RrdPlan:
    """Everything an .rrd export holds, as arrays."""

    t: np.ndarray  # sample times, s
    stride_of_sample: np.ndarray  # int64, the stride each sample belongs to (0 before the first TD)
    series: dict[str, np.ndarray] = field(default_factory=dict)  # entity -> values on t
    event_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    event_text: list[str] = field(default_factory=list)
    event_level: list[str] = field(default_factory=list)
    stride_index: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    stride_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stride_series: dict[str, np.ndarray] = field(default_factory=dict)
    draw_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    draw_strips: np.ndarray = field(
        default_factory=lambda: np.zeros((0, 3, 2, 2))
    )  # body, leg, tail


def _robot_strips(
    c: dict[str, np.ndarray], chi: np.ndarray, k: np.ndarray, rho_l: float, rho_t: float
) -> np.ndarray:
    """(len(k), 3 strips, 2 points, (x, -z)): body, leg and tail segments at samples ``k``."""
    x, z = c["x_m"][k], c["z_m"][k]
    phi1, th1, phi2 = (np.nan_to_num(c[n][k]) for n in ("phi1_rad", "theta1_rad", "phi2_rad"))
    theta2 = rho_l - np.nan_to_num(chi[k])
    ts, ta = th1 + phi1, phi1 + phi2
    hip = np.stack([x, z], -1)
    fwd = np.stack([np.cos(phi1), np.sin(phi1)], -1) * BODY_HALF_LENGTH_M
    toe = hip + theta2[:, None] * np.stack([np.sin(ts), -np.cos(ts)], -1)
    tail = hip + rho_t * np.stack([-np.cos(ta), -np.sin(ta)], -1)
    strips = np.stack(
        [np.stack([hip - fwd, hip + fwd], 1), np.stack([hip, toe], 1), np.stack([hip, tail], 1)], 1
    )
    strips[..., 1] *= -1.0
    return strips


def rrd_plan(analysis: Any, *, draw_hz: float = 50.0) -> RrdPlan:
    """What :func:`export_rrd` writes, from a :class:`~jerboa_lab.analysis.strides.StrideAnalysis`."""
    c = analysis.tel.columns
    t = c["t_s"]
    tab = analysis.table
    t_td = tab["t_td"].to_numpy()
    sos = np.clip(np.searchsorted(t_td, t, side="right") - 1, 0, None).astype(np.int64)
    plan = RrdPlan(t, sos)
    for name in TELEMETRY_SERIES:
        if name in c:
            plan.series[f"telemetry/{name}"] = c[name].astype(np.float64)
    ser = analysis.series
    for src, dst in (
        ("chi_m", "template/vertical/chi"),
        ("x1_m", "template/vertical/x1"),
        ("x2_m", "template/vertical/x2"),
        ("phase_rad", "template/vertical/phase"),
        ("theta_s_rad", "template/fore_aft/theta_s"),
        ("a1", "template/attitude/a1"),
        ("a2", "template/attitude/a2"),
    ):
        plan.series[dst] = ser[src]
    ev_t, ev_txt, ev_lvl = [], [], []
    for row in tab.itertuples(index=False):
        lvl = "INFO" if row.valid else "WARN"
        why = "" if row.valid else f" (invalid: {row.reason})"
        ev_t.append(row.t_td)
        ev_txt.append(f"TD stride {row.stride}{why}")
        ev_lvl.append(lvl)
        if np.isfinite(row.t_lo):
            ev_t.append(row.t_lo)
            ev_txt.append(f"LO stride {row.stride}: kappa {row.kappa:.3f}")
            ev_lvl.append(lvl)
    order = np.argsort(ev_t, kind="stable")
    plan.event_t = np.asarray(ev_t, float)[order]
    plan.event_text = [ev_txt[i] for i in order]
    plan.event_level = [ev_lvl[i] for i in order]
    plan.stride_index = tab["stride"].to_numpy(np.int64)
    plan.stride_t = t_td
    for name in STRIDE_SERIES:
        if name in tab:
            plan.stride_series[f"strides/{name}"] = tab[name].to_numpy(float)
    if draw_hz > 0 and t.size:
        step = max(1, int(round(1.0 / (draw_hz * analysis.tel.meta.rate_hz**-1))))
        k = np.arange(0, t.size, step)
        k = k[np.isfinite(c["x_m"][k]) & np.isfinite(c["z_m"][k])]
        r = analysis.profile.robot
        plan.draw_t = t[k]
        plan.draw_strips = _robot_strips(c, ser["chi_m"], k, r.leg_length_m, r.tail_length_m)
    return plan


def export_rrd(
    analysis: Any, path: str | Path, *, draw_hz: float = 50.0, application_id: str = "jerboa_lab"
) -> Path:
    """Write the analysis of one log to ``path`` (.rrd)."""
    import rerun as rr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plan = rrd_plan(analysis, draw_hz=draw_hz)
    rec = rr.RecordingStream(
        application_id, recording_id=f"{application_id}:{analysis.file or 'log'}"
    )
    rec.save(str(path))
    try:
        idx = [
            rr.TimeColumn("time", duration=plan.t),
            rr.TimeColumn("stride", sequence=plan.stride_of_sample),
        ]
        for ent, v in plan.series.items():
            rec.send_columns(ent, indexes=idx, columns=rr.Scalars.columns(scalars=v))
        if plan.event_t.size:
            rec.send_columns(
                "events",
                indexes=[rr.TimeColumn("time", duration=plan.event_t)],
                columns=rr.TextLog.columns(text=plan.event_text, level=plan.event_level),
            )
        if plan.stride_index.size:
            sidx = [
                rr.TimeColumn("stride", sequence=plan.stride_index),
                rr.TimeColumn("time", duration=plan.stride_t),
            ]
            for ent, v in plan.stride_series.items():
                rec.send_columns(ent, indexes=sidx, columns=rr.Scalars.columns(scalars=v))
        rec.log(
            "robot/ground",
            rr.LineStrips2D([[[-1e3, 0.0], [1e3, 0.0]]], colors=[[120, 120, 120]]),
            static=True,
        )
        n = plan.draw_t.size
        if n:
            strips = plan.draw_strips.reshape(n * 3, 2, 2)
            colors = np.tile(
                np.array([[40, 40, 40], [31, 119, 180], [214, 39, 40]], np.uint8), (n, 1)
            )
            rec.send_columns(
                "robot/links",
                indexes=[rr.TimeColumn("time", duration=plan.draw_t)],
                columns=rr.LineStrips2D.columns(strips=list(strips), colors=colors).partition(
                    [3] * n
                ),
            )
        rec.flush()
    finally:
        rec.disconnect() if hasattr(rec, "disconnect") else None
    return path
