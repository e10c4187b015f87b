"""The paper's 1-DOF templates as numerical references (numpy/scipy, no physics engine).

These are the abstract closed-loop models the Jerboa's four controllers were designed on. The lab
overlays their predictions on measured or simulated strides and the tests check the paper's claims
against them:

- :class:`VerticalTemplate`: spring-mass-damper in compression chi with the tail energy pump,
  stance flow with touchdown/liftoff events at chi = 0, flight reversing the velocity; stance map
  F1, velocity gain kappa, the kappa return map, its fixed point and slope, the limit cycle.
- :class:`ForeAftTemplate`: the modified-BHop touchdown-velocity return map F(v, kappa) with
  Raibert stepping, its Jacobian and eigenvalues, the leg-polar coordinates w = h_w(v) and the
  line where h_w is singular.
- HIR (hybrid inertial reorientation): the contraction factors zeta of the attitude return map,
  their unequal-time form, the bound on k, and a simulation of the hybrid linear system.

Signs follow docs/conventions.md. The MBHop map is the paper's formula unchanged: R(t) is the
counter-clockwise rotation [[cos t, -sin t], [sin t, cos t]], beta is the absolute leg angle at
touchdown with positive beta putting the toe ahead of the hip, v = (xdot, zdot) with z up, and the
sweep gamma = beta_TD - beta_LO is positive when running forward. The paper's SLIP coordinates place
the hip at toe + theta2 (-sin theta, cos theta), which is the same sense as ours, so no sign changes;
tests/sim2d/test_templates.py settles it against a physical stance simulation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache, cached_property
from typing import TYPE_CHECKING, Literal

import numpy as np

from jerboa_lab.errors import JerboaError

if TYPE_CHECKING:
    from jerboa_lab.model.profile import Profile

ArrayLike = float | np.ndarray


class TemplateError(JerboaError, ValueError):
    """Template parameters for which the requested quantity does not exist (e.g. no limit cycle)."""


# ----------------------------------------------------------------------------------------- helpers


def rotation(angle: ArrayLike) -> np.ndarray:
    """Counter-clockwise rotation matrices R(angle), shape (..., 2, 2)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def rotate(angle: ArrayLike, v: np.ndarray) -> np.ndarray:
    """R(angle) @ v for vectors v of shape (..., 2), broadcasting angle over the leading axes."""
    v = np.asarray(v, dtype=float)
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


J = np.array([[0.0, -1.0], [1.0, 0.0]])
"""The planar skew-symmetric matrix of the paper (rotation by +pi/2)."""


