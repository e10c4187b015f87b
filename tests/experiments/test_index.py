"""``jerboa-lab experiment all``'s index page: every experiment that ran, each with the claim rows
its own files hold (read back, not re-typed), its run size and its wall time."""

from __future__ import annotations

import csv
import html
import re
import time

import pytest

from jerboa_lab.cli import experiment as exp_cli
from jerboa_lab.cli import main

RAN = ("planar-failure", "hanging")  # the two quickest experiments stand in for all eight


def _md_rows(text: str) -> list[list[str]]:
    """The cells of every markdown table row (header and rule lines included)."""
    return [
        [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", ln.strip())[1:-1]]
        for ln in text.splitlines()
        if ln.startswith("|")
    ]


def _csv_rows(path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def all_run(runs_dir):
    """``experiment all`` over RAN at a tiny size, timed from outside."""
    out = runs_dir / "index-all"
    args = ["experiment", "all", "--seeds", "1", "--duration", "3", "--jobs", "1",
            "--no-progress", "-o", str(out)]  # fmt: skip
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(exp_cli, "NAMES", RAN)
        t0 = time.perf_counter()
        code = main(args)
        wall = time.perf_counter() - t0
    assert code == 0
    return out, wall


def test_index_lists_every_experiment_that_ran_with_its_own_claim_rows(all_run):
    out, _ = all_run
    md = (out / "index.md").read_text(encoding="utf-8")
    page = (out / "index.html").read_text(encoding="utf-8")
    rows = _md_rows(md)
    summary = [r for r in rows if len(r) == 4 and r[0] != "experiment" and r[0] != "---"]
    assert [re.sub(r"^\[(.*)\]\(.*\)$", r"\1", r[0]) for r in summary] == list(RAN)
    claim_rows = [r for r in rows if len(r) == 5 and r[0] not in ("quantity", "---")]
    want = [
        [r["quantity"], r["paper"], r["measured"], r["agrees"], r["note"]]
        for name in RAN
        for r in _csv_rows(out / f"{name}.csv")
    ]
    assert claim_rows == want  # every row of every experiment, in order, as its CSV has it
    for name in RAN:
        n_yes = sum(r["agrees"] == "yes" for r in _csv_rows(out / f"{name}.csv"))
        n = len(_csv_rows(out / f"{name}.csv"))
        (row,) = [r for r in summary if name in r[0]]
        assert row[1] == f"{n_yes}/{n}"
        assert f"[![{name}]({name}.png)]({name}.png)" in md and (out / f"{name}.png").is_file()
        assert f'href="{name}.html"' in page and (out / f"{name}.html").is_file()
        assert f'src="{name}.png"' in page
        for r in _csv_rows(out / f"{name}.csv"):
            assert ">" + html.escape(r["measured"]) + "<" in page


def test_index_gives_each_runs_size_and_wall_time(all_run):
    out, wall = all_run
    rows = [r for r in _md_rows((out / "index.md").read_text()) if len(r) == 4]
    by_name = {re.sub(r"^\[(.*)\]\(.*\)$", r"\1", r[0]): r for r in rows}
    # planar-failure at --seeds 1: one planar run and one point-mass contrast; hanging: one
    from jerboa_lab.model.profile import load_profile

    sims = {name: len(exp_cli.plan(name, 3.0, 1, load_profile())) for name in RAN}
    assert sims == {"planar-failure": 2, "hanging": 1}
    walls = []
    for name in RAN:
        size, t = by_name[name][2], by_name[name][3]
        runs = "2 runs" if sims[name] == 2 else "1 run"
        assert size == f"{runs} of 3 s, 1 seed a condition"
        walls.append(float(t.removesuffix(" s")))
    assert all(w > 0 for w in walls)
    assert sum(walls) <= wall + 0.5 * len(walls)  # parts of the run, timed inside it (rounded)


def test_index_reads_the_rows_from_the_files_and_names_a_failed_experiment(all_run, tmp_path):
    import shutil

    from jerboa_lab.analysis.experiments.index import IndexEntry, write_index

    out, _ = all_run
    d = tmp_path / "copy"
    shutil.copytree(out, d)
    rows = _csv_rows(d / "hanging.csv")
    rows[0]["measured"] = "edited after the run: 42"
    with (d / "hanging.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    entries = [
        IndexEntry("hanging", 1.0, 1, duration_s=3.0, seeds=1),
        IndexEntry("leap", 0.5, 0, error="no leap found in any recording"),
    ]
    write_index(d, entries, total_wall_s=2.0, source="the recordings in logs/")
    md = (d / "index.md").read_text()
    assert "edited after the run: 42" in md
    assert "edited after the run: 42" in (d / "index.html").read_text()
    assert "| leap | failed: no leap found in any recording | 0 recordings | 0.5 s |" in md
    assert "1 of 2 experiments ran on the recordings in logs/" in md
    assert "(`leap`)" not in md  # no section (and no figure link) for what wrote nothing


def test_all_refuses_to_overwrite_the_index_without_force(all_run, capsys):
    out, _ = all_run
    for name in RAN:  # only the index is left in the way
        for p in out.glob(f"{name}.*"):
            p.rename(p.with_name(p.name + ".bak"))
    try:
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(exp_cli, "NAMES", RAN)
            code = main(["experiment", "all", "--duration", "1", "--no-progress", "-o", str(out)])
        assert code == 1
        assert "index.html exists" in capsys.readouterr().err
    finally:
        for p in out.glob("*.bak"):
            p.rename(p.with_name(p.name.removesuffix(".bak")))
