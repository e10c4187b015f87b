"""Many logs -> one stride table: a per-file job run in a process pool or on a Dask cluster.

The per-file job (:func:`analyze_file`) is the same everywhere: load the log, segment it, build
its stride table. :func:`run_pool` runs it over local processes (``--jobs``), :func:`run_dask` over
a ``distributed`` cluster (``--dask tcp://scheduler:8786``), writing a partitioned Parquet dataset
that DuckDB or pandas can query.
"""

from __future__ import annotations

import contextlib
import glob
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from jerboa_lab.errors import ConfigError, InputFormatError, JerboaError

if TYPE_CHECKING:
    from concurrent.futures import Executor, ProcessPoolExecutor

__all__ = [
    "LOG_SUFFIXES",
    "StrideJob",
    "FileResult",
    "expand_inputs",
    "analyze_file",
    "ANALYSIS_COLUMNS",
    "analysis_columns",
    "WORKER_MODULES",
    "open_pool",
    "run_pool",
    "run_dask",
    "write_table",
    "concat_results",
]

LOG_SUFFIXES: tuple[str, ...] = (
    ".mcap",
    ".log",
    ".asc",
    ".blf",
    ".trc",
    ".csv",
    ".log.gz",
    ".asc.gz",
    ".trc.gz",
    ".csv.gz",
)


@dataclass(frozen=True)
class StrideJob:
    """Options of the per-file job (picklable: plain values only)."""

    profile: str | None = None
    events: str = "kinematic"
    fit_leg: bool = False
    align: str | None = None  # also resample strides for averages: "phase" or "time"
    samples: int = 100  # grid points (per phase, or over t_max)
    t_max: float = 1.0  # time alignment window, s (trimmed later to the strides' length)
    csv_rows: bool = False  # also format the table as CSV rows in the worker (see write_table)


@dataclass
class FileResult:
    """The stride table of one file, or why it failed."""

    path: str
    table: Any = None  # pandas DataFrame
    error: str = ""
    leg_fit: dict[str, float] | None = None
    duration_s: float = 0.0
    samples: Any = None  # StrideSamples, for reports
    csv: str | None = None  # the table as CSV rows without header (StrideJob.csv_rows)


def _is_log(p: Path) -> bool:
    """A CAN log or MCAP by name; a .csv only if it looks like python-can's CSV (folders also
    hold our own stride tables)."""
    name = p.name.lower()
    if not any(name.endswith(s) for s in LOG_SUFFIXES):
        return False
    if name.endswith(".csv"):
        try:
            with p.open("r", encoding="utf-8", errors="replace") as fh:
                return fh.readline().lower().startswith("timestamp,arbitration_id")
        except OSError:
            return False
    return True


def expand_inputs(specs: Iterable[str | Path], exclude: Iterable[str | Path] = ()) -> list[Path]:
    """Files, folders (searched recursively for logs) and glob patterns -> sorted unique paths.

    ``exclude`` (e.g. the output file) is left out even when a folder or pattern matches it.
    """
    out: list[Path] = []
    for spec in specs:
        s = str(spec)
        p = Path(s)
        if p.is_dir():
            out.extend(q for q in sorted(p.rglob("*")) if q.is_file() and _is_log(q))
        elif p.exists():
            out.append(p)
        elif any(ch in s for ch in "*?["):
            hits = [Path(h) for h in sorted(glob.glob(s, recursive=True))]
            if not hits:
                raise ConfigError(f"{s}: the pattern matches no file")
            out.extend(h for h in hits if h.is_file())
        else:
            raise InputFormatError(f"{s}: no such file or folder")
    seen: set[Path] = {Path(e).resolve() for e in exclude}
    uniq = []
    for q in out:
        r = q.resolve()
        if r not in seen:
            seen.add(r)
            uniq.append(q)
    return uniq


def analyze_telemetry(tel: Any, job: StrideJob, name: str) -> FileResult:
    """The job's analysis step on a table already in memory."""
    from jerboa_lab.analysis.strides import analyze

    a = analyze(tel, job.profile, events=job.events, fit_leg=job.fit_leg, file=name)
    r = FileResult(name, a.table, "", a.leg_fit, float(tel.duration_s))
    if job.csv_rows:  # formatting floats is most of a CSV's cost: done here, in parallel
        r.csv = a.table.to_csv(index=False, header=False)
    if job.align:
        from jerboa_lab.analysis.averages import stride_samples

        r.samples = stride_samples(a, align=job.align, n=job.samples, t_max=job.t_max)
    return r


ANALYSIS_COLUMNS: tuple[str, ...] = (
    "t_s", "valid", "x_m", "z_m", "xdot_mps", "zdot_mps", "phi1_rad", "phi1dot_radps",
    "phi2_rad", "phi2dot_radps", "theta1_rad", "theta1dot_radps", "tau_tail_nm",
    "td_angle_cmd_rad", "mode", "body",
)  # fmt: skip
"""The telemetry columns the stride analysis reads (plus every ``gain_*``); commands, health and
temperatures are not among them (tests/analysis/test_batch_pool.py keeps this list true)."""


