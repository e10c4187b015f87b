"""Many logs -> one stride table: a per-file job run in a process pool or on a Dask cluster.

The per-file job (:func:`analyze_file`) is the same everywhere: load the log, segment it, build
its stride table, and name what was wrong with the file (no frame of the profile, no strides,
damage) in ``warnings``. :func:`run_pool` runs it over local processes (``--jobs``),
:func:`run_dask` over a ``distributed`` cluster (``--dask tcp://scheduler:8786``).

:func:`write_table` writes the stacked table atomically (a temporary file, then a rename);
:func:`write_dataset` a partitioned Parquet dataset that DuckDB or pandas can query, one partition
per input keyed by its name and content hash (``file=run.mcap-<sha256[:12]>``), so two inputs
never share a partition and the same input always lands in the same one. Every row carries its
``source_path`` and ``source_sha256``; the dataset's ``_jerboa_dataset.json`` lists every
partition's source and the inputs of the last write that failed or gave no strides.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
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
    "write_dataset",
    "DatasetWrite",
    "dataset_sources",
    "partition_key",
    "file_sha256",
    "MANIFEST",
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
    strict: bool = False  # a damaged or cut CAN-log line fails the file (default: skip, warn)
    mapping: str | None = None  # mapping file for MCAP topics of decoded signals (--mapping)
    settings: tuple[tuple[str, Any], ...] = ()  # body parameters, dotted keys (--set)
    sidecar: bool = True  # also read each log's <log>.jerboa.toml (ingest.bodyparams)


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
    warnings: list[str] = field(default_factory=list)  # no frame of the profile, no strides, damage
    source_path: str = ""  # the input's absolute path
    sha256: str = ""  # of the input's bytes
    body_parameters: dict[str, Any] = field(default_factory=dict)  # --set / sidecar applied

    @property
    def status(self) -> str:
        """``failed`` (no table), ``empty`` (no strides), ``warned`` or ``ok``."""
        if self.table is None:
            return "failed"
        if not len(self.table):
            return "empty"
        return "warned" if self.warnings else "ok"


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


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (its identity in a dataset, whatever its name)."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _telemetry_warnings(tel: Any) -> list[str]:
    """What a loaded log lacked or lost: no frame of the profile's bus, truncation, damage."""
    out: list[str] = []
    ex = tel.meta.extra
    if not len(tel):
        out.append("no frame of the robot profile's messages in this file (wrong bus or profile?)")
    if ex.get("truncated"):
        out.append("the file is truncated (a recorder that died): its end is missing")
    out.extend(f"damaged: {p}" for p in ex.get("problems", ()) or ())
    return out


def analyze_telemetry(
    tel: Any, job: StrideJob, name: str, *, source_path: str = "", sha256: str = ""
) -> FileResult:
    """The job's analysis step on a table already in memory. With ``source_path`` and
    ``sha256`` every row carries them (columns ``source_path``, ``source_sha256``)."""
    from jerboa_lab.analysis.strides import analyze

    warnings = _telemetry_warnings(tel)
    a = analyze(tel, job.profile, events=job.events, fit_leg=job.fit_leg, file=name)
    table = a.table
    if source_path or sha256:
        at = list(table.columns).index("file") + 1 if "file" in table else 0
        table.insert(at, "source_path", source_path)
        table.insert(at + 1, "source_sha256", sha256)
    if len(tel) and not len(table):
        why = no_strides_reason(tel, len(a.events))
        warnings.append(f"0 strides in {tel.duration_s:.1f} s of telemetry: {why}")
    r = FileResult(name, table, "", a.leg_fit, float(tel.duration_s), warnings=warnings)
    r.body_parameters = dict(tel.meta.extra.get("body_parameters") or {})
    r.source_path, r.sha256 = source_path, sha256
    if job.csv_rows:  # formatting floats is most of a CSV's cost: done here, in parallel
        r.csv = table.to_csv(index=False, header=False)
    if job.align and len(table):
        from jerboa_lab.analysis.averages import stride_samples

        r.samples = stride_samples(a, align=job.align, n=job.samples, t_max=job.t_max)
    return r


