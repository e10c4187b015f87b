"""Frames -> telemetry, checked against values computed by hand from the DBC's definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jerboa_lab.model.convert import (
    LiveTelemetry,
    frames_elapsed,
    frames_to_telemetry,
    unwrap_counts,
)
from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import MOTORS, motor_message

COUNT = 2 * math.pi / 16384  # boom encoder count, rad
T0 = 1_700_000_000.0


def bus(profile, n, *, boom=None, motors=None, period=0.002, t0=T0, counters=None):
    """Boom + 4 motor status frames at 500 Hz from raw count arrays (defaults: zeros)."""
    c = profile.codec
    t = t0 + np.arange(n) * period
    cnt = np.arange(n) % 256 if counters is None else counters
    parts = [c.batch("Boom", t, c.encode_raw("Boom", n, counter=cnt, **(boom or {})))]
    for k, m in enumerate(MOTORS):
        raw = (motors or {}).get(m, {})
        name = motor_message("MotorStatus", m)
        parts.append(c.batch(name, t + 1e-4 * (k + 1), c.encode_raw(name, n, counter=cnt, **raw)))
    return FrameBatch.concat(parts)


def test_yaw_unwraps_across_int24_wrap_and_maps_to_arc_length(profile):
    n = 50
    yaw = (8388600 + 1000 * np.arange(n) + 2**23) % 2**24 - 2**23  # wraps near frame 0
    tel = frames_to_telemetry(bus(profile, n, boom={"yaw": yaw}), profile)
    expected_yaw = (8388600 + 1000 * np.arange(n)) * COUNT
    ok = tel["valid_boom"]
    assert ok.sum() >= n - 2
    got = tel["yaw_rad"][ok]
    assert np.allclose(got, np.interp(tel.t[ok] + T0, T0 + np.arange(n) * 0.002, expected_yaw))
    assert np.allclose(tel["x_m"][ok], 1.2 * got)  # elevation 0: x = R * yaw
    assert np.allclose(tel["z_m"][ok], 0.15)
    # constant yaw rate 1000 counts / 2 ms
    assert np.nanmedian(tel["xdot_mps"]) == pytest.approx(1.2 * 1000 * COUNT / 0.002, rel=1e-5)


def test_elevation_and_pitch_full_scale_negative(profile):
    n = 10
    tel = frames_to_telemetry(bus(profile, n, boom={"elevation": -32768, "pitch": -32768}), profile)
    e = -32768 * COUNT
    assert tel["elevation_rad"][0] == pytest.approx(e)
    assert tel["z_m"][0] == pytest.approx(0.15 + 1.2 * math.sin(e))
    assert tel["phi1_rad"][0] == pytest.approx(-32768 * COUNT)


def test_motor_position_unwraps_across_plus_minus_3_2768(profile):
    raw = np.array([32760, 32767, -32768, -32760, -32000])
    tel = frames_to_telemetry(bus(profile, 5, motors={"hip_left": {"position": raw}}), profile)
    # frames of hip_left are 0.1 ms late; compare at the frame-aligned samples by interpolation
    t_f = np.arange(5) * 0.002 + 1e-4
    exp = np.interp(tel.t, t_f, np.array([32760, 32767, 32768, 32776, 33536]) * 1e-4)
    ok = tel["valid_hip_left"]
    assert np.allclose(tel["pos_hip_left_rad"][ok], exp[ok])


def test_mirrored_motors_do_not_cancel(profile):
    # hip_left +0.5 rad, hip_right mounted mirrored reads -0.5 rad: theta1 = +0.5, not 0
    motors = {
        "hip_left": {"position": 5000, "velocity": 100, "current": 1000},
        "hip_right": {"position": -5000, "velocity": -100, "current": -1000},
        "tail_a": {"position": 3000, "current": 500},
        "tail_b": {"position": -1000, "current": -500},
    }
    tel = frames_to_telemetry(bus(profile, 10, motors=motors), profile)
    i = 5
    assert tel["theta1_rad"][i] == pytest.approx(0.5)
    assert tel["theta1dot_radps"][i] == pytest.approx(1.0)
    assert tel["tau_hip_nm"][i] == pytest.approx(0.095 * (10.0 + 10.0))
    assert tel["phi2_rad"][i] == pytest.approx(0.2)  # mean(0.3, 0.1)
    assert tel["tail_yaw_rad"][i] == pytest.approx(0.1)  # half the difference
    assert tel["tau_tail_nm"][i] == pytest.approx(0.095 * 10.0)


def test_counter_wrap_is_not_a_drop_and_drops_are_counted():
    t = np.arange(20) * 0.002
    c = (250 + np.arange(20)) % 256
    assert (frames_elapsed(t, c, 0.002) == 1).all()
    keep = np.ones(20, bool)
    keep[6] = False  # the frame with counter 0
    el = frames_elapsed(t[keep], c[keep], 0.002)
    assert el.sum() - len(el) == 1
    # a 0.7 s silence aliases the uint8 counter (350 periods): timestamps disambiguate
    t2 = np.array([0.0, 0.7])
    c2 = np.array([10, (10 + 350) % 256])
    assert frames_elapsed(t2, c2, 0.002).tolist() == [350]


def test_isolated_drop_is_interpolated_and_gaps_are_invalid(profile):
    n = 200
    yaw = np.arange(n) * 10
    frames = bus(profile, n, boom={"yaw": yaw})
    is_boom = frames.arb_id == 0x100
    drop = np.zeros(len(frames), bool)
    boom_idx = np.flatnonzero(is_boom)
    drop[boom_idx[50]] = True  # one isolated frame
    drop[boom_idx[100:110]] = True  # a 22 ms gap
    tel = frames_to_telemetry(frames.take(~drop), profile)
    assert tel.meta.dropped_frames["Boom"] == 11
    assert tel.meta.interpolated_samples["boom"] >= 1
    t = tel.t
    near_drop = np.abs(t - 0.100) < 1e-9
    assert tel["valid_boom"][near_drop].all()
    assert tel["yaw_rad"][near_drop][0] == pytest.approx(500 * COUNT)
    in_gap = (t > 0.199) & (t < 0.219)
    assert not tel["valid_boom"][in_gap].any()
    assert np.isnan(tel["x_m"][in_gap]).all()
    assert not tel["valid"][in_gap].any()
    assert [g for g in tel.meta.gaps if g[0] == "boom"] == [
        ("boom", pytest.approx(0.198), pytest.approx(0.220))
    ]
    # velocity is not differentiated across the gap: finite on both sides, NaN inside
    assert np.isfinite(tel["xdot_mps"][(t > 0.1) & (t < 0.18)]).all()
    assert np.isfinite(tel["xdot_mps"][(t > 0.24) & (t < 0.35)]).all()


def test_state_gains_and_commands(profile):
    c = profile.codec
    t = T0 + np.arange(10) * 0.002
    st = c.batch(
        "ControllerState",
        t,
        c.encode_raw("ControllerState", 10, mode=[1] * 5 + [2] * 5, body=2, stride=65535, armed=1),
    )
    rep = c.batch("GainReport", [T0 + 0.005], c.encode("GainReport", 1, param=0, value=7.5))
    ack = c.batch(
        "GainAck", [T0 + 0.011], c.encode("GainAck", 1, param=0, seq=1, status=1, value=12.0)
    )
    nack = c.batch(
        "GainAck", [T0 + 0.013], c.encode("GainAck", 1, param=0, seq=2, status=3, value=99.0)
    )
    cmd = c.batch(
        "MotorCommandHipRight", t, c.encode("MotorCommandHipRight", 10, torque=1.5, mode=1)
    )
    tel = frames_to_telemetry(FrameBatch.concat([st, rep, ack, nack, cmd]), profile)
    assert tel["mode"].tolist() == [1] * 5 + [2] * 5
    assert (tel["body"] == 2).all() and (tel["stride_counter"] == 65535).all()
    g = tel["gain_k_t"]
    assert np.isnan(g[:3]).all() and (g[3:6] == 7.5).all() and (g[6:] == 12.0).all()
    # hip_right is mirrored (direction -1): +1.5 N*m on the motor is -1.5 N*m on the joint
    assert tel["tau_cmd_hip_right_nm"][3] == pytest.approx(-1.5)


def test_schema_validates(profile):
    tel = frames_to_telemetry(bus(profile, 100), profile)
    tel.validate()
    df = tel.to_pandas()
    assert df.index.name == "t_s" and len(df) == len(tel)


def test_live_matches_batch(profile):
    n = 2000
    yaw = (np.arange(n) * 9000 + 2**23) % 2**24 - 2**23  # wraps several times
    frames = bus(
        profile,
        n,
        boom={"yaw": yaw},
        motors={"hip_left": {"position": (np.arange(n) * 40 + 2**15) % 2**16 - 2**15}},
    )
    batch = frames_to_telemetry(frames, profile)
    live = LiveTelemetry(profile, t0_unix=float(frames.t.min()))
    order = np.argsort(frames.t)
    for chunk in np.array_split(order, 37):
        live.feed(frames.take(np.sort(chunk)))
        live.update()
    w = live.window()
    m = len(w)
    assert m > len(batch) - 20
    for col in ("yaw_rad", "x_m", "pos_hip_left_rad", "theta1_rad"):
        a, b = w[col], batch[col][:m]
        ok = np.isfinite(a) & np.isfinite(b)
        assert ok.sum() > m - 30
        assert np.allclose(a[ok], b[ok]), col


def _ramp_bus(profile, n):
    """Yaw and hip position ramps (wrapping), so every row of a window is distinguishable."""
    yaw = (np.arange(n) * 9000 + 2**23) % 2**24 - 2**23
    hip = {"hip_left": {"position": (np.arange(n) * 40 + 2**15) % 2**16 - 2**15}}
    return bus(profile, n, boom={"yaw": yaw}, motors=hip)


def _feed_in_time_order(live, frames, chunk_s):
    """Feed ``frames`` as a live source would: everything received in each ``chunk_s``."""
    t = frames.t
    order = np.argsort(t, kind="stable")
    edges = np.searchsorted(t[order], np.arange(t.min(), t.max() + chunk_s, chunk_s))
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b > a:
            live.feed(frames.take(np.sort(order[a:b])))
            yield


def test_live_keeps_keep_s_and_windows_match_batch(profile):
    # 6 s in 20 ms updates: the row buffer moves its rows to new arrays twice (keep_s = 2 s)
    frames = _ramp_bus(profile, 3000)
    batch = frames_to_telemetry(frames, profile)
    live = LiveTelemetry(profile, t0_unix=float(frames.t.min()), keep_s=2.0)
    kept = []
    for _ in _feed_in_time_order(live, frames, 0.02):
        live.update()
        kept.append(len(live.window()))
    rate = profile.bus.telemetry_rate_hz
    assert max(kept) == kept[-1] == int(2.0 * rate)
    for seconds in (0.013, 0.5, 1.7, 5.0):
        w = live.window(seconds)
        assert len(w) == min(int(seconds * rate), kept[-1])
        i0 = int(np.searchsorted(batch.t, w.t[0] - 1e-9))
        assert np.array_equal(w.t, batch.t[i0 : i0 + len(w)])
        for col in ("x_m", "theta1_rad"):
            assert np.allclose(w[col], batch[col][i0 : i0 + len(w)], equal_nan=True), col


def test_converted_window_reads_without_converting(profile):
    """``converted_window`` (the stride table's frequent check) returns the rows converted so
    far and leaves pending frames alone; ``window`` converts them, and the two then agree."""
    frames = _ramp_bus(profile, 1500)
    live = LiveTelemetry(profile, t0_unix=float(frames.t.min()))
    chunks = _feed_in_time_order(live, frames, 0.1)
    for _ in range(5):
        next(chunks)
    first = live.window(None)
    assert len(first) > 0
    for _ in range(3):
        next(chunks)  # 0.3 s more, fed and not converted
    before = live.converted_window(None)
    assert np.array_equal(before.t, first.t)  # nothing converted by the read
    after = live.window(None)
    assert len(after) >= len(first) + int(0.25 * profile.bus.telemetry_rate_hz)
    again = live.converted_window(None)
    assert np.array_equal(again.t, after.t) and np.array_equal(again["x_m"], after["x_m"])
    assert len(live.converted_window(0.1)) == int(0.1 * profile.bus.telemetry_rate_hz)


def test_provisional_rows_extend_the_window_to_the_newest_frames(profile):
    frames = _ramp_bus(profile, 1500)
    live = LiveTelemetry(profile, t0_unix=float(frames.t.min()))
    dt = 1.0 / profile.bus.telemetry_rate_hz
    seen: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for _ in _feed_in_time_order(live, frames, 0.04):
        final = live.window(1.0)
        tel, n = live.provisional_window(1.0)
        if not len(final):
            continue
        # the final rows, then n provisional rows, on one uniform grid
        assert np.array_equal(tel.t[: len(tel) - n], final.t)
        assert np.allclose(np.diff(tel.t), dt)
        assert n >= 1 and tel["valid"][-n:].all()
        # the hold-back (8 ms) is gone: the newest row is within two grid steps of the newest
        # frame (the four motor frames of a tick arrive up to 0.4 ms after its boom frame)
        newest_row = tel.t[-1] + live.t0
        assert live.t_latest - newest_row <= 2 * dt + 1e-9
        assert live.t_latest - (final.t[-1] + live.t0) >= live.latency_s - dt
        seen.append((tel.t[-n:], tel["x_m"][-n:], tel["theta1_rad"][-n:]))
    # positions in provisional rows equal the final rows that replace them
    final = live.window()
    for t, x, th in seen:
        i = np.searchsorted(final.t, t - 1e-9)
        ok = i < len(final)
        assert np.allclose(final["x_m"][i[ok]], x[ok])
        assert np.allclose(final["theta1_rad"][i[ok]], th[ok])


def test_unwrap_hint_keeps_turns():
    raw = np.array([100, 200])
    assert unwrap_counts(raw, 2**24, hint=3 * 2**24 + 90).tolist() == [
        3 * 2**24 + 100,
        3 * 2**24 + 200,
    ]
