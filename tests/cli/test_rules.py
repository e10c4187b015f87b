"""The rules of docs/cli.md: one overwrite rule, exit codes, progress on stderr, messages."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from jerboa_lab.cli import build_parser, main
from tests.cli.conftest import run_cli

WRITERS = {
    "strides": ["{inp}", "-o", "{out}.csv"],
    "report": ["{inp}", "-o", "{out}.html"],
    "export": ["{inp}", "--rrd", "{out}.rrd"],
    "sim": ["-o", "{out}.mcap", "--duration", "1"],
    "convert": ["{inp}", "-o", "{out}.csv"],
    "calibrate": ["--from", "{inp}", "-o", "{out}.toml"],
    "record": ["--can", "virtual:overwrite-rule", "-o", "{out}.mcap"],
    "demo": ["--record", "{out}.mcap", "--duration", "1"],
    "dashboard": [
        "--can",
        "virtual:overwrite-rule-dash",
        "--record",
        "{out}.mcap",
        "--duration",
        "1",
    ],
}
LIVE = ("record", "demo", "dashboard")  # live commands: no progress bar to switch off


@pytest.mark.parametrize("cmd", sorted(WRITERS))
def test_an_existing_output_is_refused_without_force(cmd, tmp_path, capsys) -> None:
    inp = tmp_path / "in.mcap"
    inp.write_bytes(b"not read: the refusal comes first")
    argv = [a.format(inp=inp, out=tmp_path / "out") for a in WRITERS[cmd]]
    (out,) = [Path(a) for a in argv if Path(a).name.startswith("out.")]
    out.write_bytes(b"precious")
    code, _, err = run_cli(capsys, cmd, *argv, *(["--no-progress"] if cmd not in LIVE else []))
    assert code == 1, err
    assert f"{out} exists; pass --force to replace it" in err
    assert out.read_bytes() == b"precious"


def test_bad_command_lines_exit_1_not_2(capsys) -> None:
    """2 means partial; a usage error is an error."""
    assert main(["strides"]) == 1
    assert main(["info", "--no-such-option", "x.mcap"]) == 1
    assert main(["no-such-command"]) == 1
    capsys.readouterr()


LONG = {
    "strides": ["x.mcap"],
    "report": ["x.mcap", "-o", "r.html"],
    "info": ["x.mcap"],
    "export": ["x.mcap", "--rrd", "x.rrd"],
    "convert": ["x.mcap", "-o", "x.csv"],
    "calibrate": ["--from", "x.mcap", "-o", "c.toml"],
    "inertia": ["x.mcap"],
    "sim": ["-o", "x.mcap"],
}


@pytest.mark.parametrize("cmd", sorted(LONG))
def test_every_long_command_takes_no_progress(cmd) -> None:
    args = build_parser(cmd).parse_args([cmd, *LONG[cmd], "--no-progress"])
    assert args.no_progress is True


@pytest.mark.slow
def test_stdout_stays_parseable_with_progress_on(runs, capsys) -> None:
    code, out, err = run_cli(capsys, "info", runs["a"], "--json")
    assert code == 0 and json.loads(out)["frames"] > 1000
    code, out, err = run_cli(capsys, "strides", runs["a"], runs["b"], "--no-verdicts")
    assert code == 0
    assert "file/s" in err and "\r" in err  # the bar ran, on stderr ...
    assert "\r" not in out and "file/s" not in out  # ... and stdout is the summary alone
    assert re.match(r"2 file\(s\), \d+ strides \(\d+ valid\)\n", out)


def test_a_path_is_named_once(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"garbage")
    code, _, err = run_cli(capsys, "strides", bad, "--no-progress")
    assert code == 1 and err.count("bad.mcap") == 1, err


def test_info_on_a_folder_says_what_to_give(tmp_path, capsys) -> None:
    (tmp_path / "day1").mkdir()
    log = tmp_path / "day1" / "run.log"
    log.write_text("(1700000000.000000) can0 123#00\n")
    code, _, err = run_cli(capsys, "info", tmp_path)
    assert code == 1
    assert "is a folder of 1 log file(s)" in err and f"jerboa-lab info {log}" in err
    code, _, err = run_cli(capsys, "info", tmp_path / "day1" / "..")
    assert code == 1 and "folder" in err


@pytest.mark.slow
def test_the_library_names_no_flag_and_the_cli_adds_it(runs, tmp_path, capsys) -> None:
    """A log without the robot's mode, segmented with the robot's events."""
    from jerboa_lab.analysis.strides import analyze
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.ingest import load, read_frames
    from jerboa_lab.ingest.canlog import write_log
    from jerboa_lab.model.profile import load_profile

    frames, _ = read_frames(runs["a"])
    keep = frames.arb_id != load_profile().frame_id("ControllerState")
    log = tmp_path / "nomode.log"
    write_log(log, frames.take(keep))
    with pytest.raises(ConfigError) as e:
        analyze(load(log), events="robot")
    assert "--" not in str(e.value) and "kinematic" in str(e.value)
    code, _, err = run_cli(capsys, "strides", log, "--events", "robot", "--no-progress")
    assert code == 1 and "(run without --events robot)" in err and err.count("nomode.log") == 1
