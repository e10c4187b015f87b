"""The experiment catalogue: every run indexed with its metadata, gains and stride statistics,
incrementally (unchanged files skipped, a changed one re-indexed), queryable with SQL, also as
Parquet, and damaged files listed with their problem."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import jerboa_lab
from jerboa_lab.analysis.batch import StrideJob, analyze_file, file_sha256
from jerboa_lab.analysis.catalog import build_catalog, parquet_beside, query_catalog
from jerboa_lab.cli import main

pytestmark = pytest.mark.slow
T0 = 1_765_000_000.0
RUNS = {  # name: (body, k_p, tail mass kg, seed)
    "a.mcap": ("planar", 0.28, 0.10, 1),
    "b.mcap": ("planar", 0.25, 0.10, 2),
    "sub/c.mcap": ("point-mass", 0.30, 0.10, 3),
    "sub/d.mcap": ("planar", 0.30, 0.15, 4),
}


def _sim(out: Path, body: str, k_p: float, tail: float, seed: int) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    argv = ["sim", "--body", body, "--duration", "2", "--seed", str(seed), "--gain",
            f"k_p={k_p}", "--tail-mass", str(tail), "--start-time", str(T0), "--no-progress",
            "-o", str(out)]  # fmt: skip
    assert main(argv) == 0
    return out


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("lab") / "runs"
    for name, spec in RUNS.items():
        _sim(d / name, *spec)
    data = (d / "a.mcap").read_bytes()
    (d / "sub" / "killed.mcap").write_bytes(data[: int(len(data) * 0.6)])  # a killed recorder
    (d / "bad.mcap").write_bytes(b"this is not an mcap file")
    return d


def _rows(db: Path) -> dict[str, dict]:
    df = query_catalog(db, None)
    return {
        Path(p).relative_to(db.parent / "runs").as_posix(): r
        for p, r in zip(df["path"], df.to_dict("records"), strict=True)
    }


def test_index_values_equal_the_runs_own_analysis(lab, capsys) -> None:
    db = lab.parent / "lab.duckdb"
    code = main(["catalog", str(lab), "-o", str(db), "--jobs", "2", "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 2  # bad.mcap could not be read: partial
    assert "indexed 6, 1 failed, skipped 0" in out and "bad.mcap" in err
    rows = _rows(db)
    assert set(rows) == {*RUNS, "sub/killed.mcap", "bad.mcap"}
    for name, (body, k_p, tail, seed) in RUNS.items():
        r, p = rows[name], lab / name
        assert (r["body"], r["seed"], r["profile"]) == (body, seed, "jerboa-boom-v1")
        assert r["k_p"] == pytest.approx(k_p) and r["tail_mass_kg"] == pytest.approx(tail)
        assert r["sha256"] == file_sha256(p) and r["size_bytes"] == p.stat().st_size
        table = analyze_file(p, StrideJob()).table
        valid = table[table["valid"]]
        assert r["strides"] == len(table) >= 3 and r["strides_valid"] == len(valid)
        assert r["kappa_mean"] == pytest.approx(valid["kappa"].mean(), rel=1e-12)
        assert r["speed_mean_mps"] == pytest.approx(valid["speed_mean"].mean(), rel=1e-12)
        assert r["duration_s"] == pytest.approx(jerboa_lab.load(p).duration_s)
        assert r["status"] == "ok" and list(r["problems"]) == []
    k = rows["sub/killed.mcap"]
    assert k["status"] == "warned" and any("truncated" in x for x in k["problems"])
    assert k["duration_s"] == pytest.approx(jerboa_lab.load(lab / "sub" / "killed.mcap").duration_s)
    bad = rows["bad.mcap"]
    assert bad["status"] == "failed" and "not an MCAP" in bad["error"]
    # the Parquet copy holds the same rows, for engines without DuckDB
    pq = pd.read_parquet(parquet_beside(db))
    assert sorted(pq["path"]) == sorted(query_catalog(db, None)["path"])
    np.testing.assert_allclose(
        pq.sort_values("path")["k_p"].to_numpy(float, na_value=np.nan),
        query_catalog(db, None)["k_p"].to_numpy(float),
        equal_nan=True,
    )


def test_reindex_skips_unchanged_and_reindexes_a_changed_file(lab, tmp_path) -> None:
    runs = tmp_path / "runs"
    shutil.copytree(lab, runs)
    db = tmp_path / "lab.duckdb"
    first = build_catalog([runs], db, jobs=1)
    assert len(first.indexed) == 6 and first.skipped == 0
    again = build_catalog([runs], db, jobs=1)
    assert again.indexed == [] and again.skipped == 6 and again.total == 6
    os.utime(runs / "a.mcap", ns=(1, 2))  # only touched: the hash decides, skipped
    touched = build_catalog([runs], db, jobs=1)
    assert touched.indexed == [] and touched.touched == 1
    old = query_catalog(db, "name = 'b.mcap'").iloc[0]
    (runs / "b.mcap").unlink()
    _sim(runs / "b.mcap", "planar", 0.29, 0.10, 9)  # the same name, another run
    changed = build_catalog([runs], db, jobs=1)
    assert changed.indexed == [str((runs / "b.mcap").resolve())] and changed.skipped == 5
    new = query_catalog(db, "name = 'b.mcap'").iloc[0]
    assert new["sha256"] == file_sha256(runs / "b.mcap") != old["sha256"]
    assert new["k_p"] == pytest.approx(0.29) and new["seed"] == 9
    (runs / "sub" / "d.mcap").unlink()
    gone = build_catalog([runs], db, jobs=1)
    assert gone.removed == [str((runs / "sub" / "d.mcap").resolve())] and gone.total == 5


def test_where_lists_exactly_the_matching_runs(lab, tmp_path, capsys) -> None:
    db = tmp_path / "lab.duckdb"
    build_catalog([lab], db, jobs=1)
    capsys.readouterr()
    q = "body='planar' and k_p>0.26"  # the profile bounds k_p to [0.25, 0.3]
    assert main(["catalog", str(db), "--where", q, "--columns", "name,k_p", "--csv"]) == 0
    out, err = capsys.readouterr()
    got = pd.read_csv(__import__("io").StringIO(out))
    # killed.mcap is the first 60 % of a.mcap: the same planar run at k_p 0.28
    assert sorted(got["name"]) == ["a.mcap", "d.mcap", "killed.mcap"] and "3 run(s)" in err
    want = {
        n.rsplit("/", 1)[-1] for n, (b, k, _t, _s) in RUNS.items() if b == "planar" and k > 0.26
    }
    assert set(got["name"]) == want | {"killed.mcap"}
    tail = query_catalog(parquet_beside(db), "tail_mass_kg = 0.1 and body = 'planar'")
    assert sorted(tail["name"]) == ["a.mcap", "b.mcap", "killed.mcap"]
    assert main(["catalog", str(db), "--where", "no_such_column > 1"]) == 1
    assert "--where" in capsys.readouterr().err


def test_output_that_is_not_a_catalogue_is_refused(lab, tmp_path, capsys) -> None:
    db = tmp_path / "other.duckdb"
    db.write_bytes(b"someone's file")
    assert main(["catalog", str(lab / "a.mcap"), "-o", str(db), "--no-progress"]) == 1
    assert "--force" in capsys.readouterr().err and db.read_bytes() == b"someone's file"
    assert main(["catalog", str(lab / "a.mcap"), "-o", str(db), "--no-progress", "--force"]) == 0
    assert list(query_catalog(db, None)["name"]) == ["a.mcap"]
    # the catalogue's own Parquet copy without its DuckDB file: rewritten; someone's Parquet: kept
    db.unlink()
    assert main(["catalog", str(lab / "b.mcap"), "-o", str(db), "--no-progress"]) == 0
    assert list(pd.read_parquet(parquet_beside(db))["name"]) == ["b.mcap"]
    other = tmp_path / "x.duckdb"
    pd.DataFrame({"a": [1]}).to_parquet(parquet_beside(other))
    assert main(["catalog", str(lab / "a.mcap"), "-o", str(other), "--no-progress"]) == 1
    assert "x.parquet exists" in capsys.readouterr().err


def test_dask_indexes_the_same_rows(lab, tmp_path) -> None:
    """--dask: the same indexer on a LocalCluster bound to 127.0.0.1 gives the same rows."""
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    local, remote = tmp_path / "local.duckdb", tmp_path / "remote.duckdb"
    build_catalog([lab], local, jobs=1)
    with LocalCluster(
        host="127.0.0.1", protocol="tcp", n_workers=1, threads_per_worker=2, processes=False,
        dashboard_address=None,
    ) as c:  # fmt: skip
        rep = build_catalog([lab], remote, dask=c.scheduler_address)
    assert len(rep.indexed) == 6
    a, b = query_catalog(local, None), query_catalog(remote, None)
    cols = ["path", "sha256", "status", "body", "k_p", "strides", "strides_valid", "kappa_mean"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
