"""``dashboard --compare-catalog LAB.duckdb --where SQL``: a catalogue query chooses Compare's runs.

Two short simulated runs (a planar and a point-mass body) are indexed; the query must select
exactly the run of the asked body, and that run must load in Compare as that body."""

from __future__ import annotations

from pathlib import Path

import pytest

from jerboa_lab.cli import build_parser, main
from jerboa_lab.cli.dashboard import compare_paths
from jerboa_lab.errors import ConfigError

T0 = 1_765_000_000.0


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> tuple[Path, dict[str, Path]]:
    d = tmp_path_factory.mktemp("cmp")
    runs = {}
    for body, seed in (("planar", 1), ("point-mass", 2)):
        out = d / "runs" / f"{body}.mcap"
        out.parent.mkdir(parents=True, exist_ok=True)
        argv = ["sim", "--body", body, "--duration", "1.5", "--seed", str(seed),
                "--start-time", str(T0), "--no-progress", "-o", str(out)]  # fmt: skip
        assert main(argv) == 0
        runs[body] = out
    db = d / "lab.duckdb"
    assert main(["catalog", str(d / "runs"), "-o", str(db), "--jobs", "1", "--no-progress"]) == 0
    return db, runs


def _args(*argv: str):
    return build_parser("dashboard").parse_args(["dashboard", *argv])


@pytest.mark.parametrize("body", ["planar", "point-mass"])
def test_the_query_selects_the_runs_of_that_body(lab, body) -> None:
    db, runs = lab
    got = compare_paths(_args("--compare-catalog", str(db), "--where", f"body='{body}'"))
    assert got == [str(runs[body].resolve())]


def test_no_where_takes_every_run_and_compare_files_come_first(lab) -> None:
    db, runs = lab
    extra = runs["planar"].parent / "elsewhere.mcap"
    got = compare_paths(_args("--compare", str(extra), "--compare-catalog", str(db)))
    assert got == [str(extra)] + sorted(str(p.resolve()) for p in runs.values())


def test_the_chosen_run_loads_in_compare_as_its_body(lab) -> None:
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.webui.compare import entry_from_telemetry
    from jerboa_lab.webui.replay import load_recording_telemetry

    db, _ = lab
    (path,) = compare_paths(_args("--compare-catalog", str(db), "--where", "body='point-mass'"))
    prof = load_profile()
    tel, _rec = load_recording_telemetry(path, prof)
    e = entry_from_telemetry(tel, prof, Path(path).name)
    assert e.body == "point-mass"


def test_a_query_matching_nothing_or_where_alone_is_a_config_error(lab) -> None:
    db, _ = lab
    with pytest.raises(ConfigError, match="no readable run"):
        compare_paths(_args("--compare-catalog", str(db), "--where", "body='vertical'"))
    with pytest.raises(ConfigError, match="--compare-catalog"):
        compare_paths(_args("--where", "body='planar'"))
    with pytest.raises(ConfigError, match="--where"):  # bad SQL: the catalogue's own typed error
        compare_paths(_args("--compare-catalog", str(db), "--where", "no_such_column=1"))
