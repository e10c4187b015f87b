"""The vectorised codec against cantools, on every frame type, random and extreme payloads."""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.model.frames import FrameBatch, FrameFlags


def _payloads(lay, rng, n):
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    data[: min(n, 4)] = [[0] * 8, [255] * 8, [0x80] * 8, [0x7F] * 8][: min(n, 4)]
    data[:, lay.length :] = 0
    return data


def test_decode_equals_cantools_on_every_message(profile):
    rng = np.random.default_rng(1)
    codec = profile.codec
    for name, lay in codec.messages.items():
        msg = profile.db.get_message_by_name(name)
        data = _payloads(lay, rng, 300)
        ours = codec.decode(name, data)
        for i in range(len(data)):
            ref = msg.decode(bytes(data[i, : lay.length]), decode_choices=False, scaling=True)
            for sig, v in ref.items():
                a = ours[sig][i]
                if np.isnan(v):
                    assert np.isnan(a), (name, sig, i)
                else:
                    assert a == pytest.approx(v, rel=1e-12, abs=1e-12), (name, sig, i)


def test_encode_round_trips_extremes_through_cantools(profile):
    codec = profile.codec
    for name, lay in codec.messages.items():
        msg = profile.db.get_message_by_name(name)
        raw = {}
        for s in lay.signals.values():
            if s.is_float:
                raw[s.name] = np.array([0.0, -1.5, 3.25e5, np.float32(1e-20)])
            else:
                raw[s.name] = np.array([s.raw_min, s.raw_max, 0, -1 if s.signed else 1])
        data = codec.encode_raw(name, 4, **raw)
        back = codec.decode_raw(name, data)
        for i in range(4):
            ref = msg.decode(bytes(data[i, : lay.length]), decode_choices=False, scaling=False)
            for sig in lay.signals:
                assert back[sig][i] == pytest.approx(raw[sig][i], rel=1e-6)
                assert ref[sig] == pytest.approx(back[sig][i], rel=1e-6)
            # and cantools' own encoder produces the same bytes
            enc = msg.encode({k: v[i].item() for k, v in raw.items()}, scaling=False, strict=False)
            assert bytes(data[i, : lay.length]) == enc, name


def test_physical_encode_rounds_and_saturates(profile):
    c = profile.codec
    d = c.encode("MotorStatusHipLeft", 3, position=[1.00004, 99.0, -99.0], velocity=0.0)
    pos = c.decode("MotorStatusHipLeft", d)["position"]
    assert pos.tolist() == pytest.approx([1.0, 3.2767, -3.2768])


def test_split_counts_unknown_wrong_dlc_and_error_frames(profile):
    c = profile.codec
    boom = c.encode("Boom", 3, yaw=0.1)
    t = np.arange(7) * 1e-3
    ids = np.array([0x100, 0x100, 0x100, 0x7FF, 0x100, 0x100, 0x130])
    data = np.vstack([boom, np.zeros((4, 8), np.uint8)])
    dlc = np.array([8, 8, 8, 8, 3, 8, 8])
    flags = np.array([0, 0, 0, 0, 0, FrameFlags.ERROR, 0])
    sp = c.split(FrameBatch.from_arrays(t, ids, data, dlc, flags))
    assert len(sp.by_name["Boom"][0]) == 3
    assert sp.unknown_ids == {0x7FF: 1}
    assert sp.wrong_dlc == {0x100: 1}
    assert sp.error_frames == 1
    assert len(sp.by_name["ControllerState"][0]) == 1


def test_big_endian_signals_match_cantools(testdata):
    """Motorola signals from a third-party DBC decode like cantools."""
    import cantools

    from jerboa_lab.model.codec import Codec

    db = cantools.database.load_file(str(testdata / "can_samples/cantools/motohawk.dbc"))
    codec = Codec.from_db(db)
    rng = np.random.default_rng(3)
    for name, lay in codec.messages.items():
        msg = db.get_message_by_name(name)
        data = _payloads(lay, rng, 200)
        ours = codec.decode(name, data)
        for i in range(len(data)):
            ref = msg.decode(bytes(data[i, : lay.length]), decode_choices=False)
            for sig, v in ref.items():
                assert ours[sig][i] == pytest.approx(v, rel=1e-12, abs=1e-12)


def test_split_in_chunks_equals_split_whole(profile, monkeypatch):
    """Long batches are split a chunk at a time; the result is the same as in one go."""
    from jerboa_lab.model.codec import Codec

    c = profile.codec
    rng = np.random.default_rng(5)
    n = 5000
    ids = rng.choice([0x100, 0x110, 0x130, 0x7FF, 0x141], n)
    dlc = np.where(rng.random(n) < 0.02, 3, 8)
    dlc[ids == 0x141] = 8
    flags = np.where(rng.random(n) < 0.01, FrameFlags.ERROR, 0)
    fb = FrameBatch.from_arrays(np.arange(n) * 1e-4, ids, rng.integers(0, 256, (n, 8)), dlc, flags)
    whole = c.split(fb)
    monkeypatch.setattr(Codec, "SPLIT_CHUNK", 777)
    chunked = c.split(fb)
    assert whole.unknown_ids == chunked.unknown_ids and whole.wrong_dlc == chunked.wrong_dlc
    assert (
        whole.error_frames == chunked.error_frames and whole.remote_frames == chunked.remote_frames
    )
    assert whole.by_name.keys() == chunked.by_name.keys()
    for k, (t, d) in whole.by_name.items():
        assert np.array_equal(t, chunked.by_name[k][0]) and np.array_equal(d, chunked.by_name[k][1])
