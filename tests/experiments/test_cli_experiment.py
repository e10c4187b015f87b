"""``jerboa-lab experiment``: the files it writes, the overwrite rule, --dpi, and --logs on the
sim's own recordings giving back the sim path's numbers."""

from __future__ import annotations

import json

import pytest

from jerboa_lab.cli import main


def _png_width(path) -> int:
    import matplotlib.image as mpimg

    return int(mpimg.imread(path).shape[1])


@pytest.fixture(scope="module")
def planar_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp")
    args = ["experiment", "planar-failure", "--seeds", "2", "--duration", "3", "--jobs", "1",
            "--keep-runs", "--no-progress", "-o", str(out)]  # fmt: skip
    assert main(args) == 0
    return out


def test_writes_figure_page_and_claim_table(planar_runs):
    for suffix in (".png", ".pdf", ".html", ".csv", ".md", ".json"):
        assert (planar_runs / f"planar-failure{suffix}").stat().st_size > 0
    md = (planar_runs / "planar-failure.md").read_text()
    assert "fails after about 10 strides" in md  # the paper's statement beside the measurement
    assert sorted(p.name for p in (planar_runs / "runs" / "planar-failure").iterdir()) == [
        "planar-aft-seed0.mcap", "planar-aft-seed1.mcap",
        "point-mass-aft-seed0.mcap", "point-mass-aft-seed1.mcap",
    ]  # fmt: skip


def test_refuses_to_overwrite_without_force(planar_runs, capsys):
    args = ["experiment", "planar-failure", "--seeds", "1", "--duration", "1", "--no-progress",
            "-o", str(planar_runs)]  # fmt: skip
    assert main(args) == 1
    assert "--force" in capsys.readouterr().err


def test_logs_reproduce_the_sim_numbers_at_the_stated_dpi(planar_runs, tmp_path):
    again = tmp_path / "again"
    args = ["experiment", "planar-failure", "--logs", str(planar_runs / "runs"), "--jobs", "1",
            "--no-progress", "--dpi", "100", "-o", str(again)]  # fmt: skip
    assert main(args) == 0
    sim = json.loads((planar_runs / "planar-failure.json").read_text())["bodies"]
    logs = json.loads((again / "planar-failure.json").read_text())["bodies"]
    assert set(sim) == set(logs) == {"planar", "point-mass"}  # grouped by the files' metadata
    for body in sim:
        assert sorted(sim[body]["strides"]) == sorted(logs[body]["strides"])
        assert sorted(sim[body]["fell"]) == sorted(logs[body]["fell"])
    w200, w100 = (
        _png_width(planar_runs / "planar-failure.png"),
        _png_width(again / "planar-failure.png"),
    )
    assert w200 / w100 == pytest.approx(2.0, rel=0.03)  # savefig got the dpi
