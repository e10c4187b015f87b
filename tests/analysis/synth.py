"""Synthetic hopping telemetry with exactly known events (test helper, not a test).

An analytic SLIP-like hopper: the system CoM is ballistic in flight; in stance it is driven by a
damped linear leg spring pinned at the toe (integrated here with scipy at tight tolerance) plus an
optional 'pump' acceleration along the leg while it extends. The tail and body pitch swing as known
smooth functions of time, so the hip is ``CoM + offset(phi1 + phi2)`` as in the analysis' model.
Ground truth (TD, LO, velocities, apex) comes from root finding on the continuous solution.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.signal import savgol_filter

from jerboa_lab.model.telemetry import COLUMNS, Telemetry, TelemetryMeta, empty_column

RHO, OMEGA, ZETA, G = 0.105, 30.0, 0.12, 9.81
MB, MT, RT = 2.269, 0.150, 0.3
CT = MT * RT / (MB + MT)


@dataclass
class SynthSpec:
    n_strides: int = 8
    x0: float = 0.0
    z0: float = 0.16  # CoM height at start (in flight)
    vx0: float = 0.5
    vz0: float = 0.0
    beta_td: float | list[float] | None = None  # None: Raibert stepping on the flight speed
    xdot_star: float = 0.5
    k_p: float = 0.1
    t_s: float = 0.09
    pump: float = 6.0  # m/s^2 along the leg while extending
    damping: float = ZETA
    stance_g: float = G  # gravity in stance (0: the paper's stance model)
    tail_amp: float = 0.5  # rad, swing of phi1 + phi2
    tail_freq: float = 3.1
    pitch_amp: float = 0.05
    pitch_freq: float = 1.7
    t_pad: float = 0.0137  # first sample time offset (events never on the grid)
    rate_hz: float = 500.0
    noise_m: float = 0.0002
    quant_m: float = 0.00046
    quant_rad: float = 0.0001
    drop_frac: float = 0.0
    seed: int = 0


@dataclass
class SynthRun:
    tel: Telemetry
    truth: dict[str, np.ndarray]
    spec: SynthSpec
    fns: dict = field(default_factory=dict)


def _alpha(t, s: SynthSpec):
    return s.tail_amp * np.sin(2 * np.pi * s.tail_freq * t)


def _alphadot(t, s: SynthSpec):
    return s.tail_amp * 2 * np.pi * s.tail_freq * np.cos(2 * np.pi * s.tail_freq * t)


def _phi1(t, s: SynthSpec):
    return s.pitch_amp * np.sin(2 * np.pi * s.pitch_freq * t)


def _phi1dot(t, s: SynthSpec):
    return s.pitch_amp * 2 * np.pi * s.pitch_freq * np.cos(2 * np.pi * s.pitch_freq * t)


def _off(t, s):
    a = _alpha(t, s)
    ad = _alphadot(t, s)
    return CT * np.cos(a), CT * np.sin(a), -CT * ad * np.sin(a), CT * ad * np.cos(a)


def generate(spec: SynthSpec | None = None) -> SynthRun:
    """Integrate ``spec.n_strides`` strides and sample them as a telemetry table."""
    s = spec or SynthSpec()
    if isinstance(s.beta_td, list):
        betas = s.beta_td
    elif s.beta_td is not None:
        betas = [s.beta_td] * (s.n_strides + 1)
    else:
        betas = None
    pieces = []  # (kind, t0, t1, data)
    com = np.array([s.x0, s.z0, s.vx0, s.vz0])
    t = 0.0
    beta_prev = 0.0
    t_lo_prev = -1.0
    truth = {k: [] for k in ("t_td", "t_lo", "beta_td", "beta_lo", "xdot_td", "zdot_td",
                             "xdot_lo", "zdot_lo", "x_td", "apex_z", "chi_lo")}  # fmt: skip

    def flight_com(t0, c0, tt):
        dt = tt - t0
        return (c0[0] + c0[2] * dt, c0[1] + c0[3] * dt - 0.5 * G * dt * dt, c0[2] + 0 * dt,
                c0[3] - G * dt)  # fmt: skip

    def theta_flight(tt, t_lo, b_lo, b_next):
        if t_lo < 0:
            return b_next + 0 * tt
        return b_next + (b_lo - b_next) * np.exp(-(tt - t_lo) / 0.02)

    for i in range(s.n_strides + 1):
        if betas is None:
            b_next = com[2] * s.t_s / (2 * RHO) + s.k_p * (com[2] - s.xdot_star)
        else:
            b_next = betas[i]
        t0, c0, tlo, blo = t, com.copy(), t_lo_prev, beta_prev

        def h(tt, t0=t0, c0=c0, tlo=tlo, blo=blo, b_next=b_next):
            x, z, _, _ = flight_com(t0, c0, tt)
            ox, oz, _, _ = _off(tt, s)
            return z + oz - RHO * np.cos(theta_flight(tt, tlo, blo, b_next))

        # first downward crossing of h after the leg has reached rest-length clearance
        tt = t0 + 0.005
        while h(tt) <= 0 and tt < t0 + 0.1:
            tt += 0.001
        while h(tt + 0.001) > 0:
            tt += 0.001
        if h(tt) <= 0:
            raise RuntimeError(f"stride {i}: no flight after LO (t={tt:.3f}, h={h(tt):.4f})")
        t_td = brentq(h, tt, tt + 0.001, xtol=1e-13)
        pieces.append(("flight", t0, t_td, (t0, c0, tlo, blo, b_next)))
        if i > 0:  # apex of the previous flight (hip)
            ts = np.linspace(t0, t_td, 20001)
            _, zc, _, _ = flight_com(t0, c0, ts)
            truth["apex_z"].append(float(np.max(zc + _off(ts, s)[1])))
        if i == s.n_strides:
            truth["t_td"].append(t_td)
            break
        xc, zc, vxc, vzc = flight_com(t0, c0, t_td)
        ox, oz, oxd, ozd = _off(t_td, s)
        th = theta_flight(t_td, tlo, blo, b_next)
        hx, hz, hvx, hvz = xc + ox, zc + oz, vxc + oxd, vzc + ozd
        toe = hx + RHO * np.sin(th)
        truth["t_td"].append(t_td)
        truth["beta_td"].append(th)
        truth["xdot_td"].append(hvx)
        truth["zdot_td"].append(hvz)
        truth["x_td"].append(hx)

        def rhs(tt, y, toe=toe):
            ox, oz, oxd, ozd = _off(tt, s)
            ux, uz = y[0] + ox - toe, y[1] + oz
            r = np.hypot(ux, uz)
            chi = RHO - r
            chid = -(ux * (y[2] + oxd) + uz * (y[3] + ozd)) / r
            f = OMEGA**2 * chi + 2 * s.damping * OMEGA * chid + (s.pump if chid < 0 else 0.0)
            return [y[2], y[3], f * ux / r, f * uz / r - s.stance_g]

        def force(tt, y, toe=toe, t_td=t_td):
            ox, oz, oxd, ozd = _off(tt, s)
            ux, uz = y[0] + ox - toe, y[1] + oz
            r = np.hypot(ux, uz)
            chid = -(ux * (y[2] + oxd) + uz * (y[3] + ozd)) / r
            val = OMEGA**2 * (RHO - r) + 2 * s.damping * OMEGA * chid
            return val if tt > t_td + 0.01 else 1.0

        force.terminal = True
        force.direction = -1
        sol = solve_ivp(rhs, (t_td, t_td + 0.5), [xc, zc, vxc, vzc], events=force,
                        rtol=1e-11, atol=1e-13, dense_output=True, max_step=0.002)  # fmt: skip
        t_lo = float(sol.t_events[0][0])
        y = sol.sol(t_lo)
        ox, oz, oxd, ozd = _off(t_lo, s)
        ux, uz = y[0] + ox - toe, y[1] + oz
        b_lo = np.arctan2(-ux, uz)
        pieces.append(("stance", t_td, t_lo, (sol, toe)))
        truth["t_lo"].append(t_lo)
        truth["beta_lo"].append(b_lo)
        truth["xdot_lo"].append(y[2] + oxd)
        truth["zdot_lo"].append(y[3] + ozd)
        truth["chi_lo"].append(RHO - np.hypot(ux, uz))
        com, t, t_lo_prev, beta_prev = y.copy(), t_lo, t_lo, b_lo

    t_end = pieces[-1][2]
    n = int((t_end - s.t_pad) * s.rate_hz)
    ts = s.t_pad + np.arange(n) / s.rate_hz
    hx, hz, th = np.zeros(n), np.zeros(n), np.zeros(n)
    for kind, a, b, d in pieces:
        m = (ts >= a) & (ts < b)
        tt = ts[m]
        ox, oz, _, _ = _off(tt, s)
        if kind == "flight":
            t0, c0, tlo, blo, bn = d
            xc, zc, _, _ = flight_com(t0, c0, tt)
            hx[m], hz[m] = xc + ox, zc + oz
            th[m] = theta_flight(tt, tlo, blo, bn)
        else:
            sol, toe = d
            y = sol.sol(tt)
            hx[m], hz[m] = y[0] + ox, y[1] + oz
            th[m] = np.arctan2(toe - hx[m], hz[m])
    tel = _to_telemetry(ts, hx, hz, th, s)
    tr = {k: np.asarray(v) for k, v in truth.items()}
    from jerboa_lab.analysis.coords import leg_frame

    tr["w_tan"], tr["w_rad"] = leg_frame(tr["xdot_td"], tr["zdot_td"], tr["beta_td"])
    _, tr["w_rad_lo"] = leg_frame(tr["xdot_lo"], tr["zdot_lo"], tr["beta_lo"])
    tr["kappa"] = -tr["w_rad_lo"] / tr["w_rad"]
    return SynthRun(tel, tr, s)


def _q(v, q):
    return np.round(v / q) * q if q > 0 else v


def _to_telemetry(ts, hx, hz, th, s: SynthSpec) -> Telemetry:
    rng = np.random.default_rng(s.seed)
    n = ts.size
    x = _q(hx + rng.normal(0, s.noise_m, n), s.quant_m)
    z = _q(hz + rng.normal(0, s.noise_m, n), s.quant_m)
    phi1 = _q(_phi1(ts, s), s.quant_rad)
    alpha = _alpha(ts, s)
    phi2 = _q(alpha - _phi1(ts, s), s.quant_rad)
    theta1 = _q(th - _phi1(ts, s), s.quant_rad)
    if s.drop_frac > 0:  # isolated dropped frames, bridged by linear interpolation
        drop = rng.random(n) < s.drop_frac
        drop[[0, -1]] = False
        keep = ~drop
        for a in (x, z, phi1, phi2, theta1):
            a[drop] = np.interp(ts[drop], ts[keep], a[keep])
    dt = 1.0 / s.rate_hz
    cols = {c.name: empty_column(c.name, n) for c in COLUMNS}
    cols.update(
        t_s=ts,
        x_m=x,
        z_m=z,
        xdot_mps=savgol_filter(x, 7, 2, deriv=1, delta=dt),
        zdot_mps=savgol_filter(z, 7, 2, deriv=1, delta=dt),
        phi1_rad=phi1,
        phi1dot_radps=_phi1dot(ts, s),
        theta1_rad=theta1,
        theta1dot_radps=savgol_filter(theta1, 7, 2, deriv=1, delta=dt),
        phi2_rad=phi2,
        phi2dot_radps=_alphadot(ts, s) - _phi1dot(ts, s),
        tau_tail_nm=np.zeros(n),
        valid=np.ones(n, bool),
        valid_boom=np.ones(n, bool),
    )
    return Telemetry(cols, TelemetryMeta(source="synth", rate_hz=s.rate_hz))
