"""MCAP fault injection: truncation everywhere, bit flips, absurd lengths, a writer killed by SIGKILL.

Every damaged file must give either the recovered data with a precise warning (``problems``,
``truncated``, ``bytes_recovered``) or a one-line typed error (InputFormatError /
TruncatedFileError); never a hang (each case runs under a deadline), a raw exception, invented or
altered frames (every recovered frame is checked bit for bit against the frame written with that
serial number, and serial numbers must increase: a subset in order, a prefix for truncation) or
unbounded memory (tracemalloc peak bounded for lengths claiming 2^62-2^63 bytes).

The ground truth for record boundaries comes from an independent walk of the intact file here
(opcode + length framing per the MCAP spec), not from the reader under test.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
import tracemalloc
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.errors import InputFormatError, JerboaError, TruncatedFileError
from jerboa_lab.ingest.mcap import RecordingWriter, read_mcap, read_recording
from jerboa_lab.model.frames import FrameBatch

T0 = 1_765_000_000.0
MAGIC = b"\x89MCAP0\r\n"
CASE_TIMEOUT_S = 10.0


# ------------------------------------------------------------------------------ ground truth


def serial_frames(n: int, rate_hz: float = 1000.0, seed: int = 0) -> FrameBatch:
    """Frames whose bytes 0-3 hold their serial number; everything else random (bit patterns)."""
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n) / rate_hz + rng.uniform(0, 1e-4, n)
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    data[:, :4] = np.arange(n, dtype="<u4").view(np.uint8).reshape(n, 4)
    return FrameBatch(
        t,
        rng.integers(0, 0x800, n).astype(np.uint32),
        rng.integers(0, 9, n).astype(np.uint8),
        data,
        rng.integers(0, 2, n).astype(np.uint8),
    )


def serials(fb: FrameBatch) -> np.ndarray:
    return fb.data[:, :4].copy().view("<u4")[:, 0].astype(np.int64)


def assert_faithful(got: FrameBatch, truth: FrameBatch, where: object) -> np.ndarray:
    """Every recovered frame equals, bit for bit, the written frame of its serial; in order."""
    s = serials(got)
    assert ((s >= 0) & (s < len(truth))).all(), (where, "invented serial numbers")
    assert (np.diff(s) > 0).all(), (where, "frames out of order or duplicated")
    ref = truth.take(s)
    assert np.array_equal(got.t.view(np.uint64), ref.t.view(np.uint64)), where
    assert np.array_equal(got.arb_id, ref.arb_id), where
    assert np.array_equal(got.dlc, ref.dlc), where
    assert np.array_equal(got.flags, ref.flags), where
    assert np.array_equal(got.data, ref.data), where
    return s


@dataclass
class Rec:
    """One intact recording and its framing, walked independently of the reader."""

    raw: bytes
    truth: FrameBatch
    records: list[tuple[int, int, int]]  # (offset, opcode, end) of every data-section record
    data_end: int  # end of the DataEnd record
    frame_chunk_ends: list[tuple[int, int]]  # (chunk record end, frames up to and including it)


def walk(raw: bytes) -> tuple[list[tuple[int, int, int]], int]:
    out, pos = [], 8
    while True:
        op, n = struct.unpack_from("<BQ", raw, pos)
        out.append((pos, op, pos + 9 + n))
        pos += 9 + n
        if op == 0x0F:  # DataEnd
            return out, pos


def make_rec(n: int, chunk_s: float, compression: str = "zstd", rate_hz: float = 1000.0) -> Rec:
    from jerboa_lab.model.profile import load_profile

    truth = serial_frames(n, rate_hz)
    bio = io.BytesIO()
    w = RecordingWriter(bio, load_profile(), chunk_s=chunk_s, compression=compression)
    step = max(1, int(rate_hz * chunk_s / 3))
    for i in range(0, n, step):
        w.write_frames(truth.take(slice(i, i + step)))
        w.write_event(float(truth.t[i]), "Note", {"serial": i})
    w.close()
    raw = bio.getvalue()
    records, data_end = walk(raw)
    # frames per frame chunk, counted by decompressing each chunk here (not with our reader)
    ends, total = [], 0
    for off, op, end in records:
        if op != 0x06:
            continue
        k = frames_in_chunk(raw, off)
        if k:
            total += k
            ends.append((end, total))
    assert total == n
    return Rec(raw, truth, records, data_end, ends)


def frames_in_chunk(raw: bytes, off: int) -> int:
    """Frames in one chunk (decompressed here with the compression libraries, not our reader)."""
    start, stop, usize, crc = struct.unpack_from("<QQQI", raw, off + 9)
    p = off + 9 + 28
    (clen,) = struct.unpack_from("<I", raw, p)
    comp = raw[p + 4 : p + 4 + clen].decode()
    p += 4 + clen
    (dlen,) = struct.unpack_from("<Q", raw, p)
    body = raw[p + 8 : p + 8 + dlen]
    if comp == "zstd":
        import zstandard

        body = zstandard.ZstdDecompressor().decompress(body)
    elif comp == "lz4":
        import lz4.frame

        body = lz4.frame.decompress(body)
    q, k = 0, 0
    while q < len(body):
        op, m = struct.unpack_from("<BQ", body, q)
        if op == 0x05 and body[q + 9 + 22 : q + 9 + 26] == b"JFB1":
            k += struct.unpack_from("<I", body, q + 9 + 26)[0]
        q += 9 + m
    return k


@pytest.fixture(scope="module")
def small() -> Rec:
    """1.2 s at 1 kHz in 0.2 s chunks (6 frame chunks, with decoded and event messages, zstd)."""
    return make_rec(1200, 0.2)


@pytest.fixture(scope="module")
def big() -> Rec:
    """60 s at 5 kHz in 1 s chunks: 300k frames."""
    return make_rec(300_000, 1.0, rate_hz=5000.0)


# ------------------------------------------------------------------------------ one case


@contextlib.contextmanager
def deadline(seconds: float = CASE_TIMEOUT_S):
    """Fail the case (instead of hanging the suite) if it runs longer than ``seconds``."""

    def boom(*_: object) -> None:
        raise TimeoutError(f"case took longer than {seconds} s (a hang?)")

    old = signal.signal(signal.SIGALRM, boom)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def read_case(data: bytes, tmp: Path | None, where: object, reader=read_recording):
    """Read damaged bytes (from a file under ``tmp``, else from memory): the result, or the
    typed one-line error it raised."""
    src: Path | bytes = data
    if tmp is not None:
        src = tmp / "case.mcap"
        src.write_bytes(data)
    try:
        with deadline():
            return reader(src)
    except JerboaError as e:
        msg = str(e)
        assert msg and "\n" not in msg, (where, msg)
        assert isinstance(e, InputFormatError), (where, type(e))
        return e


# ------------------------------------------------------------------------------ truncation


def expected_after_cut(rec: Rec, cut: int) -> tuple[int, int]:
    """(frames, bytes_recovered) a perfect reader recovers from ``raw[:cut]``."""
    frames = max([k for end, k in rec.frame_chunk_ends if end <= cut], default=0)
    good = max([end for _, _, end in rec.records if end <= cut], default=8)
    return frames, min(good, rec.data_end)


def check_truncated(rec: Rec, cut: int, tmp: Path | None) -> None:
    got = read_case(rec.raw[:cut], tmp, cut)
    if isinstance(got, Exception):
        # only before the frames channel is known: nothing at all could be recovered
        first_chunk = next(off for off, op, _ in rec.records if op == 0x06)
        assert cut < first_chunk, (cut, got)
        if cut < 8 + 9:
            assert isinstance(got, TruncatedFileError), (cut, got)
        return
    want_frames, want_bytes = expected_after_cut(rec, cut)
    assert got.truncated, cut
    assert got.bytes_total == cut, cut
    if tmp is not None:
        assert got.source == str(tmp / "case.mcap")
    assert got.bytes_recovered == want_bytes, (cut, got.bytes_recovered, want_bytes)
    assert any("truncated" in p for p in got.problems), (cut, got.problems)
    assert all("\n" not in p for p in got.problems), cut
    assert len(got.frames) == want_frames, (cut, len(got.frames), want_frames)
    s = assert_faithful(got.frames, rec.truth, cut)
    assert np.array_equal(s, np.arange(want_frames)), cut  # a gapless prefix


def test_truncation_at_every_record_boundary(small, tmp_path):
    cuts = sorted({off for off, _, _ in small.records} | {small.data_end} | set(range(0, 20)))
    for cut in cuts:
        check_truncated(small, cut, tmp_path)
        check_truncated(small, cut + 1, tmp_path)  # one byte into the next record


@pytest.mark.slow
def test_truncation_at_every_byte_of_the_last_records(small):
    last = small.records[-6][0]  # the last frame chunk, the decoded chunk, indexes, DataEnd
    for cut in range(last, small.data_end + 1):
        check_truncated(small, cut, None)


@pytest.mark.slow
def test_truncation_at_every_byte_of_the_summary(small, tmp_path):
    raw = small.raw
    for cut in range(small.data_end, len(raw)):
        got = read_case(raw[:cut], None, cut)
        assert not isinstance(got, Exception), (cut, got)
        assert got.truncated and got.bytes_recovered == small.data_end, cut
        assert any("summary" in p for p in got.problems), (cut, got.problems)
        assert len(got.frames) == len(small.truth), cut  # only the index was lost
        assert_faithful(got.frames, small.truth, cut)
    whole = read_case(raw, tmp_path, "intact")
    assert not whole.truncated and not whole.problems and whole.bytes_recovered == len(raw)
    assert_faithful(whole.frames, small.truth, "intact")
    assert len(whole.frames) == len(small.truth)


@pytest.mark.slow
def test_truncation_at_random_offsets_of_a_big_recording(big, tmp_path):
    rng = np.random.default_rng(3)
    for cut in sorted(rng.integers(8, len(big.raw), 30).tolist()):
        check_truncated(big, cut, tmp_path)


# ------------------------------------------------------------------------------ bit flips


def check_flipped(rec: Rec, data: bytes, tmp: Path | None, where: object) -> object:
    got = read_case(data, tmp, where)
    if isinstance(got, Exception):
        return got
    assert_faithful(got.frames, rec.truth, where)
    # every byte of an intact file is under a CRC (data section, chunk, attachment, summary) or
    # is framing: no flip may pass unreported, whether or not frames were lost
    assert got.problems, (where, "damage not reported")
    assert all(p and "\n" not in p for p in got.problems), where
    return got


def flip(raw: bytes, pos: int, bit: int) -> bytes:
    b = bytearray(raw)
    b[pos] ^= 1 << bit
    return bytes(b)


def chunk_fields(raw: bytes, off: int) -> dict[str, int]:
    """Byte offsets of one Chunk record's fields."""
    p = off + 9
    (clen,) = struct.unpack_from("<I", raw, p + 28)
    data_len_at = p + 32 + clen
    return {
        "opcode": off,
        "length": off + 1,
        "start_time": p,
        "uncompressed_size": p + 16,
        "crc": p + 24,
        "compression": p + 32,
        "data_len": data_len_at,
        "data": data_len_at + 8,
    }


