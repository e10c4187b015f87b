"""The O(n) alignment path of frames_to_telemetry against the plain binary-search definitions.

``count_at_or_before`` replaces ``np.searchsorted(tf, tg + eps, side="right")`` and ``_bracket``
works from it without full-length masks: both must give exactly what the definitions in
docs/telemetry.md say, written here the slow, obvious way (search, then one mask per rule).
"""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.model.convert import (
    _bracket,
    _interp,
    count_at_or_before,
    elapsed_from_steps,
    frames_to_telemetry,
)
from jerboa_lab.model.frames import FrameBatch

EPS = 1e-6


def _grid(rng: np.random.Generator, m: int, dt: float, absolute: bool) -> np.ndarray:
    start = int(rng.integers(0, 1000))
    tg = (start + np.arange(m, dtype=np.float64)) * dt
    return 1.765e9 + tg if absolute else tg


def _frames_near(rng: np.random.Generator, tg: np.ndarray, n: int, eps: float) -> np.ndarray:
    """Frame times on, just beside and between the keys ``tg + eps``: the hard cases."""
    keys = rng.choice(tg, n) + eps
    kind = rng.integers(0, 5, n)
    t = np.where(kind == 0, keys, 0.0)
    t = np.where(kind == 1, np.nextafter(keys, np.inf), t)
    t = np.where(kind == 2, np.nextafter(keys, -np.inf), t)
    t = np.where(kind == 3, keys - eps, t)  # exactly on the grid time
    span = tg[-1] - tg[0]
    t = np.where(kind == 4, rng.uniform(tg[0] - 0.1 * span, tg[-1] + 0.1 * span, n), t)
    return np.sort(t)


@pytest.mark.parametrize("absolute", [False, True])
@pytest.mark.parametrize("eps", [0.0, EPS])
def test_count_equals_binary_search_on_hard_cases(absolute, eps):
    rng = np.random.default_rng(7 + int(absolute))
    for trial in range(300):
        m = int(rng.integers(2, 300))
        tg = _grid(rng, m, (0.002, 1 / 3, 1e-3)[trial % 3], absolute)
        tf = _frames_near(rng, tg, int(rng.integers(1, 400)), eps)
        if trial % 4 == 0:
            tf = np.sort(np.repeat(tf, 3))  # duplicated timestamps
        want = np.searchsorted(tf, tg + eps, side="right")
        assert np.array_equal(count_at_or_before(tf, tg, eps), want)


def test_count_on_irregular_grid_infinite_and_tiny_inputs():
    rng = np.random.default_rng(3)
    tg = np.sort(rng.exponential(1.0, 500)).cumsum()  # far from uniform: guesses miss
    tf = np.sort(rng.uniform(-5, tg[-1] + 5, 800))
    assert np.array_equal(count_at_or_before(tf, tg, EPS), np.searchsorted(tf, tg + EPS, "right"))
    tf_inf = np.concatenate(([-np.inf], tf, [np.inf]))
    assert np.array_equal(
        count_at_or_before(tf_inf, tg, EPS), np.searchsorted(tf_inf, tg + EPS, "right")
    )
    tf_nan = np.concatenate((tf, [np.nan]))  # sorted NaN goes last
    assert np.array_equal(
        count_at_or_before(tf_nan, tg, EPS), np.searchsorted(tf_nan, tg + EPS, "right")
    )
    assert count_at_or_before(np.empty(0), tg).tolist() == [0] * len(tg)
    assert count_at_or_before(np.array([0.5]), np.array([0.0])).tolist() == [0]
    assert count_at_or_before(np.array([0.0, 0.0]), np.array([0.0, 0.0])).tolist() == [2, 2]


def _reference_bracket(tf, tg, thr, period, hold):
    """The rules of docs/telemetry.md section 5, one full-length mask each."""
    n = len(tf)
    right = np.searchsorted(tf, tg + EPS, side="right")
    prev = np.clip(right - 1, 0, n - 1)
    nxt = np.clip(right, 0, n - 1)
    span = tf[nxt] - tf[prev]
    at_last = right == n
    at_frame = np.abs(tg - tf[prev]) <= EPS
    inside = ~at_last & (span <= thr)
    tail = at_last & (tg - tf[n - 1] <= thr) if hold else np.zeros(len(tg), bool)
    valid = (right >= 1) & (at_frame | inside | tail)
    bridged = inside & (right >= 1) & (span > 1.5 * period) if period else np.zeros(len(tg), bool)
    return prev, valid, int(bridged.sum()), np.flatnonzero(valid & ~inside & ~tail)


@pytest.mark.parametrize("hold", [False, True])
@pytest.mark.parametrize("period", [None, 0.002])
def test_bracket_equals_the_mask_definitions(hold, period):
    rng = np.random.default_rng(11)
    tg = np.arange(3000) * 0.002
    for _ in range(40):
        first, last = int(rng.integers(-20, 200)), int(rng.integers(2800, 3100))
        tf = np.arange(first, last) * 0.002 + rng.uniform(0, 80e-6, last - first)
        keep = rng.random(len(tf)) > rng.choice([0.0, 0.05, 0.4])  # single drops and gaps
        for _ in range(int(rng.integers(0, 6))):
            a = rng.uniform(-0.1, 6.2)
            keep &= ~((tf > a) & (tf < a + rng.uniform(0.003, 0.3)))
        tf = tf[keep]
        on_grid = rng.random(len(tf)) < 0.2  # some frames exactly at grid times
        tf = np.where(on_grid, np.round(tf / 0.002) * 0.002, tf)
        tf = np.sort(tf)
        if not len(tf):
            continue
        j, valid, bridged, snap = _reference_bracket(tf, tg, 0.005, period, hold)
        br = _bracket(tf, tg, 0.005, period, hold, np.diff(tf))
        assert np.array_equal(br.j, j)
        assert np.array_equal(br.valid, valid)
        assert br.bridged == bridged
        assert np.array_equal(np.sort(br.snap), snap)
        assert np.array_equal(np.sort(br.invalid), np.flatnonzero(~valid))