def no_strides_reason(tel: Any, n_touchdowns: int) -> str:
    """Why a table that loaded gives no stride, for the "0 strides" warning.

    ``not hopping`` when the hip height barely changes over the valid samples, ``no touchdown
    found`` when it does but no touchdown was detected, else too few touchdowns for a stride
    (a stride runs from one touchdown to the next).
    """
    import numpy as np

    from jerboa_lab.model.telemetry import STRIDE_QUANTITIES

    missing = [
        q
        for q in STRIDE_QUANTITIES
        if q not in tel.columns or not np.isfinite(np.asarray(tel.columns[q], np.float64)).any()
    ]
    if missing:
        return "quantity missing: " + ", ".join(missing) + " never arrived"
    valid = np.asarray(tel.columns.get("valid", np.zeros(len(tel), bool)), bool)
    if not valid.any():
        return "no valid sample: the quantities never arrive together (gaps everywhere)"
    z = np.asarray(tel.columns["z_m"], np.float64)[valid]
    z = z[np.isfinite(z)]
    ptp = float(np.ptp(z)) if z.size else 0.0
    span = f"{valid.sum() / max(float(tel.meta.rate_hz), 1e-9):.1f} s of valid samples"
    if ptp < 0.01:
        return f"not hopping: the hip height varies by {ptp * 1e3:.1f} mm over {span}"
    if n_touchdowns == 0:
        return f"no touchdown found in {span} (the hip height varies by {ptp * 1e2:.1f} cm)"
    return f"only {n_touchdowns} touchdown(s) in {span}: a stride needs two"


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


def _without_path(msg: str, path: str | Path) -> str:
    """The message without a leading ``path: `` (the caller names the path once)."""
    for prefix in (f"{path}: ", f"{Path(path).resolve()}: "):
        if msg.startswith(prefix):
            return msg[len(prefix) :]
    return msg


def analyze_file(path: str | Path, job: StrideJob = StrideJob()) -> FileResult:
    """Load one log and build its stride table. Errors come back in ``error`` (without the
    path, which the caller names once), never raised, so one broken file does not stop a batch;
    an unexpected exception is reported as an internal error of that file."""
    import jerboa_lab

    src = str(Path(path).resolve())
    try:
        sha = file_sha256(path)
        tel = jerboa_lab.load(
            path,
            profile=job.profile,
            strict=job.strict,
            mapping=job.mapping,
            settings=dict(job.settings),
            sidecar=job.sidecar,
            require=True,  # no frame of the profile, or a quantity missing: a named failed input
        )
        return analyze_telemetry(tel, job, str(path), source_path=src, sha256=sha)
    except JerboaError as e:
        return FileResult(str(path), None, _without_path(str(e), path), source_path=src)
    except OSError as e:
        return FileResult(str(path), None, f"{e.strerror or e}", source_path=src)
    except Exception as e:  # a bug on one file: named, and the batch goes on
        msg = f"internal error {type(e).__name__}: {e} (please report it with this file)"
        return FileResult(str(path), None, msg, source_path=src)


def _progress(total: int, enabled: bool, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="file", disable=not enabled, file=sys.stderr)


WORKER_MODULES: tuple[str, ...] = (
    "jerboa_lab.analysis.strides",
    "jerboa_lab.ingest.mcap",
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
    desc: str = "strides",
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
                return run_pool(
                    paths, job, progress=progress, worker=worker, executor=ex, desc=desc
                )
        results: list[FileResult] = []
        with _progress(len(paths), progress, desc) as bar:
            for p in paths:
                results.append(worker(p, job))
                bar.update()
        return results
    from concurrent.futures import as_completed

    slots: list[FileResult | None] = [None] * len(paths)
    futs = {executor.submit(worker, paths[i], job): i for i in _largest_first(paths)}
    # the bar (and its monitor thread) only after the workers exist
    with _progress(len(paths), progress, desc) as bar:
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


def _safe_name(path: str) -> str:
    stem = Path(path).name
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in stem)


def partition_key(path: str | Path, sha256: str) -> str:
    """``<file name>-<first 12 hex of its SHA-256>``: unique per content, stable across runs."""
    return f"{_safe_name(str(path))}-{sha256[:12]}"


def _dask_task(path: str, job: StrideJob) -> FileResult:
    """Per-file job on a Dask worker."""
    return analyze_file(path, job)


