"""Estimate the inertia ratio i_b / i_t from the paper's hanging test.

Hung at its CoM and driven by a sinusoidal feed-forward tail torque, the robot conserves angular
momentum about the pivot: ``(i_b + i_t) phi1dot + i_t phi2dot = 0``, so the pitch coordinate
``a1 = (i_b + i_t) phi1 + i_t phi2`` stays constant while the shape ``a2`` oscillates. The ratio
``r = i_b / i_t`` that makes ``a1`` stillest minimises ``sum(((r + 1) phi1 + phi2)^2)`` over the
(de-meaned, optionally band-limited) angles, which has the closed form
``r + 1 = -<phi1, phi2> / <phi1, phi1>``.

The closed form gives a number for any log, so :func:`check_hanging_test` refuses one on
which it cannot hold: a window too short to cover a few swings, a tail barely driven (the ratio
is then noise over noise), or an a1 far from still at the best ratio (the robot does not hang
at its CoM, or something else acts on it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "estimate_inertia_ratio",
    "inertia_ratio_from_telemetry",
    "check_hanging_test",
    "MIN_DURATION_S",
    "MIN_SWING_RMS_RAD",
    "MAX_STILLNESS",
]

MIN_DURATION_S = 2.0  # a few periods of the paper's ~1-2 Hz feed-forward sinusoid
MIN_SWING_RMS_RAD = 0.05  # ~3 degrees rms of tail: ~100x the encoder and IMU noise
MAX_STILLNESS = 0.3  # rms(a1) / rms(i_t phi2) at the estimate


def _detrend(a: np.ndarray) -> np.ndarray:
    """Remove a straight line (slow drift of the hanging robot), ignoring NaNs."""
    n = np.arange(a.size, dtype=float)
    ok = np.isfinite(a)
    if ok.sum() < 3:
        return np.where(ok, a - np.nanmean(a), np.nan)
    p = np.polyfit(n[ok], a[ok], 1)
    return a - np.polyval(p, n)


def estimate_inertia_ratio(phi1: np.ndarray, phi2: np.ndarray) -> tuple[float, dict[str, float]]:
    """``(i_b / i_t, properties)`` from body pitch and tail angle of a hanging-at-CoM log.

    properties: ``stillness`` = rms(a1) / rms(i_t phi2) at the estimate (0 when a1 is perfectly
    still), ``phi2_rms_rad`` (how hard the tail was driven) and ``n`` (samples used).
    """
    p1, p2 = _detrend(np.asarray(phi1, float)), _detrend(np.asarray(phi2, float))
    ok = np.isfinite(p1) & np.isfinite(p2)
    p1, p2 = p1[ok], p2[ok]
    den = float(p1 @ p1)
    if p1.size < 10 or den <= 0:
        return float("nan"), {
            "stillness": float("nan"),
            "phi2_rms_rad": float("nan"),
            "n": int(p1.size),
        }
    s = -float(p1 @ p2) / den  # r + 1
    a1 = s * p1 + p2  # a1 / i_t
    props = {
        "stillness": float(np.sqrt(np.mean(a1**2)) / np.sqrt(np.mean(p2**2))),
        "phi2_rms_rad": float(np.sqrt(np.mean(p2**2))),
        "n": int(p1.size),
    }
    return s - 1.0, props


def inertia_ratio_from_telemetry(
    tel: Any, t_start: float = 0.0, t_stop: float = np.inf
) -> tuple[float, dict[str, float]]:
    """:func:`estimate_inertia_ratio` on a telemetry table (optionally a time window); the
    properties also give ``duration_s``, the time the valid samples span."""
    c = tel.columns
    m = (c["t_s"] >= t_start) & (c["t_s"] <= t_stop)
    if "valid" in c:
        m &= c["valid"]
    ratio, props = estimate_inertia_ratio(c["phi1_rad"][m], c["phi2_rad"][m])
    t = np.asarray(c["t_s"])[m]
    props["duration_s"] = float(t[-1] - t[0]) if t.size else 0.0
    return ratio, props


def check_hanging_test(
    ratio: float,
    props: dict[str, float],
    *,
    min_duration_s: float = MIN_DURATION_S,
    min_swing_rms_rad: float = MIN_SWING_RMS_RAD,
    max_stillness: float = MAX_STILLNESS,
) -> None:
    """Refuse an estimate that cannot hold (PreconditionError naming the figure that failed)."""
    from jerboa_lab.errors import PreconditionError

    dur = float(props.get("duration_s", np.nan))
    if not np.isfinite(ratio) or not dur >= min_duration_s:
        raise PreconditionError(
            f"too little usable pitch and tail data: {props.get('n', 0)} valid samples over "
            f"{dur:.2f} s, needs >= {min_duration_s:g} s of a hanging test with the tail driven",
            "duration_s",
            dur,
            f">= {min_duration_s:g} s",
        )
    swing = float(props["phi2_rms_rad"])
    if not swing >= min_swing_rms_rad:
        raise PreconditionError(
            f"the tail barely swings: tail swing rms = {swing:.4f} rad, needs >= "
            f"{min_swing_rms_rad:g} rad; drive the tail harder (a sinusoidal feed-forward torque)",
            "phi2_rms_rad",
            swing,
            f">= {min_swing_rms_rad:g} rad",
        )
    still = float(props["stillness"])
    if not still <= max_stillness:
        raise PreconditionError(
            f"a1 is far from still at the best ratio: stillness = {still:.3f}, needs <= "
            f"{max_stillness:g}; hang the robot at its CoM and keep it off the ground",
            "stillness",
            still,
            f"<= {max_stillness:g}",
        )