def test_gap_is_invalid_and_a_frame_before_it_is_taken_as_is():
    """A 100 ms gap after a frame exactly on a grid time: that sample keeps the frame's value,
    every sample strictly inside the gap is NaN, interpolation resumes after it."""
    tf = np.concatenate((np.arange(0, 51) * 0.002, 0.2 + np.arange(0, 51) * 0.002))
    vf = 3.0 * tf + 1.0  # a ramp: interpolation is exact
    tg = np.arange(0, 151) * 0.002
    br = _bracket(tf, tg, 0.005, 0.002)
    out = _interp(tf, vf, tg, br)
    gap = (tg > 0.1 + 1e-9) & (tg < 0.2 - 1e-9)
    assert np.isnan(out[gap]).all() and not br.valid[gap].any()
    assert out[50] == vf[50]  # t = 0.1 s: the frame is there; the gap follows
    assert np.allclose(out[~gap], 3.0 * tg[~gap] + 1.0, rtol=0, atol=1e-12)
    assert br.bridged == 0


def test_isolated_drop_is_bridged_and_counted():
    tf = np.delete(np.arange(0, 100) * 0.002 + 1e-5, 40)  # one 2 ms frame missing
    tg = np.arange(0, 99) * 0.002
    br = _bracket(tf, tg, 0.005, 0.002)
    assert br.valid[1:].all() and not br.valid[0]  # before the first frame: nothing known
    assert br.bridged == 2  # the samples at 80 and 82 ms lie between frames at 78.01 and 82.01 ms


def test_counter_steps_count_frames_whatever_the_wrap():
    """Counter differences are taken modulo 256 however they were formed (negative after a
    wrap, or several turns apart): the frames elapsed are the true ones."""
    rng = np.random.default_rng(4)
    true = rng.integers(0, 200, 5000)
    dc = true + 256 * rng.integers(-3, 4, 5000)  # the same step seen through wraps
    dt = true * 0.002 + rng.uniform(-2e-4, 2e-4, 5000)
    assert np.array_equal(elapsed_from_steps(dt, dc, 0.002), true)


def test_telemetry_is_independent_of_frame_order_chunking(profile):
    """The same frames as one batch and as a pre-split group give the same table."""
    c = profile.codec
    n = 4000
    t = 1_765_000_000.0 + np.arange(n) * 0.002 + np.random.default_rng(2).uniform(0, 8e-5, n)
    raw = {"yaw": np.arange(n) * 3, "elevation": 500 + (np.arange(n) % 50), "counter": np.arange(n)}
    fb = c.batch("Boom", t, c.encode_raw("Boom", n, **raw))
    a = frames_to_telemetry(fb, profile)
    b = frames_to_telemetry(c.split(fb), profile)
    shuffled = fb.take(np.random.default_rng(3).permutation(n))
    d = frames_to_telemetry(FrameBatch.concat([shuffled]), profile)
    for k, v in a.columns.items():
        assert np.array_equal(v, b.columns[k], equal_nan=True), k
        assert np.array_equal(v, d.columns[k], equal_nan=True), k
    assert a.columns["valid_boom"][1:].all()
    yaw_step = profile.codec.messages["Boom"].signals["yaw"].scale * 3
    rate = np.diff(a.columns["yaw_rad"][5:-5]) / 0.002
    assert np.allclose(rate, yaw_step / 0.002, rtol=0.05)


def test_extreme_raw_counts_keep_their_sign_through_the_motor_direction(profile):
    """The most negative count of a signed field, on a mirrored motor (direction -1), becomes
    the most positive physical value: no integer overflow on the way (the raw fields may be
    decoded in their own narrow width)."""
    from jerboa_lab.model.profile import MOTORS, motor_message

    c = profile.codec
    n = 50
    t = 1_765_000_000.0 + np.arange(n) * 0.002
    parts = [c.batch("Boom", t, c.encode_raw("Boom", n, counter=np.arange(n)))]
    for m in MOTORS:
        name = motor_message("MotorStatus", m)
        sig = c.messages[name].signals
        lo = {k: sig[k].raw_min for k in ("velocity", "current")}
        parts.append(c.batch(name, t, c.encode_raw(name, n, counter=np.arange(n), **lo)))
    tel = frames_to_telemetry(FrameBatch.concat(parts), profile)
    assert any(profile.motors[m].direction == -1 for m in MOTORS)
    for m in MOTORS:
        sig = c.messages[motor_message("MotorStatus", m)].signals
        d = profile.motors[m].direction
        for col, s in ((f"vel_{m}_radps", "velocity"), (f"current_{m}_a", "current")):
            want = d * float(sig[s].raw_min) * sig[s].scale
            assert np.all(tel.columns[col] == want), (col, tel.columns[col][:3], want)
