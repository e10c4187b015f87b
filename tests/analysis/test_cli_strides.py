"""`jerboa-lab strides` on real files written by `jerboa-lab sim` (MCAP and candump)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jerboa_lab.cli import main
from jerboa_lab.model.strides import STRIDE_COLUMNS
from tests.analysis.simdata import match

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("logs")
    (d / "sub").mkdir()
    assert (
        main(
            [
                "sim",
                "--body",
                "point-mass",
                "--duration",
                "6",
                "--seed",
                "2",
                "-o",
                str(d / "pm.mcap"),
            ]
        )
        == 0
    )
    assert (
        main(["sim", "--body", "vertical", "--duration", "6", "-o", str(d / "sub" / "v.log")]) == 0
    )
    return d


def test_folder_to_csv_matches_truth(logs: Path, capsys) -> None:
    out = logs / "strides.csv"
    assert main(["strides", str(logs), "-o", str(out), "--jobs", "2", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "2 file(s)" in text and "verdict" in text
    df = pd.read_csv(out, keep_default_na=False, na_values=[""])
    assert set(STRIDE_COLUMNS) <= set(df.columns)
    assert set(Path(f).name for f in df["file"]) == {"pm.mcap", "v.log"}
    pm = df[df["file"].map(lambda f: Path(f).name == "pm.mcap")]
    assert len(pm) >= 20 and pm["valid"].all()
    for name in ("v.log",):  # the simulator writes its ground truth next to CAN logs
        sub = df[df["file"].map(lambda f, n=name: Path(f).name == n)].reset_index(drop=True)
        gt = pd.read_parquet(logs / "sub" / (name + ".truth.parquet"))
        i, j = match(sub, gt)
        assert len(i) == len(sub) == len(gt)
        err = np.abs(sub["t_td"].to_numpy()[i] - gt["t_td"].to_numpy()[j])
        assert np.median(err) <= 1e-3
        assert (sub["stride"].to_numpy() == np.arange(len(sub))).all()


def test_glob_parquet_and_dataset(logs: Path) -> None:
    pq = logs / "s.parquet"
    assert (
        main(
            [
                "strides",
                str(logs / "**" / "*.log"),
                "-o",
                str(pq),
                "--jobs",
                "1",
                "--no-progress",
                "--no-verdicts",
            ]
        )
        == 0
    )
    df = pd.read_parquet(pq)
    assert df["file"].map(lambda f: Path(f).name).eq("v.log").all()
    ds = logs / "dataset"
    assert main(["strides", str(logs), "-o", str(ds), "--no-progress", "--no-verdicts"]) == 0
    back = pd.read_parquet(ds)
    assert len(back) > len(df) and back["file"].nunique() == 2


def test_jobs_do_not_change_the_results(logs: Path, capsys) -> None:
    """One process or a pool (whose workers also compute the verdicts' predictions): the same
    table and the same verdicts, file order kept."""
    tables, texts = [], []
    for jobs in ("1", "2"):
        out = logs / f"jobs{jobs}.parquet"
        assert main(["strides", str(logs), "-o", str(out), "--jobs", jobs, "--no-progress"]) == 0
        tables.append(pd.read_parquet(out))
        texts.append(capsys.readouterr().out.replace(str(out), "OUT"))
    pd.testing.assert_frame_equal(tables[0], tables[1])
    assert texts[0] == texts[1] and "stable" in texts[0]
    names = [Path(f).name for f in tables[0]["file"].unique()]
    assert names == ["pm.mcap", "v.log"]  # expand_inputs' sorted order, not completion order


def test_robot_events_and_fit_leg(logs: Path, capsys) -> None:
    out = logs / "robot.csv"
    args = [
        "strides",
        str(logs / "pm.mcap"),
        "-o",
        str(out),
        "--events",
        "robot",
        "--fit-leg",
        "--no-progress",
    ]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "leg omega" in text
    omega = float(text.split("leg omega = ")[1].split()[0])
    assert omega == pytest.approx(30.0, rel=0.1)  # the simulator's leg
    df = pd.read_csv(out)
    assert (df["events"] == "robot").all()


def test_errors_are_messages(tmp_path: Path, capsys) -> None:
    assert main(["strides", str(tmp_path / "missing.mcap"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "no such file" in err and "Traceback" not in err
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap at all")
    assert main(["strides", str(bad), "--no-progress"]) == 1
    assert "bad.mcap" in capsys.readouterr().err


def test_report_cli(logs: Path, capsys) -> None:
    out = logs / "report.html"
    assert main(["report", str(logs), "-o", str(out), "--no-progress", "--jobs", "1"]) == 0
    text = out.read_text()
    assert text.count("data:image/png;base64,") == 2 and "point-mass" in text and "vertical" in text
    assert "stable" in capsys.readouterr().out
    png = logs / "fig.png"
    assert (
        main(["report", str(logs / "pm.mcap"), "-o", str(png), "--align", "phase", "--no-progress"])
        == 0
    )
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["report", str(logs), "-o", str(out), "--no-progress"]) == 1  # exists
    assert "exists; pass --force" in capsys.readouterr().err
    args = ["report", str(logs), "-o", str(out), "--group-by", "nosuch", "--no-progress", "-f"]
    assert main(args) == 1
    assert "no such stride-table column" in capsys.readouterr().err
