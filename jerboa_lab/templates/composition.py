"""The templates' predictions of what the app measures, corrected where the robot departs from them.

docs/fidelity.md derives each one. Three families:

- :class:`LoadedVertical`: the vertical template (paper eq. fVH) as the robot runs it: gravity in
  stance and in flight, the leg's damper, touchdown at rest length and liftoff where the ground
  force vanishes (the stride table's events), and the leg carrying the whole robot's weight on the
  hip's inertial mass m_b (the swinging tail's mass is decoupled from the hip). It predicts the
  touchdown radius |x|_TD = chidot_TD / omega, kappa* and the stride-map slope.
- :func:`slip_w_jacobian`: Prop. 6's composed SLIP map in w = h_w(v) coordinates,
  DF_w = diag(1, s_v) + p q^T with p = -2 k_p' J w*, q^T = e1^T Dh_w^-1, at the measured
  operating point; s_v is the vertical stride-map slope and k_p' corrects k_p for the sweep the
  robot really makes (see the docstring).
- :func:`hir_contraction`: the exact HIR stride map at finite k_g for the measured T_s, T_f
  (Prop. 7), with its high-gain limit zeta (the paper's) beside it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from jerboa_lab.templates.base import TemplateError, profile_and_gains
from jerboa_lab.templates.foreaft import ForeAftTemplate
from jerboa_lab.templates.hir import hir_stride_eigenvalues, hir_zeta_unequal
from jerboa_lab.templates.linalg import J

if TYPE_CHECKING:
    from jerboa_lab.model.profile import Profile

__all__ = [
    "HirPrediction",
    "LoadedStance",
    "LoadedVertical",
    "SlipPrediction",
    "hir_contraction",
    "slip_w_jacobian",
]


@dataclass(frozen=True)
class LoadedStance:
    """One stance of :class:`LoadedVertical` from TD (chi = 0) to LO (ground force zero)."""

    chidot_td_mps: float
    chidot_lo_mps: float  # negative: the leg extends
    chi_lo_m: float  # compression left at liftoff (> 0 with a damper)
    stance_s: float
    t_s: np.ndarray
    chi_m: np.ndarray
    chidot_mps: np.ndarray

    @property
    def kappa(self) -> float:
        """The stride table's kappa: -chidot_LO / chidot_TD."""
        return -self.chidot_lo_mps / self.chidot_td_mps


