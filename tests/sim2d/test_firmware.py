"""The emulated firmware: GainSet/GainAck, Arm, EStop, heartbeat watchdog, leap, frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jerboa_lab.model.frames import ESTOP_MAGIC, AckStatus, Body, Fault, Mode
from jerboa_lab.model.profile import MOTORS, load_profile
from jerboa_lab.sim2d.firmware import HEARTBEAT_TIMEOUT_S, Firmware
from jerboa_lab.sim2d.headless import SimLoop


@pytest.fixture(scope="module")
def profile():
    return load_profile()


def _gain_set(fw: Firmware, name: str, value: float, seq: int = 7, t: float = 0.0):
    pid = fw.profile.gains[name].id
    return fw.on_frame("GainSet", {"param": pid, "seq": seq, "value": value}, t)


def test_gain_set_applied_and_reported(profile):
    fw = Firmware(profile, Body.POINT_MASS, armed=True, require_heartbeat=False)
    spec = profile.gains["k_t"]
    value = 0.5 * (spec.min + spec.max) + 0.123
    out = _gain_set(fw, "k_t", value, seq=9)
    assert [n for n, _ in out] == ["GainAck", "GainReport"]
    ack = out[0][1]
    assert ack["status"] == AckStatus.APPLIED and ack["seq"] == 9 and ack["param"] == spec.id
    assert ack["value"] == pytest.approx(value) and fw.gains["k_t"] == pytest.approx(value)
    assert out[1][1] == {"param": float(spec.id), "value": pytest.approx(value)}


@pytest.mark.parametrize("side", ["above", "below"])
def test_gain_set_out_of_bounds_is_clamped_and_acked_so(profile, side):
    fw = Firmware(profile, Body.PLANAR, armed=True, require_heartbeat=False)
    spec = profile.gains["k_p"]
    asked = spec.max + 10.0 if side == "above" else spec.min - 10.0
    bound = spec.max if side == "above" else spec.min
    ack = _gain_set(fw, "k_p", asked)[0][1]
    assert ack["status"] == AckStatus.CLAMPED
    assert ack["value"] == bound and fw.gains["k_p"] == bound


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_gain_set_non_finite_refused(profile, bad):
    fw = Firmware(profile, Body.PLANAR, armed=True, require_heartbeat=False)
    before = fw.gains["k"]
    out = _gain_set(fw, "k", bad)
    assert len(out) == 1
    assert out[0][1]["status"] == AckStatus.REJECTED_NOT_FINITE
    assert out[0][1]["value"] == before and fw.gains["k"] == before


def test_gain_set_unknown_param_and_not_armed(profile):
    fw = Firmware(profile, Body.PLANAR, armed=False, require_heartbeat=False)
    unused = max(g.id for g in profile.gains.values()) + 1
    ack = fw.on_frame("GainSet", {"param": unused, "seq": 1, "value": 1.0}, 0.0)[0][1]
    assert ack["status"] == AckStatus.UNKNOWN_PARAM
    before = fw.gains["k_t"]
    ack = _gain_set(fw, "k_t", before + 1.0)[0][1]
    assert ack["status"] == AckStatus.REJECTED_NOT_ARMED and fw.gains["k_t"] == before


def test_estop_zero_torque_within_one_control_period(profile):
    """EStop between ticks: the very next physics interval runs with zero torque, and stays so."""
    loop = SimLoop(profile, Body.POINT_MASS, require_heartbeat=False)
    for _ in range(60):  # drop and land: the controller is pumping
        loop.tick()
    while not np.any(loop.sim.applied_motor_torque_nm):
        loop.tick()
    assert loop.firmware.torque_enabled
    t_estop = loop.t
    loop.on_frame("EStop", {"magic": ESTOP_MAGIC, "reason": 1}, t_estop)
    assert not np.any(loop.firmware.command)  # at once
    _, _, cmd = loop.tick()
    assert loop.sim.t - t_estop <= loop.dt + 1e-12
    assert not np.any(cmd) and not np.any(loop.sim.applied_motor_torque_nm)
    assert loop.firmware.mode == Mode.ESTOPPED and not loop.firmware.armed
    for _ in range(50):
        _, _, cmd = loop.tick()
        assert not np.any(cmd)
    # gains are refused while e-stopped; re-arming clears the stop
    assert _gain_set(loop.firmware, "k_t", 1.0)[0][1]["status"] == AckStatus.REJECTED_NOT_ARMED
    loop.on_frame("Arm", {"arm": 1, "seq": 1})
    loop.tick()
    assert loop.firmware.armed and loop.firmware.mode in (Mode.STANCE, Mode.FLIGHT)


def test_estop_wrong_magic_ignored(profile):
    fw = Firmware(profile, Body.PLANAR, armed=True, require_heartbeat=False)
    fw.on_frame("EStop", {"magic": 0x5A, "reason": 0}, 0.0)
    assert fw.armed and fw.mode != Mode.ESTOPPED


def test_heartbeat_watchdog_disarms(profile):
    loop = SimLoop(profile, Body.VERTICAL, armed=False, require_heartbeat=True)
    loop.on_frame("Arm", {"arm": 1, "seq": 0})
    for _ in range(8):  # heartbeats every 0.1 s keep it armed
        loop.on_frame("LabHeartbeat", {"counter": 0})
        for _ in range(50):
            loop.tick()
    assert loop.firmware.armed
    last = loop.t
    loop.on_frame("LabHeartbeat", {"counter": 1})
    while loop.t < last + HEARTBEAT_TIMEOUT_S + 0.01:
        loop.tick()
    fw = loop.firmware
    assert not fw.armed and fw.mode == Mode.FAULT and fw.faults & Fault.HEARTBEAT_LOST
    _, _, cmd = loop.tick()
    assert not np.any(cmd)
    health = [s for n, s in fw.periodic(loop.t + 1.0) if n == "Health"]
    assert health and int(health[0]["faults"]) & Fault.HEARTBEAT_LOST


def test_disarmed_firmware_commands_nothing(profile):
    loop = SimLoop(profile, Body.PLANAR, armed=False, require_heartbeat=False)
    for _ in range(200):
        _, _, cmd = loop.tick()
        assert not np.any(cmd)
    assert loop.firmware.mode == Mode.IDLE


def test_periodic_frames_follow_dbc_cycle_times(profile):
    fw = Firmware(profile, Body.PLANAR, armed=True, require_heartbeat=False)
    counts: dict[str, int] = {}
    reported: set[float] = set()
    for i in range(2000):  # 4 s of 500 Hz ticks
        for name, sig in fw.periodic(i * 0.002):
            counts[name] = counts.get(name, 0) + 1
            if name == "GainReport":
                reported.add(sig["param"])
    cycle = {n: profile.db.get_message_by_name(n).cycle_time / 1000.0 for n in counts}
    for name, n in counts.items():
        assert n == pytest.approx(4.0 / cycle[name], abs=1), name
    assert reported == {float(g.id) for g in profile.gains.values()}  # round-robin covers all


def test_stance_flight_detection_from_sensors(profile):
    """The firmware's phase follows the true contact with a few ms of lag, never from physics."""
    loop = SimLoop(profile, Body.VERTICAL)
    truth, mode = [], []
    for _ in range(1000):
        st, _, _ = loop.tick()
        truth.append(st.in_contact)
        mode.append(loop.firmware.mode == Mode.STANCE)
    truth_a, mode_a = np.array(truth), np.array(mode)
    assert truth_a.any() and (~truth_a).any()
    agree = np.mean(truth_a == mode_a)
    assert agree > 0.9
    tds = [t for k, t in loop.events if k == "td"]
    assert loop.firmware.stride == len(tds)


