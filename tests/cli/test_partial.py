"""Several inputs, some bad: each bad one named once (stderr and output), the rest used, exit 2."""

from __future__ import annotations

import json

import pandas as pd
import pyarrow.parquet as pq
import pytest

from tests.cli.conftest import run_cli

pytestmark = pytest.mark.slow


def test_report_builds_from_the_good_files(runs, tmp_path, capsys) -> None:
    out = tmp_path / "r.html"
    code, stdout, err = run_cli(capsys, "report", runs["a"], runs["alien"], runs["bad"], "-o", out,
                                "--no-progress", "--jobs", "1")  # fmt: skip
    assert code == 2, err  # today: internal error ValueError (exit 3), nothing written
    assert "internal error" not in err and "Traceback" not in err
    for name in ("alien.log", "bad.mcap"):
        assert err.count(name) == 1, err  # named once, path not repeated
    assert "no frame of the robot profile" in err and "not an MCAP" in err
    page = out.read_text()
    assert "Inputs left out or damaged" in page and "alien.log" in page and "bad.mcap" in page
    assert page.count("data:image/png;base64,") == 2
    assert "1 file(s)" in stdout


def test_strides_names_the_empty_file_and_exits_2(runs, tmp_path, capsys) -> None:
    out = tmp_path / "s.parquet"
    code, stdout, err = run_cli(capsys, "strides", runs["a"], runs["alien"], runs["bad"], "-o", out,
                                "--no-progress", "--no-verdicts")  # fmt: skip
    assert code == 2  # today: the alien file passes silently
    assert err.count("alien.log") == 1 and err.count("bad.mcap") == 1
    assert "2 of 3 input(s) failed or gave none" in stdout
    df = pd.read_parquet(out)
    assert set(df["source_path"]) == {str(runs["a"].resolve())}
    inputs = json.loads(pq.read_schema(out).metadata[b"jerboa_lab.inputs"])
    assert [(d["path"].rsplit("/", 1)[-1], d["status"]) for d in inputs] == [
        ("run.mcap", "ok"),
        ("alien.log", "failed"),  # no frame of the profile: a named failed input (issue 14)
        ("bad.mcap", "failed"),
    ]
    assert "0x7AB 500" in inputs[1]["error"]  # what the log held, with its count
    assert "not an MCAP" in inputs[2]["error"] and "bad.mcap" not in inputs[2]["error"]


def test_dataset_record_names_the_bad_inputs(runs, tmp_path, capsys) -> None:
    ds = tmp_path / "ds"
    code, _, _ = run_cli(capsys, "strides", runs["a"], runs["alien"], "-o", ds, "--no-progress",
                         "--no-verdicts")  # fmt: skip
    assert code == 2
    man = json.loads((ds / "_jerboa_dataset.json").read_text())
    status = {d["path"].rsplit("/", 1)[-1]: d["status"] for d in man["last_write"]["inputs"]}
    assert status == {"run.mcap": "ok", "alien.log": "failed"}
    assert len(man["partitions"]) == 1


def test_no_strides_anywhere_is_an_error(runs, tmp_path, capsys) -> None:
    code, _, err = run_cli(capsys, "report", runs["alien"], "-o", tmp_path / "r.html",
                           "--no-progress")  # fmt: skip
    assert code == 1 and "no strides in any" in err and "internal" not in err
    assert not (tmp_path / "r.html").exists()
