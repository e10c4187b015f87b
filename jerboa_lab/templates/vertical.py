"""Vertical hopping template: the leg's spring-mass-damper in compression chi with the tail pump.

Stance flow with touchdown/liftoff events at chi = 0 and flight reversing the velocity; the stance
map F1, the velocity gain kappa, the kappa return map, its fixed point and slope, the limit cycle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache, cached_property
from typing import TYPE_CHECKING, Literal

import numpy as np

from jerboa_lab.templates.base import TemplateError, profile_and_gains
from jerboa_lab.templates.linalg import ArrayLike

if TYPE_CHECKING:
    from jerboa_lab.model.profile import Profile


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

    omega_radps: float
    damping_ratio: float
    k_t_mps2: float
    eps_m: float
    rtol: float = 1e-10
    atol: float = 1e-13

    @classmethod
    def from_profile(
        cls, profile: Profile | str | None = None, gains: Mapping[str, float] | None = None
    ) -> VerticalTemplate:
        """Leg model (omega, beta) of the profile and its default gains k_t, eps (overridable)."""
        p, g = profile_and_gains(profile, gains)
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
