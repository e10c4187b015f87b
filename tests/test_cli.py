"""Every subcommand listed by ``jerboa-lab --help`` exists and teaches with its own --help."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from jerboa_lab.cli import COMMANDS


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_subcommand_module_has_the_interface(name):
    mod = importlib.import_module(f"jerboa_lab.cli.{COMMANDS[name][0]}")
    for attr in ("add_arguments", "run", "DESCRIPTION"):
        assert hasattr(mod, attr), f"jerboa_lab.cli.{COMMANDS[name][0]} lacks {attr}"
    assert "jerboa-lab" in mod.DESCRIPTION  # --help carries an example


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_subcommand_help_runs(name):
    r = subprocess.run(
        [sys.executable, "-m", "jerboa_lab", name, "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert f"jerboa-lab {name}" in r.stdout


def test_unknown_file_is_one_line_error(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "jerboa_lab", "info", str(tmp_path / "nope.mcap")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode != 0
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_sigusr1_prints_stacks_and_sigterm_closes_a_recording_cleanly(tmp_path):
    """SIGUSR1 prints every thread's stack and the session goes on; SIGTERM takes Ctrl-C's
    path: the recorder finishes its file (no truncation)."""
    import signal
    import time

    from jerboa_lab.ingest.mcap import read_recording

    out = tmp_path / "term.mcap"
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "jerboa_lab",
            "record",
            "--can",
            "virtual:term-test",
            "-o",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    p.send_signal(signal.SIGUSR1)
    time.sleep(1.0)
    assert p.poll() is None  # still recording
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert "Traceback" not in err
    assert err.count("(most recent call first)") >= 2  # the main thread and the recorder's
    assert 'File "' in err
    rec = read_recording(out)
    assert not rec.truncated and not rec.problems


@pytest.mark.parametrize("cmd", [["demo"], ["dashboard", "--can", "virtual:refused-port"]])
def test_a_refused_port_leaves_no_recording_behind(tmp_path, cmd):
    # the port is checked before the recording is created: a failed start writes no empty file
    from jerboa_lab.cli import main

    rec = tmp_path / "r.mcap"
    assert main([*cmd, "--port", "0", "--record", str(rec), "--duration", "1"]) == 1
    assert not rec.exists()
