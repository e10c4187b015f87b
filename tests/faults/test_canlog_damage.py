"""Damaged CAN logs: a cut last line, a flipped bit, a garbage line, a byte gone from an ASC line.

Each fault is made the way a lab meets it (a killed ``candump -L > file`` leaves a cut last
line; a bad disk flips a bit; a merged file gets a stray line). The good frames around the damage
must come back bit-identical, the damaged lines must be named by number and never decoded with
a guessed DLC, and ``strict`` must restore all-or-nothing.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.errors import InputFormatError, TruncatedFileError
from jerboa_lab.ingest import read_frames
from jerboa_lab.ingest.canlog import parse_candump_line, read_log, write_log
from jerboa_lab.model.frames import FrameBatch

T0 = 1_700_000_000.0


def counted_frames(n: int) -> FrameBatch:
    """Frames whose first 4 data bytes are their index: which ones survived is then exact."""
    t = T0 + np.arange(n) * 1e-3
    data = np.zeros((n, 8), np.uint8)
    data[:, :4] = np.arange(n, dtype="<u4").view(np.uint8).reshape(n, 4)
    data[:, 4:] = 0xA5
    return FrameBatch(
        t, np.full(n, 0x120, np.uint32), np.full(n, 8, np.uint8), data, np.zeros(n, np.uint8)
    )


def index_of(fb: FrameBatch) -> np.ndarray:
    return fb.data[:, :4].copy().view("<u4")[:, 0]


def flip_bit(line: str, col: int) -> str:
    """Flip bit 6 of one character: a hex digit becomes a letter or control code beyond 'F'."""
    return line[:col] + chr(ord(line[col]) ^ 0x40) + line[col + 1 :]


@pytest.fixture
def candump(tmp_path: Path) -> tuple[Path, FrameBatch]:
    fb = counted_frames(2000)
    path = tmp_path / "run.log"
    write_log(path, fb)
    return path, fb


def test_cut_flipped_and_garbage_lines_are_skipped_named_and_the_rest_kept(candump):
    path, fb = candump
    lines = path.read_text().splitlines(keepends=True)
    assert len(lines) == 2000
    # line 101 (frame 100): one bit flipped in its data; line 1001: a garbage line inserted after
    # frame 999; the last frame's line cut after its timestamp's first digits (a killed candump)
    lines[100] = flip_bit(lines[100], lines[100].index("#") + 3)
    lines.insert(1000, "\x00\x13garbage ~~ not a frame\n")
    lines[-1] = "(1700000"
    path.write_text("".join(lines))

    frames, info = read_log(path)
    kept = index_of(frames)
    assert kept.tolist() == [i for i in range(1999) if i != 100]
    # the good frames are bit-identical to what was written
    ref = fb.take(kept)
    assert np.array_equal(frames.data, ref.data) and np.array_equal(frames.dlc, ref.dlc)
    np.testing.assert_allclose(frames.t, ref.t, atol=1e-6, rtol=0)
    assert info.damaged_lines == 2
    assert [d.lineno for d in info.damaged] == [101, 1001]
    assert "non-hex" in info.damaged[0].reason
    assert info.truncated and info.truncated_line is not None
    assert info.truncated_line.lineno == 2001 and info.truncated_line.text == "(1700000"
    text = " ".join(info.problems)
    assert "line 101" in text and "line 1001" in text and "2 of 2001 lines" in text
    assert "truncated" in text and "line 2001" in text

    # through the generic reader too: truncation and damage reach ReadInfo
    _, ri = read_frames(path)
    assert ri.truncated and ri.recovered == "1998 frames, lines 1-2000"
    assert any("line 1001" in p for p in ri.problems)


def test_a_line_cut_inside_its_data_is_never_decoded_with_a_guessed_dlc(candump):
    """A cut after an even number of digits would parse as a shorter frame: it must not."""
    path, _ = candump
    text = path.read_text()
    last = text.rstrip("\n").rsplit("\n", 1)[1]
    cut = last[: last.index("#") + 5]  # ID#1122: looks like a complete 2-byte frame
    assert parse_candump_line(cut)[2] == 2  # as a line on its own it would be DLC 2
    path.write_text(text[: len(text) - len(last) - 1] + cut)
    frames, info = read_log(path)
    assert len(frames) == 1999 and set(frames.dlc.tolist()) == {8}
    assert info.truncated and info.damaged_lines == 0


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("(1.0) can0 123#1122334", "odd number of hex digits"),
        ("(1.0) can0 123#112233445566778899", "at most 8"),
        ("(1.0) can0 12#11", "3 or 8"),
        ("(1.0) can0 923#11", "above 7FF"),
        ("(1.0) can0 123#11G2", "non-hex"),
        ("(1.0) can0 123R11", "not '(TIME)"),
        ("(1.0) can0 123##111223", "odd number"),
        ("(1.0) can0 123##111223344556677889900", "not a CAN FD length"),
    ],
)
def test_malformed_candump_lines_name_their_fault(tmp_path, line, reason):
    path = tmp_path / "x.log"
    path.write_text(f"(0.5) can0 100#00\n{line}\n(1.5) can0 101#01\n")
    frames, info = read_log(path)
    assert frames.arb_id.tolist() == [0x100, 0x101]
    assert info.damaged_lines == 1 and info.damaged[0].lineno == 2
    assert reason in info.damaged[0].reason
    with pytest.raises(InputFormatError, match=r"x\.log: line 2: cannot parse"):
        read_log(path, strict=True)


def test_strict_restores_all_or_nothing(candump):
    path, _ = candump
    text = path.read_text()
    path.write_text(text[: len(text) - 20])  # cut inside the last line
    with pytest.raises(TruncatedFileError, match=r"run\.log: line 2000: the file ends inside"):
        read_log(path, strict=True)
    with pytest.raises(TruncatedFileError):
        read_frames(path, strict=True)
    frames, info = read_log(path)
    assert len(frames) == 1999 and info.truncated


def test_asc_line_with_a_data_byte_missing_is_skipped_not_shortened(tmp_path):
    fb = counted_frames(300)
    path = tmp_path / "run.asc"
    write_log(path, fb)
    lines = path.read_text().splitlines(keepends=True)
    frame_lines = [i for i, ln in enumerate(lines) if " Rx " in ln]
    assert len(frame_lines) == 300
    i = frame_lines[50]
    toks = lines[i].split(" ")
    k = toks.index("8")  # the DLC; drop the first data byte after it
    lines[i] = " ".join(toks[: k + 1] + toks[k + 2 :])
    j = frame_lines[200]
    lines[j] = lines[j].replace(" Rx ", " Rx \ufffd ", 1)  # a corrupted byte (invalid UTF-8)
    last = frame_lines[-1]
    lines[last] = lines[last][:30]  # the last frame line cut, no end-of-line
    del lines[last + 1 :]
    lines.insert(frame_lines[250], "%%%% garbage %%%%\n")
    path.write_text("".join(lines))
    frames, info = read_log(path)
    kept = index_of(frames).tolist()
    assert kept == [k for k in range(299) if k not in (50, 200)]
    assert set(frames.dlc.tolist()) == {8}
    assert info.damaged_lines == 3
    assert [d.lineno for d in info.damaged] == [i + 1, j + 1, frame_lines[250] + 1]
    assert "DLC 8 but 7 data bytes" in info.damaged[0].reason
    assert info.truncated
    with pytest.raises(InputFormatError, match=f"line {i + 1}"):
        read_log(path, strict=True)


def test_a_file_of_nothing_but_damage_is_still_an_error(tmp_path):
    path = tmp_path / "junk.log"
    path.write_text("hello\nworld\n")
    with pytest.raises(InputFormatError, match=r"junk\.log: line 1: cannot parse 'hello'"):
        read_log(path)


@pytest.mark.slow
def test_info_reads_a_damaged_log_and_strict_refuses_it(candump):
    path, _ = candump
    lines = path.read_text().splitlines(keepends=True)
    lines[10] = flip_bit(lines[10], lines[10].index("#") + 1)
    lines[-1] = "(1700000"
    path.write_text("".join(lines))
    cmd = [sys.executable, "-m", "jerboa_lab", "info", str(path)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "1998" in r.stdout and "line 11" in r.stdout and "line 2000" in r.stdout
    r = subprocess.run([*cmd, "--strict"], capture_output=True, text=True)
    assert r.returncode == 1
    assert "line 11" in r.stderr and "Traceback" not in r.stderr


def test_python_can_csv_rows_with_a_wrong_dlc_or_garbage_are_skipped(tmp_path):
    import can

    fb = counted_frames(100)
    path = tmp_path / "run.csv"
    w = can.CSVWriter(str(path))
    for m in fb.to_messages():
        w.on_message_received(m)
    w.stop()
    lines = path.read_text().splitlines(keepends=True)  # a header, then frame i on line i + 2
    lines[6] = lines[6].replace(",8,", ",7,")  # frame 5: DLC 7, 8 bytes of data
    lines[10] = "garbage\n"  # frame 9
    lines[-1] = lines[-1][:15]  # frame 99, cut
    path.write_text("".join(lines))
    frames, info = read_log(path)
    assert index_of(frames).tolist() == [i for i in range(99) if i not in (5, 9)]
    assert [d.lineno for d in info.damaged] == [7, 11]
    assert "DLC 7 but 8 data bytes" in info.damaged[0].reason
    assert info.truncated and info.truncated_line.lineno == 101
    with pytest.raises(InputFormatError, match="line 7"):
        read_log(path, strict=True)