def analysis_columns() -> tuple[str, ...]:
    """:data:`ANALYSIS_COLUMNS` and the gain columns."""
    from jerboa_lab.model.profile import GAIN_NAMES

    return ANALYSIS_COLUMNS + tuple(f"gain_{g}" for g in GAIN_NAMES)


def analyze_file(path: str | Path, job: StrideJob = StrideJob()) -> FileResult:
    """Load one log and build its stride table. Errors come back in ``error``, never raised, so
    one broken file does not stop a batch."""
    import jerboa_lab

    try:
        tel = jerboa_lab.load(path, profile=job.profile)
        return analyze_telemetry(tel, job, str(path))
    except JerboaError as e:
        return FileResult(str(path), None, str(e))
    except OSError as e:
        return FileResult(str(path), None, f"{e.strerror or e}")


def _progress(total: int, enabled: bool, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="file", disable=not enabled, file=sys.stderr)


WORKER_MODULES: tuple[str, ...] = (
    "jerboa_lab.analysis.strides",
    "jerboa_lab.ingest.mcapfmt",
    "jerboa_lab.ingest.canlog",
    "jerboa_lab.model.convert",
    "pandas",
)
"""What the per-file job imports: loaded once in the parent before the workers fork (or in the
forkserver), so no worker pays the ~1 s of imports again and the parent has them for the
steps after the pool (stacking, writing, verdicts)."""


def _preload() -> None:
    import importlib

    for name in WORKER_MODULES:
        # an optional reader missing: the job reports it per file
        with contextlib.suppress(ImportError):
            importlib.import_module(name)


def _start_method(requested: str | None) -> str:
    """fork on Linux when this process runs no other thread (workers inherit the preloaded
    modules), else forkserver; spawn elsewhere."""
    import threading

    if requested:
        return requested
    if not sys.platform.startswith("linux"):
        return "spawn"
    return "fork" if threading.active_count() == 1 else "forkserver"


@contextlib.contextmanager
def open_pool(
    jobs: int | None, n_tasks: int, *, mp_context: str | None = None
) -> Iterator[ProcessPoolExecutor | None]:
    """A process pool of ``min(jobs, n_tasks)`` workers for :func:`run_pool` and whatever runs
    after it (the verdicts' template predictions); ``None`` when one process does it all.

    Workers are forked with the job's modules already imported (see :data:`WORKER_MODULES`)
    and are shut down on exit.
    """
    jobs = jobs or os.cpu_count() or 1
    workers = min(jobs, n_tasks)
    if workers <= 1:
        yield None
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    method = _start_method(mp_context)
    ctx = mp.get_context(method)
    if method == "forkserver":
        ctx.set_forkserver_preload(list(WORKER_MODULES))
    elif method == "fork":
        _preload()
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
        yield ex


def _largest_first(paths: Sequence[str | Path]) -> list[int]:
    """Indices of ``paths`` by decreasing file size: the longest jobs start first, so no worker
    is left with a long file while the others idle at the end (LPT scheduling)."""

    def size(p: str | Path) -> int:
        try:
            return os.stat(p).st_size
        except OSError:
            return 0

    sizes = [size(p) for p in paths]
    return sorted(range(len(paths)), key=lambda i: -sizes[i])


def run_pool(
    paths: Sequence[str | Path],
    job: StrideJob = StrideJob(),
    *,
    jobs: int | None = None,
    progress: bool = True,
    worker: Callable[[str | Path, StrideJob], FileResult] = analyze_file,
    mp_context: str | None = None,
    executor: Executor | None = None,
) -> list[FileResult]:
    """Run the per-file job over ``paths`` in ``jobs`` processes (default: all cores); results
    in the order of ``paths``.

    ``executor`` (from :func:`open_pool`) reuses a pool the caller keeps for later steps;
    otherwise one is opened and closed here. On Linux the workers are forked when this process
    runs no other thread (they inherit the imported modules, so they start at once and callers
    need no ``__main__`` guard), else they come from a forkserver that preloads the analysis;
    elsewhere they are spawned. Files are handed out largest first.
    """
    if executor is None:
        with open_pool(jobs, len(paths), mp_context=mp_context) as ex:
            if ex is not None:
                return run_pool(paths, job, progress=progress, worker=worker, executor=ex)
        results: list[FileResult] = []
        with _progress(len(paths), progress, "strides") as bar:
            for p in paths:
                results.append(worker(p, job))
                bar.update()
        return results
    from concurrent.futures import as_completed

    slots: list[FileResult | None] = [None] * len(paths)
    futs = {executor.submit(worker, paths[i], job): i for i in _largest_first(paths)}
    # the bar (and its monitor thread) only after the workers exist
    with _progress(len(paths), progress, "strides") as bar:
        for f in as_completed(futs):
            slots[futs[f]] = f.result()
            bar.update()
    return [r for r in slots if r is not None]