def test_bit_flips_in_chunk_data_skip_only_that_chunk(small, tmp_path):
    rng = np.random.default_rng(5)
    biggest = int(np.diff([0] + [k for _, k in small.frame_chunk_ends]).max())
    for off, op, end in small.records:
        if op != 0x06:
            continue
        f = chunk_fields(small.raw, off)
        for pos in rng.integers(f["data"], end, 3).tolist():
            got = check_flipped(small, flip(small.raw, pos, int(rng.integers(8))), tmp_path, pos)
            assert not isinstance(got, Exception), (pos, got)
            lost = len(small.truth) - len(got.frames)
            assert lost <= biggest, pos  # at most the one chunk
            if lost:
                assert any(f"chunk at byte {off}" in p for p in got.problems), got.problems


def test_bit_flips_in_every_chunk_header_field(small, tmp_path):
    frame_chunks = [
        off
        for off, op, end in small.records
        if op == 0x06 and any(e == end for e, _ in small.frame_chunk_ends)
    ]
    off = frame_chunks[2]
    f = chunk_fields(small.raw, off)
    for name, at in f.items():
        width = {"opcode": 1, "length": 8, "compression": 8, "data": 16}.get(name, 8)
        for byte in range(at, at + width):
            for bit in (0, 3, 7):
                check_flipped(small, flip(small.raw, byte, bit), tmp_path, (name, byte, bit))