@dataclass(frozen=True)
class LoadedVertical:
    """Vertical template with gravity, the damped leg and the stride table's event definitions.

    Stance: chi'' = r g + g_v(x) - r (2 beta omega chi' + omega^2 chi), r = m / m_b, where the leg
    (k_s = m omega^2, c = 2 beta omega m, m the robot's whole mass) and the weight m g act on the
    hip's inertial mass m_b, and g_v = k_t x2 / (|x| + eps), x = (chi, chidot/omega), is the
    firmware's pump (scaled by m_b, so it reaches the hip unchanged). Liftoff where the ground
    force k_s chi + c chi' is zero; ballistic flight under the same r g back to chi = 0. With
    r = 1 and g = 0 and liftoff at chi = 0 this is the paper's template (eq. fVH).
    """

    omega_radps: float
    damping_ratio: float
    k_t_mps2: float
    eps_m: float
    gravity_mps2: float = 9.81
    mass_ratio: float = 1.0
    liftoff_at_force_zero: bool = True

    @classmethod
    def from_profile(
        cls,
        profile: Profile | str | None = None,
        gains: Mapping[str, float] | None = None,
        *,
        paper: bool = False,
    ) -> LoadedVertical:
        """The profile's leg, masses and gravity with its gains; ``paper`` gives eq. fVH itself."""
        p, g = profile_and_gains(profile, gains)
        if paper:
            return cls(p.leg.omega_radps, p.leg.damping_ratio, g["k_t"], g["eps"], 0.0, 1.0,
                       False)  # fmt: skip
        r = p.robot.total_mass_kg / p.robot.body_mass_kg
        return cls(p.leg.omega_radps, p.leg.damping_ratio, g["k_t"], g["eps"],
                   p.robot.gravity_mps2, r, True)  # fmt: skip

    @property
    def g_eff_mps2(self) -> float:
        """The weight per unit inertial mass on the hip, r g (m/s^2)."""
        return self.mass_ratio * self.gravity_mps2

    def stance(self, chidot_td_mps: float, n_samples: int = 0) -> LoadedStance:
        """Integrate one stance from (0, chidot_TD) to liftoff."""
        from scipy.integrate import solve_ivp

        c = float(chidot_td_mps)
        if not c > 0:
            raise TemplateError(f"touchdown compression rate must be > 0, got {c}")
        w, b, r = self.omega_radps, self.damping_ratio, self.mass_ratio
        kt, eps, ge = self.k_t_mps2, self.eps_m, self.g_eff_mps2
        force_lo = self.liftoff_at_force_zero

        def f(_t: float, y: np.ndarray) -> list[float]:
            chi, cd = y
            x2 = cd / w
            gv = kt * x2 / (math.hypot(chi, x2) + eps)
            return [cd, ge + gv - r * (2 * b * w * cd + w * w * chi)]

        def liftoff(_t: float, y: np.ndarray) -> float:
            if force_lo:
                return w * y[0] + 2 * b * y[1] if y[1] < 0 else 1.0
            return y[0]

        liftoff.terminal = True  # type: ignore[attr-defined]
        liftoff.direction = -1  # type: ignore[attr-defined]
        sol = solve_ivp(f, (0.0, 8 * math.pi / w), [0.0, c], events=liftoff, rtol=1e-10,
                        atol=1e-13, dense_output=n_samples > 0)  # fmt: skip
        if not sol.t_events[0].size:
            raise TemplateError(f"no liftoff within 4 periods from chidot_td = {c} m/s")
        t_lo = float(sol.t_events[0][0])
        chi_lo, cd_lo = (float(v) for v in sol.y_events[0][0])
        if n_samples > 0:
            ts = np.linspace(0.0, t_lo, n_samples)
            xs = sol.sol(ts)
        else:
            ts, xs = np.empty(0), np.empty((2, 0))
        return LoadedStance(c, cd_lo, max(chi_lo, 0.0), t_lo, ts, xs[0], xs[1])

    def flight(self, chi_lo_m: float, chidot_lo_mps: float) -> tuple[float, float]:
        """Ballistic flight from liftoff back to rest length: (next chidot_TD, flight time)."""
        ge = self.g_eff_mps2
        v2 = chidot_lo_mps**2 - 2 * ge * chi_lo_m
        if v2 <= 0:
            raise TemplateError("liftoff too slow to reach rest length: no flight")
        v = math.sqrt(v2)
        return v, ((-chidot_lo_mps + v) / ge if ge > 0 else math.nan)

    def stride_map(self, chidot_td_mps: float) -> float:
        """Touchdown compression rate of the next stride (m/s)."""
        s = self.stance(chidot_td_mps)
        if self.gravity_mps2 == 0 and not self.liftoff_at_force_zero:
            return -s.chidot_lo_mps
        return self.flight(s.chi_lo_m, s.chidot_lo_mps)[0]

    @cached_property
    def _fixed_point(self) -> float:
        from scipy.optimize import brentq

        r0 = self.k_t_mps2 / (2 * self.damping_ratio * self.omega_radps**2) - self.eps_m
        if r0 <= 0:
            raise TemplateError(f"k_t = {self.k_t_mps2} m/s^2 too small for a limit cycle")
        guess = self.omega_radps * r0

        def gap(c: float) -> float:
            try:
                return self.stride_map(c) - c
            except TemplateError:
                return -c

        lo, hi = 0.05 * guess, 3.0 * guess
        if not gap(lo) > 0 > gap(hi):
            raise TemplateError("no hopping fixed point of the loaded vertical template")
        return float(brentq(gap, lo, hi, xtol=1e-13))

    def fixed_point(self) -> float:
        """chidot* at touchdown on the hopping cycle (m/s)."""
        return self._fixed_point

    @property
    def radius_m(self) -> float:
        """|x| at touchdown on the cycle, chidot* / omega (m): the stride table's cycle size."""
        return self.fixed_point() / self.omega_radps

    @cached_property
    def cycle_stance(self) -> LoadedStance:
        """The stance of the cycle, sampled (for the composition figure)."""
        return self.stance(self.fixed_point(), 181)

    @property
    def kappa_star(self) -> float:
        """kappa at the fixed point (1 for the paper's template; > 1 with gravity and a damper)."""
        return self.cycle_stance.kappa

    @property
    def stance_s(self) -> float:
        return self.cycle_stance.stance_s

    @property
    def flight_s(self) -> float:
        s = self.cycle_stance
        return self.flight(s.chi_lo_m, s.chidot_lo_mps)[1]

    def stride_map_slope(self, rel_step: float = 1e-4) -> float:
        """D of the stride map at chidot*: the kappa map's slope too (a conjugate coordinate)."""
        c = self.fixed_point()
        h = rel_step * c
        return (self.stride_map(c + h) - self.stride_map(c - h)) / (2 * h)

    def kappa_at(self, chidot_td_mps: float) -> float:
        """Stance restitution at a given (e.g. measured) touchdown rate."""
        return self.stance(chidot_td_mps).kappa


