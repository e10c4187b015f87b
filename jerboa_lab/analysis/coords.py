"""Template coordinates: the vertical state x, the leg-frame velocity w, the attitude a.

All functions are vectorised and unit-carrying by name (SI, radians):

- vertical: deflection ``chi = rho_l - theta2`` (``theta2`` = hip-to-pinned-toe distance in stance),
  ``x = (chi, chidot / omega)``, phase ``angle(x) = atan2(x1, x2)`` (from the x2 axis, as the pump uses);
- SLIP / fore-aft: ``w = R(-beta) v`` -> ``(w_tan, w_rad)``, ``w_rad`` = rate of change of leg length;
- attitude: ``a = M2 (phi1, phi2)`` with ``M2 = [[i_b + i_t, i_t], [i_t, i_t]]``.
"""

from __future__ import annotations

import numpy as np

from jerboa_lab.analysis.segment import Events, SegmentParams, _gather

__all__ = [
    "leg_frame",
    "from_leg_frame",
    "vertical_state",
    "vertical_phase",
    "attitude",
    "stance_deflection",
    "template_series",
]


def leg_frame(vx: np.ndarray, vz: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``w = R(-beta) v``: tangential ``v . (cos b, sin b)`` and radial ``v . (-sin b, cos b)``.

    The radial unit vector points from the toe to the hip, so ``w_rad < 0`` while landing.
    """
    c, s = np.cos(beta), np.sin(beta)
    return c * vx + s * vz, -s * vx + c * vz


def from_leg_frame(
    w_tan: np.ndarray, w_rad: np.ndarray, beta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`leg_frame`: ``v = R(beta) w``."""
    c, s = np.cos(beta), np.sin(beta)
    return c * w_tan - s * w_rad, s * w_tan + c * w_rad


def vertical_state(
    chi: np.ndarray, chidot: np.ndarray, omega: float
) -> tuple[np.ndarray, np.ndarray]:
    """The vertical template's state ``x = (chi, chidot / omega)`` (both in metres)."""
    return chi, chidot / omega


def vertical_phase(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Phase measured from the x2 axis: ``atan2(x1, x2)`` (so the pump is ``cos(phase)``)."""
    return np.arctan2(x1, x2)


def attitude(phi1: np.ndarray, phi2: np.ndarray, m2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``a = M2 (phi1, phi2)``: pitch ``a1`` and shape ``a2`` (kg*m^2*rad)."""
    return m2[0, 0] * phi1 + m2[0, 1] * phi2, m2[1, 0] * phi1 + m2[1, 1] * phi2


def stance_deflection(
    z: np.ndarray,
    zdot: np.ndarray,
    theta_s: np.ndarray,
    theta_s_dot: np.ndarray,
    ev: Events,
    params: SegmentParams | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Leg deflection ``chi`` and its rate per sample; NaN outside stance.

    With the toe on the ground the leg length is ``theta2 = z / cos(theta_s)`` (pinned or sliding),
    so ``chi = rho_l - z / cos(theta_s)``.
    """
    p = params or ev.params
    n = z.size
    chi = np.full(n, np.nan)
    chid = np.full(n, np.nan)
    ok = np.isfinite(ev.td["t"]) & np.isfinite(ev.lo["t"])
    idx, _ = _gather(ev.td["k"][ok] + 1, ev.lo["k"][ok] + 1)
    c, s = np.cos(theta_s[idx]), np.sin(theta_s[idx])
    chi[idx] = p.rho_l - z[idx] / c
    chid[idx] = -(zdot[idx] * c + z[idx] * s * theta_s_dot[idx]) / (c * c)
    return chi, chid


def template_series(tel: object, ev: Events, m2: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sample template coordinates of a telemetry table (NaN where undefined).

    Keys: ``chi_m, x1_m, x2_m, phase_rad, theta_s_rad, a1, a2, stance`` (bool).
    """
    c = tel.columns  # type: ignore[attr-defined]
    p = ev.params
    theta_s = c["theta1_rad"] + c["phi1_rad"]
    theta_s_dot = np.nan_to_num(c["theta1dot_radps"] + c["phi1dot_radps"])
    chi, chid = stance_deflection(c["z_m"], c["zdot_mps"], theta_s, theta_s_dot, ev, p)
    x1, x2 = vertical_state(chi, chid, p.omega)
    a1, a2 = attitude(c["phi1_rad"], c["phi2_rad"], m2)
    return {
        "chi_m": chi,
        "x1_m": x1,
        "x2_m": x2,
        "phase_rad": vertical_phase(x1, x2),
        "theta_s_rad": theta_s,
        "a1": a1,
        "a2": a2,
        "stance": np.isfinite(chi),
    }