def test_bit_flips_in_record_lengths_and_opcodes(small, tmp_path):
    for off, op, _ in small.records[1:]:
        for byte, bits in ((off, (0, 1, 2, 7)), (off + 1, (0, 4, 7)), (off + 8, (7,))):
            for bit in bits:
                check_flipped(small, flip(small.raw, byte, bit), tmp_path, (off, op, byte, bit))


@pytest.mark.slow
def test_bit_flips_in_the_summary_and_footer(small):
    raw = small.raw
    for pos in range(small.data_end, len(raw)):
        for bit in (pos % 8,):
            got = check_flipped(small, flip(raw, pos, bit), None, pos)
            assert not isinstance(got, Exception), (pos, got)
            assert len(got.frames) == len(small.truth), pos  # the data section is intact


def test_random_bit_flips_anywhere(small, tmp_path):
    rng = np.random.default_rng(17)
    for _ in range(150):
        pos = int(rng.integers(0, len(small.raw)))
        check_flipped(small, flip(small.raw, pos, int(rng.integers(8))), tmp_path, pos)


def test_damage_in_a_file_without_summary_is_reported_precisely(small):
    """A killed writer's file (no DataEnd CRC, no summary) with a flipped opcode, length or
    index: any frame lost beyond the truncation must have its own problem."""
    cut = small.records[-3][0]  # before the last chunk's indexes: no DataEnd, no summary
    want, _ = expected_after_cut(small, cut)
    base = small.raw[:cut]
    for off, op, _ in small.records[1:-4]:
        bytes_bits = [(off, b) for b in range(8)] + [(off + 1, b) for b in (0, 3, 7)]
        if op == 0x07:  # MessageIndex: its channel id
            bytes_bits += [(off + 9, b) for b in range(8)]
        for byte, bit in bytes_bits:
            got = read_case(flip(base, byte, bit), None, (off, op, byte, bit))
            if isinstance(got, Exception):
                continue
            s = assert_faithful(got.frames, small.truth, (off, op, byte, bit))
            if len(s) < want:
                other = [p for p in got.problems if not p.startswith("truncated")]
                assert other, ((off, op, byte, bit), len(s), want, got.problems)


