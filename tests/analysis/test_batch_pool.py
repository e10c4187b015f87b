"""The process pool of the batch: results in input order whatever the schedule, largest files
first, workers that start with the job's modules loaded, one pool reused across steps, and CSV
rows formatted in the workers that add up to exactly the stacked table's CSV."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jerboa_lab.analysis.batch import (
    WORKER_MODULES,
    FileResult,
    StrideJob,
    _largest_first,
    concat_results,
    open_pool,
    run_pool,
    write_table,
)


def _echo(path: str | Path, job: StrideJob) -> FileResult:
    """A stand-in per-file job: which process ran it, and the modules it found loaded."""
    loaded = ",".join(m for m in WORKER_MODULES if m in sys.modules)
    return FileResult(str(path), None, loaded, None, float(os.getpid()))


def _files(tmp_path: Path, sizes: list[int]) -> list[Path]:
    out = []
    for i, n in enumerate(sizes):
        p = tmp_path / f"f{i}.mcap"
        p.write_bytes(b"x" * n)
        out.append(p)
    return out


def test_largest_first_order(tmp_path: Path) -> None:
    paths = _files(tmp_path, [10, 300, 20, 300, 5])
    assert _largest_first(paths + [tmp_path / "missing.mcap"]) == [1, 3, 2, 0, 4, 5]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork start method")
def test_pool_keeps_input_order_and_preloads(tmp_path: Path) -> None:
    paths = _files(tmp_path, [5, 50, 500, 1, 70, 9])
    res = run_pool(paths, jobs=2, progress=False, worker=_echo)
    assert [r.path for r in res] == [str(p) for p in paths]
    pids = {r.duration_s for r in res}
    assert os.getpid() not in pids and 1 <= len(pids) <= 2
    for r in res:  # forked after the preload: the modules were there before the job ran
        assert set(WORKER_MODULES) <= set(r.error.split(","))


def test_one_job_runs_in_process(tmp_path: Path) -> None:
    paths = _files(tmp_path, [3, 4])
    with open_pool(1, len(paths)) as ex:
        assert ex is None
    res = run_pool(paths, jobs=1, progress=False, worker=_echo)
    assert [r.duration_s for r in res] == [float(os.getpid())] * 2
    with open_pool(4, 1) as ex:  # one file: no pool either
        assert ex is None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork start method")
def test_a_kept_pool_serves_later_steps(tmp_path: Path) -> None:
    paths = _files(tmp_path, [1, 2, 3])
    with open_pool(2, len(paths)) as ex:
        assert ex is not None
        first = run_pool(paths, progress=False, worker=_echo, executor=ex)
        later = ex.submit(os.getpid).result()
    assert [r.path for r in first] == [str(p) for p in paths]
    assert later != os.getpid()  # ran in a worker of the same pool, after the files


def _table(file: str, n: int, seed: int, *, int_stride: bool = True) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    kappa = rng.normal(0.9, 0.1, n)
    kappa[::3] = np.nan  # NaN is written as an empty field
    return pd.DataFrame(
        {
            "file": file,
            "stride": np.arange(n) if int_stride else np.arange(n) * 1.0,
            "kappa": kappa,
            "t_td": rng.random(n) * 1e3,
            "valid": rng.random(n) > 0.2,
            "reason": ["", "fall", "fall+gap"][seed % 3],
        }
    )


def test_csv_from_worker_rows_is_byte_identical(tmp_path: Path) -> None:
    tables = [_table("a.mcap", 7, 1), _table("b.mcap", 0, 2), _table("c.log", 11, 3)]
    results = [FileResult(t["file"].iloc[0] if len(t) else "b", t) for t in tables]
    for r in results:
        r.csv = r.table.to_csv(index=False, header=False)
    df = concat_results(results)
    write_table(df, tmp_path / "rows.csv", results)
    df.to_csv(tmp_path / "whole.csv", index=False)
    assert (tmp_path / "rows.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    back = pd.read_csv(tmp_path / "rows.csv", keep_default_na=False, na_values=[""])
    assert len(back) == 18 and np.isnan(back["kappa"].iloc[0])


def test_csv_falls_back_when_dtypes_differ(tmp_path: Path) -> None:
    """An int column in one file and a float one in another print differently once stacked
    (1 vs 1.0): the rows are then formatted from the stacked table."""
    tables = [_table("a.mcap", 5, 1), _table("b.mcap", 4, 2, int_stride=False)]
    results = [FileResult(str(t["file"].iloc[0]), t) for t in tables]
    for r in results:
        r.csv = r.table.to_csv(index=False, header=False)
    df = concat_results(results)
    write_table(df, tmp_path / "rows.csv", results)
    text = (tmp_path / "rows.csv").read_text()
    assert text == df.to_csv(index=False)
    assert "\na.mcap,1.0," in text  # the stacked column is float


@pytest.mark.parametrize("body", ["point-mass", "planar"])
def test_analysis_columns_are_all_the_analysis_reads(body: str) -> None:
    """Every telemetry column outside ``analysis_columns()`` replaced by its 'unknown' fill (what
    a loader converting only those columns gives): the very same stride table."""
    from jerboa_lab.analysis.batch import analysis_columns
    from jerboa_lab.analysis.strides import analyze
    from jerboa_lab.model.telemetry import Telemetry, empty_column
    from tests.analysis.simdata import sim_log

    tel = sim_log(body, seed=3, duration_s=4.0).tel
    keep = set(analysis_columns())
    n = len(tel)
    cols = {k: (v if k in keep else empty_column(k, n)) for k, v in tel.columns.items()}
    assert len(keep & set(cols)) >= 20 and len(set(cols) - keep) >= 10
    full = analyze(tel, file="f").table
    assert len(full) >= 8
    pd.testing.assert_frame_equal(analyze(Telemetry(cols, tel.meta), file="f").table, full)
