"""Damaged MCAP: truncation at random offsets, bit flips, broken framing, and a writer killed by SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from typing import Any

import numpy as np
import pytest

from jerboa_lab.errors import InputFormatError, JerboaError, TruncatedFileError
from jerboa_lab.ingest.mcap import (
    FRAMES_TOPIC,
    RecordingWriter,
    read_mcap,
    read_recording,
    scan_mcap,
)
from jerboa_lab.model.frames import FrameBatch

T0 = 1_765_000_000.0


def frames(n: int, seed: int = 0) -> FrameBatch:
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n) * 1e-3
    return FrameBatch(
        t,
        rng.integers(0, 0x800, n).astype(np.uint32),
        np.full(n, 8, np.uint8),
        rng.integers(0, 256, (n, 8)).astype(np.uint8),
        np.zeros(n, np.uint8),
    )


@pytest.fixture(scope="module")
def recording(tmp_path_factory, profile):
    """6 s of frames at 1 kHz in 1 s chunks, and where each frame chunk ends in the file."""
    from mcap.reader import make_reader

    fb = frames(6000)
    path = tmp_path_factory.mktemp("rec") / "r.mcap"
    with RecordingWriter(path, profile, chunk_s=1.0, decoded=True) as w:
        for i in range(0, len(fb), 250):
            w.write_frames(fb.take(slice(i, i + 250)))
            w.write_event(float(fb.t[i]), "Note", {"i": i})
    with path.open("rb") as f:
        s = make_reader(f).get_summary()
    cid = next(c.id for c in s.channels.values() if c.topic == FRAMES_TOPIC)
    ends = sorted(
        (ci.chunk_start_offset + ci.chunk_length, (ci.message_end_time, ci.message_start_time))
        for ci in s.chunk_indexes
        if cid in ci.message_index_offsets
    )
    return path, fb, [e for e, _ in ends]


def frames_in_complete_chunks(fb: FrameBatch, chunk_ends: list[int], cut: int) -> int:
    return 1000 * sum(1 for e in chunk_ends if e <= cut)


def test_truncation_at_random_offsets(recording, tmp_path):
    path, fb, ends = recording
    data = path.read_bytes()
    rng = np.random.default_rng(7)
    cuts = sorted(
        set(rng.integers(9, len(data) - 1, 40).tolist())
        | {e + 1 for e in ends}
        | {e - 1 for e in ends}
    )
    for cut in cuts:
        p = tmp_path / "cut.mcap"
        p.write_bytes(data[:cut])
        try:
            rec = read_recording(p)
        except InputFormatError as e:  # so early that not even the frame channel survived
            assert cut < ends[0], (cut, e)
            continue
        assert rec.truncated, cut
        assert rec.bytes_total == cut and 0 < rec.bytes_recovered <= cut
        assert any("truncated" in pr for pr in rec.problems)
        n = len(rec.frames)
        assert n == frames_in_complete_chunks(fb, ends, cut), (
            cut
        )  # every complete chunk, nothing else
        assert np.array_equal(rec.frames.t, fb.t[:n]) and np.array_equal(
            rec.frames.data, fb.data[:n]
        )


def test_tiny_and_foreign_files_are_rejected_clearly(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"")
    with pytest.raises(TruncatedFileError):
        scan_mcap(p)
    p.write_bytes(b"\x89MCA")
    with pytest.raises(TruncatedFileError, match="truncated"):
        read_recording(p)
    p.write_bytes(b"(1.0) can0 123#00\n" * 10)
    with pytest.raises(InputFormatError, match="not an MCAP file"):
        read_mcap(p)


def test_bit_flip_in_a_chunk_skips_only_that_chunk(recording, tmp_path):
    path, fb, ends = recording
    data = bytearray(path.read_bytes())
    target = ends[2] - 500  # inside the compressed records of the 3rd frame chunk
    data[target] ^= 0x10
    p = tmp_path / "flip.mcap"
    p.write_bytes(bytes(data))
    rec = read_recording(p)
    assert any("chunk at byte" in pr and "skipped" in pr for pr in rec.problems), rec.problems
    assert len(rec.frames) == 5000
    keep = np.r_[0:2000, 3000:6000]
    assert np.array_equal(rec.frames.t, fb.t[keep]) and np.array_equal(
        rec.frames.data, fb.data[keep]
    )


def test_random_bit_flips_never_escape_as_raw_errors(recording, tmp_path):
    path, fb, _ = recording
    data = path.read_bytes()
    rng = np.random.default_rng(11)
    truth = {(float(t), bytes(d)) for t, d in zip(fb.t, fb.data, strict=True)}
    for _ in range(40):
        bad = bytearray(data)
        pos = int(rng.integers(8, len(bad)))
        bad[pos] ^= 1 << int(rng.integers(0, 8))
        p = tmp_path / "f.mcap"
        p.write_bytes(bytes(bad))
        try:
            rec = read_recording(p)
        except JerboaError:
            continue  # typed, with a message: acceptable for damage in the header records
        got = {(float(t), bytes(d)) for t, d in zip(rec.frames.t, rec.frames.data, strict=True)}
        if got != truth:
            assert rec.problems, pos  # any loss is reported
        assert got <= truth, pos  # damage never invents frames


def test_corrupt_record_length_resyncs_on_the_next_chunk(recording, tmp_path):
    path, fb, ends = recording
    data = bytearray(path.read_bytes())
    sc = scan_mcap(path)
    cid = next(c.id for c in sc.channels.values() if c.topic == FRAMES_TOPIC)
    chunk = [c for c in sc.chunks if c.channel_ids and cid in c.channel_ids][3]
    sc.close()
    data[chunk.offset + 1 : chunk.offset + 9] = (2**62).to_bytes(8, "little")
    for keep_summary in (True, False):
        p = tmp_path / "len.mcap"
        p.write_bytes(bytes(data) if keep_summary else bytes(data[: ends[-1] + 200]))
        rec = read_recording(p)
        assert any("corrupt record framing" in pr for pr in rec.problems), rec.problems
        assert 4000 <= len(rec.frames) < 6000
        assert set(rec.frames.t.tolist()) <= set(fb.t.tolist())


CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.model.frames import FrameBatch
    from jerboa_lab.ingest.mcap import RecordingWriter

    prof = load_profile()
    w = RecordingWriter(sys.argv[1], prof, chunk_s=0.2)
    i = 0
    last = -1
    t0 = time.time()
    while True:  # 50 frames every 10 ms in real time, until killed
        n = 50
        t = t0 + (i + np.arange(n)) * 2e-4
        data = np.zeros((n, 8), np.uint8)
        data[:, :4] = np.frombuffer((i + np.arange(n, dtype='<u4')).tobytes(), np.uint8).reshape(n, 4)
        w.write_frames(FrameBatch.from_arrays(t, 0x100, data))
        i += n
        if w.frames_written != last:
            last = w.frames_written
            print(last, flush=True)
        time.sleep(0.01)
    """
)