def test_a_chunk_whose_opcode_bit_flipped_is_still_read(small):
    """0x06 -> 0x86 (private), 0x02 (Footer), 0x04 (Channel), 0x16 (invalid): the record is a
    self-consistent chunk, so it is read as one (its CRC validates the content) and said so."""
    off = [o for o, op, _ in small.records if op == 0x06][3]
    for bit in (7, 2, 1, 4):
        for data in (small.raw, small.raw[: small.records[-3][0]]):  # with and without summary
            got = read_case(flip(data, off, bit), None, bit)
            assert len(got.frames) == len(small.truth), (bit, got.problems)
            assert_faithful(got.frames, small.truth, bit)
            assert any(f"record at byte {off} has opcode" in p for p in got.problems), bit


def test_a_damaged_channel_record_yields_to_the_summary_copy(small):
    """The frames channel's topic damaged in the data section: the CRC-validated summary copy is
    used (all frames read, the damage named); without a summary: a one-line typed error."""
    raw = small.raw
    at = raw.index(b"/jerboa/can/frames") + 9  # the data section's Channel record
    assert at < small.data_end
    got = read_case(flip(raw, at, 1), None, "topic")
    assert len(got.frames) == len(small.truth)
    assert_faithful(got.frames, small.truth, "topic")
    assert any("differs from the summary" in p for p in got.problems), got.problems
    err = read_case(flip(raw, at, 1)[: small.records[-3][0]], None, "topic, no summary")
    assert isinstance(err, InputFormatError) and "not a Jerboa Lab recording" in str(err)


