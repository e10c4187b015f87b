"""The simulated robot's frames: quantisation, counters, wraps, drops, rates, timing, bus load."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from jerboa_lab.model.convert import unwrap_counts
from jerboa_lab.model.frames import FrameBatch, Mode
from jerboa_lab.model.profile import MOTORS, load_profile, motor_message
from jerboa_lab.sim2d.canbus import (
    BusOptions,
    FrameGenerator,
    SensorNoise,
    TickBlock,
    bus_load,
    frame_bits,
)

DT = 0.002
TWO_PI_16384 = 2 * np.pi / 16384


@pytest.fixture(scope="module")
def profile():
    return load_profile()


def make_block(n: int, seed: int = 1, *, yaw0: float = 0.0, pos0: float = 0.0) -> TickBlock:
    """Smooth, varied, in-range values for n ticks of 2 ms."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    ph = rng.uniform(0, 2 * np.pi, 4)
    return TickBlock(
        t=t,
        boom_yaw_rad=yaw0 + 0.4 * t + 0.01 * np.sin(7 * t),
        boom_elevation_rad=0.05 + 0.03 * np.sin(2 * np.pi * 2.5 * t),
        body_pitch_rad=0.2 * np.sin(3 * t),
        motor_pos_rad=pos0 + 1.5 * np.sin(2 * t[:, None] + ph),
        motor_vel_radps=20.0 * np.cos(5 * t[:, None] + ph),
        motor_current_a=30.0 * np.sin(11 * t[:, None] + ph),
        command_nm=3.0 * np.sin(13 * t[:, None] + ph),
        mode=np.where(np.sin(20 * t) > 0, int(Mode.STANCE), int(Mode.FLIGHT)),
        stride=(t // 0.33).astype(np.int64),
        armed=np.ones(n, np.int64),
        td_angle_rad=0.1 + 0.05 * np.sin(t),
        pump_accel_mps2=8.0 * np.cos(20 * t),
        target_speed_mps=np.full(n, 0.5),
        faults=np.zeros(n, np.int64),
    )


def split(profile, fb: FrameBatch) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return profile.codec.split(fb).by_name


def tick_index(t: np.ndarray) -> np.ndarray:
    """Control tick a frame belongs to: every frame is sent within 2 ms of its tick."""
    return np.floor(t / DT + 1e-9).astype(np.int64)


def test_sensor_frames_decode_to_true_values_within_quantisation(profile):
    blk = make_block(1500)
    fb = FrameGenerator(profile, "planar").frames(blk)
    by = split(profile, fb)
    tb, db = by["Boom"]
    k = tick_index(tb)
    boom = profile.codec.decode("Boom", db)
    half = TWO_PI_16384 / 2 + 1e-12
    assert np.max(np.abs(boom["yaw"] - blk.boom_yaw_rad[k])) <= half
    assert np.max(np.abs(boom["elevation"] - blk.boom_elevation_rad[k])) <= half
    assert np.max(np.abs(boom["pitch"] - blk.body_pitch_rad[k])) <= half
    for j, m in enumerate(MOTORS):
        tm, dm = by[motor_message("MotorStatus", m)]
        km = tick_index(tm)
        ms = profile.codec.decode(motor_message("MotorStatus", m), dm)
        assert np.max(np.abs(ms["position"] - blk.motor_pos_rad[km, j])) <= 0.5e-4 + 1e-12
        assert np.max(np.abs(ms["velocity"] - blk.motor_vel_radps[km, j])) <= 0.005 + 1e-12
        assert np.max(np.abs(ms["current"] - blk.motor_current_a[km, j])) <= 0.005 + 1e-12
        tc, dc = by[motor_message("MotorCommand", m)]
        mc = profile.codec.decode(motor_message("MotorCommand", m), dc)
        assert np.max(np.abs(mc["torque"] - blk.command_nm[tick_index(tc), j])) <= 0.0005 + 1e-12
        assert np.all(mc["mode"] == 1)
    ts, ds = by["ControllerState"]
    cs = profile.codec.decode("ControllerState", ds)
    np.testing.assert_array_equal(cs["mode"], blk.mode[tick_index(ts)])
    np.testing.assert_array_equal(cs["stride"], blk.stride[tick_index(ts)])
    assert np.all(cs["body"] == 3) and np.all(cs["armed"] == 1)
    tt, dtg = by["ControllerTargets"]
    ct = profile.codec.decode("ControllerTargets", dtg)
    kt = tick_index(tt)
    assert np.max(np.abs(ct["td_angle"] - blk.td_angle_rad[kt])) <= 0.5e-4 + 1e-12
    assert np.max(np.abs(ct["pump_accel"] - blk.pump_accel_mps2[kt])) <= 0.005 + 1e-12


def test_cantools_decodes_the_same_values(profile):
    """An independent decoder (cantools, from the DBC) agrees with the truth."""
    blk = make_block(300, seed=4)
    fb = FrameGenerator(profile, "point-mass").frames(blk)
    checked = set()
    for i in range(len(fb)):
        msg = profile.db.get_message_by_frame_id(int(fb.arb_id[i]))
        d = msg.decode(bytes(fb.data[i, : fb.dlc[i]]), decode_choices=False)
        k = int(tick_index(fb.t[i : i + 1])[0])
        checked.add(msg.name)
        if msg.name == "Boom":
            assert abs(d["yaw"] - blk.boom_yaw_rad[k]) <= TWO_PI_16384 / 2 + 1e-9
            assert abs(d["pitch"] - blk.body_pitch_rad[k]) <= TWO_PI_16384 / 2 + 1e-9
        elif msg.name.startswith("MotorStatus"):
            j = [motor_message("MotorStatus", m) for m in MOTORS].index(msg.name)
            assert abs(d["position"] - blk.motor_pos_rad[k, j]) <= 0.5e-4 + 1e-9
            assert abs(d["current"] - blk.motor_current_a[k, j]) <= 0.005 + 1e-9
        elif msg.name == "ControllerState":
            assert d["body"] == 2 and d["mode"] == blk.mode[k]
        elif msg.name == "GainReport":
            spec = profile.gain_by_id(int(d["param"]))
            assert spec is not None
            assert d["value"] == pytest.approx(spec.default, rel=1e-6)
    assert {"Boom", "ControllerState", "ControllerTargets", "Health", "GainReport"} <= checked


def test_counters_roll_over_255_to_0_and_continue_across_blocks(profile):
    gen = FrameGenerator(profile, "planar")
    blk = make_block(700)
    parts = []
    for a in range(0, 700, 7):  # uneven blocks
        cols = [f.name for f in fields(TickBlock) if f.name != "noise_applied"]
        sub = TickBlock(**{c: getattr(blk, c)[a : a + 7] for c in cols})
        parts.append(gen.frames(sub))
    by = split(profile, FrameBatch.concat(parts))
    for name in ("Boom", "MotorStatusTailB", "MotorCommandHipLeft", "ControllerState"):
        c = profile.codec.decode_raw(name, by[name][1])["counter"]
        assert len(c) == 700
        np.testing.assert_array_equal(c, np.arange(700) % 256)
        i255 = np.flatnonzero(c == 255)
        assert len(i255) == 2 and np.all(c[i255 + 1] == 0)


def test_yaw_is_modular_int24_and_motor_positions_wrap_at_3_2768(profile):
    yaw_wrap = (1 << 23) * TWO_PI_16384  # +3216.99 rad, 512 turns
    n = 2000
    blk = make_block(n, yaw0=yaw_wrap - 0.4 * n * DT / 2, pos0=0.0)
    blk.motor_pos_rad[:, 0] = 3.2768 - 1.0 + 2.0 * np.arange(n) / n  # ramps through +3.2768
    fb = FrameGenerator(profile, "planar").frames(blk)
    by = split(profile, fb)
    tb, db = by["Boom"]
    raw = profile.codec.decode_raw("Boom", db)["yaw"]
    assert raw.max() > (1 << 23) - 100 and raw.min() < -(1 << 23) + 100  # it wrapped
    yaw = unwrap_counts(raw, 1 << 24) * TWO_PI_16384
    k = tick_index(tb)
    assert np.max(np.abs(yaw - blk.boom_yaw_rad[k])) <= TWO_PI_16384 / 2 + 1e-9
    tm, dm = by["MotorStatusHipLeft"]
    rp = profile.codec.decode_raw("MotorStatusHipLeft", dm)["position"]
    assert rp.max() == 32767 or rp.max() > 32700
    assert rp.min() < -32700  # wrapped to the negative end, not saturated
    pos = unwrap_counts(rp, 1 << 16) * 1e-4
    assert np.max(np.abs(pos - blk.motor_pos_rad[tick_index(tm), 0])) <= 0.5e-4 + 1e-9


def test_rates_per_id_match_the_dbc_within_1_percent(profile):
    n = 10_000  # 20 s
    fb = FrameGenerator(profile, "planar").frames(make_block(n))
    duration = n * DT
    ids, counts = np.unique(fb.arb_id, return_counts=True)
    seen = dict(zip(ids.tolist(), counts.tolist(), strict=True))
    for m in profile.db.messages:
        if "LabApp" in m.senders or not m.cycle_time or m.name == "GainAck":
            assert m.frame_id not in seen, m.name
            continue
        rate = seen[m.frame_id] / duration
        assert rate == pytest.approx(1000.0 / m.cycle_time, rel=0.01), m.name


def test_bus_load_matches_the_profile_figures(profile):
    """The issue: about 5,100 frames/s, 50% of 1 Mbit/s unstuffed and 61% with worst stuffing."""
    n = 5000
    fb = FrameGenerator(profile, "planar").frames(make_block(n))
    load = bus_load(fb, n * DT, profile.bus.bitrate_bps)
    assert load.frames_per_s == pytest.approx(5100, rel=0.01)
    assert load.load_no_stuffing == pytest.approx(0.50, abs=0.01)
    assert load.load_worst_stuffing == pytest.approx(0.61, abs=0.01)
    # a standard data frame: 44 bits of overhead + 8 per byte + 3 of interframe space
    assert int(frame_bits(8)) == 111 and int(frame_bits(0)) == 47
    assert int(frame_bits(8, "worst")) == 111 + 24


def test_drop_fraction_is_respected_and_shows_as_counter_gaps(profile):
    n = 10_000
    opts = BusOptions(drop_fraction=0.1, seed=3)
    gen = FrameGenerator(profile, "planar", options=opts)
    fb = gen.frames(make_block(n))
    sent = sum(gen.sent_per_id.values())
    dropped = sum(gen.dropped_per_id.values())
    assert sent - dropped == len(fb)
    assert dropped / sent == pytest.approx(0.1, abs=0.01)
    by = split(profile, fb)
    for name in ("Boom", "MotorStatusHipRight", "ControllerState"):
        t, d = by[name]
        c = profile.codec.decode_raw(name, d)["counter"]
        fid = profile.frame_id(name)
        assert n - len(c) == gen.dropped_per_id[fid]
        step = np.diff(c) % 256  # 1 = consecutive, 1 + k = k frames lost in between
        seq = int(c[0]) + np.concatenate(([0], np.cumsum(step)))  # counters started at 0
        lost = int(c[0]) + int((step - 1).sum()) + (n - 1 - int(seq[-1]))
        assert lost == gen.dropped_per_id[fid]
        # each counter gap is a time gap of the same number of periods
        dtk = np.rint(np.diff(t) / DT).astype(np.int64)
        np.testing.assert_array_equal(dtk, step)


def test_timestamps_follow_a_1_mbit_bus_in_arbitration_order(profile):
    n = 500
    fb = FrameGenerator(profile, "planar").frames(make_block(n))
    assert np.all(np.diff(fb.t) > 0)
    # consecutive frames never overlap on the wire (minus the receive-stamp jitter, 5 us)
    min_len = frame_bits(fb.dlc[1:], "none") / 1e6
    assert np.all(np.diff(fb.t) >= min_len - 5e-6)
    # in each tick: sensor frames (Boom, MotorStatus) in ID order, then the controller's
    k = tick_index(fb.t)
    for tick in (0, 1, 137, 250):
        ids = fb.arb_id[k == tick].tolist()
        assert ids[:5] == [0x100, 0x110, 0x111, 0x112, 0x113]
        assert ids[5:10] == [0x120, 0x121, 0x122, 0x123, 0x130]
        assert ids == sorted(ids)
    # jitter exists but is small: the Boom frame (123 us long) ends 50..250 us after its tick
    tb = fb.t[fb.arb_id == 0x100]
    off = tb - np.arange(n) * DT
    assert 1e-6 < off.std() < 40e-6 and off.min() > 50e-6 and off.max() < 250e-6


def test_noise_is_gaussian_per_signal_and_seeded(profile):
    n = 20_000
    blk = make_block(n)
    zero = {f.name: 0.0 for f in fields(SensorNoise)}
    noise = SensorNoise(**{**zero, "motor_current_a": 0.5, "body_pitch_rad": 0.002})
    fb1 = FrameGenerator(profile, "planar", options=BusOptions(noise=noise, seed=7)).frames(blk)
    fb2 = FrameGenerator(profile, "planar", options=BusOptions(noise=noise, seed=7)).frames(blk)
    fb3 = FrameGenerator(profile, "planar", options=BusOptions(noise=noise, seed=8)).frames(blk)
    np.testing.assert_array_equal(fb1.data, fb2.data)
    np.testing.assert_array_equal(fb1.t, fb2.t)
    assert not np.array_equal(fb1.data, fb3.data)
    by = split(profile, fb1)
    t, d = by["MotorStatusTailA"]
    err = profile.codec.decode("MotorStatusTailA", d)["current"] - blk.motor_current_a[:, 2]
    assert err.std() == pytest.approx(0.5, rel=0.05) and abs(err.mean()) < 0.02
    ev = profile.codec.decode("MotorStatusTailA", d)["velocity"] - blk.motor_vel_radps[:, 2]
    assert np.max(np.abs(ev)) <= 0.005 + 1e-12  # no noise configured on velocity
    tb, db = by["Boom"]
    ep = profile.codec.decode("Boom", db)["pitch"] - blk.body_pitch_rad
    assert ep.std() == pytest.approx(np.hypot(0.002, TWO_PI_16384 / np.sqrt(12)), rel=0.05)


def test_disarmed_or_estopped_commands_are_zero_torque_mode_off(profile):
    blk = make_block(100)
    blk.armed[:50] = 0
    blk.mode[50:] = int(Mode.ESTOPPED)
    by = split(profile, FrameGenerator(profile, "planar").frames(blk))
    mc = profile.codec.decode("MotorCommandTailA", by["MotorCommandTailA"][1])
    assert np.all(mc["torque"] == 0) and np.all(mc["mode"] == 0)


def test_gain_reports_round_robin_and_replies_are_encoded(profile):
    gen = FrameGenerator(profile, "planar")
    n = 250 * 16  # 8 s: 16 reports, each gain twice
    gains = {"k_t": 6.5, "xdot_star": -0.25}
    fb = gen.frames(make_block(n), gains=gains)
    gr = profile.codec.decode("GainReport", split(profile, fb)["GainReport"][1])
    ids = gr["param"].astype(int)
    np.testing.assert_array_equal(ids, np.tile(np.arange(8), 2))
    vals = dict(zip(ids.tolist(), gr["value"].tolist(), strict=False))
    assert vals[profile.gains["k_t"].id] == pytest.approx(6.5)
    assert vals[profile.gains["xdot_star"].id] == pytest.approx(-0.25)
    assert vals[profile.gains["k_g"].id] == pytest.approx(profile.gains["k_g"].default)
    blk = make_block(5)
    blk.t = blk.t + n * DT
    ack = {"param": 1, "seq": 9, "status": 1, "value": 0.5}
    fb2 = gen.frames(blk, replies=[(n * DT + 0.0031, "GainAck", ack)])
    ta, da = split(profile, fb2)["GainAck"]
    got = profile.codec.decode("GainAck", da)
    assert len(ta) == 1 and got["seq"][0] == 9 and got["status"][0] == 1
    assert got["value"][0] == pytest.approx(0.5)
    assert n * DT + 0.002 < ta[0] - 0 < n * DT + 0.004  # sent in the tick it arrived in


def test_a_gain_change_is_reported_at_once(profile):
    gen = FrameGenerator(profile, "planar")
    n = 100  # 0.2 s: no round-robin report falls after tick 0
    kt = np.full(n, 8.0)
    kt[37:] = 9.5
    fb = gen.frames(make_block(n), gains={"k_t": kt})
    t, d = split(profile, fb)["GainReport"]
    dec = profile.codec.decode("GainReport", d)
    change = dec["param"] == profile.gains["k_t"].id
    # the round-robin's first report (tick 0) is param 0 = k_t, then the change at tick 37
    np.testing.assert_allclose(dec["value"][change], [8.0, 9.5])
    later = t > 37 * DT
    assert np.count_nonzero(later) == 1 and dec["value"][later][0] == pytest.approx(9.5)
    assert 37 * DT < t[later][0] < 38 * DT
    # the next block starts where this one ended: no spurious report
    blk = make_block(n)
    blk.t = blk.t + n * DT
    fb2 = gen.frames(blk, gains={"k_t": np.full(n, 9.5)})
    assert "GainReport" not in split(profile, fb2)


def test_firmware_and_bus_see_the_same_noisy_sample(profile):
    """With sensor noise the firmware reads the very samples the bus frames carry: the frames
    decode to the run's (noisy) sensors to within the bus quantum, the generator adds no second
    noise, and the noise is there (the readings differ from the noise-free run's by about sigma)."""
    from jerboa_lab.sim2d.headless import SimLoop, sensor_quanta, simulate

    nz = SensorNoise().scaled(3.0)
    noisy = simulate(profile, "point-mass", duration_s=1.0, noise=nz)
    clean = simulate(profile, "point-mass", duration_s=1.0)
    assert noisy.extra["sensor_noise_applied"] and not clean.extra["sensor_noise_applied"]
    blk = TickBlock.from_simrun(noisy)
    assert blk.noise_applied
    # the same seed and start: up to the first tick the state is the same, so the first
    # readings differ by the noise alone
    d = noisy.sensors["body_pitch_rad"][:1] - clean.sensors["body_pitch_rad"][:1]
    assert 0 < abs(d[0]) < 5 * nz.body_pitch_rad
    # each tick's reading minus the noise-free reading of the true state: the noise, at its std
    loop = SimLoop(profile, "point-mass", noise=nz)
    samples = []
    for _ in range(500):
        loop.advance()
        v = loop.last_state
        ideal = loop.sim.sensor_values(v[1], v[2], v[5], v[7], v[8], v[11], v[12])
        samples.append(np.subtract(loop.last_sensors[4], ideal[4]))  # motor velocities
    assert np.std(samples) == pytest.approx(nz.motor_vel_radps, rel=0.1)
    assert abs(np.mean(samples)) < 0.1 * nz.motor_vel_radps
    gen = FrameGenerator(profile, "point-mass", options=BusOptions(noise=nz, seed=5))
    frames = gen.frames(blk)
    boom = profile.codec.decode("Boom", split(profile, frames)["Boom"][1])
    q = sensor_quanta(profile)["body_pitch_rad"]
    n = min(len(boom["pitch"]), len(blk.body_pitch_rad))
    assert np.max(np.abs(boom["pitch"][:n] - blk.body_pitch_rad[:n])) <= 0.5 * q + 1e-12
    # the firmware's own reading is that sample, quantised like the bus
    loop = SimLoop(profile, "point-mass", noise=nz)
    for _ in range(5):
        loop.advance()
        read = round(loop.last_sensors[2] / q) * q - profile.boom.pitch_zero_rad
        assert loop.firmware.estimate["phi1"] == pytest.approx(read, abs=1e-12)
        assert abs(loop.last_sensors[2] - loop.last_state[5]) > 1e-9  # noisy, not the truth
