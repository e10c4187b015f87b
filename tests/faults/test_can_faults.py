"""Fault injection at the model level: what a real CAN bus throws at frames_to_telemetry.

Every test builds a bus whose physical values are known in closed form (linear ramps in encoder
counts, so linear interpolation onto the grid is exact), injects one kind of fault, and checks
the numbers: the values that survive, the counts in the metadata, the validity mask.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jerboa_lab.model.convert import LiveTelemetry, frames_to_telemetry
from jerboa_lab.model.frames import FrameBatch, FrameFlags
from jerboa_lab.model.profile import MOTORS, load_profile, motor_message
from jerboa_lab.model.telemetry import COLUMNS

PROFILE = load_profile()
CODEC = PROFILE.codec
KNOWN_IDS = sorted(lay.frame_id for lay in CODEC.messages.values())
DLC = {lay.frame_id: lay.length for lay in CODEC.messages.values()}

COUNT = 2 * math.pi / 16384  # boom encoder count, rad
T0 = 1_700_000_000.0
PERIOD = 0.002
EPS = 1e-6  # frame times are absolute Unix seconds: ~0.2 us of float64 resolution

# Linear ramps in raw counts per 500 Hz frame index k. Yaw starts next to the int24 wrap and hip
# positions next to the int16 wrap, so unwrapping is exercised by every test.
YAW0, YAW_STEP = 8_388_000, 7
ELEV_RAW = 1000
PITCH0, PITCH_STEP = -200, 2
POS0 = {"hip_left": 32_000, "hip_right": -32_000, "tail_a": 1000, "tail_b": -500}
POS_STEP = {"hip_left": 3, "hip_right": -3, "tail_a": 5, "tail_b": -2}
MOTOR_DT = {m: 1e-4 * (j + 1) for j, m in enumerate(MOTORS)}  # motors follow the boom frame
STATE_DT = 6e-4
HEALTH_EVERY = 50  # Health at 10 Hz


def wrap(raw: np.ndarray, bits: int) -> np.ndarray:
    """Two's complement wrap of unbounded counts to a signed field of ``bits``."""
    half = 1 << (bits - 1)
    return (np.asarray(raw, np.int64) + half) % (1 << bits) - half