@pytest.mark.slow
def test_kill_minus_9_keeps_every_complete_chunk(tmp_path):
    path = tmp_path / "killed.mcap"
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(path)], stdout=subprocess.PIPE, text=True
    )
    flushed = []
    deadline = time.monotonic() + 60
    try:
        assert proc.stdout is not None
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            flushed.append(int(line))
            if len(flushed) >= 8:  # several chunks on disk, one open
                break
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert len(flushed) >= 8, "child never reached 8 chunks"
    rec = read_recording(path)
    assert rec.truncated and any("truncated" in p for p in rec.problems)
    n = len(rec.frames)
    assert n >= flushed[-1]  # everything reported flushed before the kill is there
    counter = rec.frames.data[:, :4].copy().view("<u4")[:, 0]
    assert np.array_equal(counter, np.arange(n))  # a gapless prefix, in order
    assert rec.profile().name == "jerboa-boom-v1"  # attachments were written first


# ------------------------------------------------------------------------- jerboa-lab recover

RECOVER_CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.model.frames import FrameBatch
    from jerboa_lab.ingest.mcap import RecordingWriter

    prof = load_profile()
    w = RecordingWriter(sys.argv[1], prof, chunk_s=0.2, metadata={"body": "planar"})
    w.attach("notes.txt", b"spring 2", "text/plain")
    i = 0
    t0 = time.time()
    while True:  # frames, an event and a note every 10 ms, until killed
        n = 50
        t = t0 + (i + np.arange(n)) * 2e-4
        data = np.zeros((n, 8), np.uint8)
        data[:, :4] = np.frombuffer((i + np.arange(n, dtype='<u4')).tobytes(), np.uint8).reshape(n, 4)
        w.write_frames(FrameBatch.from_arrays(t, 0x100, data))
        w.write_event(float(t[0]), "Note", {"i": i})
        w.write_json("/lab/notes", float(t[0]), {"i": i})
        i += n
        if i >= 3000:
            print("ready", flush=True)
        time.sleep(0.01)
    """
)


def _messages_in_file_order(path) -> list[tuple[str, int, bytes]]:
    scan = scan_mcap(path)
    try:
        out = []
        for blk in scan.blocks():
            for i in range(len(blk)):
                topic = scan.channels[int(blk.channel_id[i])].topic
                out.append((topic, int(blk.log_time[i]), bytes(blk.payload(i))))
        return out
    finally:
        scan.close()


def _official(path) -> tuple[list[tuple[str, int, bytes]], Any]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        r = make_reader(f, validate_crcs=True)
        msgs = [
            (ch.topic, m.log_time, bytes(m.data))
            for _s, ch, m in r.iter_messages(log_time_order=False)
        ]
        summary = r.get_summary()
        atts = [(a.name, a.data) for a in r.iter_attachments()]
        meta = [(m.name, dict(m.metadata)) for m in r.iter_metadata()]
    return msgs, (summary, atts, meta)


def _recover(src, out, *extra) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "jerboa_lab", "recover", str(src), "-o", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True)


@pytest.mark.slow
def test_recover_a_killed_recording_keeps_every_channel_event_and_attachment(tmp_path, profile):
    killed = tmp_path / "killed.mcap"
    script = tmp_path / "child.py"
    script.write_text(RECOVER_CHILD)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(killed)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    before = _messages_in_file_order(killed)
    damaged = read_recording(killed)
    assert damaged.truncated and len(damaged.events) >= 2

    out = tmp_path / "fixed.mcap"
    r = _recover(killed, out)
    assert r.returncode == 0, r.stderr
    assert "truncated" in r.stderr
    # the official reader reads it (CRCs checked), with every message in the order written
    msgs, (summary, atts, meta) = _official(out)
    assert msgs == before
    topics = {c.topic for c in summary.channels.values()}
    assert topics == set(damaged.topics)  # every channel, decoded ones included
    assert ("notes.txt", b"spring 2") in atts and len(atts) == len(damaged.attachments)
    assert [n for n, _ in meta] == ["jerboa.recording", "jerboa.profile", "jerboa.session"]
    assert dict(meta)["jerboa.session"] == {"body": "planar"}
    # ours reads it as a complete recording: same frames bit for bit, same events, in order
    fixed = read_recording(out)
    assert not fixed.truncated and not fixed.problems
    for col in ("t", "arb_id", "dlc", "data", "flags"):
        assert np.array_equal(getattr(fixed.frames, col), getattr(damaged.frames, col))
    assert [(e.t, e.kind, e.data) for e in fixed.events] == [
        (e.t, e.kind, e.data) for e in damaged.events
    ]
    assert fixed.json_topics == damaged.json_topics
    assert fixed.profile().hash == profile.hash

    # the overwrite rule: an existing OUT is refused without --force, and left as it was
    size = out.stat().st_size
    r = _recover(killed, out)
    assert r.returncode == 1 and "--force" in r.stderr and out.stat().st_size == size
    assert _recover(killed, out, "--force", "--json").returncode == 0


def test_recover_skips_only_a_corrupt_chunk_and_names_it(recording, tmp_path):
    from jerboa_lab.ingest.mcap import recover_mcap

    path, fb, ends = recording
    data = bytearray(path.read_bytes())
    data[ends[2] - 100] ^= 0x10  # inside the third frame chunk's compressed data
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    out = tmp_path / "out.mcap"
    rep = recover_mcap(bad, out)
    assert any("chunk at byte" in p for p in rep.problems)
    msgs, (summary, atts, _meta) = _official(out)
    assert msgs == _messages_in_file_order(bad)
    assert rep.messages[FRAMES_TOPIC] == 5 and rep.messages["/jerboa/events"] < 24
    back = read_recording(out)
    assert len(back.frames) == 5000 and not back.problems
    assert set(back.frames.t.tolist()) < set(fb.t.tolist())


def test_recover_refuses_a_file_with_nothing_left(tmp_path):
    from jerboa_lab.ingest.mcap import MAGIC, recover_mcap

    p = tmp_path / "cut.mcap"
    p.write_bytes(MAGIC + b"\x01\x05")
    with pytest.raises(TruncatedFileError, match="nothing to recover"):
        recover_mcap(p, tmp_path / "o.mcap")
