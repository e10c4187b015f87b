"""The demo's simulated robot runs in a child process: it never outlives the demo, and every
frame it sends reaches the recording (it holds its clock until the app's bus streams)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jerboa_lab.webui.server import free_port

pytestmark = pytest.mark.slow


def _children(pid: int) -> list[int]:
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        kids += [int(k) for k in text]
    return kids


def _robot_of(pid: int) -> int:
    for k in _children(pid):
        cmd = Path(f"/proc/{k}/cmdline").read_bytes().split(b"\0")
        if b"sim" in cmd and b"--lifeline" in cmd:
            return k
    raise AssertionError(f"no simulated robot among the children of {pid}")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_kill_9_of_the_demo_stops_its_robot(tmp_path):
    cmd = [sys.executable, "-m", "jerboa_lab", "demo", "--no-record", "--duration", "120"]
    cmd += ["--port", str(free_port())]
    log = tmp_path / "demo.log"
    with open(log, "w") as out:
        demo = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 90
        while "Jerboa Lab dashboard:" not in log.read_text():
            assert demo.poll() is None and time.monotonic() < end, log.read_text()[-2000:]
            time.sleep(0.2)
        robot = _robot_of(demo.pid)
        assert "its own process, on socketcand:127.0.0.1:" in log.read_text()
        os.kill(demo.pid, signal.SIGKILL)
        demo.wait(10)
        end = time.monotonic() + 10
        while _alive(robot) and time.monotonic() < end:
            time.sleep(0.1)
        assert not _alive(robot), "the robot kept running after its demo was killed"
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait(10)


def test_every_frame_the_robot_sent_is_received_and_recorded(tmp_path):
    stats, rec = tmp_path / "stats.json", tmp_path / "demo.mcap"
    cmd = [sys.executable, "-m", "jerboa_lab", "demo", "--record", str(rec), "--duration", "6"]
    cmd += ["--port", str(free_port()), "--stats-json", str(stats)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(stats.read_text())
    sent = sum(doc["robot_sent_per_id"].values())
    assert sent == doc["robot_frames_sent"] and sent > 6 * 4000  # ~5,100 frames/s for 6 s
    assert doc["robot_send_errors"] == 0
    from jerboa_lab.ingest.mcap import read_recording
    from jerboa_lab.model.frames import FrameFlags

    fr = read_recording(rec).frames
    rx = (fr.flags & int(FrameFlags.TX)) == 0  # what came from the robot (not the app's own)
    assert int(rx.sum()) == sent  # from its first frame on: none lost, none before the app
