"""The paper's claims about its 1-DOF templates, checked against independent computations.

Ground truths: the closed-form damped oscillator, a linearisation about the invariant circle, a
central-force (SLIP, no gravity) stance simulated here, the paper's closed forms, and finite
differences. Parameters come from the jerboa-boom-v1 profile (omega 30 rad/s, beta 0.12,
rho_l 0.105 m, and its [gains]).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from jerboa_lab.model.profile import load_profile
from jerboa_lab.templates import (
    ForeAftTemplate,
    TemplateError,
    VerticalTemplate,
    chi_phase,
    hir_k_bound,
    hir_return_map,
    hir_stride_eigenvalues,
    hir_zeta,
    hir_zeta_unequal,
    kappa_of_w2,
    rotate,
    rotation,
    simulate_hir,
)

PROFILE = load_profile()
GAINS = PROFILE.default_gains()


@pytest.fixture(scope="module")
def vt() -> VerticalTemplate:
    return VerticalTemplate.from_profile(PROFILE)


@pytest.fixture(scope="module")
def fa() -> ForeAftTemplate:
    return ForeAftTemplate.from_profile(PROFILE)


# ------------------------------------------------------------------------------------- vertical


def test_profile_parameters_are_used(vt, fa):
    assert vt.omega_radps == PROFILE.leg.omega_radps == 30.0
    assert vt.damping_ratio == PROFILE.leg.damping_ratio == 0.12
    assert (vt.k_t_mps2, vt.eps_m) == (GAINS["k_t"], GAINS["eps"])
    assert fa.rho_l_m == PROFILE.robot.leg_length_m == 0.105
    assert (fa.t_s_s, fa.k_p_radspm, fa.xdot_star_mps) == (
        GAINS["t_s"],
        GAINS["k_p"],
        GAINS["xdot_star"],
    )
    assert VerticalTemplate.from_profile(PROFILE, {"k_t": 11.0}).k_t_mps2 == 11.0


def test_flow_matches_the_spring_mass_damper_with_pump(vt):
    # x = (chi, chidot/omega): x1' = omega x2, x2' = (-omega^2 chi - 2 beta omega chidot + tau)/omega
    rng = np.random.default_rng(1)
    x = rng.normal(scale=0.03, size=(50, 2))
    chi, chidot = x[:, 0], vt.omega_radps * x[:, 1]
    tau = vt.k_t_mps2 * x[:, 1] / (np.hypot(*x.T) + vt.eps_m)
    chi_dd = -(vt.omega_radps**2) * chi - 2 * vt.damping_ratio * vt.omega_radps * chidot + tau
    f = vt.flow(x)
    np.testing.assert_allclose(f[:, 0], chidot)  # x1dot = chidot = omega x2
    np.testing.assert_allclose(f[:, 1], chi_dd / vt.omega_radps, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(vt.pump_mps2(x), tau)


def test_unpumped_stance_is_the_damped_oscillator():
    # k_t = 0: closed form x = e^(-b w t) sin(w_d t): stance pi/w_d, restitution e^(-b pi / sqrt(1-b^2))
    t = VerticalTemplate(30.0, 0.12, 0.0, 0.005)
    s = t.stance(1.0)
    wd = 30.0 * math.sqrt(1 - 0.12**2)
    assert s.stance_s == pytest.approx(math.pi / wd, rel=1e-8)
    assert s.chidot_lo_mps == pytest.approx(
        -math.exp(-0.12 * math.pi / math.sqrt(1 - 0.12**2)), rel=1e-7
    )
    assert t.velocity_gain(np.array([0.3, 1.0, 3.0])) == pytest.approx(-s.chidot_lo_mps, rel=1e-7)


@pytest.mark.parametrize("k_t", [4.0, 8.0, 12.0])
@pytest.mark.parametrize("chidot0", [0.15, 2.5])
def test_limit_cycle_radius_from_simulated_flow(k_t, chidot0):
    t = VerticalTemplate(30.0, 0.12, k_t, GAINS["eps"])
    r_star = k_t / (2 * 0.12 * 30.0**2) - GAINS["eps"]
    run = t.simulate(chidot0, n_strides=40)
    last = run.stride == 39
    r = np.hypot(run.chi_m[last], run.chidot_mps[last] / 30.0)
    assert np.all(np.abs(r / r_star - 1) < 0.01)  # paper: |x|* = k_t/(2 beta omega^2) - eps
    assert run.chidot_td_mps[-1] == pytest.approx(30.0 * r_star, rel=0.01)
    assert t.radius_m == pytest.approx(r_star)
    # on the cycle the flow is a rotation at omega: stance lasts pi/omega
    assert run.stance_s[-1] == pytest.approx(math.pi / 30.0, rel=0.01)
    # approach is monotone from either side (attracting), never overshooting the cycle
    td = run.chidot_td_mps
    assert np.all(np.diff(td) > 0) if chidot0 < 30 * r_star else np.all(np.diff(td) < 0)


def test_fixed_point_and_kappa_star(vt):
    c = vt.fixed_point()
    assert c == pytest.approx(vt.omega_radps * vt.radius_m, rel=1e-7)
    assert float(vt.stance_map(c)) == pytest.approx(-c, rel=1e-9)
    assert float(vt.velocity_gain(c)) == pytest.approx(1.0, abs=1e-9)
    assert float(vt.kappa_return_map(1.0)) == pytest.approx(1.0, abs=1e-8)
    # kappa > 1 below the cycle (the pump adds energy), < 1 above
    g = vt.velocity_gain(np.array([0.5 * c, 2.0 * c]))
    assert g[0] > 1 > g[1]


def test_kappa_map_slope_is_minus_stance_slope_and_matches_linearisation(vt):
    d_f1 = vt.stance_map_slope()
    d_fk = vt.kappa_map_slope()
    assert d_fk == pytest.approx(-d_f1, rel=1e-5)  # Prop. (vertical stability)
    # independent: radial perturbations about the invariant circle shrink by
    # exp(-pi beta r*/(r* + eps)) per stance (integral of cos^2 over half a turn)
    r, b = vt.radius_m, vt.damping_ratio
    assert -d_f1 == pytest.approx(math.exp(-math.pi * b * r / (r + vt.eps_m)), rel=1e-6)
    assert vt.predicted_stance_slope() == pytest.approx(d_f1, rel=1e-6)
    assert 0 < d_fk < 1  # stable


def test_kappa_return_map_iterates_like_the_touchdown_velocities(vt):
    run = vt.simulate(0.5, n_strides=4)
    kappas = run.chidot_td_mps[1:] / run.chidot_td_mps[:-1]  # -F1(c)/c per stride
    np.testing.assert_allclose(vt.kappa_return_map(kappas[:-1]), kappas[1:], rtol=1e-7)
    np.testing.assert_allclose(vt.velocity_gain_inverse(kappas), run.chidot_td_mps[:-1], rtol=1e-7)
    # outside the map's range: below exp(-pi beta / sqrt(1 - beta^2)) ~ 0.68, the gain of a stance
    # whose pump is saturated (large chidot), whatever k_t (50 is inside it at k_t = 10)
    assert np.isnan(vt.velocity_gain_inverse(0.1))
    # kappa recovered from the radial TD velocity w2 = -chidot
    np.testing.assert_allclose(kappa_of_w2(-run.chidot_td_mps[:-1], vt), kappas, rtol=1e-9)


def test_limit_cycle_curve_matches_the_simulated_stance(vt):
    lc = vt.limit_cycle(n=101)
    s = vt.stance(vt.chidot_star_mps, n_samples=101)
    assert lc.stance_s == pytest.approx(s.stance_s, rel=1e-6)
    np.testing.assert_allclose(lc.chi_m, s.chi_m, atol=1e-6)
    np.testing.assert_allclose(lc.chidot_mps, s.chidot_mps, atol=1e-4)
    assert lc.chi_m.max() == pytest.approx(vt.radius_m, rel=1e-4)
    np.testing.assert_allclose(chi_phase(lc.chi_m, lc.chidot_mps, 30.0)[1:-1], lc.phase_rad[1:-1])


def test_limit_cycle_with_static_sag(vt):
    g = 9.81
    lc = vt.limit_cycle(n=201, gravity_mps2=g)
    sag = g / 30.0**2
    assert lc.sag_m == pytest.approx(sag)
    assert lc.chi_m[0] == 0 == lc.chi_m[-1] and lc.chi_m.min() >= -1e-15
    assert lc.chi_m.max() == pytest.approx(sag + vt.radius_m, rel=1e-4)
    # ground truth: chi'' + 2 b w chi' + w^2 chi = g + pump(chi - sag), i.e. the template in chi - sag
    r = vt.radius_m
    y0 = [-sag, math.sqrt(r**2 - sag**2)]

    def back_at_ground(_t, y):
        return y[0] + sag

    back_at_ground.terminal, back_at_ground.direction = True, -1
    sol = solve_ivp(
        lambda _t, y: vt.flow(y), (0, 1), y0, events=back_at_ground, rtol=1e-11, atol=1e-13
    )
    assert lc.stance_s == pytest.approx(sol.t_events[0][0], rel=1e-6)
    assert lc.stance_s > math.pi / 30.0
    # physical liftoff of the damped leg: force k chi + c chidot reaches zero, still compressed
    lf = vt.limit_cycle(n=201, gravity_mps2=g, liftoff="force")
    force_end = 30.0**2 * lf.chi_m[-1] + 2 * 0.12 * 30.0 * lf.chidot_mps[-1]
    assert force_end == pytest.approx(0.0, abs=1e-9)
    assert 0.005 < lf.chi_m[-1] < 0.011 and lf.stance_s < lc.stance_s


def test_no_limit_cycle_is_an_error():
    t = VerticalTemplate(30.0, 0.12, 0.5, 0.005)  # k_t/(2 b w^2) = 2.3 mm < eps
    with pytest.raises(TemplateError):
        t.limit_cycle()
    with pytest.raises(TemplateError):
        t.fixed_point()
    assert np.isnan(t.stance_map(np.array([-0.2]))).all()


# ------------------------------------------------------------------------------------- fore-aft


def _slip_stance(v, beta, rho_l, omega, damping=0.0):
    """Unit-mass point on a radial spring(-damper) leg pinned at the toe, no gravity (pendular
    stance of the paper). Conventions: hip = toe + r (-sin th, cos th). Returns LO velocity, LO
    angle, stance time."""
    p0 = rho_l * np.array([-math.sin(beta), math.cos(beta)])

    def f(_t, y):
        p, u = y[:2], y[2:]
        r = np.hypot(*p)
        e = p / r
        acc = (-(omega**2) * (r - rho_l) - 2 * damping * omega * (u @ e)) * e
        return np.concatenate([u, acc])

    def lo(_t, y):
        return np.hypot(*y[:2]) - rho_l

    lo.terminal, lo.direction = True, 1
    sol = solve_ivp(f, (1e-9, 1.0), np.concatenate([p0, v]), events=lo, rtol=1e-11, atol=1e-13)
    y = sol.y_events[0][0]
    return y[2:], math.atan2(-y[0], y[1]), sol.t_events[0][0]


@pytest.mark.parametrize("damping", [0.0, 0.12])
@pytest.mark.parametrize("v1,v2,beta", [(0.5, -0.96, 0.15), (1.0, -1.2, 0.4), (-0.4, -0.9, -0.1)])
def test_mbhop_rotation_convention_matches_physical_stance(fa, v1, v2, beta, damping):
    # The paper's F(v, kappa) = R(gamma - beta) diag(1, kappa) R(-beta) v with CCW R, beta > 0 toe
    # ahead and gamma = beta_TD - beta_LO, against a simulated stance plus flight reversal of zdot.
    v = np.array([v1, v2])
    v_lo, beta_lo, _ = _slip_stance(v, beta, fa.rho_l_m, 30.0, damping)
    v_next = np.array([v_lo[0], -v_lo[1]])
    gamma = beta - beta_lo
    assert np.sign(gamma) == np.sign(v1)  # forward running sweeps the toe from ahead to behind
    w_td, w_lo = rotate(-beta, v), rotate(-beta_lo, v_lo)
    assert w_lo[0] == pytest.approx(w_td[0], rel=1e-7)  # angular momentum about the toe
    kappa = -w_lo[1] / w_td[1]
    assert kappa == pytest.approx(1.0, abs=1e-7) if damping == 0 else kappa < 1
    pred = rotation(gamma - beta) @ np.diag([1.0, kappa]) @ rotation(-beta) @ v
    np.testing.assert_allclose(pred, v_next, atol=1e-8)
    # the template itself, with its own sweep, is the same formula
    fa_g = ForeAftTemplate(fa.t_s_s, fa.rho_l_m, 0.0, v1)
    np.testing.assert_allclose(
        fa_g.return_map(v, kappa, beta=beta),
        rotation(fa_g.sweep(v1) - beta) @ np.diag([1.0, kappa]) @ rotation(-beta) @ v,
    )


def test_larger_td_angle_slows_down_physically(fa):
    # Raibert (iii): toe further ahead than neutral decelerates; both in the model and physically
    v = np.array([0.5, -0.96])
    lo = [_slip_stance(v, b, fa.rho_l_m, 30.0)[0][0] for b in (0.05, 0.3)]
    assert lo[1] < 0.5 < lo[0]
    f = [
        fa.return_map(v, 1.0, beta=b)[0]
        for b in (fa.neutral_angle(0.5) - 0.1, fa.neutral_angle(0.5) + 0.1)
    ]
    assert f[1] < 0.5 < f[0]
    assert fa.return_map(v, 1.0, beta=fa.neutral_angle(0.5)) == pytest.approx(v)


def test_speed_is_conserved_at_unit_kappa(fa):
    rng = np.random.default_rng(7)
    v = np.stack([rng.uniform(-1.5, 1.5, 200), rng.uniform(-2.5, -0.2, 200)], -1)
    f = fa.return_map(v, 1.0)
    np.testing.assert_allclose(np.linalg.norm(f, axis=-1), np.linalg.norm(v, axis=-1), rtol=1e-13)
    ang = fa.sweep(v[:, 0]) - 2 * fa.td_angle(v[:, 0])  # pure rotation R(gamma - 2 beta)
    np.testing.assert_allclose(f, rotate(ang, v), atol=1e-14)
    assert not np.allclose(
        np.linalg.norm(fa.return_map(v, 0.8), axis=-1), np.linalg.norm(v, axis=-1)
    )


@pytest.mark.parametrize("xdot_star", [0.3, 0.5, 1.0, -0.5])
@pytest.mark.parametrize("v2_star", [-0.6, -0.961, -1.5])
@pytest.mark.parametrize("k_p", [0.05, 0.1, 0.3])
def test_mbhop_jacobian_eigenvalues(fa, xdot_star, v2_star, k_p):
    t = ForeAftTemplate(fa.t_s_s, fa.rho_l_m, k_p, xdot_star)
    vs = t.fixed_point(v2_star)
    np.testing.assert_allclose(t.return_map(vs), vs, atol=1e-15)
    jac = t.jacobian(vs, h=1e-6)
    np.testing.assert_allclose(jac, t.jacobian_at_fixed_point(v2_star), atol=1e-8)
    ev = np.sort(np.linalg.eigvals(jac).real)
    np.testing.assert_allclose(ev, np.sort([1.0, 1.0 + 2 * k_p * v2_star]), atol=1e-7)
    assert ev[0] < 1  # the fore-aft DOF contracts (v2* < 0); the other is the conserved speed


def test_mbhop_analytic_jacobian_away_from_fixed_point(fa):
    rng = np.random.default_rng(3)
    v = np.stack([rng.uniform(-1, 1.5, 20), rng.uniform(-2, -0.3, 20)], -1)
    np.testing.assert_allclose(fa.jacobian_analytic(v), fa.jacobian(v), atol=1e-8)


def test_raibert_speed_converges_to_target(fa):
    v = np.array([0.0, -0.96])
    for _ in range(200):
        v = fa.return_map(v, 1.0)
    assert v[0] == pytest.approx(fa.xdot_star_mps, abs=1e-6)
    assert np.linalg.norm(v) == pytest.approx(math.hypot(0.0, 0.96), rel=1e-12)


def test_hw_is_leg_polar_velocity_and_singular_line(fa):
    beta = fa.td_angle(0.5)
    v = np.array([0.5, -0.96])
    w = fa.hw(v)
    e_t = np.array([math.cos(beta), math.sin(beta)])  # direction of decreasing theta_s
    e_r = np.array([-math.sin(beta), math.cos(beta)])  # toe -> hip
    np.testing.assert_allclose(w, [v @ e_t, v @ e_r])
    assert w[1] < 0 < w[0]
    # Jacobian: analytic vs numerical, determinant 1 + v2 (T_s/(2 rho_l) + k_p)
    rng = np.random.default_rng(5)
    vv = np.stack([rng.uniform(-1, 1.5, 30), rng.uniform(-3, -0.2, 30)], -1)
    from jerboa_lab.templates import numerical_jacobian

    jn = numerical_jacobian(fa.hw, vv)
    np.testing.assert_allclose(fa.hw_jacobian(vv), jn, atol=1e-8)
    np.testing.assert_allclose(np.linalg.det(jn), fa.hw_jacobian_det(vv), atol=1e-8)
    v_sing = -1 / (fa.t_s_s / (2 * fa.rho_l_m) + fa.k_p_radspm)
    assert fa.hw_singular_v2_mps == pytest.approx(v_sing)
    on_line = np.array([[0.3, v_sing], [-0.7, v_sing], [1.2, v_sing]])
    assert np.abs(np.linalg.det(numerical_jacobian(fa.hw, on_line))).max() < 1e-7
    np.testing.assert_allclose(fa.hw_singular_distance(on_line), 0.0, atol=1e-15)
    assert fa.hw_singular_distance(v) > 0 and fa.hw_singular_distance(np.array([0.5, -2.5])) < 0
    np.testing.assert_array_equal(
        fa.near_hw_singular(np.array([[0.5, v_sing + 0.05], [0.5, -0.96]]), tol_mps=0.1),
        [True, False],
    )
    # the paper's sufficient set v2 < -2 rho_l/T_s lies beyond the line
    assert -2 * fa.rho_l_m / fa.t_s_s < v_sing
    # round trip away from the line, at touchdown angles a leg can have (|beta| < 0.6 rad: h_w
    # is not injective globally, and at beta ~ 1 rad another branch lies on the same side)
    vr = np.stack([rng.uniform(-0.6, 1.0, 40), rng.uniform(v_sing + 0.2, -0.2, 40)], -1)
    vr = vr[np.abs(fa.td_angle(vr[:, 0])) < 0.6]
    assert len(vr) >= 20
    np.testing.assert_allclose(fa.hw_inverse(fa.hw(vr)), vr, atol=1e-10)


# ------------------------------------------------------------------------------------------ HIR


@pytest.mark.parametrize("k", [3.0, 8.0, 15.0, 25.0])
@pytest.mark.parametrize("omega_a", [math.pi / 0.1, math.pi / 0.2])
def test_hir_contraction_equal_times(k, omega_a):
    t = math.pi / omega_a
    run = simulate_hir(
        [0.8, -0.5], [-0.8 * k, 0.5 * k], k=k, k_g=5000.0, t_stance_s=t, t_flight_s=t, n_strides=5
    )
    ratio = run.td_state[-1, :2] / run.td_state[-2, :2]
    zeta = math.exp(-k * math.pi / omega_a) * (1 - k * math.pi / omega_a)
    assert hir_zeta(k, omega_a) == pytest.approx(zeta)
    np.testing.assert_allclose(ratio, [zeta, zeta], atol=0.005)


@pytest.mark.parametrize(
    "k,ts,tf", [(3.0, 0.10, 0.20), (10.0, 0.08, 0.19), (15.0, 0.10, 0.30), (6.0, 0.2, 0.05)]
)
def test_hir_contraction_unequal_times(k, ts, tf):
    run = simulate_hir(
        [1.0, 1.0], [0.0, 0.0], k=k, k_g=5000.0, t_stance_s=ts, t_flight_s=tf, n_strides=6
    )
    ratio = run.td_state[-1, :2] / run.td_state[-2, :2]
    z_p = math.exp(-k * ts) * (1 - k * tf)
    z_s = math.exp(-k * tf) * (1 - k * ts)
    np.testing.assert_allclose(hir_zeta_unequal(k, ts, tf), [z_p, z_s])
    np.testing.assert_allclose(ratio, [z_p, z_s], atol=0.005)
    # pitch is held in flight (a1'' = 0) and shape in stance (a2'' = 0 without disturbance)
    phases = run.state.reshape(12, -1, 4)  # (stance, flight) x 6 strides, samples, state
    assert run.stance.reshape(12, -1)[::2].all() and not run.stance.reshape(12, -1)[1::2].any()
    assert np.abs(np.ptp(phases[1::2, :, 2], axis=1)).max() < 1e-9  # a1dot constant in flight
    assert np.abs(np.ptp(phases[::2, :, 3], axis=1)).max() < 1e-9  # a2dot constant in stance
    assert np.abs(np.ptp(phases[::2, :, 2], axis=1)).max() > 1e-3  # ... and controlled otherwise


def test_hir_zeta_is_the_high_gain_limit():
    k, ts, tf = 8.0, 0.1, 0.2
    target = np.array(hir_zeta_unequal(k, ts, tf))
    errs = []
    for k_g in (250.0, 1000.0, 4000.0):
        e1, e2 = hir_stride_eigenvalues(k, k_g, ts, tf)
        dom = np.array([e1[np.argmax(np.abs(e1))].real, e2[np.argmax(np.abs(e2))].real])
        errs.append(np.abs(dom - target).max())
        assert np.abs(e1).min() < 1e-6 and np.abs(e2).min() < 1e-6  # the fast transient is gone
    assert errs[2] < errs[1] / 3 < errs[0] / 9  # O(1/k_g)
    assert errs[2] < 0.005


def test_hir_k_bound_keeps_attitude_within_eps():
    omega_a, eps_a = math.pi / 0.1, 0.01
    rng = np.random.default_rng(11)
    for d_max in (0.002, 0.01, 0.05):
        k = hir_k_bound(omega_a, d_max, eps_a) * 1.0001
        assert k == pytest.approx(2 * omega_a / math.pi * math.log(1 + d_max / eps_a) * 1.0001)
        z = float(hir_zeta(k, omega_a))
        assert abs(z) < 1 / (1 + d_max / eps_a)
        a = np.array([0.3, -0.4])
        worst = 0.0
        for n in range(300):
            a = hir_return_map(a, k, math.pi / omega_a, math.pi / omega_a, rng.uniform(0, d_max))
            if n > 100:
                worst = max(worst, float(np.linalg.norm(a)))
        assert worst <= eps_a
    # the map is the paper's a -> zeta (a + delta e2) at equal times
    np.testing.assert_allclose(
        hir_return_map(np.array([0.2, 0.1]), 5.0, 0.1, 0.1, 0.03),
        hir_zeta(5.0, math.pi / 0.1) * np.array([0.2, 0.13]),
    )
