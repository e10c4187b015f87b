"""The stride table: one row per stride (TD -> LO -> next TD), columns per docs/strides.md.

:func:`stride_arrays` is the pure core (telemetry columns in, a dict of per-stride arrays out);
:func:`stride_table` wraps it in a pandas DataFrame; :func:`analyze` is the thin object layer the
CLI, the dashboard and the exports share.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from jerboa_lab.analysis.coords import attitude, leg_frame, template_series
from jerboa_lab.analysis.segment import Events, SegmentParams, _gather, flight_state, segment
from jerboa_lab.model.frames import Body, Mode
from jerboa_lab.model.profile import GAIN_NAMES, load_profile

__all__ = [
    "InvalidityLimits",
    "segment_telemetry",
    "stride_arrays",
    "stride_table",
    "StrideAnalysis",
    "analyze",
    "singular_w_rad",
    "session_overrides",
    "attitude_inertia",
    "session_markers",
    "trial_labels",
    "TABLE_ORDER",
]


@dataclass(frozen=True)
class InvalidityLimits:
    """When a stride is kept but marked invalid."""

    max_stance_s: float = 0.4
    max_flight_s: float = 1.5
    min_hip_z_frac: float = 0.4  # hip below this fraction of rho_l: fallen
    max_pitch_rad: float = 1.2
    max_flight_rms_m: float = 0.004  # flight not ballistic (held, pushed, hit something)
    singular_band: float = 0.1  # relative distance to h_w's singular line flagged
    max_toe_slide_m: float = 0.003  # toe (x + z tan beta) moving more than this in stance: slip


def segment_telemetry(tel: Any, params: SegmentParams, events: str = "kinematic") -> Events:
    """:func:`~jerboa_lab.analysis.segment.segment` on a telemetry table's columns."""
    c = tel.columns
    return segment(
        c["t_s"],
        c["x_m"],
        c["z_m"],
        c["theta1_rad"],
        c["phi1_rad"],
        c["phi2_rad"],
        c["phi1dot_radps"],
        c["phi2dot_radps"],
        c.get("mode"),
        theta_s_dot=c["theta1dot_radps"] + c["phi1dot_radps"],
        params=params,
        events=events,
    )


def session_overrides(meta: Any) -> dict[str, Any]:
    """What the recording's session metadata declares about the robot: ``body``, ``m_tail``
    (the tail mass, e.g. the 100 g tail experiment) and ``com_body`` (body CoM from the hip)."""
    import json

    md = (getattr(meta, "extra", {}) or {}).get("recording_metadata", {}) or {}
    out: dict[str, Any] = {}
    try:
        if "jerboa.session.tail_mass_kg" in md:
            out["m_tail"] = float(md["jerboa.session.tail_mass_kg"])
        if "jerboa.session.com_offset_m" in md:
            com = json.loads(str(md["jerboa.session.com_offset_m"]))
            out["com_body"] = (float(com[0]), float(com[1]))
    except (ValueError, TypeError, IndexError):
        pass  # a malformed declaration: the profile's values stand
    body = md.get("jerboa.session.body")
    if body:
        out["body"] = str(body)
    return out


def attitude_inertia(profile: Any, tail_mass_kg: float | None = None) -> np.ndarray:
    """M2 of the profile's robot, with the tail's inertia for ``tail_mass_kg`` if given
    (the body's own inertia i_b does not change with the tail)."""
    r = profile.robot
    if tail_mass_kg is None or tail_mass_kg == r.tail_mass_kg:
        return r.m2
    ib, it = r.body_inertia_kgm2, tail_mass_kg * r.tail_length_m**2
    return np.array([[ib + it, it], [it, it]])


_TRIAL_START = {"trial_start", "trialstart", "trial-start"}
_TRIAL_STOP = {"trial_stop", "trialstop", "trial_end", "trialend", "trial-stop", "trial-end"}


