"""``strides -o DATASET/``: one partition per input that never collides, replaced exactly, atomic."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from jerboa_lab.analysis.batch import (
    MANIFEST,
    StrideJob,
    file_sha256,
    run_pool,
    write_dataset,
)
from tests.cli.conftest import run_cli, sim

pytestmark = pytest.mark.slow


def _alone(path: Path) -> pd.DataFrame:
    """The stride table of one file on its own."""
    (r,) = run_pool([path], StrideJob(), jobs=1, progress=False)
    assert r.table is not None and len(r.table) > 3
    return r.table


def test_same_name_in_two_folders_keeps_both_runs(runs, tmp_path, capsys) -> None:
    a, b = runs["a"], runs["b"]
    ds = tmp_path / "ds"
    code, _, err = run_cli(capsys, "strides", a.parent, b.parent, "-o", ds, "--no-progress",
                           "--no-verdicts")  # fmt: skip
    assert code == 0, err
    back = pd.read_parquet(ds)
    ta, tb = _alone(a), _alone(b)
    assert len(back) == len(ta) + len(tb)  # today: one run overwrote the other
    key_a, key_b = f"run.mcap-{file_sha256(a)[:12]}", f"run.mcap-{file_sha256(b)[:12]}"
    dirs = sorted(p.name for p in ds.iterdir() if p.is_dir())
    assert dirs == sorted([f"file={key_a}", f"file={key_b}"])
    for path, key, alone in ((a, key_a, ta), (b, key_b, tb)):
        rows = back[back["file"].astype(str) == key].sort_values("t_td")
        assert (rows["source_path"] == str(path.resolve())).all()
        assert (rows["source_sha256"] == file_sha256(path)).all()
        pd.testing.assert_series_equal(
            rows["t_td"].reset_index(drop=True),
            alone["t_td"].reset_index(drop=True),
            check_dtype=False,  # Parquet is nullable (Float64), the in-memory table float64
        )
    man = json.loads((ds / MANIFEST).read_text())
    assert {v["source_path"] for v in man["partitions"].values()} == {
        str(a.resolve()),
        str(b.resolve()),
    }
    assert not [p for p in ds.rglob(".*")]  # no temporary file left behind


def test_rewrite_replaces_exactly_the_inputs_given(runs, tmp_path, capsys) -> None:
    root = tmp_path / "archive"
    shutil.copytree(runs["root"] / "day1", root / "day1")
    shutil.copytree(runs["root"] / "day2", root / "day2")
    a, b = root / "day1" / "run.mcap", root / "day2" / "run.mcap"
    ds = tmp_path / "ds"
    args = ["strides", "-o", ds, "--no-progress", "--no-verdicts"]
    assert run_cli(capsys, *args[:1], a, b, *args[1:])[0] == 0
    before_b = (next(ds.glob("file=*" + file_sha256(b)[:12])) / "part-0.parquet").read_bytes()

    # the same input again: refused without --force, and nothing touched
    code, _, err = run_cli(capsys, "strides", a, *args[1:])
    assert code == 1 and "--force" in err and str(ds) in err and err.count(str(ds)) == 1

    # day1's run re-recorded (new bytes, same path): --force replaces its partition only
    sim(a, "point-mass", 7, 3.0, "--force")
    code, _, err = run_cli(capsys, "strides", a, *args[1:], "--force")
    assert code == 0, err
    parts = sorted(p.name for p in ds.glob("file=*"))
    assert parts == sorted([f"file=run.mcap-{file_sha256(a)[:12]}",
                            f"file=run.mcap-{file_sha256(b)[:12]}"])  # fmt: skip
    assert "left 1 partition(s) of inputs not given" in err and "--clean" in err
    assert (
        next(ds.glob("file=*" + file_sha256(b)[:12])) / "part-0.parquet"
    ).read_bytes() == before_b
    back = pd.read_parquet(ds)
    assert len(back) == len(_alone(a)) + len(_alone(b))
    assert set(back["source_sha256"]) == {file_sha256(a), file_sha256(b)}

    # --clean: the dataset holds exactly the inputs given
    code, _, err = run_cli(capsys, "strides", a, *args[1:], "--force", "--clean")
    assert code == 0 and "removed 1 partition" in err
    assert set(pd.read_parquet(ds)["source_path"]) == {str(a.resolve())}


def test_a_failed_write_leaves_the_old_partition(runs, tmp_path, monkeypatch) -> None:
    """Atomic partitions: a write that dies half way leaves the old file whole and no temp."""
    ds = tmp_path / "ds"
    (res,) = run_pool([runs["a"]], StrideJob(), jobs=1, progress=False)
    write_dataset(ds, [res])
    (part,) = ds.glob("file=*/part-0.parquet")
    old = part.read_bytes()

    def dies(self, path, *a, **k):
        Path(path).write_bytes(b"PAR1 half a file")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("pyarrow.parquet.write_table", dies)  # the partition writer
    with pytest.raises(OSError):
        write_dataset(ds, [res])
    assert part.read_bytes() == old
    assert [p.name for p in ds.rglob("*") if p.name.startswith(".")] == []


def test_csv_of_several_inputs_names_each_source(runs, tmp_path, capsys) -> None:
    out = tmp_path / "s.csv"
    code, _, err = run_cli(capsys, "strides", runs["a"], runs["b"], "-o", out, "--no-progress",
                           "--no-verdicts")  # fmt: skip
    assert code == 0, err
    df = pd.read_csv(out)
    assert set(zip(df["source_path"], df["source_sha256"], strict=True)) == {
        (str(p.resolve()), file_sha256(p)) for p in (runs["a"], runs["b"])
    }


def test_a_folder_of_other_files_is_not_a_dataset(runs, tmp_path, capsys) -> None:
    d = tmp_path / "notes"
    d.mkdir()
    (d / "readme.txt").write_text("lab notes")
    code, _, err = run_cli(capsys, "strides", runs["a"], "-o", d, "--no-progress", "--no-verdicts")
    assert code == 1 and "not a stride dataset" in err
    assert sorted(p.name for p in d.iterdir()) == ["readme.txt"]
