"""Simulated logs with ground truth for the analysis tests (test helper, not a test).

A headless sim2d run -> the robot's CAN frames (sensor noise, DBC quantisation, 1% dropped
frames) -> the lead's frames_to_telemetry, exactly the path a recorded log takes. References
that the simulator's stride table does not define the way the analysis does (the leg-force zero
crossing; the hip's radial velocity at LO) are computed here from the truth arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass
class SimLog:
    run: object  # SimRun
    tel: object  # Telemetry
    truth: object  # pandas DataFrame: run.strides plus the references below


def _force_zero(t: np.ndarray, f: np.ndarray, t0: float, t1: float) -> float:
    """Last downward zero crossing of the leg force in (t0, t1], linearly interpolated."""
    k = np.flatnonzero((t > t0) & (t <= t1))
    if k.size < 2:
        return np.nan
    fk = f[k]
    c = np.flatnonzero((fk[:-1] > 0) & (fk[1:] <= 0))
    if not c.size:
        return np.nan
    i = k[c[-1]]
    return float(t[i] + (t[i + 1] - t[i]) * f[i] / (f[i] - f[i + 1]))


@lru_cache(maxsize=8)
def sim_log(
    body: str,
    seed: int = 1,
    duration_s: float = 8.0,
    state_frames: bool = True,
    schedule: tuple[tuple[float, str, float], ...] = (),
    profile: str = "jerboa-boom-v1",
) -> SimLog:
    """``profile``: any profile; one whose bus is not the Jerboa's is simulated on the Jerboa's
    electronics and its frames made through its own DBC and mappings (canbus.simulated_body)."""
    from jerboa_lab.model.convert import frames_to_telemetry
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.sim2d.canbus import (
        BusOptions,
        FrameGenerator,
        SensorNoise,
        TickBlock,
        simulated_body,
    )
    from jerboa_lab.sim2d.headless import simulate

    prof = load_profile(profile)
    from jerboa_lab.model.profile import GAIN_NAMES

    run = simulate(
        simulated_body(prof), body, duration_s=duration_s, seed=seed, gain_schedule=schedule
    )
    opts = BusOptions(noise=SensorNoise(), drop_fraction=0.01, seed=seed)
    gains = {g: run.firmware[f"gain_{g}"] for g in GAIN_NAMES} if schedule else run.gains
    frames = FrameGenerator(prof, body, options=opts).frames(
        TickBlock.from_simrun(run), gains=gains
    )
    if not state_frames and "mode" in prof.controller:
        frames = frames.take(frames.arb_id != prof.frame_id(prof.controller["mode"].message))
    tel = frames_to_telemetry(frames, prof)
    gt = run.strides.copy()
    tr, t = run.truth, run.t
    gt["t_lo_force"] = [
        _force_zero(t, tr["leg_force_n"], a, b + 0.01)
        for a, b in zip(gt["t_td"], gt["t_lo"], strict=True)
    ]
    tl = gt["t_lo_force"].to_numpy()
    beta = np.interp(tl, t, tr["theta1"] + tr["phi1"])
    vx, vz = np.interp(tl, t, tr["xdot"]), np.interp(tl, t, tr["zdot"])
    gt["w_rad_lo_hip"] = -np.sin(beta) * vx + np.cos(beta) * vz
    gt["kappa_hip"] = -gt["w_rad_lo_hip"] / gt["w_rad"]
    return SimLog(run, tel, gt)


def match(table, truth, tol: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Row positions (analysis, truth) of strides whose TD agree within ``tol`` seconds."""
    a = table["t_td"].to_numpy()
    b = truth["t_td"].to_numpy()
    j = np.clip(np.searchsorted(b, a), 1, max(b.size - 1, 1))
    j = np.where(np.abs(b[j - 1] - a) < np.abs(b[j] - a), j - 1, j)
    ok = np.abs(b[j] - a) < tol
    return np.flatnonzero(ok), j[ok]
