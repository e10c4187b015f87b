"""Our recording format: lossless round trips, chunk timing, metadata, attachments, decoded channels."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from jerboa_lab.ingest.mcap import (
    DECODED_PREFIX,
    EVENTS_TOPIC,
    FRAMES_TOPIC,
    RecordingWriter,
    read_mcap,
    read_recording,
)
from jerboa_lab.model.frames import FrameBatch, FrameFlags

T0 = 1_765_000_000.123456789


def random_frames(n: int, seed: int = 0, t0: float = T0, dt: float = 2e-4) -> FrameBatch:
    """Arbitrary frames: any IDs, DLCs, flags, payloads; jittered, sometimes out-of-order times."""
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) * dt + rng.normal(0, dt / 3, n)
    return FrameBatch(
        t,
        rng.integers(0, 1 << 29, n).astype(np.uint32),
        rng.integers(0, 16, n).astype(np.uint8),
        rng.integers(0, 256, (n, 8)).astype(np.uint8),
        rng.integers(0, 32, n).astype(np.uint8),
    )


def boom_frames(profile, seconds: float, t0: float = T0) -> tuple[FrameBatch, np.ndarray]:
    t = t0 + np.arange(int(seconds * 500)) * 0.002
    yaw = 0.8 * np.sin(2 * np.pi * 0.5 * (t - t0))
    d = profile.codec.encode(
        "Boom", len(t), yaw=yaw, elevation=0.05, pitch=-0.02, counter=np.arange(len(t)) % 256
    )
    return profile.codec.batch("Boom", t, d), yaw


def same_frames(a: FrameBatch, b: FrameBatch) -> bool:
    return (
        np.array_equal(a.t.view(np.uint64), b.t.view(np.uint64))  # bit-exact times
        and np.array_equal(a.arb_id, b.arb_id)
        and np.array_equal(a.dlc, b.dlc)
        and np.array_equal(a.data, b.data)
        and np.array_equal(a.flags, b.flags)
    )


def test_frames_round_trip_bit_exact(tmp_path, profile):
    fb = random_frames(30_000)
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, profile, decoded=False) as w:
        for part in np.array_split(np.arange(len(fb)), 7):  # batches of arbitrary sizes
            w.write_frames(fb.take(part))
    assert w.frames_written == len(fb)
    assert w.bytes_written == path.stat().st_size
    rec = read_recording(path)
    assert rec.problems == [] and not rec.truncated
    assert same_frames(rec.frames, fb)
    assert rec.bytes_recovered == rec.bytes_total == path.stat().st_size


def test_events_json_tables_attachments_metadata(tmp_path, profile):
    import pandas as pd

    fb, _ = boom_frames(profile, 2.0)
    table = pd.DataFrame({"stride": np.arange(5), "apex_z_m": [0.3, np.nan, 0.31, 0.29, 0.3]})
    path = tmp_path / "r.mcap"
    session = {"body": "planar", "tail_mass_kg": "0.150", "notes": "trial 3, new leg spring"}
    with RecordingWriter(path, profile, metadata=session) as w:
        w.write_frames(fb)
        w.write_event(T0 + 0.5, "GainSet", {"param": "k_t", "value": 6.5, "seq": 3})
        w.write_event(T0 + 0.1, "EStop", {"reason": 1})
        w.write_json("/lab/notes", T0 + 1.0, {"text": "hop"})
        w.write_table("ground_truth", table)
        w.attach("photo.txt", b"\x00\x01binary", "text/plain")
        with pytest.raises(ValueError, match="reserved"):
            w.write_json(FRAMES_TOPIC, T0, {})
    rec = read_recording(path)
    assert rec.problems == []
    assert [(e.kind, e.t) for e in rec.events] == [("EStop", T0 + 0.1), ("GainSet", T0 + 0.5)]
    assert rec.events[1].data == {"param": "k_t", "value": 6.5, "seq": 3}
    assert rec.json_topics["/lab/notes"] == [(pytest.approx(T0 + 1.0, abs=1e-9), {"text": "hop"})]
    pd.testing.assert_frame_equal(rec.tables["ground_truth"], table)
    assert rec.attachments["photo.txt"] == b"\x00\x01binary"
    assert rec.attachments[profile.path.name] == profile.path.read_bytes()
    assert rec.attachments[profile.dbc_path.name] == profile.dbc_path.read_bytes()
    assert rec.session == session
    pm = rec.metadata["jerboa.profile"]
    assert pm["name"] == profile.name and pm["hash"] == profile.hash
    assert float(pm["calibration.boom.radius_m"]) == profile.boom.radius_m
    assert rec.metadata["jerboa.recording"]["tool_version"]


def test_embedded_profile_decodes_on_its_own(tmp_path, profile):
    fb, yaw = boom_frames(profile, 1.0)
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, profile) as w:
        w.write_frames(fb)
    rec = read_recording(path)
    prof = rec.profile()
    assert prof.hash == profile.hash and prof.path != profile.path
    phys = prof.codec.decode("Boom", rec.frames.data)
    lsb = profile.codec.messages["Boom"].signals["yaw"].scale
    assert np.max(np.abs(phys["yaw"] - yaw)) <= lsb / 2 + 1e-12


def test_chunks_hold_at_most_chunk_s_of_frames_and_official_reader_agrees(tmp_path, profile):
    from mcap.reader import make_reader

    fb, _ = boom_frames(profile, 5.5)
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, profile, chunk_s=1.0) as w:
        w.write_frames(fb)  # one big batch must still be split by frame time
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        frames_cid = next(c.id for c in summary.channels.values() if c.topic == FRAMES_TOPIC)
        spans = [
            (ci.message_end_time - ci.message_start_time) / 1e9
            for ci in summary.chunk_indexes
            if frames_cid in ci.message_index_offsets
        ]
        msgs = list(reader.iter_messages())
    assert len(spans) == 6  # 5.5 s of frames in chunks of <= 1 s
    # A chunk's frames start within 1 s of each other (its frame block's log time is the first frame)
    blocks = [m for _, c, m in msgs if c.topic == FRAMES_TOPIC]
    firsts = np.array([m.log_time for m in blocks]) / 1e9
    assert np.all(np.diff(firsts) <= 1.0 + 1e-6) and np.all(np.diff(firsts) > 0.99)
    assert summary.statistics.message_count == len(msgs)


def test_wall_clock_flush_puts_chunks_on_disk_before_close(tmp_path, profile):
    now = [0.0]
    fb, _ = boom_frames(profile, 0.2)
    path = tmp_path / "r.mcap"
    w = RecordingWriter(path, profile, clock=lambda: now[0])
    w.write_frames(fb.take(slice(0, 50)))
    size_open = path.stat().st_size
    now[0] = 1.5  # a slow bus: little frame time has passed, but a wall-clock second has
    w.write_frames(fb.take(slice(50, 100)))
    size_flushed = path.stat().st_size
    assert size_flushed > size_open
    rec = read_recording(path)  # the writer is still open: no summary yet
    assert rec.truncated and len(rec.frames) == 100
    assert same_frames(rec.frames, fb.take(slice(0, 100)))
    w.close()


def test_decoded_channels_are_plain_json_at_the_decoded_rate(tmp_path, profile):
    from mcap.reader import make_reader

    fb, yaw = boom_frames(profile, 4.0)
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, profile, decoded_rate_hz=50.0) as w:
        w.write_frames(fb)
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        dec = [(s, c, m) for s, c, m in reader.iter_messages(topics=[DECODED_PREFIX + "Boom"])]
    assert abs(len(dec) - 4.0 * 50) <= 1
    s, c, _ = dec[0]
    assert c.message_encoding == "json" and s.encoding == "jsonschema"
    schema = json.loads(s.data)
    assert set(schema["required"]) == {"t_unix_s", "yaw", "elevation", "pitch", "counter"}
    objs = [json.loads(m.data) for _, _, m in dec]
    t = np.array([o["t_unix_s"] for o in objs])
    got = np.array([o["yaw"] for o in objs])
    truth = np.interp(t, fb.t, yaw)
    lsb = profile.codec.messages["Boom"].signals["yaw"].scale
    assert np.max(np.abs(got - truth)) <= lsb
    assert np.all(np.diff(t) > 0.015)
    # Jerboa Lab itself never needs the decoded channels: frames are the data
    assert same_frames(read_recording(path).frames, fb)


def test_stream_target_and_empty_recording(profile):
    buf = io.BytesIO()
    w = RecordingWriter(buf, profile)
    w.write_event(T0, "Note", {"text": "nothing happened"})
    w.close()
    rec = read_recording(io.BytesIO(buf.getvalue()))
    assert len(rec.frames) == 0 and rec.problems == [] and not rec.truncated
    assert rec.events[0].data == {"text": "nothing happened"}
    res = read_mcap(io.BytesIO(buf.getvalue()))
    assert res.kind == "jerboa-recording" and res.recording is not None
    assert {c.topic for c in res.channels} >= {FRAMES_TOPIC, EVENTS_TOPIC}


def test_writer_options_checked(profile, tmp_path):
    with pytest.raises(ValueError, match="compression"):
        RecordingWriter(tmp_path / "x.mcap", profile, compression="gzip")
    for comp in ("lz4", ""):
        fb = random_frames(3000, seed=2)
        p = tmp_path / f"c{comp}.mcap"
        with RecordingWriter(p, profile, compression=comp, decoded=False) as w:
            w.write_frames(fb)
        assert same_frames(read_recording(p).frames, fb)


def test_recording_to_telemetry(tmp_path, profile):
    fb, yaw = boom_frames(profile, 1.0)
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, profile) as w:
        w.write_frames(fb)
    tel = read_mcap(path).to_telemetry()
    # yaw is a boom column; compare on the grid against the encoded truth (quantised)
    t = tel.meta.t0_unix + tel["t_s"]
    ok = tel["valid_boom"]
    assert ok.sum() > 400
    lsb = profile.codec.messages["Boom"].signals["yaw"].scale
    assert np.max(np.abs(tel["yaw_rad"][ok] - np.interp(t[ok], fb.t, yaw))) < 2 * lsb


def test_flags_survive(tmp_path, profile):
    fb = random_frames(1000, seed=5)
    fb.flags[:] = FrameFlags.EXTENDED | FrameFlags.TX
    p = tmp_path / "f.mcap"
    with RecordingWriter(p, profile, decoded=False) as w:
        w.write_frames(fb)
    assert np.all(read_recording(p).frames.flags == (FrameFlags.EXTENDED | FrameFlags.TX))


def test_reader_skips_decoded_chunks_and_shows_progress(tmp_path, profile, monkeypatch, capsys):
    from jerboa_lab.ingest.mcap import scan as mcap_scan

    fb, _ = boom_frames(profile, 3.0)
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, profile, decoded=True) as w:
        w.write_frames(fb)
    calls = []
    real = mcap_scan.McapScan._decompress

    def counting(self, c, validate):
        calls.append(c.offset)
        return real(self, c, validate)

    monkeypatch.setattr(mcap_scan.McapScan, "_decompress", counting)
    rec = read_recording(path, progress=True)
    assert same_frames(rec.frames, fb)
    n_chunks = len(scan_chunks(path))
    assert n_chunks == 6 and len(calls) == 3  # 3 s: 3 frame chunks read, 3 decoded chunks skipped
    assert "reading" in capsys.readouterr().err  # tqdm progress on stderr


def scan_chunks(path):
    from jerboa_lab.ingest.mcap import scan_mcap

    s = scan_mcap(path)
    s.close()
    return s.chunks


def test_user_profile_with_dbc_in_a_sibling_folder_rebuilds(tmp_path, profile):
    from jerboa_lab.model.profile import load_profile

    (tmp_path / "dbc").mkdir()
    (tmp_path / "cal").mkdir()
    (tmp_path / "dbc" / "robot.dbc").write_bytes(profile.dbc_path.read_bytes())
    text = profile.path.read_text().replace(
        'dbc = "jerboa-boom-v1.dbc"', 'dbc = "../dbc/robot.dbc"'
    )
    text = text.replace("radius_m = 1.2 ", "radius_m = 1.35 ")
    (tmp_path / "cal" / "mine.toml").write_text(text)
    mine = load_profile(tmp_path / "cal" / "mine.toml")
    assert mine.boom.radius_m == 1.35
    fb, _ = boom_frames(mine, 0.5)
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, mine) as w:
        w.write_frames(fb)
    (tmp_path / "cal" / "mine.toml").unlink()  # years later: the user's files are gone
    (tmp_path / "dbc" / "robot.dbc").unlink()
    prof = read_recording(path).profile()
    assert prof.hash == mine.hash and prof.boom.radius_m == 1.35


def test_numpy_event_data_and_nonfinite_times_are_recorded(tmp_path, profile):
    fb = random_frames(2000, seed=8)
    fb.t[[5, 700]] = [np.nan, np.inf]  # a broken clock must not break the recording
    p = tmp_path / "n.mcap"
    with RecordingWriter(p, profile) as w:
        w.write_frames(fb)
        w.write_event(
            T0, "GainAck", {"value": np.float32(2.5), "seq": np.int64(3), "v": np.arange(2)}
        )
    rec = read_recording(p)
    assert same_frames(rec.frames, fb)
    assert rec.events[0].data == {"value": 2.5, "seq": 3, "v": [0, 1]}