def test_standing_robot_holds_its_tail(profile):
    """Armed but not hopping (no pump): a long stance hands the tail to the shape controller."""
    from jerboa_lab.sim2d.model import TrueState

    loop = SimLoop(  # k_t = 0 is below the profile's bounds: the pump off, on purpose
        profile, Body.VERTICAL, gains={"k_t": 0.0}, initial=TrueState(z=0.106), clamp_gains=False
    )
    phi2 = []
    for _ in range(1500):  # 3 s
        st, _, _ = loop.tick()
        phi2.append(st.phi2)
    assert loop.firmware.mode == Mode.STANCE
    # the tail sags at first, then is held (uncontrolled, the 150 g tail swings round its joint)
    assert np.abs(phi2[-500:]).max() < 0.3


@pytest.mark.parametrize("body", ["vertical", "point-mass", "planar"])
@pytest.mark.parametrize("theta1", [0.0, 0.2])
def test_pump_torque_gives_the_commanded_leg_acceleration(profile, body, theta1):
    """The pump's torque, applied to the simulated robot standing on its leg, changes the leg's
    radial acceleration by the commanded -g_v (chi'' = +g_v) on every body: on the planar body
    the free pitch makes the same torque about 2.4x as effective, which the firmware's mapping
    must account for (otherwise the planar robot pumps itself until its toe slips)."""
    from jerboa_lab.sim2d.model import HopperSim, TrueState
    from jerboa_lab.sim2d.params import SimParams

    params = SimParams.from_profile(profile, body)
    fw = Firmware(profile, body)
    gv = 3.0
    tau = fw._pump_torque(gv, theta1, 0.0)
    d = [profile.motors[m].direction for m in MOTORS]
    start = TrueState(z=0.094, theta2=0.094, theta1=theta1, in_contact=True)
    dt = 0.002

    def radial_speed(torque: float) -> float:
        sim = HopperSim(params, initial=start, profile=profile)
        sim.step(dt, [0.0, 0.0, d[2] * torque / 2, d[3] * torque / 2])
        return sim.state.theta2dot

    acc = (radial_speed(tau) - radial_speed(0.0)) / dt
    assert acc == pytest.approx(-gv, rel=0.08)


