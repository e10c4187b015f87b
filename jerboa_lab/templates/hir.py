"""Hybrid inertial reorientation (HIR): the attitude template in the a = M2 (phi1, phi2) coordinates.

The contraction factors zeta of the attitude return map, their unequal-time form, the bound on k,
and an exact (matrix-exponential) simulation of the hybrid linear system at finite k_g.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jerboa_lab.templates.linalg import ArrayLike


def hir_zeta(k: ArrayLike, omega_a: ArrayLike) -> np.ndarray:
    """HIR contraction zeta = e^(-k pi/omega_a) (1 - k pi/omega_a) (stance and flight pi/omega_a)."""
    u = np.asarray(k, float) * math.pi / np.asarray(omega_a, float)
    return np.exp(-u) * (1 - u)


def hir_zeta_unequal(
    k: ArrayLike, t_stance_s: ArrayLike, t_flight_s: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """(zeta_pitch, zeta_shape) for stance T_s and flight T_f, in the high-k_g limit.

    Pitch a1 is controlled in stance (decays e^(-k T_s)) and coasts in flight at the rate it had
    (factor 1 - k T_f); shape a2 the other way round.
    """
    k = np.asarray(k, float)
    ts, tf = np.asarray(t_stance_s, float), np.asarray(t_flight_s, float)
    return np.exp(-k * ts) * (1 - k * tf), np.exp(-k * tf) * (1 - k * ts)


def hir_k_bound(omega_a: float, delta_max: float, eps_a: float) -> float:
    """k > (2 omega_a / pi) log(1 + delta_max / eps_a) keeps |a| within eps_a (HIR proposition)."""
    return 2 * omega_a / math.pi * math.log1p(delta_max / eps_a)


def hir_return_map(
    a: np.ndarray, k: float, t_stance_s: float, t_flight_s: float, delta_bar: ArrayLike = 0.0
) -> np.ndarray:
    """Touchdown return map a -> (zeta_p a1, zeta_sh (a2 + delta_bar)); equal times give the paper's."""
    a = np.asarray(a, float)
    zp, zs = hir_zeta_unequal(k, t_stance_s, t_flight_s)
    return np.stack([zp * a[..., 0], zs * (a[..., 1] + np.asarray(delta_bar, float))], -1)


@dataclass(frozen=True)
class HirRun:
    """A simulation of the HIR hybrid system; state s = (a1, a2, a1dot, a2dot)."""

    td_state: np.ndarray  # (n + 1, 4) at each touchdown
    lo_state: np.ndarray  # (n, 4) at each liftoff
    t_s: np.ndarray  # dense samples, time from the first touchdown
    state: np.ndarray  # (m, 4)
    stance: np.ndarray  # (m,) bool


def _hir_matrices(k: float, k_g: float, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Augmented (5x5, last state = 1) system matrices of eq. (HIR) in stance and in flight."""
    a_st = np.zeros((5, 5))
    a_st[0, 2] = a_st[1, 3] = 1.0
    a_fl = a_st.copy()
    # stance: a1'' = -k_g (a1' + k a1), a2'' = delta; flight: a1'' = 0, a2'' = -k_g (a2' + k a2)
    a_st[2, 0], a_st[2, 2], a_st[3, 4] = -k_g * k, -k_g, delta
    a_fl[3, 1], a_fl[3, 3] = -k_g * k, -k_g
    return a_st, a_fl


def simulate_hir(
    a0: np.ndarray,
    adot0: np.ndarray,
    *,
    k: float,
    k_g: float,
    t_stance_s: float,
    t_flight_s: float,
    n_strides: int,
    delta: float = 0.0,
    samples_per_phase: int = 32,
) -> HirRun:
    """Simulate eq. (HIR) from a touchdown: stance (pitch controlled, shape disturbed by a constant
    ``delta``), then flight (shape controlled, pitch coasting), ``n_strides`` times.

    The modes are linear, so each phase is integrated exactly with a matrix exponential.
    """
    from scipy.linalg import expm

    a_st, a_fl = _hir_matrices(k, k_g, delta)
    phases = ((a_st, t_stance_s, True), (a_fl, t_flight_s, False))
    taus = [np.linspace(0.0, t, samples_per_phase) for _, t, _ in phases]
    props = [
        np.stack([expm(m * tau) for tau in tt]) for (m, _, _), tt in zip(phases, taus, strict=True)
    ]
    s = np.concatenate([np.asarray(a0, float), np.asarray(adot0, float), [1.0]])
    td, lo, ts, xs, st = [s[:4].copy()], [], [], [], []
    t0 = 0.0
    for _ in range(n_strides):
        for (_, dur, is_stance), tt, pr in zip(phases, taus, props, strict=True):
            traj = pr @ s
            ts.append(t0 + tt)
            xs.append(traj[:, :4])
            st.append(np.full(tt.size, is_stance))
            s = traj[-1]
            t0 += dur
            (lo if is_stance else td).append(s[:4].copy())
    return HirRun(
        np.array(td),
        np.array(lo).reshape(-1, 4),
        np.concatenate(ts) if ts else np.empty(0),
        np.concatenate(xs) if xs else np.empty((0, 4)),
        np.concatenate(st) if st else np.empty(0, bool),
    )


def hir_stride_eigenvalues(
    k: float, k_g: float, t_stance_s: float, t_flight_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues of the exact stride map of (a1, a1dot) and of (a2, a2dot), delta = 0.

    As k_g grows, one eigenvalue of each tends to zeta_pitch (resp. zeta_shape) and the other to 0.
    """
    from scipy.linalg import expm

    a_st, a_fl = _hir_matrices(k, k_g, 0.0)
    m = expm(a_fl * t_flight_s) @ expm(a_st * t_stance_s)
    m1 = m[np.ix_([0, 2], [0, 2])]
    m2 = m[np.ix_([1, 3], [1, 3])]
    return np.linalg.eigvals(m1), np.linalg.eigvals(m2)