def test_a_chunk_lost_to_framing_damage_is_named_from_the_summary(small):
    off = [o for o, op, _ in small.records if op == 0x06][3]
    bad = bytearray(small.raw)
    bad[off] = 0x00  # an impossible opcode: the chunk cannot be read
    got = read_case(bytes(bad), None, "opcode 0")
    assert any("corrupt record framing" in p for p in got.problems), got.problems
    assert any("chunk index" in p and str(off) in p for p in got.problems), got.problems
    s = assert_faithful(got.frames, small.truth, "opcode 0")
    assert 0 < len(s) < len(small.truth)


@pytest.mark.parametrize("compression", ["lz4", ""])
def test_other_compressions_survive_flips_and_cuts(compression, tmp_path):
    rec = make_rec(1500, 0.5, compression)
    rng = np.random.default_rng(2)
    for pos in rng.integers(0, len(rec.raw), 40).tolist():
        check_flipped(rec, flip(rec.raw, pos, int(rng.integers(8))), tmp_path, pos)
    for off, _, _ in rec.records[::3]:
        check_truncated(rec, off + 5, tmp_path)


# ------------------------------------------------------------------------------ absurd lengths


HUGE = (2**62, 2**63 - 1, 2**63, 2**64 - 1)


def bounded_read(data: bytes, tmp: Path, where: object, limit_bytes: int) -> object:
    tracemalloc.start()
    try:
        got = read_case(data, tmp, where)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < limit_bytes, (where, f"peak {peak / 1e6:.0f} MB")
    return got


def test_length_fields_claiming_exabytes_allocate_nothing_of_the_sort(small, tmp_path):
    """Record lengths, chunk sizes and string/array lengths set to ~2^63 are never allocated."""
    raw = small.raw
    limit = 20 * len(raw) + 8_000_000
    targets = []
    for off, op, _ in small.records[1:]:
        targets.append(("record length", op, off + 1, 8))
        if op == 0x06:
            f = chunk_fields(raw, off)
            targets += [
                ("uncompressed_size", op, f["uncompressed_size"], 8),
                ("data_len", op, f["data_len"], 8),
                ("compression string length", op, f["compression"], 4),
            ]
        if op in (0x03, 0x04, 0x0C, 0x09):  # schema, channel, metadata, attachment: a string length
            targets.append(
                (
                    "first string length",
                    op,
                    off + 9 + (2 if op in (3, 4) else 0) + (16 if op == 9 else 0),
                    4,
                )
            )
    for what, op, at, width in targets:
        for v in HUGE:
            bad = bytearray(raw)
            bad[at : at + width] = (v % (1 << (8 * width))).to_bytes(width, "little")
            got = bounded_read(bytes(bad), tmp_path, (what, op, at, v), limit)
            if not isinstance(got, Exception):
                assert_faithful(got.frames, small.truth, (what, at))
                assert got.problems, (what, at)


def test_huge_uncompressed_size_in_every_compression(tmp_path):
    for comp in ("zstd", "lz4", ""):
        rec = make_rec(1500, 0.5, comp)
        off = next(off for off, op, _ in rec.records if op == 0x06)
        f = chunk_fields(rec.raw, off)
        for v in HUGE:
            bad = bytearray(rec.raw)
            bad[f["uncompressed_size"] : f["uncompressed_size"] + 8] = v.to_bytes(8, "little")
            got = bounded_read(bytes(bad), tmp_path, (comp, v), 20 * len(rec.raw) + 8_000_000)
            assert not isinstance(got, Exception), (comp, v, got)
            assert_faithful(got.frames, rec.truth, (comp, v))
            assert any(f"chunk at byte {off}" in p for p in got.problems), got.problems


def test_third_party_reader_survives_the_same_damage(small, tmp_path):
    """read_mcap (what `info` and `load` use) on flipped and cut files: frames or a typed error."""
    rng = np.random.default_rng(23)
    for pos in rng.integers(0, len(small.raw), 40).tolist():
        got = read_case(flip(small.raw, pos, int(rng.integers(8))), tmp_path, pos, read_mcap)
        if not isinstance(got, Exception):
            assert_faithful(got.frames, small.truth, pos)
    for cut in rng.integers(0, len(small.raw), 20).tolist():
        got = read_case(small.raw[:cut], tmp_path, cut, read_mcap)
        if not isinstance(got, Exception):
            assert_faithful(got.frames, small.truth, cut)
            assert got.truncated