def _flight_readings(profile, t: np.ndarray, x_com: np.ndarray, phi2: np.ndarray):
    """Boom and motor readings (quantised to the bus) of a robot in flight at z = 0.2 m whose
    CoM moves as x_com while its tail swings as phi2 (pitch locked at 0)."""
    from jerboa_lab.sim2d.headless import sensor_quanta
    from jerboa_lab.sim2d.model import HopperSim
    from jerboa_lab.sim2d.params import SimParams

    r = profile.robot
    x_hip = x_com + r.tail_mass_kg * r.tail_length_m / r.total_mass_kg * np.cos(phi2)
    phi2dot = np.gradient(phi2, t)
    sim = HopperSim(SimParams.from_profile(profile, "point-mass"), profile=profile)
    qn = sensor_quanta(profile)

    def q(v, name):
        return round(v / qn[name]) * qn[name]

    for i in range(len(t)):
        yaw, elev, pitch, pos, vel, _ = sim.sensor_values(
            x_hip[i], 0.2, 0.0, 0.0, 0.0, phi2[i], phi2dot[i]
        )
        yield (
            q(yaw, "boom_yaw_rad"),
            q(elev, "boom_elevation_rad"),
            q(pitch, "body_pitch_rad"),
            [q(v, "motor_pos_rad") for v in pos],
            [q(v, "motor_vel_radps") for v in vel],
        )


@pytest.mark.parametrize("v_com", [0.2, 0.3, -0.25])
def test_stepping_uses_the_com_speed_fitted_over_the_flight(profile, v_com):
    """In flight the CoM moves at constant speed while the hip does not (the tail swings back):
    the firmware's fitted CoM speed matches it to a few mm/s from quantised boom readings (0.46 mm
    a count), where the 500 Hz tracker's hip rate is off by several cm/s, and the commanded TD
    angle is Raibert's for that speed."""
    fw = Firmware(profile, Body.POINT_MASS, armed=True, require_heartbeat=False)
    t = np.arange(60) * fw.dt  # a 0.12 s flight
    phi2 = 0.5 * np.cos(2 * np.pi * 3.0 * t)  # the tail swinging +-0.5 rad
    x_com = 1.0 + v_com * t
    tracker_err = []
    for i, reading in enumerate(_flight_readings(profile, t, x_com, phi2)):
        fw.control_values(t[i], *reading)
        assert fw.mode == Mode.FLIGHT
        if i > 10:
            tracker_err.append(abs(fw.estimate["xdot"] - v_com))
    assert fw.flight_speed_mps == pytest.approx(v_com, abs=0.005)
    assert max(tracker_err) > 0.03  # the hip's own rate would not do
    g = fw.gains
    beta = v_com * g["t_s"] / (2 * profile.robot.leg_length_m) + g["k_p"] * (v_com - g["xdot_star"])
    assert fw.targets["td_angle_rad"] == pytest.approx(beta, abs=0.005 * (0.47 + g["k_p"]))


def test_pump_is_feed_forward_as_in_the_paper(profile):
    """The pump torque depends on the commanded g_v (and, on a body free to pitch, the leg
    angle), not on how far the tail has swung: the force on the leg spring follows the
    commanded torque, so a lighter tail that swings further does not get more (Table II)."""
    for body in ("vertical", "point-mass", "planar"):
        fw = Firmware(profile, body)
        taus = [fw._pump_torque(3.0, 0.1, phi2) for phi2 in (-0.8, 0.0, 0.6, 1.0)]
        assert np.ptp(taus) == 0.0 and taus[0] < 0  # pumping down on chi'' = +g_v needs tau < 0
        fw.pump_xi_correction = True  # the optional geometric correction does depend on it
        assert abs(fw._pump_torque(3.0, 0.1, 1.0)) > 1.1 * abs(fw._pump_torque(3.0, 0.1, 0.1))
