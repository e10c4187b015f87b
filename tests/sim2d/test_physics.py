"""The pymunk model against analytic answers: sag, spring-mass-damper stance, locks, signs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jerboa_lab.errors import ConfigError
from jerboa_lab.model.frames import Body
from jerboa_lab.model.profile import load_profile
from jerboa_lab.sim2d.model import HopperSim, TrueState
from jerboa_lab.sim2d.params import SimParams


@pytest.fixture(scope="module")
def profile():
    return load_profile()


def _sim(profile, body, initial=None, **kw):
    return HopperSim(SimParams.from_profile(profile, body, **kw), initial=initial, profile=profile)


def _tail_hold(sim: HopperSim, target: float = 0.0) -> np.ndarray:
    """Per-motor torques holding the tail at ``target`` (gravity feed-forward + stiff PD)."""
    p, s = sim.params, sim.state
    tau = -p.tail_mass_kg * p.gravity_mps2 * p.tail_length_m * math.cos(s.phi1 + s.phi2)
    tau += -20.0 * (s.phi2 - target) - 0.5 * s.phi2dot
    d = sim._dir
    return np.array([0.0, 0.0, d[2] * tau / 2, d[3] * tau / 2])


def _stance_1dof(v_td: float, omega: float, beta: float, g: float, dt: float = 1e-6):
    """Spring-mass-damper stance with gravity; LO when the leg force k chi + c chidot is zero."""
    chi, chid, t = 0.0, v_td, 0.0
    while True:
        acc = -2 * beta * omega * chid - omega**2 * chi + g
        chid += acc * dt
        chi += chid * dt
        t += dt
        if t > 0.01 and omega**2 * chi + 2 * beta * omega * chid <= 0:
            return t, chi, -chid


def test_static_sag_matches_weight_over_stiffness(profile):
    sim = _sim(profile, Body.VERTICAL, TrueState(z=0.106))
    for _ in range(1500):  # 3 s: the damped bounce settles
        sim.step(0.002, _tail_hold(sim))
    p, s = sim.params, sim.state
    sag = p.leg_length_m - s.theta2
    expected = (p.total_mass_kg - p.toe_mass_kg) * p.gravity_mps2 / p.leg_stiffness_npm
    assert s.in_contact and abs(s.zdot) < 1e-3
    assert sag == pytest.approx(expected, rel=0.02)
    assert s.leg_force_n == pytest.approx((p.total_mass_kg - p.toe_mass_kg) * 9.81, rel=0.02)


def test_stance_is_a_spring_mass_damper_and_lifts_off_compressed(profile):
    """Drop test: stance time and LO velocity of the 1-DOF template with gravity and damping."""
    sim = _sim(profile, Body.VERTICAL, TrueState(z=0.145), tail_mass_kg=1e-4)  # no tail dynamics
    states = []
    while not any(k == "lo" for k, _ in sim.events):
        sim.step(0.0005, np.zeros(4))
        states.append(sim.state)
    t = np.array([s.t for s in states])
    zd = np.array([s.zdot for s in states])
    t_td = next(tt for k, tt in sim.events if k == "td")
    t_lo = next(tt for k, tt in sim.events if k == "lo")
    v_td, v_lo = -np.interp(t_td, t, zd), np.interp(t_lo, t, zd)
    p = sim.params
    m = p.total_mass_kg - p.toe_mass_kg  # the mass the leg carries (this robot has no tail)
    k, c = p.leg_stiffness_npm, p.leg_damping_nspm
    t_s, chi_lo, v_lo_ref = _stance_1dof(v_td, math.sqrt(k / m), c / (2 * math.sqrt(k * m)), 9.81)
    assert v_td == pytest.approx(math.sqrt(2 * 9.81 * 0.040), rel=0.01)  # free fall from 40 mm
    assert t_lo - t_td == pytest.approx(t_s, rel=0.03)
    assert v_lo == pytest.approx(v_lo_ref, rel=0.03)  # pymunk's own damper was 9 % off
    chi_at_lo = p.leg_length_m - np.interp(t_lo, t, [s.theta2 for s in states])
    assert chi_at_lo == pytest.approx(chi_lo, abs=0.0015)
    assert chi_at_lo > 0.003  # the damped leg leaves the ground still compressed
    # TD is the first contact: the leg is at its rest length there
    assert p.leg_length_m - np.interp(t_td, t, [s.theta2 for s in states]) < 5e-4


def test_motor_torque_saturates_at_stall(profile):
    sim = _sim(profile, Body.PLANAR, TrueState(z=1.0))
    sim.step(0.002, np.array([10.0, -10.0, 0.5, -50.0]))
    stall = sim.params.motor_stall_nm
    assert np.array_equal(sim.applied_motor_torque_nm, [stall, -stall, 0.5, -stall])
    hip, tail = sim.applied_joint_torque_nm
    assert hip == pytest.approx(2 * stall)  # hip_right is mirrored: both push the same way
    assert tail == pytest.approx(0.5 + stall)


def _angular_momentum(sim: HopperSim) -> float:
    bodies = [sim.chassis, sim.thigh, sim.toe, sim.tail]
    m = np.array([b.mass for b in bodies])
    r = np.array([tuple(b.local_to_world(b.center_of_gravity)) for b in bodies])
    v = np.array([tuple(b.velocity) for b in bodies])
    rc, vc = (m[:, None] * r).sum(0) / m.sum(), (m[:, None] * v).sum(0) / m.sum()
    spin = sum(b.moment * b.angular_velocity for b in bodies if math.isfinite(b.moment))
    d, dv = r - rc, v - vc
    return float(spin + (m * (d[:, 0] * dv[:, 1] - d[:, 1] * dv[:, 0])).sum())


def test_planar_flight_conserves_angular_momentum_under_internal_torques(profile):
    sim = _sim(profile, Body.PLANAR, TrueState(z=5.0, xdot=0.3))
    l0 = _angular_momentum(sim)
    rng = np.random.default_rng(1)
    spin = 0.0
    for _ in range(100):  # flight-like torques: a light hip servo, a strong tail
        sim.step(0.002, rng.uniform(-1, 1, 4) * np.array([0.05, 0.05, 2.0, 2.0]))
        spin = max(spin, abs(sim.state.phi1dot) * sim.params.body_inertia_kgm2)
    assert not sim.events
    assert spin > 0.01  # the body did turn hard
    assert abs(_angular_momentum(sim) - l0) < 0.01 * spin


@pytest.mark.parametrize("body", [Body.VERTICAL, Body.POINT_MASS])
def test_locks_are_real_constraints(profile, body):
    sim = _sim(profile, body, TrueState(z=0.13, x=0.2, xdot=0.4 if body != Body.VERTICAL else 0))
    rng = np.random.default_rng(2)
    worst = {"x": 0.0, "phi1": 0.0, "theta1": 0.0}
    impact = 0.0  # the lock's strain while the fallen hip lands on its collision circle
    lying = sim.params.hip_radius_m - sim.params.toe_radius_m + 0.01
    for _ in range(500):
        sim.step(0.002, rng.uniform(-3.5, 3.5, 4))
        s = sim.state
        if s.z > lying:
            worst["phi1"] = max(worst["phi1"], abs(s.phi1))
        else:
            impact = max(impact, abs(s.phi1))
        worst["x"] = max(worst["x"], abs(s.x - 0.2))
        worst["theta1"] = max(worst["theta1"], abs(s.theta1))
    assert worst["phi1"] < 1e-3
    # pymunk's constraints are stiff, not rigid: the point-mass robot's fall onto its hip strains
    # the pitch lock by about 1.3 mrad for a moment (docs/sim2d.md); lying, it is back within 1
    assert impact < 3e-3 and abs(sim.state.phi1) < 1e-3
    if body == Body.VERTICAL:
        assert worst["x"] < 1e-4 and worst["theta1"] < 1e-3
    else:
        assert worst["x"] > 0.05 and worst["theta1"] > 0.1  # free


def test_tail_torque_pushes_the_body_as_the_convention_says(profile):
    """tau_t > 0 on a horizontal tail pushes the hip by (tau/(rho m_b)) (-sin, cos) = up."""
    p = SimParams.from_profile(profile, Body.POINT_MASS)
    tau = 3.0
    sim = _sim(profile, Body.POINT_MASS, TrueState(z=2.0))
    d = sim._dir
    sim.step(0.01, np.array([0, 0, d[2] * tau / 2, d[3] * tau / 2]))
    s = sim.state
    az = s.zdot / 0.01 + p.gravity_mps2
    ax = s.xdot / 0.01
    assert az == pytest.approx(tau / (p.tail_length_m * p.body_mass_kg), rel=0.1)
    assert abs(ax) < 0.1 * az
    assert s.phi2dot > 0  # and the tail turned CCW (downward from aft)


def test_hip_torque_swings_the_toe_forward(profile):
    sim = _sim(profile, Body.POINT_MASS, TrueState(z=2.0))
    d = sim._dir
    sim.step(0.02, np.array([d[0] * 0.05, d[1] * 0.05, 0, 0]))
    s = sim.state
    assert s.theta1 > 0 and s.toe_x > s.x  # positive leg angle: toe ahead of the hip


def test_sensors_invert_to_truth(profile):
    sim = _sim(profile, Body.PLANAR, TrueState(x=3.7, z=0.14, phi1=0.1, theta1=-0.2, phi2=0.3))
    s, sen = sim.state, sim.sensors()
    b = profile.boom
    elev = sen.boom_elevation_rad - b.elevation_zero_rad
    assert b.pivot_height_m + b.radius_m * math.sin(elev) == pytest.approx(s.z, abs=1e-12)
    x = b.radius_m * math.cos(elev) * (sen.boom_yaw_rad - b.yaw_zero_rad)
    assert x == pytest.approx(s.x, abs=1e-12)
    cal = [profile.motors[m] for m in ("hip_left", "hip_right", "tail_a", "tail_b")]
    angles = [c.direction * (e - c.zero_rad) for c, e in zip(cal, sen.motor_pos_rad, strict=True)]
    assert angles == pytest.approx([s.theta1, s.theta1, s.phi2, s.phi2])
    assert {c.direction for c in cal} == {1, -1}  # the mirrored motors are exercised


def test_current_sensor_from_applied_torque(profile):
    sim = _sim(profile, Body.PLANAR, TrueState(z=1.0))
    sim.step(0.002, np.array([1.0, -2.0, 9.0, 0.0]))
    cur = sim.sensors().motor_current_a
    back = profile.torque.torque(cur)
    assert back == pytest.approx(sim.applied_motor_torque_nm)


def test_deterministic_per_seed(profile):
    p = SimParams.from_profile(profile, Body.PLANAR)
    runs = []
    for seed in (3, 3, 4):
        sim = HopperSim(p, seed=seed, profile=profile)
        for _ in range(150):
            sim.step(0.002, np.array([0.1, -0.1, 0.2, -0.2]))
        runs.append(sim.state)
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_params_validation(profile):
    with pytest.raises(ConfigError):
        SimParams.from_profile(profile, "planar", physics_hz=1000)
    with pytest.raises(ConfigError):
        SimParams.from_profile(profile, "planar", no_such_param=1)
    p = SimParams.from_profile(profile, "planar", tail_mass_kg=0.1)
    assert p.tail_inertia_kgm2 == pytest.approx(0.1 * 0.3**2)
    assert p.leg_stiffness_npm == pytest.approx(profile.robot.total_mass_kg * 30.0**2)  # same leg
    # counterbalanced by default: the robot's CoM is at the hip with the tail level
    bal = SimParams.from_profile(profile, "planar")
    assert bal.robot_com_offset_m[0] == pytest.approx(0.0, abs=1e-12)
    raw = SimParams.from_profile(profile, "planar", counterbalance=False)
    assert raw.robot_com_offset_m[0] == pytest.approx(-0.150 * 0.3 / raw.total_mass_kg)


def test_memory_view_hot_loop_matches_pymunk_accessors(profile):
    """The hot loop reads and writes the bodies through memory views over pymunk's cpBody; the
    fallback through pymunk's accessor calls must give the same trajectory (and the views must
    be in use on this pymunk)."""
    rng = np.random.default_rng(3)
    torques = rng.uniform(-3.0, 3.0, size=(150, 4))
    start = TrueState(z=0.13, xdot=0.3, phi1=0.05, phi2=0.1)
    fast = _sim(profile, "planar", initial=start)
    slow = _sim(profile, "planar", initial=start)
    assert fast._views is not None
    slow._views = None
    for tau in torques:
        fast.step(0.002, tau)
        slow.step(0.002, tau)
    a, b = fast.state, slow.state
    for name in ("x", "z", "xdot", "zdot", "phi1", "theta1", "theta2", "phi2", "leg_force_n"):
        # the same physics; only the rounding of the force expression differs
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-6, abs=1e-6), name
    assert [k for k, _ in fast.events] == [k for k, _ in slow.events]
    assert any(k == "td" for k, _ in fast.events)  # the comparison includes ground contact