# ------------------------------------------------------------------------------ the CLI


def run_info(path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "jerboa_lab", "info", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )


@pytest.mark.slow
def test_info_on_damaged_files_warns_and_exits_cleanly(small, tmp_path):
    raw = small.raw
    chunks = [off for off, op, _ in small.records if op == 0x06]
    mid = chunks[len(chunks) // 2]
    cases: dict[str, tuple[bytes, str | None, tuple[int, ...]]] = {
        "cut-mid-record": (raw[: mid + 7], "truncated", (0,)),
        "cut-in-summary": (raw[: small.data_end + 30], "summary", (0,)),
        "flip-in-chunk": (flip(raw, chunk_fields(raw, mid)["data"] + 40, 3), "chunk at byte", (0,)),
        "huge-length": (
            raw[: mid + 1] + (2**63).to_bytes(8, "little") + raw[mid + 9 :],
            "corrupt record framing",
            (0,),
        ),
        "before-any-chunk": (raw[: chunks[0] - 3], None, (0, 1)),
        "cut-in-header": (raw[:12], None, (1,)),
        "not-mcap": (b"hello, world\n" * 4, None, (1,)),
        "empty": (b"", None, (1,)),
    }
    for name, (data, needle, codes) in cases.items():
        p = tmp_path / f"{name}.mcap"
        p.write_bytes(data)
        r = run_info(p)
        assert "Traceback" not in r.stderr and "internal error" not in r.stderr, (name, r.stderr)
        assert r.returncode in codes, (name, r.returncode, r.stdout, r.stderr)
        if r.returncode == 1:
            lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
            assert len(lines) == 1 and lines[0].startswith("jerboa-lab: error:"), (name, r.stderr)
            assert str(p) in lines[0], (name, lines)
        else:
            warn = [ln for ln in r.stdout.splitlines() if ln.startswith("problem")]
            assert warn, (name, r.stdout)
            if needle:
                assert any(needle in ln for ln in warn), (name, r.stdout)


# ------------------------------------------------------------------------------ kill -9


WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.model.frames import FrameBatch
    from jerboa_lab.ingest.mcap import RecordingWriter

    w = RecordingWriter(sys.argv[1], load_profile(), chunk_s=0.05)
    i = 0
    while True:  # as fast as it can: the kill lands mid-write at a random place
        n = int(sys.argv[2])
        t = 1.765e9 + (i + np.arange(n)) * 1e-4
        data = np.zeros((n, 8), np.uint8)
        data[:, :4] = (i + np.arange(n, dtype='<u4')).view(np.uint8).reshape(n, 4)
        data[:, 4] = 0x5A
        w.write_frames(FrameBatch.from_arrays(t, 0x123, data))
        i += n
        if i == n:
            print("started", flush=True)
    """
)


@pytest.mark.slow
@pytest.mark.parametrize("delay_s,batch", [(0.3, 200), (0.9, 2000), (1.7, 7000)])
def test_writer_killed_mid_write(tmp_path, delay_s, batch):
    path = tmp_path / "killed.mcap"
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(path), str(batch)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "started"
        time.sleep(delay_s)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    size = path.stat().st_size
    got = read_case(path.read_bytes(), tmp_path, ("killed", delay_s))
    assert not isinstance(got, Exception), got
    assert got.truncated and any("truncated" in p for p in got.problems), got.problems
    assert got.bytes_total == size and 0 < got.bytes_recovered <= size
    n = len(got.frames)
    assert n > 0
    s = serials(got.frames)
    assert np.array_equal(s, np.arange(n))  # a gapless prefix, in order
    assert np.array_equal(got.frames.t, 1.765e9 + np.arange(n) * 1e-4)
    assert (got.frames.data[:, 4] == 0x5A).all() and (got.frames.arb_id == 0x123).all()
    assert got.profile().name == "jerboa-boom-v1"
