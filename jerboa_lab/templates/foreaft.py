"""Fore-aft template: modified BHop with Raibert stepping, and the leg-polar coordinates w = h_w(v).

The MBHop map is the paper's formula unchanged: R(t) is the counter-clockwise rotation, beta is the
absolute leg angle at touchdown with positive beta putting the toe ahead of the hip, v = (xdot,
zdot) with z up, and the sweep gamma = beta_TD - beta_LO is positive when running forward. The
paper's SLIP coordinates place the hip at toe + theta2 (-sin theta, cos theta), the same sense as
docs/conventions.md, so no sign changes; tests/templates settle it against a physical stance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from jerboa_lab.templates.base import profile_and_gains
from jerboa_lab.templates.linalg import ArrayLike, numerical_jacobian, rotate, rotation
from jerboa_lab.templates.vertical import VerticalTemplate

if TYPE_CHECKING:
    from jerboa_lab.model.profile import Profile


@dataclass(frozen=True)
class ForeAftTemplate:
    """Modified BHop with Raibert stepping: F(v, kappa) = R(gamma - beta) diag(1, kappa) R(-beta) v.

    v = (xdot, zdot) at touchdown (m/s, z up, zdot < 0), gamma(v1) = v1 T_s / rho_l the stance sweep,
    beta(v1) = gamma/2 + k_p (v1 - xdot*) the Raibert touchdown angle (rad, toe ahead positive).
    """

    t_s_s: float
    rho_l_m: float
    k_p_radspm: float
    xdot_star_mps: float

    @classmethod
    def from_profile(
        cls, profile: Profile | str | None = None, gains: Mapping[str, float] | None = None
    ) -> ForeAftTemplate:
        """Leg length of the profile and its default gains t_s, k_p, xdot_star (overridable)."""
        p, g = profile_and_gains(profile, gains)
        return cls(g["t_s"], p.robot.leg_length_m, g["k_p"], g["xdot_star"])

    @property
    def dbeta_dv1(self) -> float:
        """D beta = T_s / (2 rho_l) + k_p (rad s/m)."""
        return self.t_s_s / (2 * self.rho_l_m) + self.k_p_radspm

    def sweep(self, v1: ArrayLike) -> np.ndarray:
        """gamma = v1 T_s / rho_l (rad): the angle the leg sweeps in stance."""
        return np.asarray(v1, float) * self.t_s_s / self.rho_l_m

    def neutral_angle(self, v1: ArrayLike) -> np.ndarray:
        """beta* = gamma / 2 (rad): the touchdown angle that keeps the speed."""
        return 0.5 * self.sweep(v1)

    def td_angle(self, v1: ArrayLike) -> np.ndarray:
        """Raibert touchdown angle beta(v1) = beta*(v1) + k_p (v1 - xdot*) (rad)."""
        v1 = np.asarray(v1, float)
        return self.neutral_angle(v1) + self.k_p_radspm * (v1 - self.xdot_star_mps)

    def return_map(
        self, v: np.ndarray, kappa: ArrayLike = 1.0, beta: ArrayLike | None = None
    ) -> np.ndarray:
        """Next touchdown velocity F(v, kappa) for (..., 2) arrays; ``beta`` overrides Raibert's."""
        v = np.asarray(v, float)
        b = self.td_angle(v[..., 0]) if beta is None else np.asarray(beta, float)
        w = rotate(-b, v)
        w = np.stack([w[..., 0], np.asarray(kappa, float) * w[..., 1]], -1)
        return rotate(self.sweep(v[..., 0]) - b, w)

    def jacobian(self, v: np.ndarray, kappa: float = 1.0, h: float = 1e-6) -> np.ndarray:
        """Numerical Jacobian D_v F(v, kappa), (..., 2, 2)."""
        return numerical_jacobian(lambda u: self.return_map(u, kappa), v, h)

    def jacobian_analytic(self, v: np.ndarray) -> np.ndarray:
        """D F(v, 1) = R + J R v (D gamma - 2 D beta) e1^T with R = R(gamma - 2 beta) (paper)."""
        v = np.asarray(v, float)
        ang = self.sweep(v[..., 0]) - 2 * self.td_angle(v[..., 0])
        r = rotation(ang)
        jrv = rotate(ang + math.pi / 2, v)  # J R v
        d = self.t_s_s / self.rho_l_m - 2 * self.dbeta_dv1
        outer = np.zeros(v.shape[:-1] + (2, 2))
        outer[..., :, 0] = d * jrv
        return r + outer

    def fixed_point(self, v2_star_mps: ArrayLike) -> np.ndarray:
        """Fixed points v* = (xdot*, v2*) of F(., 1): any vertical TD velocity v2* (set by hopping)."""
        v2 = np.asarray(v2_star_mps, float)
        return np.stack([np.full_like(v2, self.xdot_star_mps), v2], -1)

    def jacobian_at_fixed_point(self, v2_star_mps: float) -> np.ndarray:
        """[[1 + 2 k_p v2*, 0], [-2 k_p v1*, 1]] (paper, eq. FbhisoEval)."""
        kp, v1 = self.k_p_radspm, self.xdot_star_mps
        return np.array([[1 + 2 * kp * v2_star_mps, 0.0], [-2 * kp * v1, 1.0]])

    def eigenvalues_at_fixed_point(self, v2_star_mps: float) -> tuple[float, float]:
        """{1, 1 + 2 k_p v2*}: neutral speed magnitude, and the fore-aft contraction."""
        return 1.0, 1.0 + 2 * self.k_p_radspm * v2_star_mps

    # -- leg-polar coordinates
    def hw(self, v: np.ndarray) -> np.ndarray:
        """w = h_w(v) = R(-beta(v)) v: (tangential, radial) TD velocity in the leg frame (m/s).

        w2 is the rate of change of leg length (negative at touchdown); w1 > 0 running forward.
        """
        v = np.asarray(v, float)
        return rotate(-self.td_angle(v[..., 0]), v)

    def hw_inverse(self, w: np.ndarray, v_guess: np.ndarray | None = None) -> np.ndarray:
        """v with h_w(v) = w, by Newton's method.

        h_w is only a local diffeomorphism, so the answer depends on the start: by default the
        fixed-point iteration v <- R(beta(v1)) w from v = w, which picks the branch through the
        operating range. Near a solution its rate is |v2| (T_s/(2 rho_l) + k_p), below 1 exactly
        on the operating side of the singular line, so it runs until it has converged there
        (slowly near the line), not a fixed number of times.
        """
        w = np.asarray(w, float)
        if v_guess is None:
            v = w.copy()
            for _ in range(2000):
                nxt = rotate(self.td_angle(v[..., 0]), w)
                done = np.all(np.abs(nxt - v) < 1e-9 * (1 + np.abs(v)))
                v = nxt
                if done:
                    break
        else:
            v = np.array(v_guess, float)
        for _ in range(50):
            r = self.hw(v) - w
            jac = self.hw_jacobian(v)
            step = np.linalg.solve(jac, r[..., None])[..., 0]
            v = v - step
            if np.all(np.abs(step) < 1e-14 * (1 + np.abs(v))):
                break
        return v

    def hw_jacobian(self, v: np.ndarray) -> np.ndarray:
        """D h_w = R - J R v D beta e1^T with R = R(-beta) (paper, Lemma 1)."""
        v = np.asarray(v, float)
        b = self.td_angle(v[..., 0])
        jrv = rotate(math.pi / 2 - b, v)
        out = rotation(-b).copy()
        out[..., :, 0] -= self.dbeta_dv1 * jrv
        return out

    def hw_jacobian_det(self, v: np.ndarray) -> np.ndarray:
        """det D h_w = 1 + v2 (T_s/(2 rho_l) + k_p): zero on the singular line."""
        return 1.0 + np.asarray(v, float)[..., 1] * self.dbeta_dv1

    @property
    def hw_singular_v2_mps(self) -> float:
        """The line v2 = -1 / (T_s/(2 rho_l) + k_p) (m/s) on which h_w is singular."""
        return -1.0 / self.dbeta_dv1

    def hw_singular_distance(self, v: np.ndarray) -> np.ndarray:
        """Signed distance v2 - v2_singular (m/s): > 0 on the shallow side, < 0 beyond the line."""
        return np.asarray(v, float)[..., 1] - self.hw_singular_v2_mps

    def near_hw_singular(self, v: np.ndarray, tol_mps: float = 0.1) -> np.ndarray:
        """Flag touchdown velocities within ``tol_mps`` of the singular line of h_w."""
        return np.abs(self.hw_singular_distance(v)) < tol_mps


def kappa_of_w2(w2_mps: ArrayLike, vertical: VerticalTemplate) -> np.ndarray:
    """kappa = h_kappa(-w2): the velocity gain the vertical template predicts for a radial TD rate."""
    return vertical.velocity_gain(-np.asarray(w2_mps, float))
