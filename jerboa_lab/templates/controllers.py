"""The four template controllers of the paper's Table II as pure functions (scalar or array in).

The emulated firmware plays them back unchanged on every body; the analysis and the UI use them to
say what the controller commanded. Signs follow docs/conventions.md.
"""

from __future__ import annotations

import math

import numpy as np

from jerboa_lab.templates.linalg import ArrayLike


def pump_accel(
    chi_m: ArrayLike, chidot_mps: ArrayLike, omega_radps: float, k_t_mps2: float, eps_m: float
) -> ArrayLike:
    """Vertical: the tail energy pump g_v = k_t x2 / (|x| + eps), x = (chi, chidot/omega) (m/s^2)."""
    if type(chi_m) is float and type(chidot_mps) is float:  # the 500 Hz firmware: no numpy
        x2s = chidot_mps / omega_radps
        return k_t_mps2 * x2s / (math.hypot(chi_m, x2s) + eps_m)
    x1 = np.asarray(chi_m, float)
    x2 = np.asarray(chidot_mps, float) / omega_radps
    return k_t_mps2 * x2 / (np.hypot(x1, x2) + eps_m)


def neutral_td_angle(xdot_mps: ArrayLike, t_s_s: float, rho_l_m: float) -> ArrayLike:
    """Fore-aft: Raibert's neutral touchdown angle beta* = gamma/2 = xdot T_s / (2 rho_l) (rad)."""
    return np.asarray(xdot_mps, float) * t_s_s / (2.0 * rho_l_m)


def raibert_td_angle(
    xdot_mps: ArrayLike, t_s_s: float, rho_l_m: float, k_p_radspm: float, xdot_star_mps: float
) -> ArrayLike:
    """Fore-aft: Raibert stepping beta(xdot) = beta*(xdot) + k_p (xdot - xdot*) (rad, toe ahead +)."""
    if type(xdot_mps) is float:  # the 500 Hz firmware: no numpy
        return xdot_mps * t_s_s / (2.0 * rho_l_m) + k_p_radspm * (xdot_mps - xdot_star_mps)
    v = np.asarray(xdot_mps, float)
    return neutral_td_angle(v, t_s_s, rho_l_m) + k_p_radspm * (v - xdot_star_mps)


def pitch_control(a1: ArrayLike, a1dot: ArrayLike, k_per_s: float, k_g_per_s: float) -> ArrayLike:
    """Pitch: g_p(a1, a1dot) = -k_g k a1 - k_g a1dot; the hip applies tau_h = -g_p in stance."""
    if type(a1) is float and type(a1dot) is float:  # the 500 Hz firmware: no numpy
        return -k_g_per_s * k_per_s * a1 - k_g_per_s * a1dot
    return -k_g_per_s * k_per_s * np.asarray(a1, float) - k_g_per_s * np.asarray(a1dot, float)


def shape_control(a2: ArrayLike, a2dot: ArrayLike, k_per_s: float, k_g_per_s: float) -> ArrayLike:
    """Shape: g_sh(a2, a2dot) = -k_g k a2 - k_g a2dot; the tail applies tau_t = g_sh in flight."""
    if type(a2) is float and type(a2dot) is float:  # the 500 Hz firmware: no numpy
        return -k_g_per_s * k_per_s * a2 - k_g_per_s * a2dot
    return -k_g_per_s * k_per_s * np.asarray(a2, float) - k_g_per_s * np.asarray(a2dot, float)