def numerical_jacobian(f, v: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian of a map R^2 -> R^2 acting on (..., 2) arrays: (..., 2, 2)."""
    v = np.asarray(v, dtype=float)
    cols = []
    for j in range(2):
        dv = np.zeros(2)
        dv[j] = h
        cols.append((f(v + dv) - f(v - dv)) / (2 * h))
    return np.stack(cols, -1)


def _gains(
    profile: Profile | str | None, gains: Mapping[str, float] | None
) -> tuple[Profile, dict[str, float]]:
    from jerboa_lab.model.profile import load_profile

    p = load_profile(profile)
    g = p.default_gains()
    if gains:
        g.update({k: float(v) for k, v in gains.items()})
    return p, g


# ------------------------------------------------------------------------------ vertical template


@dataclass(frozen=True)
class StanceResult:
    """One stance of the vertical template from touchdown (chi = 0, chidot > 0) to liftoff."""

    chidot_td_mps: float
    chidot_lo_mps: float  # negative: the leg extends at liftoff
    stance_s: float
    t_s: np.ndarray  # dense samples from TD (0) to LO
    chi_m: np.ndarray
    chidot_mps: np.ndarray


@dataclass(frozen=True)
class VerticalRun:
    """Several strides of the hybrid vertical template (stance flow, flight reverses velocity)."""

    chidot_td_mps: np.ndarray  # (n + 1,) touchdown compression rate of each stride, and the next
    chidot_lo_mps: np.ndarray  # (n,)
    stance_s: np.ndarray  # (n,)
    stride: np.ndarray  # dense samples: stride index
    t_s: np.ndarray  # dense samples: time from that stride's TD
    chi_m: np.ndarray
    chidot_mps: np.ndarray


@dataclass(frozen=True)
class LimitCycle:
    """The predicted stance arc of the vertical limit cycle, sampled from TD to LO."""

    t_s: np.ndarray  # time from touchdown
    chi_m: np.ndarray  # compression (m), sag included when asked
    chidot_mps: np.ndarray  # compression rate (m/s)
    phase_rad: np.ndarray  # angle of (chi - sag, chidot/omega) from the x2 axis: atan2(x1, x2)
    radius_m: float
    sag_m: float
    stance_s: float


@dataclass(frozen=True)
class VerticalTemplate:
    """Vertical hopping template: chi'' + 2 beta omega chi' + omega^2 chi = tau with the tail pump.

    State x = (chi, chidot/omega) in metres; the pump tau = k_t x2 / (|x| + eps) (m/s^2) gives the
    closed-loop stance flow xdot = -omega J x + (-2 beta omega + k_t / (omega (|x| + eps))) x2 e2.
    Touchdown and liftoff are at x1 = chi = 0; ballistic flight reverses chidot. Gravity in stance
    is neglected, as in the paper (see :meth:`limit_cycle` for the static-sag offset).
    """

    omega_radps: float = 30.0
    damping_ratio: float = 0.12
    k_t_mps2: float = 8.0
    eps_m: float = 0.005
    rtol: float = 1e-10
    atol: float = 1e-13

    @classmethod
    def from_profile(
        cls, profile: Profile | str | None = None, gains: Mapping[str, float] | None = None
    ) -> VerticalTemplate:
        """Leg model (omega, beta) of the profile and its default gains k_t, eps (overridable)."""
        p, g = _gains(profile, gains)
        return cls(p.leg.omega_radps, p.leg.damping_ratio, g["k_t"], g["eps"])

    # -- closed forms
    @property
    def radius_m(self) -> float:
        """Limit-cycle radius |x|* = k_t / (2 beta omega^2) - eps (m); <= 0 means no cycle."""
        return self.k_t_mps2 / (2 * self.damping_ratio * self.omega_radps**2) - self.eps_m

    @property
    def chidot_star_mps(self) -> float:
        """Touchdown compression rate on the limit cycle, omega |x|* (m/s)."""
        return self.omega_radps * self.radius_m

    def predicted_stance_slope(self) -> float:
        """D F1 at the fixed point from linearising the flow about the invariant circle.

        On |x| = r* the flow is a pure rotation at omega, and radial perturbations obey
        d(dr)/dphi = -cos^2(phi) 2 beta r*/(r* + eps) dr, so half a turn multiplies them by
        exp(-pi beta r*/(r* + eps)); F1 maps to negative rates, hence the minus sign.
        """
        r = self._require_cycle()
        return -math.exp(-math.pi * self.damping_ratio * r / (r + self.eps_m))

    # -- the flow
    def flow(self, x: np.ndarray) -> np.ndarray:
        """Closed-loop stance vector field on (..., 2) arrays of x = (chi, chidot/omega)."""
        x = np.asarray(x, dtype=float)
        w, b = self.omega_radps, self.damping_ratio
        r = np.hypot(x[..., 0], x[..., 1])
        gain = -2 * b * w + self.k_t_mps2 / (w * (r + self.eps_m))
        return np.stack([w * x[..., 1], -w * x[..., 0] + gain * x[..., 1]], -1)

    def pump_mps2(self, x: np.ndarray) -> np.ndarray:
        """Pump acceleration on chi, tau = k_t x2 / (|x| + eps) (m/s^2)."""
        x = np.asarray(x, dtype=float)
        return self.k_t_mps2 * x[..., 1] / (np.hypot(x[..., 0], x[..., 1]) + self.eps_m)

    def stance(self, chidot_td_mps: float, n_samples: int = 0) -> StanceResult:
        """Integrate one stance from (0, chidot_td/omega) to the liftoff event x1 = 0 (solve_ivp)."""
        from scipy.integrate import solve_ivp

        c = float(chidot_td_mps)
        w = self.omega_radps
        if not c > 0:
            empty = np.empty(0)
            return StanceResult(c, math.nan, math.nan, empty, empty, empty)

        def f(_t: float, y: np.ndarray) -> np.ndarray:
            return self.flow(y)

        def liftoff(_t: float, y: np.ndarray) -> float:
            return y[0]

        liftoff.terminal = True  # type: ignore[attr-defined]
        liftoff.direction = -1  # type: ignore[attr-defined]
        sol = solve_ivp(
            f,
            (0.0, 8 * math.pi / w),
            [0.0, c / w],
            events=liftoff,
            rtol=self.rtol,
            atol=self.atol,
            dense_output=n_samples > 0,
        )
        if not sol.t_events[0].size:
            raise TemplateError(f"no liftoff within 4 periods from chidot_td = {c} m/s")
        t_lo = float(sol.t_events[0][0])
        x_lo = sol.y_events[0][0]
        if n_samples > 0:
            ts = np.linspace(0.0, t_lo, n_samples)
            xs = sol.sol(ts)
            xs[0, -1] = 0.0
        else:
            ts, xs = np.empty(0), np.empty((2, 0))
        return StanceResult(c, float(w * x_lo[1]), t_lo, ts, xs[0], w * xs[1])

    def stance_map(self, chidot_td_mps: ArrayLike) -> np.ndarray:
        """F1: touchdown compression rate -> liftoff compression rate (m/s, negative); NaN if <= 0."""
        c = np.asarray(chidot_td_mps, dtype=float)
        out = np.array([self.stance(ci).chidot_lo_mps for ci in c.ravel()])
        return out.reshape(c.shape)

    def stance_time(self, chidot_td_mps: ArrayLike) -> np.ndarray:
        """Stance duration (s) from each touchdown compression rate."""
        c = np.asarray(chidot_td_mps, dtype=float)
        return np.array([self.stance(ci).stance_s for ci in c.ravel()]).reshape(c.shape)

    def velocity_gain(self, chidot_td_mps: ArrayLike) -> np.ndarray:
        """kappa = h_kappa(chidot) = -F1(chidot) / chidot: the effective restitution of stance."""
        c = np.asarray(chidot_td_mps, dtype=float)
        return -self.stance_map(c) / c

    def velocity_gain_inverse(self, kappa: ArrayLike) -> np.ndarray:
        """h_kappa^-1: the touchdown compression rate whose stance has velocity gain kappa (m/s)."""
        from scipy.optimize import brentq

        k = np.asarray(kappa, dtype=float)
        c0 = self.fixed_point()
        # h_kappa is monotone: try a bracket of a factor 2 around the fixed point first (kappa
        # near 1, the usual question: fewer stance integrations), then the wide one
        brackets = [(0.5 * c0, 2.0 * c0), (1e-3 * c0, 1e2 * c0)]
        gain_at = cache(lambda c: float(self.velocity_gain(c)))  # each end integrated once
        out = np.full(k.size, np.nan)
        for i, ki in enumerate(k.ravel()):
            for lo, hi in brackets:
                g_lo, g_hi = gain_at(lo), gain_at(hi)
                if min(g_lo, g_hi) < ki < max(g_lo, g_hi):
                    out[i] = brentq(
                        lambda c, ki=ki: float(self.velocity_gain(c)) - ki,
                        lo,
                        hi,
                        xtol=1e-15,
                        rtol=4 * np.finfo(float).eps,
                    )
                    break
        return out.reshape(k.shape)

    def kappa_return_map(self, kappa: ArrayLike) -> np.ndarray:
        """F_kappa(kappa) = h_kappa(kappa h_kappa^-1(kappa)): stride-to-stride velocity gain."""
        k = np.asarray(kappa, dtype=float)
        c = self.velocity_gain_inverse(k)
        return self.velocity_gain(k * c)

    def fixed_point(self) -> float:
        """chidot* with F1(chidot*) = -chidot* (m/s), found numerically from the flow (cached)."""
        return self._fixed_point

    @cached_property
    def _fixed_point(self) -> float:
        from scipy.optimize import brentq

        guess = self.omega_radps * self._require_cycle()
        return float(
            brentq(
                lambda c: float(self.stance_map(c)) + c,
                0.2 * guess,
                5.0 * guess,
                xtol=1e-15,
                rtol=4 * np.finfo(float).eps,
            )
        )

    def stance_map_slope(self, chidot_td_mps: float | None = None, rel_step: float = 1e-4) -> float:
        """D F1 at chidot (default the fixed point), by central difference of the flow."""
        c = self.fixed_point() if chidot_td_mps is None else float(chidot_td_mps)
        h = rel_step * c
        return float((self.stance_map(c + h) - self.stance_map(c - h)) / (2 * h))

    def kappa_map_slope(self, kappa: float = 1.0, step: float = 1e-4) -> float:
        """D F_kappa at kappa (default the fixed point 1), by central difference."""
        f = self.kappa_return_map(np.array([kappa - step, kappa + step]))
        return float((f[1] - f[0]) / (2 * step))

    def simulate(self, chidot_td_mps: float, n_strides: int, n_samples: int = 64) -> VerticalRun:
        """Iterate the hybrid template: stance flow to liftoff, flight reverses the velocity."""
        td = [float(chidot_td_mps)]
        lo, ts_, parts = [], [], []
        for i in range(n_strides):
            s = self.stance(td[-1], n_samples)
            lo.append(s.chidot_lo_mps)
            ts_.append(s.stance_s)
            parts.append((np.full(s.t_s.size, i), s.t_s, s.chi_m, s.chidot_mps))
            td.append(-s.chidot_lo_mps)
        cat = [np.concatenate([p[j] for p in parts]) if parts else np.empty(0) for j in range(4)]
        return VerticalRun(
            np.array(td), np.array(lo), np.array(ts_), cat[0].astype(np.int64), *cat[1:]
        )

    def limit_cycle(
        self,
        n: int = 181,
        *,
        gravity_mps2: float = 0.0,
        liftoff: Literal["chi", "force"] = "chi",
    ) -> LimitCycle:
        """The predicted stance arc (for plots), from touchdown at chi = 0 to liftoff.

        On the cycle the flow is a rotation at omega of radius |x|*. With ``gravity_mps2`` the
        oscillation centre moves to the static sag g/omega^2 (the template run in chi - sag), so the
        arc between the chi = 0 crossings is longer than half a turn, as on gravity-loaded data.
        ``liftoff="force"`` ends the arc where the leg force omega^2 chi + 2 beta omega chidot
        reaches zero (the physical liftoff of a damped leg) instead of at chi = 0.
        """
        r = self._require_cycle()
        w, b = self.omega_radps, self.damping_ratio
        sag = gravity_mps2 / w**2
        if sag >= r:
            raise TemplateError(
                f"static sag {sag:.4f} m >= limit-cycle radius {r:.4f} m: no flight"
            )
        # x = (chi - sag, chidot/omega) = r (sin p, cos p); the arc p0 -> p1 has chi >= 0.
        p0 = -math.asin(sag / r)
        if liftoff == "chi":
            p1 = math.pi + math.asin(sag / r)
        else:  # sin p + 2b cos p = -sag/r  <=>  sqrt(1+4b^2) sin(p + atan 2b) = -sag/r
            m = math.hypot(1.0, 2 * b)
            p1 = math.pi + math.asin(sag / (r * m)) - math.atan(2 * b)
        p = np.linspace(p0, p1, n)
        chi = sag + r * np.sin(p)
        chi[0] = 0.0
        if liftoff == "chi":
            chi[-1] = 0.0
        return LimitCycle((p - p0) / w, chi, w * r * np.cos(p), p, r, sag, (p1 - p0) / w)

    def _require_cycle(self) -> float:
        r = self.radius_m
        if r <= 0:
            raise TemplateError(
                f"k_t = {self.k_t_mps2} m/s^2 too small for a limit cycle: "
                f"|x|* = k_t/(2 beta omega^2) - eps = {r:.4g} m <= 0"
            )
        return r


def chi_phase(chi_m: ArrayLike, chidot_mps: ArrayLike, omega_radps: float) -> np.ndarray:
    """Phase of x = (chi, chidot/omega) measured from the x2 axis: atan2(x1, x2) (rad)."""
    return np.arctan2(np.asarray(chi_m, float), np.asarray(chidot_mps, float) / omega_radps)


# ------------------------------------------------------------------------------ fore-aft template


@dataclass(frozen=True)
class ForeAftTemplate:
    """Modified BHop with Raibert stepping: F(v, kappa) = R(gamma - beta) diag(1, kappa) R(-beta) v.

    v = (xdot, zdot) at touchdown (m/s, z up, zdot < 0), gamma(v1) = v1 T_s / rho_l the stance sweep,
    beta(v1) = gamma/2 + k_p (v1 - xdot*) the Raibert touchdown angle (rad, toe ahead positive).
    """

    t_s_s: float = 0.10
    rho_l_m: float = 0.105
    k_p_radspm: float = 0.10
    xdot_star_mps: float = 0.5

    @classmethod
    def from_profile(
        cls, profile: Profile | str | None = None, gains: Mapping[str, float] | None = None
    ) -> ForeAftTemplate:
        """Leg length of the profile and its default gains t_s, k_p, xdot_star (overridable)."""
        p, g = _gains(profile, gains)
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


# ------------------------------------------------------------------------------------------- HIR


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
