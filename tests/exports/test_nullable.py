"""Parquet exports with real missing values: NULL (not NaN or -1) and units per field.

A simulated recording whose telemetry has known gaps (gains before the first report, the
controller state dropped for a stretch) is exported with ``convert -o x.parquet`` and the
stride table with ``strides -o x.parquet`` and as a dataset folder; DuckDB's ``IS NULL`` and
pandas' nullable dtypes must see exactly the gaps jerboa_lab's own telemetry has.
"""

from __future__ import annotations

from pathlib import Path

import duckdb
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import jerboa_lab
from jerboa_lab.cli import main
from jerboa_lab.ingest import read_frames
from jerboa_lab.ingest.canlog import write_log
from jerboa_lab.model.profile import load_profile

pytestmark = pytest.mark.slow
T0 = 1_765_000_000.0


@pytest.fixture(scope="module")
def gappy(tmp_path_factory) -> dict[str, Path]:
    """A 3 s planar run with every ControllerState and GainReport frame between 1.0 and 1.6 s
    removed (so mode/body/armed are unknown there), as a candump log (no session metadata, so
    the gains are unknown until the robot's first report)."""
    d = tmp_path_factory.mktemp("nullable")
    run = d / "run.mcap"
    argv = ["sim", "--body", "planar", "--duration", "3", "--seed", "5", "--start-time", str(T0)]
    assert main([*argv, "--no-progress", "-o", str(run)]) == 0
    frames, _ = read_frames(run)
    prof = load_profile()
    state = prof.frame_id("ControllerState")
    t = frames.t - frames.t.min()
    cut = (frames.arb_id == state) & (t > 1.0) & (t < 1.6)
    log = d / "gappy.log"
    write_log(log, frames.take(~cut))
    return {"dir": d, "log": log, "run": run}


def test_telemetry_parquet_nulls_and_units(gappy) -> None:
    tel = jerboa_lab.load(gappy["log"])
    out = gappy["dir"] / "tel.parquet"
    assert main(["convert", str(gappy["log"]), "--no-progress", "-o", str(out)]) == 0
    mode = tel["mode"]
    assert (mode == -1).sum() > 200  # the cut: at least 0.4 s of 500 Hz rows unknown
    con = duckdb.connect()
    q = f"select count(*) from read_parquet('{out}') where mode is null"
    assert con.execute(q).fetchone()[0] == int((mode == -1).sum())
    for col in ("yaw_rad", "theta1_rad", "gain_k_p", "stride_counter"):
        unknown = np.isnan(tel[col]) if tel[col].dtype.kind == "f" else tel[col] == -1
        q = f"select count(*) from read_parquet('{out}') where {col} is null"
        assert con.execute(q).fetchone()[0] == int(unknown.sum()), col
    # no NaN survives as a value and no -1 stands for unknown
    assert (
        con.execute(f"select count(*) from read_parquet('{out}') where isnan(yaw_rad)").fetchone()[
            0
        ]
        == 0
    )
    assert (
        con.execute(f"select count(*) from read_parquet('{out}') where mode = -1").fetchone()[0]
        == 0
    )
    df = pd.read_parquet(out)
    assert str(df["mode"].dtype) == "Int8" and str(df["theta1_rad"].dtype) == "Float64"
    assert str(df["valid"].dtype) == "boolean"
    np.testing.assert_array_equal(df["mode"].isna().to_numpy(), mode == -1)
    known = mode != -1
    np.testing.assert_array_equal(df["mode"].to_numpy()[known].astype(np.int8), mode[known])
    np.testing.assert_array_equal(df["x_m"].to_numpy(np.float64, na_value=np.nan), tel["x_m"])
    schema = pq.read_schema(out)
    assert schema.field("xdot_mps").metadata[b"unit"] == b"m/s"
    assert schema.field("tau_hip_nm").metadata[b"unit"] == b"N*m"
    assert b"unit" not in (schema.field("mode").metadata or {})
    assert b"jerboa_lab.meta" in schema.metadata


def test_stride_parquet_and_dataset_nulls_and_units(gappy) -> None:
    from jerboa_lab.analysis.batch import StrideJob, analyze_file

    ref = analyze_file(gappy["log"], StrideJob()).table
    nan_cols = [c for c in ref.columns if ref[c].dtype.kind == "f" and ref[c].isna().any()]
    assert "gain_k_p" in nan_cols  # a candump log: gains unknown until the first GainReport
    out = gappy["dir"] / "strides.parquet"
    ds = gappy["dir"] / "ds"
    argv = ["strides", str(gappy["log"]), "--no-progress", "--no-verdicts"]
    assert main([*argv, "-o", str(out)]) == 0
    assert main([*argv, "-o", str(ds)]) == 0
    con = duckdb.connect()
    for src in (
        f"read_parquet('{out}')",
        f"read_parquet('{ds}/**/*.parquet', hive_partitioning = true)",
    ):
        n = con.execute(f"select count(*) from {src}").fetchone()[0]
        assert n == len(ref) > 3
        for c in nan_cols:
            got = con.execute(f"select count(*) from {src} where {c} is null").fetchone()[0]
            assert got == int(ref[c].isna().sum()), c
        # trial_index -1 (no trial markers in this log) is NULL, never -1
        if "trial_index" in ref:
            assert (ref["trial_index"] == -1).all()
            assert (
                con.execute(f"select count(*) from {src} where trial_index is null").fetchone()[0]
                == n
            )
    gains_before = ref["gain_k_p"].isna().sum()
    assert gains_before >= 1  # a candump log: gains unknown until the first GainReport
    df = pd.read_parquet(out)
    assert str(df["kappa"].dtype) == "Float64" and str(df["valid"].dtype) == "boolean"
    assert int(df["gain_k_p"].isna().sum()) == gains_before
    np.testing.assert_allclose(
        df["kappa"].to_numpy(np.float64, na_value=np.nan), ref["kappa"], rtol=0, equal_nan=True
    )
    for path in (out, next(ds.glob("file=*/part-0.parquet"))):
        sch = pq.read_schema(path)
        assert sch.field("speed_mean").metadata[b"unit"] == b"m/s"
        assert sch.field("t_td").metadata[b"unit"] == b"s"
        assert sch.field("gain_k_p").metadata[b"unit"] == load_profile().gains["k_p"].unit.encode()