def run_dask(
    paths: Sequence[str | Path],
    job: StrideJob = StrideJob(),
    *,
    address: str,
    out_dir: str | Path | None = None,
    progress: bool = True,
    client: Any = None,
    worker: Callable[[str, Any], Any] | None = None,
    desc: str = "strides (dask)",
) -> list[FileResult]:
    """Run the per-file job on a Dask ``distributed`` cluster (the paths must be readable there).

    ``worker`` replaces the stride job by another picklable ``(path, job) -> result`` (the
    catalogue's indexer).

    With ``out_dir`` the tables are written with :func:`write_dataset` as they come back
    (hive partitioning, ``out_dir/file=<key>/part-0.parquet``), which ``pandas.read_parquet``
    or DuckDB's ``read_parquet('out_dir/**/*.parquet', hive_partitioning = true)`` read back
    as one table.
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
    try:
        task = worker or _dask_task
        futs = [client.submit(task, str(p), job, pure=False) for p in paths]
        index = {f.key: i for i, f in enumerate(futs)}
        results: list[FileResult | None] = [None] * len(paths)
        bar = _progress(len(paths), progress, desc)
        try:
            for f in as_completed(futs):
                results[index[f.key]] = f.result()
                bar.update()
        finally:
            bar.close()
    finally:
        if own:
            client.close()
    done = [r for r in results if r is not None]
    if out_dir is not None:
        write_dataset(out_dir, done)
    return done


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


def _inputs_doc(results: Sequence[FileResult]) -> list[dict[str, Any]]:
    """Per input: path, status, strides and what was wrong (for a dataset's or table's metadata)."""
    return [
        {
            "path": r.path,
            "source_path": r.source_path,
            "source_sha256": r.sha256,
            "status": r.status,
            "strides": 0 if r.table is None else int(len(r.table)),
            "error": r.error,
            "warnings": list(r.warnings),
            **({"body_parameters": r.body_parameters} if r.body_parameters else {}),
        }
        for r in results
    ]


def _tmp_beside(out: Path) -> Path:
    """A hidden temporary name in ``out``'s folder (the rename onto ``out`` stays on one disk;
    dataset readers skip names starting with a dot)."""
    return out.with_name(f".{out.name}.tmp-{os.getpid()}")


@contextlib.contextmanager
def _atomic(out: Path) -> Iterator[Path]:
    """Yield a temporary path; on success rename it onto ``out``, on failure remove it, so
    ``out`` is either the old file or the complete new one, never half-written."""
    tmp = _tmp_beside(out)
    try:
        yield tmp
        os.replace(tmp, out)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_table(df: Any, out: str | Path, results: Sequence[FileResult] | None = None) -> Path:
    """Write the stride table atomically: ``.csv`` or ``.parquet`` (a folder: :func:`write_dataset`).

    For ``.csv``, ``results`` whose workers formatted their rows (``StrideJob(csv_rows=True)``)
    are written as they are, after the header: the same bytes as ``df.to_csv``, formatted in
    parallel. A ``.parquet`` carries the inputs (status, strides, errors) in its schema
    metadata under ``jerboa_lab.inputs``.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix == ".csv":
        out.parent.mkdir(parents=True, exist_ok=True)
        parts = _csv_parts(df, results)
        with _atomic(out) as tmp:
            if parts is None:
                df.to_csv(tmp, index=False)
            else:
                with tmp.open("w", encoding="utf-8", newline="") as fh:
                    fh.write(df.iloc[:0].to_csv(index=False))
                    fh.writelines(parts)
    elif suffix in (".parquet", ".pq"):
        import pyarrow.parquet as pq

        from jerboa_lab.model.arrow import strides_arrow

        out.parent.mkdir(parents=True, exist_ok=True)
        table = strides_arrow(df)  # NULL for missing values, units in the field metadata
        md = dict(table.schema.metadata or {})
        md[b"jerboa_lab.inputs"] = json.dumps(_inputs_doc(results or [])).encode()
        with _atomic(out) as tmp:
            pq.write_table(table.replace_schema_metadata(md), tmp)
    elif suffix == "":
        write_dataset(out, results or [])
    else:
        raise ConfigError(f"{out}: write .csv, .parquet, or a folder name for a Parquet dataset")
    return out


MANIFEST = "_jerboa_dataset.json"
"""The dataset's own record (readers skip names starting with ``_``): every partition's source
and the inputs of the last write."""


