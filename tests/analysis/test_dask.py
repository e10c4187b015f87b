"""The Dask path: the same per-file job on a LocalCluster bound to 127.0.0.1, writing a
partitioned Parquet dataset that pandas and DuckDB read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jerboa_lab.analysis.batch import StrideJob, concat_results, file_sha256, run_dask, run_pool
from jerboa_lab.cli import main

distributed = pytest.importorskip("distributed")  # a test dependency (pyproject [test])
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> list[Path]:
    d = tmp_path_factory.mktemp("dask_logs")
    out = []
    for body, seed in (("vertical", 1), ("point-mass", 2)):
        p = d / f"{body}.log"
        assert (
            main(["sim", "--body", body, "--duration", "4", "--seed", str(seed), "-o", str(p)]) == 0
        )
        out.append(p)
    return out


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(
        host="127.0.0.1", protocol="tcp", n_workers=1, threads_per_worker=2, processes=False,
        dashboard_address=None,
    ) as c:  # fmt: skip
        assert c.scheduler_address.startswith("tcp://127.0.0.1:")
        yield c


def test_dask_matches_process_pool(logs, cluster, tmp_path: Path) -> None:
    local = concat_results(run_pool(logs, StrideJob(), jobs=1, progress=False))
    ds = tmp_path / "dataset"
    res = run_dask(logs, StrideJob(), address=cluster.scheduler_address, out_dir=ds, progress=False)
    assert [r.error for r in res] == ["", ""]
    remote = concat_results(res)
    pd.testing.assert_frame_equal(remote, local)
    back = pd.read_parquet(ds).sort_values(["t_td"]).reset_index(drop=True)
    assert len(back) == len(local)
    # one partition per input, keyed by its name and content hash; rows name their source
    keys = {f"{p.name}-{file_sha256(p)[:12]}" for p in logs}
    assert set(back["file"].astype(str)) == keys
    assert set(back["source_path"]) == {str(p.resolve()) for p in logs}
    np.testing.assert_allclose(np.sort(back["kappa"]), np.sort(local["kappa"]))
    import duckdb

    q = f"select body, count(*) as n from read_parquet('{ds}/**/*.parquet', hive_partitioning = true) group by body order by body"
    got = duckdb.sql(q).df()
    want = local.groupby("body").size()
    assert dict(zip(got["body"], got["n"], strict=True)) == want.to_dict()


def test_cli_dask(logs, cluster, tmp_path: Path, capsys) -> None:
    ds = tmp_path / "cli_ds"
    args = [
        "strides",
        *map(str, logs),
        "--dask",
        cluster.scheduler_address,
        "-o",
        str(ds),
        "--no-progress",
    ]
    assert main(args) == 0
    assert "2 file(s)" in capsys.readouterr().out
    assert len(pd.read_parquet(ds)) > 10


def test_unreachable_scheduler_is_a_message(logs, capsys) -> None:
    args = ["strides", str(logs[0]), "--dask", "tcp://127.0.0.1:9", "--no-progress"]
    assert main(args) == 1
    assert "Dask scheduler" in capsys.readouterr().err