def session_markers(meta: Any) -> list[tuple[float, str, str]]:
    """Trial markers of a recording as ``(t_s, kind, label)``, from ``meta.extra["events"]``.

    Accepts events as objects with ``t``/``kind``/``data`` (Unix time, as recorded), or tuples
    ``(kind, payload)`` with ``payload["t_unix"]`` (the dashboard's), or ``(t_unix, kind, data)``.
    """
    out: list[tuple[float, str, str]] = []
    t0 = float(getattr(meta, "t0_unix", 0.0))
    for e in (getattr(meta, "extra", {}) or {}).get("events", []) or []:
        if hasattr(e, "kind"):
            t, kind, data = float(e.t), str(e.kind), dict(getattr(e, "data", {}) or {})
        elif len(e) == 2:
            kind, data = str(e[0]), dict(e[1])
            t = float(data.get("t_unix", np.nan))
        else:
            t, kind, data = float(e[0]), str(e[1]), dict(e[2] or {})
        k = kind.lower()
        if k in _TRIAL_START or k in _TRIAL_STOP:
            out.append(
                (t - t0, "start" if k in _TRIAL_START else "stop", str(data.get("label", "")))
            )
    return sorted(out)


def trial_labels(
    t_td: np.ndarray, markers: list[tuple[float, str, str]]
) -> tuple[np.ndarray, np.ndarray]:
    """Per stride: the trial index (from 0, -1 outside any trial) and its label.

    A trial runs from a ``start`` marker to the next ``stop`` (or the next ``start``); a stride
    belongs to the trial its touchdown falls in.
    """
    idx = np.full(t_td.size, -1, np.int64)
    lab = np.full(t_td.size, "", dtype=object)
    starts = [(t, label) for t, k, label in markers if k == "start"]
    for n, (t0, label) in enumerate(starts):
        ends = [t for t, k, _ in markers if t > t0]
        t1 = min(ends) if ends else np.inf
        m = (t_td >= t0) & (t_td < t1)
        idx[m], lab[m] = n, label or f"trial {n}"
    return idx, lab


def singular_w_rad(stance_s: np.ndarray, k_p: np.ndarray, rho_l: float) -> np.ndarray:
    """Vertical TD velocity of the singular line of ``h_w``: ``v2 = -1 / (T_s / (2 rho_l) + k_p)``."""
    return -1.0 / (stance_s / (2.0 * rho_l) + k_p)


def _seg_reduce(
    ufunc: np.ufunc, values: np.ndarray, start: np.ndarray, stop: np.ndarray
) -> np.ndarray:
    """``ufunc.reduce`` of ``values[start:stop]`` per segment (NaN result for empty segments).

    Sorted, non-overlapping segments (the usual case) take one ``reduceat`` on the interleaved
    bounds; overlapping ones gather their samples first.
    """
    out = np.full(start.size, np.nan)
    ne = stop > start
    if not ne.any():
        return out
    s0, s1 = start[ne], np.minimum(stop[ne], values.size)
    v = values if values.dtype == np.float64 else values.astype(np.float64)
    if np.all(s0[1:] >= s1[:-1]) and s1[-1] < values.size:
        bounds = np.empty(2 * s0.size, np.int64)
        bounds[0::2], bounds[1::2] = s0, s1
        out[ne] = ufunc.reduceat(v, bounds)[0::2]
        return out
    idx, rid = _gather(s0, s1)
    firsts = np.flatnonzero(np.r_[True, rid[1:] != rid[:-1]])
    out[ne] = ufunc.reduceat(v[idx], firsts)
    return out