@dataclass
class DatasetWrite:
    """What :func:`write_dataset` did, partition keys (``file=<key>``) in each list."""

    out: Path
    written: list[str] = field(default_factory=list)
    replaced: list[str] = field(default_factory=list)  # old partitions of the same inputs, removed
    left: list[str] = field(default_factory=list)  # old partitions of inputs not given, kept
    removed: list[str] = field(default_factory=list)  # old partitions of inputs not given (clean)
    kept_failed: list[str] = field(default_factory=list)  # old partitions of inputs that failed now


def _read_manifest(out: Path) -> dict[str, Any]:
    m = out / MANIFEST
    if not m.exists():
        return {}
    try:
        return json.loads(m.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise InputFormatError(f"{m}: unreadable dataset record ({e}); move it away") from e


def dataset_sources(out: str | Path) -> dict[str, str | None]:
    """The partitions of an existing dataset: key -> absolute source path (None when unknown,
    e.g. a dataset written before the record existed). Empty for a missing folder; a folder
    that holds other things is refused, so a dataset never lands in a folder of logs."""
    out = Path(out)
    if not out.exists():
        return {}
    if not out.is_dir():
        raise ConfigError(f"{out} is a file, not a dataset folder; give a folder name")
    parts = {
        d.name[len("file=") :] for d in out.iterdir() if d.is_dir() and d.name.startswith("file=")
    }
    man = _read_manifest(out)
    if not man and not parts and any(out.iterdir()):
        raise ConfigError(
            f"{out} is a folder that holds other files, not a stride dataset; "
            "give a new or empty folder"
        )
    known = man.get("partitions", {})
    return {k: (known.get(k) or {}).get("source_path") for k in sorted(parts)}


def _write_partition(d: Path, table: Any) -> None:
    import pyarrow.parquet as pq

    from jerboa_lab.model.arrow import strides_arrow

    d.mkdir(parents=True, exist_ok=True)
    with _atomic(d / "part-0.parquet") as tmp:
        pq.write_table(strides_arrow(table), tmp)


def write_dataset(
    out: str | Path, results: Sequence[FileResult], *, clean: bool = False
) -> DatasetWrite:
    """Write or update a partitioned Parquet dataset, one partition per input with strides.

    Each partition ``file=<key>/part-0.parquet`` (key from :func:`partition_key`) is written
    to a temporary file and renamed. Old partitions of the inputs given (same source path, or
    same key) are replaced, except those of inputs that failed this time, which are kept;
    old partitions of inputs not given are left (``clean=True`` removes them). The record
    ``_jerboa_dataset.json`` is rewritten atomically last.
    """
    out = Path(out)
    before = dataset_sources(out)
    man = _read_manifest(out)
    out.mkdir(parents=True, exist_ok=True)
    rep = DatasetWrite(out)
    partitions: dict[str, Any] = dict(man.get("partitions", {}))
    new_keys: set[str] = set()
    for r in results:
        if r.table is None or not len(r.table):
            continue
        sha = r.sha256 or "0" * 12
        key = partition_key(r.path, sha)
        n = 2
        while key in new_keys:  # identical copies of one file under one name: still apart
            key = f"{partition_key(r.path, sha)}-{n}"
            n += 1
        new_keys.add(key)
        table = r.table.drop(columns=["file"])
        if "source_path" not in table:
            table.insert(0, "source_path", r.source_path or str(Path(r.path).resolve()))
            table.insert(1, "source_sha256", r.sha256)
        _write_partition(out / f"file={key}", table)
        partitions[key] = {
            "source_path": r.source_path,
            "source_sha256": r.sha256,
            "strides": int(len(table)),
            "written_unix_s": round(time.time(), 3),
        }
        rep.written.append(key)
    given = {r.source_path or str(Path(r.path).resolve()): r for r in results}
    for key, src in before.items():
        if key in new_keys:
            continue
        r = given.get(src) if src is not None else None
        if r is not None and r.table is None:
            rep.kept_failed.append(key)
        elif r is not None:
            rep.replaced.append(key)
        elif clean:
            rep.removed.append(key)
        else:
            rep.left.append(key)
    for key in rep.replaced + rep.removed:
        shutil.rmtree(out / f"file={key}", ignore_errors=True)
        partitions.pop(key, None)
    doc = {
        "format": "jerboa-lab stride dataset",
        "version": 1,
        "partitions": dict(sorted(partitions.items())),
        "last_write": {"written_unix_s": round(time.time(), 3), "inputs": _inputs_doc(results)},
    }
    with _atomic(out / MANIFEST) as tmp:
        tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return rep
