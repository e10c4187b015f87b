"""Batch commands on damaged inputs say, per input, how much was lost (never a silent table).

A simulated 20 s recording loses 80 % of its chunks of CAN frames to bit flips (what a bad disk
or a bad copy does); a candump log of the same run loses its last line to a killed logger.
``strides``, ``report``, ``info`` and ``convert`` must each name the input and the share lost.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from jerboa_lab.ingest.mcap import FRAMES_TOPIC, read_recording, scan_mcap


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "jerboa_lab", *args], capture_output=True, text=True, timeout=600
    )


@pytest.fixture(scope="module")
def damaged(tmp_path_factory) -> tuple[Path, Path, int]:
    d = tmp_path_factory.mktemp("damaged")
    good = d / "run.mcap"
    r = cli("sim", "--body", "planar", "--duration", "20", "-o", str(good), "--no-progress")
    assert r.returncode == 0, r.stderr
    scan = scan_mcap(good)
    fid = next(c.id for c in scan.channels.values() if c.topic == FRAMES_TOPIC)
    framed = [c for c in scan.chunks if c.channel_ids is not None and fid in c.channel_ids]
    scan.close()
    data = bytearray(good.read_bytes())
    lost = [c for i, c in enumerate(framed) if i % 5]  # 4 of every 5 frame chunks
    for c in lost:
        data[c.data_start + c.data_len // 2] ^= 0x04
    bad = d / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = d / "run.log"
    assert cli("convert", str(good), "-o", str(log)).returncode == 0
    text = log.read_text()
    log.write_text(text[: len(text) - 9])  # a killed `candump -L > run.log`: last line cut
    return bad, log, round(100 * len(lost) / len(framed))


@pytest.mark.slow
def test_strides_and_report_name_the_damage_and_how_much(damaged, tmp_path):
    bad, log, pct = damaged
    assert pct == 80
    rec = read_recording(bad)
    assert rec.problems[0].endswith(f"({pct} %), {len(rec.frames)} frames read")
    r = cli("strides", str(bad), str(log), "-o", str(tmp_path / "s.csv"), "--no-progress",
            "--no-verdicts")  # fmt: skip
    assert r.returncode == 2, r.stderr  # partial: built, but not from whole inputs
    err = r.stderr
    assert f"{bad}: warning: " in err and f"chunks of CAN frames lost ({pct} %)" in err
    assert f"{log}: warning: " in err and "truncated" in err and "ends inside line" in err
    r = cli("report", str(bad), "-o", str(tmp_path / "r.html"), "--no-progress")
    assert r.returncode == 2, r.stderr
    assert f"chunks of CAN frames lost ({pct} %)" in r.stderr
    assert f"({pct} %)" in (tmp_path / "r.html").read_text()
    r = cli("strides", str(log), "--strict", "--no-progress", "--no-verdicts")
    assert r.returncode == 1 and "the file ends inside" in r.stderr


@pytest.mark.slow
def test_info_and_convert_name_the_damage(damaged, tmp_path):
    bad, log, pct = damaged
    r = cli("info", str(bad))
    assert r.returncode == 0 and f"chunks of CAN frames lost ({pct} %)" in r.stdout
    r = cli("convert", str(bad), "-o", str(tmp_path / "t.csv"))
    assert r.returncode == 0 and f"({pct} %)" in r.stdout
    r = cli("convert", str(log), "-o", str(tmp_path / "f.mcap"))
    assert r.returncode == 0 and "ends inside line" in r.stdout
    r = cli("convert", str(log), "-o", str(tmp_path / "g.mcap"), "--strict")
    assert r.returncode == 1 and "the file ends inside" in r.stderr
