"""Bus accounting on hand-made frames: bit timing, counter drops across wraps, jitter, load."""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.ingest.accounting import FrameAccounting, account, elapsed_frames, frame_bits
from jerboa_lab.model.frames import FrameBatch, FrameFlags

PERIOD = 0.002  # Boom's DBC cycle time


def boom_frames(profile, n: int, t0: float = 1.7e9, keep=None, noise_s: float = 0.0, seed: int = 0):
    """n Boom frames at 500 Hz with a rolling uint8 counter; ``keep`` masks which survive."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    t = t0 + k * PERIOD + (rng.normal(0, noise_s, n) if noise_s else 0.0)
    data = profile.codec.encode("Boom", n, counter=k % 256, yaw=0.1, elevation=0.05)
    fb = profile.codec.batch("Boom", t, data)
    return fb if keep is None else fb.take(keep)


def test_bit_counts_match_the_can_frame_layout():
    # 11-bit data frame: 1 SOF + 11 ID + RTR + IDE + r0 + 4 DLC + 8n + 15 CRC + 3 (delims, ACK) + 7 EOF + 3 IFS
    fb = FrameBatch.from_arrays(
        np.zeros(4),
        [0x100, 0x100, 0x1ABCDEF, 0x100],
        np.zeros((4, 8)),
        dlc=[8, 0, 8, 8],
        flags=[0, 0, FrameFlags.EXTENDED, FrameFlags.REMOTE],
    )
    base, worst = frame_bits(fb)
    assert base.tolist() == [1 + 11 + 3 + 4 + 64 + 15 + 3 + 7 + 3, 47, 67 + 64, 47]
    # worst-case stuffing: one stuff bit after every 4 bits of SOF..CRC (34 + 8n or 54 + 8n bits)
    assert worst.tolist() == [111 + (34 + 64 - 1) // 4, 47 + 33 // 4, 131 + (54 + 64 - 1) // 4, 55]


def test_bus_load_of_a_uniform_stream(profile):
    n = 5000
    fb = boom_frames(profile, n)  # 8-byte frames at 500 Hz on 1 Mbit/s
    st = account(fb, profile)
    span = (n - 1) * PERIOD
    assert st.bus_load_pct == pytest.approx(100 * n * 111 / (span * 1e6), rel=1e-6)
    assert st.bus_load_max_pct == pytest.approx(100 * n * 135 / (span * 1e6), rel=1e-6)
    s = st.per_id[0x100]
    assert s.name == "Boom" and s.frames == n
    assert s.rate_hz == pytest.approx(500.0, rel=1e-6)
    assert s.dropped == 0 and s.duplicates == 0 and s.gaps == 0
    assert s.jitter_s == pytest.approx(0.0, abs=1e-6)  # float64 at 1.7e9 s: ~0.2 us steps


def test_counter_wraps_are_not_drops(profile):
    st = account(boom_frames(profile, 3000), profile)  # counter wraps 11 times
    assert st.per_id[0x100].dropped == 0


@pytest.mark.parametrize(
    "removed",
    [
        [100],  # one frame
        list(range(500, 510)),  # a run of 10
        list(range(1000, 1255)),  # 255 missing: counter step 0 mod 256 -> not a duplicate
        list(range(1000, 1256)),  # 256 missing: counter step 1, as if nothing was lost
        list(range(1000, 1300)),  # 300 missing (0.6 s): a naive counter diff sees 44 - 1
        list(range(1000, 1300)) + [1500, 2000] + list(range(2500, 3100)),
    ],
)
def test_drops_counted_from_counters_and_timestamps(profile, removed):
    n = 4000
    keep = np.ones(n, bool)
    keep[removed] = False
    st = account(boom_frames(profile, n, keep=keep, noise_s=30e-6), profile)
    s = st.per_id[0x100]
    assert s.frames == n - len(removed)
    assert s.dropped == len(removed)
    assert s.duplicates == 0 and s.out_of_order == 0


def test_duplicates_and_reordering(profile):
    fb = boom_frames(profile, 1000)
    idx = np.r_[np.arange(0, 400), 399, np.arange(400, 1000)]  # frame 399 received twice
    st = account(fb.take(idx), profile)
    assert st.per_id[0x100].duplicates == 1 and st.per_id[0x100].dropped == 0


def test_elapsed_frames_resolves_aliasing():
    # counter step 4 after 0.52 s at 2 ms: 260 frames, not 4
    assert elapsed_frames(np.array([0.52]), np.array([4]), PERIOD).tolist() == [260]
    assert elapsed_frames(np.array([0.002]), np.array([1]), PERIOD).tolist() == [1]
    assert elapsed_frames(np.array([0.0]), np.array([0]), PERIOD).tolist() == [0]


def test_jitter_of_gaussian_timestamp_noise(profile):
    sigma = 100e-6
    st = account(boom_frames(profile, 20000, noise_s=sigma, seed=3), profile)
    # intervals of i.i.d. timestamp noise have standard deviation sigma * sqrt(2)
    assert st.per_id[0x100].jitter_s == pytest.approx(sigma * np.sqrt(2), rel=0.05)


def test_incremental_batches_equal_one_call(profile):
    n = 6000
    keep = np.ones(n, bool)
    keep[[10, 11, 12, 3000]] = False
    keep[4000:4400] = False
    fb = boom_frames(profile, n, keep=keep, noise_s=20e-6, seed=1)
    whole = account(fb, profile)
    acc = FrameAccounting(profile)
    cuts = np.sort(np.random.default_rng(2).choice(len(fb), 40, replace=False))
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(fb)], strict=True):
        acc.update(fb.take(slice(a, b)))
    part = acc.snapshot()
    w, p = whole.per_id[0x100], part.per_id[0x100]
    assert (
        (p.frames, p.dropped, p.gaps) == (w.frames, w.dropped, w.gaps) == (len(fb), 404, 1)
    )  # 3 + 1 + 400 lost; one gap > 10 ms
    assert p.jitter_s == pytest.approx(w.jitter_s, rel=1e-6)
    assert part.bus_load_pct == pytest.approx(whole.bus_load_pct, rel=1e-12)


def test_unknown_ids_wrong_dlc_and_error_frames(profile):
    good = boom_frames(profile, 100)
    t = good.t[:10] + 1e-4
    unknown = FrameBatch.from_arrays(t, 0x7FF, np.zeros((10, 8)))
    ext = FrameBatch.from_arrays(t[:3], 0x100, np.zeros((3, 8)), flags=FrameFlags.EXTENDED)
    short_boom = FrameBatch.from_arrays(t[:4], 0x100, np.zeros((4, 8)), dlc=5)
    err = FrameBatch.from_arrays(t[:2], 0, np.zeros((2, 8)), dlc=0, flags=FrameFlags.ERROR)
    fb = FrameBatch.concat([good, unknown, ext, short_boom, err]).sorted_by_time()
    st = account(fb, profile)
    assert st.unknown_ids == {0x7FF: 10, 0x100: 3}  # an extended 0x100 is not the 11-bit Boom
    assert st.wrong_dlc == {0x100: 4}
    assert st.error_frames == 2
    assert st.frames == len(fb)
    assert st.decodable_frames == 100
    # the short Boom frames carry no readable counter, so they create no false drops
    assert st.per_id[0x100].dropped == 0


def test_live_window_load(profile):
    acc = FrameAccounting(profile, load_window_s=1.0)
    fb = boom_frames(profile, 5000)  # 10 s
    for i in range(0, 5000, 50):  # 0.1 s batches
        acc.update(fb.take(slice(i, i + 50)))
    st = acc.snapshot()
    # the window spans about 1 s (whole batches), at 500 frames/s
    assert st.frames_per_s == pytest.approx(500.0, rel=0.12)
    assert st.bus_load_pct == pytest.approx(500 * 111 / 1e6 * 100, rel=0.12)