def _seg_any(mask: np.ndarray, start: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """Whether any ``mask[start:stop]`` is True, per segment (prefix sums: overlaps are fine)."""
    cs = np.concatenate(([0], np.cumsum(mask, dtype=np.int64)))
    a, b = np.clip(start, 0, mask.size), np.clip(stop, 0, mask.size)
    return cs[b] - cs[a] > 0


def _nearest(ref: np.ndarray, t: np.ndarray, tol: float) -> np.ndarray:
    """For each ``t``, the nearest value of sorted ``ref`` within ``tol`` (NaN if none)."""
    if ref.size == 0:
        return np.full(t.size, np.nan)
    i = np.clip(np.searchsorted(ref, t), 1, ref.size - 1) if ref.size > 1 else np.zeros(t.size, int)
    cand = np.stack([ref[np.maximum(i - 1, 0)], ref[i]])
    best = cand[np.argmin(np.abs(cand - t), axis=0), np.arange(t.size)]
    return np.where(np.abs(best - t) <= tol, best, np.nan)


def stride_arrays(
    columns: Mapping[str, np.ndarray],
    ev: Events,
    m2: np.ndarray,
    *,
    default_gains: Mapping[str, float] | None = None,
    body_label: str = "unknown",
    limits: InvalidityLimits = InvalidityLimits(),
) -> dict[str, np.ndarray]:
    """Per-stride arrays (every column of the stride table except ``file``)."""
    c = columns
    p = ev.params
    t = c["t_s"]
    n = t.size
    ns = ev.n_strides
    i = np.arange(ns)
    td = {k: v[:ns] for k, v in ev.td.items()}
    nx = {k: v[1 : ns + 1] for k, v in ev.td.items()}
    lo = {k: v[:ns] for k, v in ev.lo.items()}
    out: dict[str, Any] = {"stride": i}
    out["t_td"], out["t_lo"], out["t_next_td"] = td["t"], lo["t"], nx["t"]
    out["stance_s"] = lo["t"] - td["t"]
    out["flight_s"] = nx["t"] - lo["t"]
    bcol = c.get("body")
    if bcol is not None and ns:
        codes = bcol[td["k"]]
        labels = np.array([b.label for b in Body], dtype=object)
        lab = np.where(
            (codes > 0) & (codes < len(labels)),
            labels[np.clip(codes, 0, len(labels) - 1)],
            body_label,
        )
        out["body"] = lab.astype(object)
    else:
        out["body"] = np.full(ns, body_label, dtype=object)
    out["beta_td"], out["beta_lo"] = td["beta"], lo["beta"]
    out["gamma"] = td["beta"] - lo["beta"]
    out["beta_neutral"] = 0.5 * out["gamma"]
    out["beta_neutral_pred"] = td["xdot"] * out["stance_s"] / (2.0 * p.rho_l)
    cmd = c.get("td_angle_cmd_rad")
    out["beta_cmd"] = cmd[td["k"]] if cmd is not None else np.full(ns, np.nan)
    out["xdot_td"], out["zdot_td"] = td["xdot"], td["zdot"]
    out["w_tan"], out["w_rad"] = leg_frame(td["xdot"], td["zdot"], td["beta"])
    out["w_tan_lo"], out["w_rad_lo"] = leg_frame(lo["xdot"], lo["zdot"], lo["beta"])
    out["xdot_lo"], out["zdot_lo"] = lo["xdot"], lo["zdot"]
    with np.errstate(invalid="ignore", divide="ignore"):
        out["kappa"] = -out["w_rad_lo"] / out["w_rad"]
    out["chi_lo"] = p.rho_l - lo["z"] / np.cos(lo["beta"])

    def at(x: np.ndarray, col: str) -> np.ndarray:
        return np.interp(x, t, c[col]) if t.size else np.full(x.size, np.nan)

    phi1 = at(td["t"], "phi1_rad"), at(lo["t"], "phi1_rad")
    phi2 = at(td["t"], "phi2_rad"), at(lo["t"], "phi2_rad")
    out["a1_td"], out["a2_td"] = attitude(phi1[0], phi2[0], m2)
    out["a1_lo"], out["a2_lo"] = attitude(phi1[1], phi2[1], m2)

    # apex: highest hip height on the fitted flight after LO (model + measured CoM offset)
    a_start = np.where(np.isfinite(lo["t"]), lo["k"] + 1, nx["k"])
    a_stop = nx["k"] + 1
    if ns:
        idx, rid = _gather(a_start, a_stop)
        j = rid + 1
        _, zc, _, _ = flight_state(ev.fits, j, t[idx])
        oz = ev.oz[idx]
        zh = zc + oz
        apex = np.full(ns, np.nan)
        apex_t = np.full(ns, np.nan)
        if idx.size:
            firsts = np.flatnonzero(np.r_[True, rid[1:] != rid[:-1]])
            seg_ids = rid[firsts]
            best = np.fmax.reduceat(zh, firsts)
            apex[seg_ids] = best
            hit = np.flatnonzero(zh == apex[rid])
            _, first_hit = np.unique(rid[hit], return_index=True)
            apex_t[rid[hit[first_hit]]] = t[idx[hit[first_hit]]]
        out["apex_z"], out["apex_t"] = apex, apex_t
    else:
        out["apex_z"] = out["apex_t"] = np.zeros(0)
    out["stride_length"] = nx["x"] - td["x"]
    with np.errstate(invalid="ignore", divide="ignore"):
        out["speed_mean"] = out["stride_length"] / (nx["t"] - td["t"])
    s0, s1 = np.minimum(td["k"] + 1, n - 1), nx["k"] + 1  # samples with t_td <= t < t_next_td
    tau = c.get("tau_tail_nm")
    out["peak_tau_tail"] = (
        _seg_reduce(np.fmax, np.abs(tau), s0, s1) if tau is not None else np.full(ns, np.nan)
    )
    out["flight_rms"] = ev.fits.rms_z[1 : ns + 1]

    # events reported by the robot, for comparison
    out["t_td_robot"] = _nearest(ev.robot_td_t, td["t"], 0.05)
    out["t_lo_robot"] = _nearest(ev.robot_lo_t, lo["t"], 0.05)
    out["td_robot_dt"] = out["t_td_robot"] - td["t"]
    out["lo_robot_dt"] = out["t_lo_robot"] - lo["t"]

    # gains in force at TD, and whether any changed within the stride
    gains = {}
    changed = np.zeros(ns, bool)
    for g in GAIN_NAMES:
        col = c.get(f"gain_{g}")
        if col is None:
            gains[g] = out[f"gain_{g}"] = np.full(ns, np.nan)
            continue
        gains[g] = col[s0] if ns else np.zeros(0)
        if ns and g != "leap" and np.isfinite(col).any():  # leap is a one-shot, not a change
            hi = _seg_reduce(np.fmax, col, s0, s1)
            lo_ = _seg_reduce(np.fmin, col, s0, s1)
            changed |= np.nan_to_num(hi - lo_) > 0
        out[f"gain_{g}"] = gains[g]
    k_p = gains["k_p"].copy()
    if default_gains and "k_p" in default_gains:
        k_p[~np.isfinite(k_p)] = default_gains["k_p"]
    k_p[~np.isfinite(k_p)] = 0.0
    v2s = singular_w_rad(out["stance_s"], k_p, p.rho_l)
    out["near_singular"] = np.abs(out["zdot_td"] - v2s) < limits.singular_band * np.abs(v2s)

    # validity
    reasons: list[tuple[str, np.ndarray]] = []
    g0 = np.maximum(s0 - p.guard_samples - 2, 0)
    g1 = np.minimum(s1 + 1, n)
    valid = c.get("valid")
    if valid is not None and ns:
        reasons.append(("gap", _seg_any(~valid.astype(bool), g0, g1)))
    mode = c.get("mode")
    if mode is not None and ns:
        reasons.append(("estop", _seg_any(mode == Mode.ESTOPPED, s0, s1)))
        reasons.append(("fault", _seg_any(mode == Mode.FAULT, s0, s1)))
    if ns:
        zmin = _seg_reduce(np.fmin, c["z_m"], s0, s1)
        pmax = _seg_reduce(np.fmax, np.abs(c["phi1_rad"]), s0, s1)
        fall = ~(out["stance_s"] <= limits.max_stance_s) | (zmin < limits.min_hip_z_frac * p.rho_l)
        fall |= pmax > limits.max_pitch_rad
        reasons.append(("fall", fall))
        reasons.append(("long_flight", out["flight_s"] > limits.max_flight_s))
        toe = c["x_m"] + c["z_m"] * np.tan(c["theta1_rad"] + c["phi1_rad"])
        st0 = td["k"] + 2
        st1 = np.where(np.isfinite(lo["t"]), lo["k"] + 1, st0)
        slide = _seg_reduce(np.fmax, toe, st0, st1) - _seg_reduce(np.fmin, toe, st0, st1)
        reasons.append(("slip", slide > limits.max_toe_slide_m))
        rms = ev.fits.rms_z
        bal = ~(rms[:ns] <= limits.max_flight_rms_m) | ~(rms[1 : ns + 1] <= limits.max_flight_rms_m)
        reasons.append(("not_ballistic", bal))
        reasons.append(("gain_change", changed))
    reason = np.full(ns, "", dtype=object)
    for name, mask in reasons:
        reason = np.where(mask, np.where(reason == "", name, reason + "+" + name), reason)
    out["reason"] = reason.astype(object)
    out["valid"] = reason == ""
    out["events"] = np.full(ns, ev.source, dtype=object)
    return out


TABLE_ORDER: tuple[str, ...] = (
    "file", "stride", "t_td", "t_lo", "t_next_td", "stance_s", "flight_s", "body", "beta_td",
    "beta_lo", "gamma", "beta_neutral", "beta_neutral_pred", "beta_cmd", "xdot_td", "zdot_td",
    "w_tan", "w_rad", "w_rad_lo", "kappa", "a1_td", "a2_td", "a1_lo", "a2_lo", "apex_z",
    "speed_mean", "stride_length", "peak_tau_tail", "valid", "reason",
    *(f"gain_{g}" for g in GAIN_NAMES),
    "w_tan_lo", "xdot_lo", "zdot_lo", "chi_lo", "apex_t", "flight_rms", "near_singular",
    "t_td_robot", "t_lo_robot", "td_robot_dt", "lo_robot_dt", "events", "trial", "trial_index",
)  # fmt: skip
"""Column order of the stride table (the contract columns first, then the extras)."""


def stride_table(arrays: Mapping[str, np.ndarray], file: str = "") -> Any:
    """The stride table as a pandas DataFrame in :data:`TABLE_ORDER`."""
    import pandas as pd

    ns = len(arrays["stride"])
    data = {"file": np.full(ns, file, dtype=object), **arrays}
    return pd.DataFrame({k: data[k] for k in TABLE_ORDER if k in data})


@dataclass
class StrideAnalysis:
    """Strides of one telemetry table: events, the stride table and the template time series."""

    tel: Any
    profile: Any
    events: Events
    arrays: dict[str, np.ndarray]
    file: str = ""
    leg_fit: dict[str, float] | None = None
    m2: np.ndarray | None = None  # attitude inertia used (profile, tail mass of the session)
    extra: dict[str, Any] = field(default_factory=dict)

    @cached_property
    def table(self) -> Any:
        return stride_table(self.arrays, self.file)

    @cached_property
    def series(self) -> dict[str, np.ndarray]:
        m2 = self.m2 if self.m2 is not None else self.profile.robot.m2
        return template_series(self.tel, self.events, m2)

    @property
    def valid(self) -> np.ndarray:
        return self.arrays["valid"]


def analyze(
    tel: Any,
    profile: Any = None,
    *,
    events: str = "kinematic",
    fit_leg: bool = False,
    file: str | None = None,
    params: SegmentParams | None = None,
    limits: InvalidityLimits = InvalidityLimits(),
) -> StrideAnalysis:
    """Segment a telemetry table and build its stride table (optionally fitting the leg first)."""
    profile = load_profile(profile)
    over = (getattr(tel.meta, "extra", {}) or {}).get("profile_overrides") or {}
    if any(profile.overrides.get(k) != v for k, v in over.items()):  # --set / sidecar of the log
        profile = load_profile(profile, overrides=over)
    session = session_overrides(tel.meta)
    if params is None:
        kw = {k: session[k] for k in ("m_tail", "com_body") if k in session}
        params = SegmentParams.from_profile(profile, **kw)
    m2 = attitude_inertia(profile, params.m_tail)
    ev = segment_telemetry(tel, params, events)
    leg = None
    if fit_leg:
        from jerboa_lab.analysis.legfit import fit_leg as _fit

        leg = _fit(tel.columns, ev)
        if np.isfinite(leg["omega_radps"]) and np.isfinite(leg["damping_ratio"]):
            params = SegmentParams(
                **{
                    **params.__dict__,
                    "omega": leg["omega_radps"],
                    "damping_ratio": leg["damping_ratio"],
                }
            )
            ev = segment_telemetry(tel, params, events)
    body = str(session.get("body") or getattr(tel.meta, "extra", {}).get("body", "unknown"))
    arrays = stride_arrays(
        tel.columns,
        ev,
        m2,
        default_gains=profile.default_gains(),
        body_label=body,
        limits=limits,
    )
    markers = session_markers(tel.meta)
    arrays["trial_index"], arrays["trial"] = trial_labels(arrays["t_td"], markers)
    name = file if file is not None else str(getattr(tel.meta, "source", ""))
    return StrideAnalysis(tel, profile, ev, arrays, name, leg, m2=m2)