def bus(n: int, *, yaw_jump: int = 0, jump_at: int | None = None) -> FrameBatch:
    """Boom, 4 motor statuses, ControllerState at 500 Hz and Health at 10 Hz, for frames k < n.

    ``yaw_jump`` counts are added to yaw from frame ``jump_at`` on (the robot moved while the bus
    was silent).
    """
    k = np.arange(n)
    t = T0 + k * PERIOD
    cnt = k % 256
    yaw = YAW0 + YAW_STEP * k + (yaw_jump * (k >= jump_at) if jump_at is not None else 0)
    parts = [
        CODEC.batch(
            "Boom",
            t,
            CODEC.encode_raw(
                "Boom",
                n,
                yaw=wrap(yaw, 24),
                elevation=ELEV_RAW,
                pitch=PITCH0 + PITCH_STEP * k,
                counter=cnt,
            ),
        )
    ]
    for m in MOTORS:
        name = motor_message("MotorStatus", m)
        raw = CODEC.encode_raw(
            name,
            n,
            position=wrap(POS0[m] + POS_STEP[m] * k, 16),
            velocity=150,
            current=PROFILE.motors[m].direction * (200 if m.startswith("hip") else -300),
            temperature=40,
            counter=cnt,
        )
        parts.append(CODEC.batch(name, t + MOTOR_DT[m], raw))
    state = CODEC.encode_raw(
        "ControllerState",
        n,
        mode=1 + (k // 50) % 2,
        body=3,
        stride=(65_530 + k // 100) % 65_536,
        armed=1,
        counter=cnt,
    )
    parts.append(CODEC.batch("ControllerState", t + STATE_DT, state))
    h = k[::HEALTH_EVERY]
    health = CODEC.encode_raw("Health", len(h), battery=2400, faults=0, counter=np.arange(len(h)))
    parts.append(CODEC.batch("Health", t[h] + 8e-4, health))
    return FrameBatch.concat(parts)


def truth_yaw_rad(t_rel: np.ndarray, yaw_jump: int = 0, t_jump: float = np.inf) -> np.ndarray:
    k = t_rel / PERIOD
    return (YAW0 + YAW_STEP * k + yaw_jump * (t_rel >= t_jump - EPS)) * COUNT


def truth_pos_rad(m: str, t_rel: np.ndarray) -> np.ndarray:
    k = (t_rel - MOTOR_DT[m]) / PERIOD
    return PROFILE.motors[m].direction * (POS0[m] + POS_STEP[m] * k) * 1e-4


def check_kinematics(tel, mask: np.ndarray, **jump) -> None:
    """Boom and joint columns equal the closed-form ramps on the samples of ``mask``."""
    t = tel.t[mask]
    elev = ELEV_RAW * COUNT
    yaw = truth_yaw_rad(t, **jump)
    np.testing.assert_allclose(tel["yaw_rad"][mask], yaw, rtol=0, atol=1e-6)
    np.testing.assert_allclose(tel["x_m"][mask], 1.2 * math.cos(elev) * yaw, rtol=0, atol=1e-6)
    np.testing.assert_allclose(tel["z_m"][mask], 0.15 + 1.2 * math.sin(elev), rtol=0, atol=1e-12)
    pitch = (PITCH0 + PITCH_STEP * t / PERIOD) * COUNT
    np.testing.assert_allclose(tel["phi1_rad"][mask], pitch, rtol=0, atol=1e-6)
    for m in MOTORS:
        np.testing.assert_allclose(
            tel[f"pos_{m}_rad"][mask], truth_pos_rad(m, t), rtol=0, atol=1e-7, err_msg=m
        )
    hips = 0.5 * (truth_pos_rad("hip_left", t) + truth_pos_rad("hip_right", t))
    np.testing.assert_allclose(tel["theta1_rad"][mask], hips, rtol=0, atol=1e-7)
    # mirrored motors carry opposite raw currents for the same joint torque: +2 A per hip
    # motor, -3 A per tail motor after calibration
    np.testing.assert_allclose(tel["tau_hip_nm"][mask], 0.095 * 4.0, rtol=1e-12)
    np.testing.assert_allclose(tel["tau_tail_nm"][mask], 0.095 * -6.0, rtol=1e-12)


def assert_same_table(a, b) -> None:
    """Two telemetry tables have identical columns (NaN equal to NaN)."""
    assert len(a) == len(b)
    for c in COLUMNS:
        x, y = a[c.name], b[c.name]
        assert x.dtype == y.dtype, c.name
        if x.dtype.kind == "f":
            assert np.array_equal(x, y, equal_nan=True), c.name
        else:
            assert np.array_equal(x, y), c.name


N_SMALL = 200
CLEAN_FRAMES = bus(N_SMALL)
CLEAN = frames_to_telemetry(CLEAN_FRAMES, PROFILE)


def test_clean_bus_matches_closed_form():
    """The reference every other test compares against is itself right."""
    tel = CLEAN
    assert len(tel) == N_SMALL
    assert tel.meta.t0_unix == T0
    valid = tel["valid"]
    assert not valid[0] and valid[1:].all()  # motors' first frames come 0.1-0.4 ms after t = 0
    check_kinematics(tel, valid)
    assert all(v == 0 for v in tel.meta.dropped_frames.values())
    assert tel.meta.duplicate_frames == {} and tel.meta.gaps == []
    assert tel.meta.unknown_ids == {} and tel.meta.malformed_frames == {}
    assert tel["stride_counter"][valid].min() == 65_530  # unwrapped across 65535 -> 0
    assert tel["stride_counter"][-1] == 65_530 + (N_SMALL - 1) // 100


# ----------------------------------------------------------------------------- garbage frames

_unknown_11 = st.integers(0, 0x7FF).filter(lambda i: i not in DLC)
_garbage = st.one_of(
    st.tuples(st.just("unknown"), _unknown_11, st.integers(0, 8)),
    st.tuples(
        st.just("extended"),
        st.one_of(st.sampled_from(KNOWN_IDS), st.integers(0, (1 << 29) - 1)),
        st.integers(0, 8),
    ),
    st.tuples(st.just("error"), st.integers(0, 0x7FF), st.integers(0, 8)),
    st.tuples(
        st.just("remote"), st.one_of(st.sampled_from(KNOWN_IDS), _unknown_11), st.integers(0, 8)
    ),
    st.sampled_from(KNOWN_IDS).flatmap(
        lambda i: st.tuples(
            st.just("wrong_dlc"), st.just(i), st.integers(0, 8).filter(lambda d: d != DLC[i])
        )
    ),
)
_FLAG = {
    "unknown": 0,
    "extended": FrameFlags.EXTENDED,
    "error": FrameFlags.ERROR,
    "remote": FrameFlags.REMOTE,
    "wrong_dlc": 0,
}


@settings(max_examples=40, deadline=None)
@given(
    garbage=st.lists(
        st.tuples(_garbage, st.binary(min_size=8, max_size=8), st.floats(-0.05, 0.45)),
        min_size=1,
        max_size=60,
    )
)
def test_garbage_frames_mixed_into_a_valid_bus(garbage):
    """Unknown IDs, extended IDs, error, remote and wrong-DLC frames interleaved in time with a
    valid bus: each is counted exactly where it belongs and none changes a single value."""
    kinds = [g[0] for g in garbage]
    t = T0 + np.array([g[2] for g in garbage])
    ids = np.array([k[1] for k in kinds], np.uint32)
    dlc = np.array([k[2] for k in kinds], np.uint8)
    data = np.frombuffer(b"".join(g[1] for g in garbage), np.uint8).reshape(-1, 8)
    flags = np.array([_FLAG[k[0]] for k in kinds], np.uint8)
    junk = FrameBatch.from_arrays(t, ids, data, dlc, flags)
    tel = frames_to_telemetry(FrameBatch.concat([CLEAN_FRAMES, junk]).sorted_by_time(), PROFILE)

    assert_same_table(tel, CLEAN)
    assert tel.meta.frame_counts == CLEAN.meta.frame_counts
    assert tel.meta.dropped_frames == CLEAN.meta.dropped_frames
    assert tel.meta.t0_unix == T0  # garbage before the bus starts does not move the grid
    expect_unknown = Counter(int(k[1]) for k in kinds if k[0] in ("unknown", "extended"))
    assert tel.meta.unknown_ids == dict(expect_unknown)
    assert tel.meta.malformed_frames == dict(
        Counter(int(k[1]) for k in kinds if k[0] == "wrong_dlc")
    )
    assert tel.meta.error_frames == sum(k[0] == "error" for k in kinds)
    assert tel.meta.extra.get("remote_frames", 0) == sum(k[0] == "remote" for k in kinds)


def test_wrong_dlc_frames_are_counted_per_id_and_excluded():
    frames = bus(N_SMALL)
    boom = np.flatnonzero(frames.arb_id == 0x100)
    hip = np.flatnonzero(frames.arb_id == PROFILE.frame_id("MotorStatusHipLeft"))
    bad_boom, bad_hip = boom[[20, 60, 61, 100]], hip[[30, 150]]
    frames.dlc[bad_boom] = 5
    frames.dlc[bad_hip] = 0
    frames.data[np.r_[bad_boom, bad_hip]] = 0xFF  # their payloads would decode to nonsense
    tel = frames_to_telemetry(frames, PROFILE)
    assert tel.meta.malformed_frames == {0x100: 4, 0x110: 2}
    assert tel.meta.frame_counts["Boom"] == N_SMALL - 4
    assert tel.meta.frame_counts["MotorStatusHipLeft"] == N_SMALL - 2
    # an excluded frame is missing from the decoded stream: its counter step shows it
    assert tel.meta.dropped_frames["Boom"] == 4
    assert tel.meta.dropped_frames["MotorStatusHipLeft"] == 2
    # isolated exclusions (and the 2-frame hole) are bridged: every value still on the ramp
    assert (tel["valid"] == CLEAN["valid"]).all()
    check_kinematics(tel, tel["valid"])


def test_error_remote_and_extended_frames_are_never_decoded():
    """A remote request and an extended frame carrying a known 11-bit ID's number are not that
    message: the values stay those of the real frames."""
    n = 30
    t = T0 + 0.0011 + np.arange(n) * PERIOD
    fake = CODEC.encode_raw("Boom", n, yaw=1234, elevation=-5000, pitch=999, counter=7)
    ext = FrameBatch.from_arrays(t, 0x100, fake, 8, FrameFlags.EXTENDED)
    rtr = FrameBatch.from_arrays(t + 1e-5, 0x110, np.zeros((n, 8)), 8, FrameFlags.REMOTE)
    err = FrameBatch.from_arrays(t[:7] + 2e-5, 0, np.zeros((7, 8)), 8, FrameFlags.ERROR)
    frames = FrameBatch.concat([CLEAN_FRAMES, ext, rtr, err])
    tel = frames_to_telemetry(frames, PROFILE)
    assert_same_table(tel, CLEAN)
    assert tel.meta.unknown_ids == {0x100: n}  # the 29-bit ID 0x100 is unknown to the DBC
    assert tel.meta.extra["remote_frames"] == n
    assert tel.meta.error_frames == 7
    assert tel.meta.frame_counts["Boom"] == N_SMALL


# ----------------------------------------------------------------------------- counters


@settings(max_examples=40, deadline=None)
@given(
    runs=st.lists(
        st.tuples(
            st.integers(1, 1400), st.sampled_from([1, 1, 2, 5, 255, 256, 257, 300, 512, 600])
        ),
        max_size=4,
    ),
    dups=st.lists(st.integers(0, 1499), max_size=8, unique=True),
    seed=st.integers(0, 2**32 - 1),
)
def test_counter_jumps_count_exactly_the_missing_frames(runs, dups, seed):
    """Runs of missing frames of any length (the uint8 counter aliases past 256) are counted
    exactly under +-0.4 ms timestamp jitter; duplicates are counted and change nothing."""
    n = 1500
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    t = T0 + k * PERIOD + rng.uniform(-4e-4, 4e-4, n)
    data = CODEC.encode_raw("Boom", n, yaw=wrap(YAW0 + YAW_STEP * k, 24), counter=k % 256)
    keep = np.ones(n, bool)
    for a, length in runs:
        keep[a : min(a + length, n - 1)] = False  # first and last frames stay: drops are interior
    dups = [d for d in dups if keep[d]]
    idx = np.sort(np.r_[np.flatnonzero(keep), dups]).astype(np.int64)
    tt = t[idx].copy()
    is_dup = np.r_[False, np.diff(idx) == 0]
    tt[is_dup] += rng.uniform(0, 2e-4, int(is_dup.sum()))  # a duplicate arrives just after
    tel = frames_to_telemetry(CODEC.batch("Boom", tt, data[idx]), PROFILE)

    assert tel.meta.dropped_frames["Boom"] == int((~keep).sum())
    assert tel.meta.duplicate_frames.get("Boom", 0) == len(dups)
    assert "counter_stuck" not in tel.meta.extra
    assert tel.meta.frame_counts["Boom"] == int(keep.sum()) + len(dups)


def test_counter_stuck_is_neither_drop_nor_duplicate():
    """A sender whose counter never advances (all-zero counter field) at the nominal rate."""
    n = 100
    t = T0 + np.arange(n) * PERIOD
    tel = frames_to_telemetry(CODEC.batch("Boom", t, CODEC.encode_raw("Boom", n, yaw=5)), PROFILE)
    assert tel.meta.dropped_frames["Boom"] == 0
    assert tel.meta.duplicate_frames == {}
    assert tel.meta.extra["counter_stuck"] == {"Boom": n - 1}
    assert np.allclose(tel["yaw_rad"], 5 * COUNT)


# ----------------------------------------------------------------------------- time


def test_time_going_backwards_is_sorted_and_counted():
    """Frames stored out of order (right timestamps, wrong order): sorted back, every value
    right, no false drops, and the number of backward steps reported."""
    frames = bus(N_SMALL)
    order = np.arange(len(frames))
    swaps = 0
    for fid in (0x100, 0x111, 0x130):
        idx = np.flatnonzero(frames.arb_id == fid)
        for i in range(3, N_SMALL - 2, 23):  # disjoint adjacent swaps: one backward step each
            order[idx[i]], order[idx[i + 1]] = order[idx[i + 1]], order[idx[i]]
            swaps += 1
    tel = frames_to_telemetry(frames.take(order), PROFILE)
    assert tel.meta.extra["timestamps_out_of_order"] == swaps
    assert_same_table(tel, CLEAN)
    assert tel.meta.dropped_frames == CLEAN.meta.dropped_frames
    assert tel.meta.duplicate_frames == {}


def test_fully_shuffled_bus_gives_the_same_table():
    frames = bus(N_SMALL)
    perm = np.random.default_rng(5).permutation(len(frames))
    shuffled = frames.take(perm)
    backwards = 0
    for fid in np.unique(frames.arb_id):
        tf = shuffled.t[shuffled.arb_id == fid]
        backwards += int(np.count_nonzero(np.diff(tf) < 0))
    tel = frames_to_telemetry(shuffled, PROFILE)
    assert_same_table(tel, CLEAN)
    assert tel.meta.extra["timestamps_out_of_order"] == backwards
    assert tel.meta.dropped_frames == CLEAN.meta.dropped_frames


def test_one_timestamp_glitching_backwards_is_not_a_drop():
    """Frames received in order whose host timestamp jumped 5.2 ms back for one frame: sorting by
    time would see a counter sequence k-3, k, k-2, k-1, k+1 (3 false drops); the receive order
    says none were lost."""
    frames = bus(N_SMALL)
    boom = np.flatnonzero(frames.arb_id == 0x100)
    g = boom[100]
    frames.t[g] -= 2.6 * PERIOD
    tel = frames_to_telemetry(frames, PROFILE)
    assert tel.meta.extra["timestamps_out_of_order"] == 1
    assert tel.meta.dropped_frames["Boom"] == 0
    assert tel.meta.duplicate_frames == {}
    far = np.abs(tel.t - 100 * PERIOD) > 4 * PERIOD
    check_kinematics(tel, tel["valid"] & far)


def test_duplicate_timestamps_of_distinct_frames():
    """Two consecutive frames stamped with the same time (USB adapters deliver in bursts): not a
    duplicate, not a drop; only the two samples at those times move, and stay between the
    neighbouring frame values."""
    frames = bus(N_SMALL)
    boom = np.flatnonzero(frames.arb_id == 0x100)
    frames.t[boom[81]] = frames.t[boom[80]]
    tel = frames_to_telemetry(frames, PROFILE)
    assert tel.meta.dropped_frames["Boom"] == 0
    assert tel.meta.duplicate_frames == {}
    assert tel["valid_boom"].all()
    touched = np.zeros(len(tel), bool)
    touched[[80, 81]] = True
    check_kinematics(tel, tel["valid"] & ~touched)
    y = tel["yaw_rad"][touched] / COUNT
    assert (y >= YAW0 + YAW_STEP * 80 - 1e-3).all() and (y <= YAW0 + YAW_STEP * 82 + 1e-3).all()


def test_exact_duplicate_frames_are_counted_and_harmless():
    frames = bus(N_SMALL)
    boom = np.flatnonzero(frames.arb_id == 0x100)
    hip = np.flatnonzero(frames.arb_id == 0x113)
    extra = np.r_[boom[[10, 11, 150]], hip[[70]]]
    tel = frames_to_telemetry(frames.take(np.r_[np.arange(len(frames)), extra]), PROFILE)
    assert tel.meta.duplicate_frames == {"Boom": 3, "MotorStatusTailB": 1}
    assert tel.meta.dropped_frames["Boom"] == 0
    assert tel.meta.frame_counts["Boom"] == N_SMALL + 3
    check_kinematics(tel, tel["valid"])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_timestamps_are_dropped_and_counted(bad):
    frames = bus(N_SMALL)
    boom = np.flatnonzero(frames.arb_id == 0x100)
    frames.t[boom[[40, 90]]] = bad
    tel = frames_to_telemetry(frames, PROFILE)
    assert len(tel) == N_SMALL
    assert tel.meta.extra["nonfinite_timestamps"] == {"Boom": 2}
    assert tel.meta.frame_counts["Boom"] == N_SMALL - 2
    assert tel.meta.dropped_frames["Boom"] == 2  # not in the table: a counter gap, like a drop
    check_kinematics(tel, tel["valid"])


# ----------------------------------------------------------------------------- silence

SILENCE_FROM = 500  # frame index: t = 1.0 s


@pytest.mark.parametrize("silent_periods", [1000, 1024, 257])
def test_bus_goes_silent_and_comes_back(silent_periods):
    """Every ID silent for 2 s (1000 periods), 2.048 s (an exact multiple of the counter's 256)
    or 0.514 s, while the robot kept moving. Samples in the silence are invalid and NaN, each group
    lists one gap with the right bounds, velocities are not differentiated across it, and drops
    equal the frames really missing."""
    n = 2000 + silent_periods
    back = SILENCE_FROM + silent_periods
    jump = 40_000  # yaw counts the boom turned while nothing was heard
    full = bus(n, yaw_jump=jump, jump_at=back)
    k_of = np.rint((full.t - T0) / PERIOD - 0.45).astype(np.int64)  # frame index of each frame
    silent = (k_of >= SILENCE_FROM) & (k_of < back)
    frames = full.take(~silent)
    tel = frames_to_telemetry(frames, PROFILE)
    t = tel.t
    t_back = back * PERIOD

    # drops: exactly the frames removed, per message
    for name in ("Boom", *(motor_message("MotorStatus", m) for m in MOTORS), "ControllerState"):
        assert tel.meta.dropped_frames[name] == silent_periods, name
    fid = PROFILE.frame_id("Health")
    assert tel.meta.dropped_frames["Health"] == int(np.count_nonzero(silent & (full.arb_id == fid)))

    # gaps: one per group, from the last frame before to the first frame after
    groups = {
        "boom": 0x100,
        **{m: PROFILE.frame_id(motor_message("MotorStatus", m)) for m in MOTORS},
    }
    groups |= {"state": 0x130, "health": fid}
    assert sorted(g[0] for g in tel.meta.gaps) == sorted(groups)
    for g, a, b in tel.meta.gaps:
        tf = frames.t[frames.arb_id == groups[g]] - T0
        last = tf[tf < 1.0 - 1e-4].max()
        first = tf[tf > 1.0].min()
        assert a == pytest.approx(last, abs=EPS) and b == pytest.approx(first, abs=EPS), g
        inside = (t > a + EPS) & (t < b - EPS)
        assert not tel[f"valid_{g}"][inside].any(), g
        heard = (t > 0.001) & (t <= tf[-1] + EPS)  # after the group's last frame: unknown
        assert tel[f"valid_{g}"][heard & ~inside].all(), g

    # the kinematic state: invalid exactly inside the union of the five gaps, and each column
    # NaN inside the gaps of the groups it is computed from
    hole = {g: (t > a + EPS) & (t < b - EPS) for g, a, b in tel.meta.gaps}
    kin = np.logical_or.reduce([hole[g] for g in ("boom", *MOTORS)])
    assert np.array_equal(tel["valid"][1:], ~kin[1:])
    for col, gs in (
        ("x_m", ("boom",)),
        ("xdot_mps", ("boom",)),
        ("phi1_rad", ("boom",)),
        ("theta1_rad", ("hip_left", "hip_right")),
        ("tau_hip_nm", ("hip_left", "hip_right")),
        ("phi2_rad", ("tail_a", "tail_b")),
    ):
        assert np.isnan(tel[col][np.logical_or.reduce([hole[g] for g in gs])]).all(), col
    assert (tel["mode"][(t > 1.0) & (t < t_back)] == -1).all()
    assert (tel["stride_counter"][(t > 1.0) & (t < t_back)] == -1).all()
    assert np.isnan(tel["battery_v"][(t > 1.0 + 0.25) & (t < t_back - 0.25)]).all()

    # values on both sides are right, including the 40,000-count jump in yaw
    check_kinematics(tel, tel["valid"], yaw_jump=jump, t_jump=t_back)
    # velocities: never differentiated across the silence (the jump would be a ~3e4 m/s spike)
    vb = tel["valid_boom"]
    xdot = 1.2 * math.cos(ELEV_RAW * COUNT) * YAW_STEP * COUNT / PERIOD
    # (1e-3: one-sided fits at the run edges amplify the 0.2 us float64 noise of Unix timestamps)
    np.testing.assert_allclose(tel["xdot_mps"][vb], xdot, rtol=1e-3)
    np.testing.assert_allclose(tel["phi1dot_radps"][vb], PITCH_STEP * COUNT / PERIOD, rtol=1e-3)
    np.testing.assert_allclose(tel["zdot_mps"][vb], 0.0, atol=1e-9)
    assert np.isnan(tel["xdot_mps"][~vb]).all()


def test_live_telemetry_goes_stale_in_a_silence_and_recovers():
    """Fed 0.1 s at a time, the live table stops growing while the bus is silent and, once
    frames return, fills the silence with invalid rows: the same table as the batch conversion."""
    n, silent_periods = 2500, 1000
    full = bus(n).sorted_by_time()
    k_of = np.rint((full.t - T0) / PERIOD - 0.45).astype(np.int64)
    frames = full.take(~((k_of >= SILENCE_FROM) & (k_of < SILENCE_FROM + silent_periods)))
    live = LiveTelemetry(PROFILE, t0_unix=T0)
    newest = []
    edges = np.searchsorted(frames.t, T0 + np.arange(0.0, 5.2, 0.1))
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        live.feed(frames.take(slice(a, b)))
        live.update()
        w = live.window(0.5)
        newest.append(float(w.t[-1]))
    newest = np.array(newest)
    during = newest[10:30]  # chunks fed while the bus was silent (t = 1.0 .. 3.0 s)
    assert np.all(during == during[0]) and during[0] < 1.0
    assert newest[30] > 3.0 and np.all(np.diff(newest[30:-1]) > 0)
    w = live.window()
    batch = frames_to_telemetry(frames, PROFILE)
    m = len(w)
    assert m >= len(batch) - 15
    sub = batch.slice(0, m)
    # velocities: the newest rows of each update use a one-sided Savitzky-Golay fit (the live
    # table cannot see the future), so they agree to timestamp noise, not bit for bit
    vel = {"xdot_mps", "zdot_mps", "phi1dot_radps"}
    # 10 Hz Health: live cannot know a silence has begun until the threshold (0.25 s) passes,
    # while the batch sees the whole gap; checked in the next test and the assertion below
    slow = {"battery_v", "faults", "valid_health"}
    for c in COLUMNS:
        if c.name in slow:
            continue
        a, b = w[c.name], sub[c.name]
        if c.name in vel:
            assert np.array_equal(np.isnan(a), np.isnan(b)), c.name
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-9, err_msg=c.name)
        elif a.dtype.kind == "f":
            assert np.array_equal(a, b, equal_nan=True), c.name
        else:
            assert np.array_equal(a, b), c.name
    assert not w["valid"][(w.t > 1.0) & (w.t < 3.0)].any()
    last_health = frames.t[(frames.arb_id == PROFILE.frame_id("Health")) & (frames.t < T0 + 1.0)]
    stale = w.t > last_health.max() - T0 + 0.25 + EPS  # overdue: a gap, in live as in batch
    silent = (w.t < 3.0) & stale
    assert np.array_equal(w["valid_health"][silent], sub["valid_health"][silent])
    assert not w["valid_health"][silent].any() and np.isnan(w["battery_v"][silent]).all()
    assert np.array_equal(w["battery_v"][w.t > 3.1], sub["battery_v"][w.t > 3.1], equal_nan=True)


def test_live_holds_slow_messages_and_counts_unknown_ids_once():
    """Live updates re-read 50 ms of old frames; the held values of slower messages (Health at
    10 Hz, a GainReport round-robin of 2 Hz) must still carry over, and unknown IDs in the
    re-read frames must not be counted again."""
    n = 2000
    gk = np.arange(0, n, 250)  # a report every 0.5 s, params 0,1,2,0,1,2...
    rep = CODEC.batch(
        "GainReport",
        T0 + gk * PERIOD + 3e-4,
        CODEC.encode("GainReport", len(gk), param=np.arange(len(gk)) % 3, value=1.0 + gk),
    )
    unk = FrameBatch.from_arrays(T0 + np.arange(0, n, 7) * PERIOD + 2e-4, 0x7AA, np.zeros((286, 8)))
    frames = FrameBatch.concat([bus(n), rep, unk]).sorted_by_time()
    live = LiveTelemetry(PROFILE, t0_unix=T0)
    for chunk in np.array_split(np.arange(len(frames)), 60):
        live.feed(frames.take(chunk))
        live.update()
    w = live.window()
    batch = frames_to_telemetry(frames, PROFILE).slice(0, len(w))
    assert len(w) > n - 15
    for col in ("battery_v", "faults", "valid_health", "gain_k_t", "gain_k_p", "gain_xdot_star"):
        assert np.array_equal(w[col], batch[col], equal_nan=True), col
    assert np.isfinite(w["gain_k_p"][w.t > 0.5 + 0.001]).all()
    assert w.meta.unknown_ids == {0x7AA: 286}


def test_live_unwraps_a_fast_motor_like_the_batch():
    """A hip motor at 150 rad/s wraps its int16 position every 44 ms, less than the stretch of
    old frames each live update re-reads: the turn must still come out as in the batch."""
    n = 1500
    k = np.arange(n)
    t = T0 + k * PERIOD
    name = motor_message("MotorStatus", "hip_left")
    step = 3000  # counts per 2 ms frame = 150 rad/s
    raw = CODEC.encode_raw(name, n, position=wrap(step * k, 16), velocity=15_000, counter=k % 256)
    frames = CODEC.batch(name, t, raw)
    live = LiveTelemetry(PROFILE, t0_unix=T0)
    for chunk in np.array_split(k, 50):
        live.feed(frames.take(chunk))
        live.update()
    w = live.window()
    assert len(w) > n - 15
    ok = w["valid_hip_left"]
    assert ok[: len(w) - 1].all()
    # a wrong turn is 6.55 rad; 1e-4 rad is the float64 noise of Unix timestamps at 150 rad/s
    np.testing.assert_allclose(w["pos_hip_left_rad"][ok], step * 1e-4 * w.t[ok] / PERIOD, atol=1e-4)
    batch = frames_to_telemetry(frames, PROFILE)
    assert np.array_equal(
        w["pos_hip_left_rad"], batch["pos_hip_left_rad"][: len(w)], equal_nan=True
    )


# ----------------------------------------------------------------------------- payload extremes


def test_nonfinite_gain_values_are_never_in_force():
    c = CODEC
    rep = c.batch(
        "GainReport",
        T0 + np.array([0.005, 0.011, 0.015, 0.021, 0.009]),
        c.encode("GainReport", 5, param=[0, 0, 0, 0, 1], value=[7.5, np.nan, np.inf, 9.0, -np.inf]),
    )
    ack = c.batch(
        "GainAck", [T0 + 0.025], c.encode("GainAck", 1, param=0, seq=3, status=0, value=np.nan)
    )
    tel = frames_to_telemetry(FrameBatch.concat([CLEAN_FRAMES, rep, ack]), PROFILE)
    g = tel["gain_k_t"]
    i = np.rint(tel.t / PERIOD).astype(int)
    assert np.isnan(g[i < 3]).all()
    assert (g[(i >= 3) & (i < 11)] == 7.5).all()  # NaN at 11 ms and inf at 15 ms ignored
    assert (g[i >= 11] == 9.0).all()  # the NaN ack at 25 ms changes nothing
    assert np.isnan(tel["gain_k_p"]).all()  # only a -inf report: still unknown
    assert tel.meta.extra["nonfinite_gain_values"] == {"GainReport": 3, "GainAck": 1}


@pytest.mark.parametrize("fill", [0x00, 0xFF])
def test_all_zero_and_all_ff_payloads(fill):
    """Every frame of the bus with all bytes 0x00 or 0xFF: each signal decodes to its raw 0 or
    all-ones value, counters are stuck (not duplicates), enums out of range become unknown."""
    frames = bus(50)
    frames.data[:] = fill
    tel = frames_to_telemetry(frames, PROFILE)
    v = tel["valid"]
    assert v[1:].all()
    r = -1 if fill else 0  # signed fields read -1 when all ones
    e = r * COUNT
    assert np.allclose(tel["yaw_rad"][v], e) and np.allclose(tel["elevation_rad"][v], e)
    assert np.allclose(tel["x_m"][v], 1.2 * math.cos(e) * e)
    assert np.allclose(tel["z_m"][v], 0.15 + 1.2 * math.sin(e))
    for m in MOTORS:
        d = PROFILE.motors[m].direction
        assert np.allclose(tel[f"pos_{m}_rad"][v], d * r * 1e-4)
        assert np.allclose(tel[f"vel_{m}_radps"][v], d * r * 0.01)
        assert np.allclose(tel[f"current_{m}_a"][v], d * r * 0.01)
        assert np.allclose(tel[f"temp_{m}_c"][v], 255 if fill else 0)
    # mirrored pairs reading the same raw count cancel: theta1 = mean(+-1e-4) = 0
    assert np.allclose(tel["theta1_rad"][v], 0.0) and np.allclose(tel["tau_hip_nm"][v], 0.0)
    st_ok = tel["valid_state"]
    assert st_ok[1:].all()
    for col in ("mode", "body", "armed"):
        assert (tel[col][st_ok] == (-1 if fill else 0)).all(), col
    assert (tel["stride_counter"][st_ok] == (65_535 if fill else 0)).all()
    assert np.allclose(tel["battery_v"][tel["valid_health"]], 655.35 if fill else 0.0)
    assert (tel["faults"][tel["valid_health"]] == (65_535 if fill else 0)).all()
    assert tel.meta.dropped_frames["Boom"] == 0 and tel.meta.duplicate_frames == {}
    assert tel.meta.extra["counter_stuck"]["Boom"] == 49
    if fill:
        assert tel.meta.extra["out_of_range"] == {
            "ControllerState.mode": 50,
            "ControllerState.body": 50,
            "ControllerState.armed": 50,
        }
    else:
        assert "out_of_range" not in tel.meta.extra


def test_out_of_range_mode_is_unknown_not_a_wrapped_int8():
    n = 10
    t = T0 + np.arange(n) * PERIOD
    mode = [0, 1, 2, 3, 4, 5, 200, 255, 128, 1]
    st_ = CODEC.batch(
        "ControllerState", t, CODEC.encode_raw("ControllerState", n, mode=mode, counter=range(n))
    )
    tel = frames_to_telemetry(st_, PROFILE)
    assert tel["mode"].tolist() == [0, 1, 2, 3, 4, -1, -1, -1, -1, 1]
    assert tel.meta.extra["out_of_range"] == {"ControllerState.mode": 4}


# ----------------------------------------------------------------------------- tiny inputs


def test_empty_batch():
    tel = frames_to_telemetry(FrameBatch.empty(), PROFILE)
    assert len(tel) == 0
    tel.validate()
    assert tel.meta.frame_counts == {} and tel.meta.gaps == []


def test_batch_of_only_garbage_is_empty_but_counted():
    ids = [0x7F0, 0x7F0, 0x7F1, 0x100, 0]
    flags = [0, 0, 0, 0, FrameFlags.ERROR]
    t = T0 + np.arange(5) * 1e-3
    junk = FrameBatch.from_arrays(t, ids, np.zeros((5, 8)), [8, 8, 8, 3, 0], flags)
    tel = frames_to_telemetry(junk, PROFILE)
    assert len(tel) == 0
    tel.validate()
    assert tel.meta.unknown_ids == {0x7F0: 2, 0x7F1: 1}
    assert tel.meta.malformed_frames == {0x100: 1}
    assert tel.meta.error_frames == 1


@pytest.mark.parametrize("name", sorted(CODEC.messages))
def test_a_single_frame_of_each_message(name):
    lay = CODEC.messages[name]
    data = CODEC.encode_raw(name, 1, **{s: 1 for s in lay.signals})
    tel = frames_to_telemetry(CODEC.batch(name, [T0 + 0.5], data), PROFILE)
    assert len(tel) == 1 and tel.t[0] == 0.0 and tel.meta.t0_unix == T0 + 0.5
    tel.validate()
    assert tel.meta.frame_counts == {name: 1}
    assert not tel["valid"][0]  # one message cannot give the whole kinematic state
    assert all(v == 0 for v in tel.meta.dropped_frames.values())
    assert tel.meta.gaps == []
    if name == "Boom":
        assert tel["valid_boom"][0] and tel["yaw_rad"][0] == pytest.approx(COUNT)
        assert np.isnan(tel["xdot_mps"][0])  # one sample has no derivative
    if name == "MotorStatusHipRight":
        assert tel["valid_hip_right"][0] and tel["pos_hip_right_rad"][0] == pytest.approx(-1e-4)
        assert np.isnan(tel["theta1_rad"][0])  # the other hip is unknown
    if name == "GainReport":
        assert tel["gain_k_p"][0] == 1.0 and np.isnan(tel["gain_k_t"][0])
    if name == "ControllerState":
        assert tel["mode"][0] == 1 and tel["stride_counter"][0] == 1


@pytest.mark.parametrize(
    "names,group",
    [
        (("Boom",), "boom"),
        (("MotorStatusTailA",), "tail_a"),
        (("ControllerState",), "state"),
        (("Health",), "health"),
    ],
)
def test_frames_of_only_one_group(names, group):
    frames = bus(N_SMALL)
    ids = [PROFILE.frame_id(nm) for nm in names]
    tel = frames_to_telemetry(frames.take(np.isin(frames.arb_id, ids)), PROFILE)
    tel.validate()
    assert set(tel.meta.frame_counts) == set(names)
    assert tel[f"valid_{group}"].all()
    assert not tel["valid"].any()
    for other in ("boom", *MOTORS, "state", "health"):
        if other != group:
            assert not tel[f"valid_{other}"].any(), other
    if group == "boom":
        assert np.isnan(tel["theta1_rad"]).all()
        np.testing.assert_allclose(tel["yaw_rad"], truth_yaw_rad(tel.t), atol=1e-6)
    if group == "tail_a":
        t_rel = tel.t + MOTOR_DT["tail_a"]  # the grid starts at the first tail_a frame
        np.testing.assert_allclose(tel["pos_tail_a_rad"], truth_pos_rad("tail_a", t_rel), atol=1e-7)
        assert np.isnan(tel["x_m"]).all() and np.isnan(tel["phi2_rad"]).all()
    if group == "health":
        assert np.allclose(tel["battery_v"], 24.0)
        assert len(tel) == int(round((N_SMALL - HEALTH_EVERY) * PERIOD * 500)) + 1