@dataclass(frozen=True)
class SlipPrediction:
    """Prop. 6 at one operating point: DF_w, its eigenvalues and what went into it."""

    jacobian: np.ndarray  # (2, 2) in (w_tan, w_rad)
    eigenvalues: np.ndarray
    w_star: np.ndarray
    vertical_slope: float
    k_p_eff: float


def slip_w_jacobian(
    fa: ForeAftTemplate,
    v_star: np.ndarray,
    vertical_slope: float,
    *,
    sweep_t_s: float | None = None,
    paper_p: bool = False,
) -> SlipPrediction:
    """Prop. 6: DF_w = diag(1, s_v) + p q^T, p = -2 k_p' J w*, q^T = e1^T Dh_w^-1 at v*.

    ``v_star`` = (xdot, zdot) at touchdown, ``vertical_slope`` s_v = -DF1 (the vertical stride
    map's slope). The paper sweeps gamma = v1 T_s / rho_l with the same T_s the controller's
    neutral angle uses; ``sweep_t_s`` is the sweep time the robot really shows (rho_l gamma / v1
    from the stride table), which turns D(gamma - 2 beta) = -2 k_p into -2 k_p' with
    k_p' = k_p - (sweep_t_s - T_s) / (2 rho_l). Without it k_p' = k_p (the paper).

    The paper's proof takes D eta = -2 k_p e1^T Dh_w^-1; the chain rule through beta(F_s(v))
    adds the factor det Dh_w = 1 + v2* D beta (e1^T DF_s = (1 + 2 k_p v2*) e1^T at v*), so
    p = -2 k_p' det(Dh_w) J w* here: with s_v = 1 the eigenvalues are then exactly isolated
    MBHop's {1, 1 + 2 k_p v2*} (the w map is conjugate to it). A gain kappa(w2) that varies
    (s_v != 1) also changes the next forward speed, by -sin(beta*) w2* per unit kappa, and so the
    next touchdown angle: the column J w* D beta sin(beta*) (s_v - 1) is added to e2 (dropped
    by the paper's small-sweep assumption). ``paper_p`` gives the paper's form exactly.
    """
    v = np.asarray(v_star, float)
    kp = fa.k_p_radspm
    if sweep_t_s is not None and np.isfinite(sweep_t_s):
        kp = kp - (sweep_t_s - fa.t_s_s) / (2 * fa.rho_l_m)
    w = fa.hw(v)
    q = np.linalg.inv(fa.hw_jacobian(v))[0]
    det = 1.0 if paper_p else float(fa.hw_jacobian_det(v))
    p = -2 * kp * det * (J @ w)
    jac = np.diag([1.0, float(vertical_slope)]) + np.outer(p, q)
    if not paper_p:
        # kappa(w2) also moves the next touchdown's forward speed (by -sin(beta*) w2* per unit
        # kappa), hence the next touchdown angle: J w* D beta sin(beta*) (s_v - 1) e2^T, which
        # the paper's small-sweep assumption drops
        b = float(fa.td_angle(v[0]))
        jac[:, 1] += (J @ w) * fa.dbeta_dv1 * math.sin(b) * (float(vertical_slope) - 1.0)
    eig = np.linalg.eigvals(jac)
    eig = eig.real if np.all(np.abs(eig.imag) < 1e-12) else eig
    return SlipPrediction(jac, eig[np.argsort(-np.abs(eig))], w, float(vertical_slope), kp)


@dataclass(frozen=True)
class HirPrediction:
    """The attitude stride map of one coordinate (pitch or shape) at finite k_g."""

    eigenvalues: np.ndarray  # exact map of (a_i, a_i dot)
    spectral_radius: float
    zeta_high_gain: float  # the paper's limit k_g -> infinity


def hir_contraction(
    k: float, k_g: float, t_stance_s: float, t_flight_s: float
) -> dict[str, HirPrediction]:
    """Exact HIR stride maps (matrix exponentials of eq. HIR) for pitch and shape at finite k_g."""
    e_p, e_s = hir_stride_eigenvalues(k, k_g, t_stance_s, t_flight_s)
    z_p, z_s = hir_zeta_unequal(k, t_stance_s, t_flight_s)
    out = {}
    for name, e, z in (("pitch", e_p, z_p), ("shape", e_s, z_s)):
        e = np.asarray(e)
        e = e[np.argsort(-np.abs(e))]
        e = e.real if np.all(np.abs(np.imag(e)) < 1e-12) else e
        out[name] = HirPrediction(e, float(np.max(np.abs(e))), float(z))
    return out