def concat_results(results: Sequence[FileResult]) -> Any:
    """All successful tables stacked (the ``file`` column tells them apart)."""
    import pandas as pd

    from jerboa_lab.analysis.strides import TABLE_ORDER

    tables = [r.table for r in results if r.table is not None and len(r.table)]
    if not tables:
        return pd.DataFrame({k: [] for k in TABLE_ORDER})
    return pd.concat(tables, ignore_index=True)


def _partition_name(path: str) -> str:
    stem = Path(path).name
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in stem)


def _dask_task(path: str, job: StrideJob, out_dir: str | None) -> FileResult:
    """Per-file job on a Dask worker; with ``out_dir`` it also writes its own Parquet partition."""
    r = analyze_file(path, job)
    if out_dir is not None and r.table is not None:
        part = Path(out_dir) / f"file={_partition_name(path)}"
        part.mkdir(parents=True, exist_ok=True)
        r.table.drop(columns=["file"]).to_parquet(part / "part-0.parquet", index=False)
    return r


def run_dask(
    paths: Sequence[str | Path],
    job: StrideJob = StrideJob(),
    *,
    address: str,
    out_dir: str | Path | None = None,
    progress: bool = True,
    client: Any = None,
) -> list[FileResult]:
    """Run the per-file job on a Dask ``distributed`` cluster (the paths must be readable there).

    With ``out_dir`` every worker writes ``out_dir/file=<name>/part-0.parquet`` (hive partitioning),
    which ``pandas.read_parquet(out_dir)`` or DuckDB's ``read_parquet('out_dir/**/*.parquet',
    hive_partitioning = true)`` read back as one table.
    """
    try:
        from distributed import Client, as_completed
    except ImportError as e:
        raise ConfigError(
            "--dask needs the 'distributed' package: pip install 'dask[distributed]'"
        ) from e
    own = client is None
    if own:
        try:
            client = Client(address, timeout="10s")
        except OSError as e:
            raise ConfigError(f"cannot reach the Dask scheduler at {address}: {e}") from e
    out = str(Path(out_dir).resolve()) if out_dir is not None else None
    try:
        futs = [client.submit(_dask_task, str(p), job, out, pure=False) for p in paths]
        index = {f.key: i for i, f in enumerate(futs)}
        results: list[FileResult | None] = [None] * len(paths)
        bar = _progress(len(paths), progress, "strides (dask)")
        try:
            for f in as_completed(futs):
                results[index[f.key]] = f.result()
                bar.update()
        finally:
            bar.close()
    finally:
        if own:
            client.close()
    return [r for r in results if r is not None]


def _csv_parts(df: Any, results: Sequence[FileResult] | None) -> list[str] | None:
    """The workers' CSV rows of the stacked ``df`` in its order, when they are exactly what
    ``df.to_csv`` would write: every table has ``df``'s columns and dtypes (pandas formats a
    value by its column's dtype); else None."""
    if not results:
        return None
    parts = [r for r in results if r.table is not None and len(r.table)]
    if sum(len(r.table) for r in parts) != len(df):
        return None
    cols, dtypes = list(df.columns), list(df.dtypes)
    for r in parts:
        if r.csv is None or list(r.table.columns) != cols or list(r.table.dtypes) != dtypes:
            return None
    return [r.csv for r in parts if r.csv is not None]


def write_table(df: Any, out: str | Path, results: Sequence[FileResult] | None = None) -> Path:
    """Write the stride table: ``.csv``, ``.parquet``, or a folder -> partitioned Parquet by file.

    For ``.csv``, ``results`` whose workers formatted their rows (``StrideJob(csv_rows=True)``)
    are written as they are, after the header: the same bytes as ``df.to_csv``, formatted in
    parallel.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix == ".csv":
        out.parent.mkdir(parents=True, exist_ok=True)
        parts = _csv_parts(df, results)
        if parts is None:
            df.to_csv(out, index=False)
        else:
            with out.open("w", encoding="utf-8", newline="") as fh:
                fh.write(df.iloc[:0].to_csv(index=False))
                fh.writelines(parts)
    elif suffix in (".parquet", ".pq"):
        out.parent.mkdir(parents=True, exist_ok=True)
        df.to_parquet(out, index=False)
    elif suffix == "":
        out.mkdir(parents=True, exist_ok=True)
        for name, part in df.groupby("file", sort=False):
            d = out / f"file={_partition_name(str(name))}"
            d.mkdir(exist_ok=True)
            part.drop(columns=["file"]).to_parquet(d / "part-0.parquet", index=False)
    else:
        raise ConfigError(f"{out}: write .csv, .parquet, or a folder name for a Parquet dataset")
    return out
