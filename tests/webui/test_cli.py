"""The demo and dashboard commands: arguments, errors as messages, a short real demo run."""

from __future__ import annotations

import re
import socket
import subprocess
import sys

import pytest

from jerboa_lab.cli import main
from jerboa_lab.webui.server import free_port


def test_taken_port_is_a_clear_error(capsys):
    port = free_port()
    s = socket.socket()
    s.bind(("127.0.0.1", port))
    s.listen()
    try:
        rc = main(["demo", "--port", str(port), "--no-record"])
    finally:
        s.close()
    err = capsys.readouterr().err
    assert rc == 1
    assert f"port {port} on 127.0.0.1 is already in use" in err and "Traceback" not in err


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["dashboard"], "give --can SPEC, --replay FILE.mcap or --compare"),
        (["dashboard", "--replay", "nope.mcap", "--record", "x.mcap"], "--record needs --can"),
        (["dashboard", "--replay", "does-not-exist.mcap"], "no such recording"),
        (["demo", "--duration", "-1"], "--duration must be positive"),
        (["demo", "--body", "hexapod", "--port", "1"], "unknown body"),
    ],
)
def test_bad_arguments_are_messages(capsys, argv, msg):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 1 and msg in err, err


def test_help_teaches_the_safety_rules(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    out = capsys.readouterr().out
    assert "does not replace the robot's hardware kill switch" in out
    assert "127.0.0.1" in out and "--token" in out and "--duration" in out
    with pytest.raises(SystemExit):
        main(["dashboard", "--help"])
    out = capsys.readouterr().out
    assert "--replay" in out and "--compare" in out and "--host" in out


@pytest.mark.slow
def test_demo_runs_and_exits_after_duration(tmp_path):
    port = free_port()
    rec = tmp_path / "demo.mcap"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "jerboa_lab",
            "demo",
            "--port",
            str(port),
            "--duration",
            "6",
            "--record",
            str(rec),
            "--token",
            "fixed-token-123",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    assert f"http://127.0.0.1:{port}" in p.stdout
    assert re.search(r"control token:\s+fixed-token-123", p.stdout)
    assert "does not replace the robot's hardware kill switch" in p.stdout
    from jerboa_lab.ingest.mcap import read_recording
    from jerboa_lab.model.frames import FrameFlags
    from jerboa_lab.model.profile import load_profile

    prof = load_profile()
    recording = read_recording(rec)
    fr = recording.frames
    kinds = [e.kind for e in recording.events]
    assert "control_arm" in kinds  # the dashboard logs control actions into the session MCAP
    tx = (fr.flags & FrameFlags.TX) != 0
    sent = {prof.codec.by_id[int(i)].name for i in set(fr.arb_id[tx].tolist())}
    assert sent == {"LabHeartbeat", "Arm"}  # the demo arms its robot and keeps it alive
    assert int((fr.arb_id == prof.frame_id("Boom")).sum()) > 1000  # the robot was on the bus


@pytest.mark.slow
def test_replay_and_compare_start_and_stop(tmp_path):
    rec = tmp_path / "run.mcap"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "jerboa_lab",
            "sim",
            "--body",
            "point-mass",
            "--duration",
            "4",
            "-o",
            str(rec),
        ],
        check=True,
        capture_output=True,
        timeout=180,
    )
    for extra in (["--replay", str(rec), "--speed", "2"], ["--compare", str(rec)]):
        port = free_port()
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "jerboa_lab",
                "dashboard",
                *extra,
                "--port",
                str(port),
                "--duration",
                "3",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert p.returncode == 0, p.stderr
        assert f"http://127.0.0.1:{port}" in p.stdout and "read-only" in p.stdout
