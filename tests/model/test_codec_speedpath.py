"""Codec.split's counting-sort grouping and the strided byte-field decode, against plain
per-ID masks and per-frame byte arithmetic."""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.model.codec import Codec
from jerboa_lab.model.frames import FrameBatch, FrameFlags


def _mixed_batch(profile, n: int, seed: int) -> FrameBatch:
    """Known IDs, unknown 11- and 29-bit IDs, extended frames reusing known IDs, error and remote
    frames, wrong DLCs: every way a frame can miss its group."""
    rng = np.random.default_rng(seed)
    known = sorted(profile.codec.by_id)
    ids = rng.choice(known + [0x7FF, 0x5A5, 0x1ABCDE], n).astype(np.uint32)
    lengths = np.array(
        [
            profile.codec.by_id.get(int(i)).length if int(i) in profile.codec.by_id else 8
            for i in ids
        ]
    )
    dlc = np.where(rng.random(n) < 0.03, rng.integers(0, 9, n), lengths)
    fl = np.zeros(n, np.uint8)
    r = rng.random(n)
    fl[r < 0.01] |= np.uint8(FrameFlags.ERROR)
    fl[(r >= 0.01) & (r < 0.02)] |= np.uint8(FrameFlags.REMOTE)
    fl[(r >= 0.02) & (r < 0.03)] |= np.uint8(FrameFlags.EXTENDED)
    fl[ids > 0x7FF] |= np.uint8(FrameFlags.EXTENDED)
    t = np.sort(rng.uniform(0, 10, n))
    return FrameBatch.from_arrays(t, ids, rng.integers(0, 256, (n, 8)), dlc, fl)


def _reference_split(profile, fb: FrameBatch):
    """One boolean mask per message, in receive order: the definition of the grouping."""
    fl = fb.flags
    plain = (fl & (FrameFlags.ERROR | FrameFlags.REMOTE | FrameFlags.EXTENDED)) == 0
    groups, wrong = {}, {}
    for lay in profile.codec.messages.values():
        mine = plain & (fb.arb_id == lay.frame_id)
        ok = mine & (fb.dlc == lay.length)
        if (mine & ~ok).any():
            wrong[lay.frame_id] = int((mine & ~ok).sum())
        if ok.any():
            groups[lay.name] = (fb.t[ok], fb.data[ok])
    known = np.isin(fb.arb_id, list(profile.codec.by_id)) & plain
    unk_mask = ~known & ((fl & (FrameFlags.ERROR | FrameFlags.REMOTE)) == 0)
    u, c = np.unique(fb.arb_id[unk_mask], return_counts=True)
    unknown = {int(a): int(b) for a, b in zip(u, c, strict=True)}
    err = int(((fl & FrameFlags.ERROR) != 0).sum())
    rem = int(((fl & FrameFlags.REMOTE) != 0).sum())
    return groups, wrong, unknown, err, rem


@pytest.mark.parametrize("chunk", [1, 97, 1 << 17])
def test_split_equals_per_id_masks(profile, monkeypatch, chunk):
    monkeypatch.setattr(Codec, "SPLIT_CHUNK", chunk)
    fb = _mixed_batch(profile, 3000 if chunk == 1 else 20000, seed=chunk)
    got = profile.codec.split(fb)
    groups, wrong, unknown, err, rem = _reference_split(profile, fb)
    assert got.by_name.keys() == groups.keys()
    for name, (t, d) in groups.items():
        gt, gd = got.by_name[name]
        assert gd.dtype == np.uint8 and gd.shape == (len(t), 8)
        assert np.array_equal(gt, t) and np.array_equal(gd, d), name
    assert got.wrong_dlc == wrong and got.unknown_ids == unknown
    assert (got.error_frames, got.remote_frames) == (err, rem)
    kept = sum(len(t) for t, _ in got.by_name.values())
    dropped = sum(wrong.values()) + sum(unknown.values())
    special = int(((fb.flags & (FrameFlags.ERROR | FrameFlags.REMOTE)) != 0).sum())
    assert kept + dropped + special == len(fb)  # every frame is grouped or counted once


def test_split_accepts_non_contiguous_payloads_and_empty_batches(profile):
    fb = _mixed_batch(profile, 2000, seed=9)
    wide = np.zeros((len(fb), 16), np.uint8)
    wide[:, ::2] = fb.data  # a strided (N, 8) view
    strided = FrameBatch(fb.t, fb.arb_id, fb.dlc, wide[:, ::2], fb.flags)
    a, b = profile.codec.split(fb), profile.codec.split(strided)
    for name, (t, d) in a.by_name.items():
        assert np.array_equal(t, b.by_name[name][0]) and np.array_equal(d, b.by_name[name][1])
    buf = np.zeros(8 * len(fb) + 3, np.uint8)
    odd = buf[3:].reshape(-1, 8)  # contiguous but not 8-byte aligned
    odd[:] = fb.data
    c = profile.codec.split(FrameBatch(fb.t, fb.arb_id, fb.dlc, odd, fb.flags))
    for name, (t, d) in a.by_name.items():
        assert np.array_equal(t, c.by_name[name][0]) and np.array_equal(d, c.by_name[name][1])
    empty = profile.codec.split(FrameBatch.empty())
    assert empty.by_name == {} and empty.unknown_ids == {} and empty.error_frames == 0


def test_byte_aligned_fields_decode_from_unaligned_views(profile):
    """Payload rows that start at an odd address decode like an aligned copy, and each byte
    field equals its little-endian value computed byte by byte."""
    codec = profile.codec
    rng = np.random.default_rng(1)
    for name, lay in codec.messages.items():
        buf = rng.integers(0, 256, 8 * 500 + 1, dtype=np.uint8)
        data = buf[1:].reshape(500, 8)  # one byte off: not 8-byte aligned
        assert data.ctypes.data % 8 != 0
        got = codec.decode_raw(name, data)
        ref = codec.decode_raw(name, data.copy())
        for sig, s in lay.signals.items():
            assert np.array_equal(got[sig], ref[sig], equal_nan=True), (name, sig)
            if s.big_endian or s.is_float or s.shift % 8 or s.length not in (8, 16, 32):
                continue
            b, w = s.shift // 8, s.length // 8
            v = sum(data[:, b + i].astype(np.int64) << (8 * i) for i in range(w))
            if s.signed:
                v = np.where(v >= 1 << (s.length - 1), v - (1 << s.length), v)
            assert np.array_equal(got[sig], v), (name, sig)
