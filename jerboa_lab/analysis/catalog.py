"""The experiment catalogue: one row per recording or log, in DuckDB and Parquet.

A lab with hundreds of runs asks "every planar run with the 0.1 kg tail and k_p above 0.2";
:func:`build_catalog` indexes every log under some folders into a DuckDB file (table
:data:`TABLE`) and writes the same rows as Parquet beside it (``lab.duckdb`` ->
``lab.parquet``), so pandas, Polars or any SQL engine can read it without DuckDB.

Per file (:func:`index_file`): path, size, mtime, content SHA-256, format, profile, the session
metadata (body, tail mass, seed, source), the gains in force at the start (one column per gain,
named as the gain: ``k_p``, ``xdot_star`` ...; from the session metadata or the robot's first
report), start time, duration, the stride statistics (count, valid, mean forward speed and mean
velocity gain kappa of the valid strides) and the problems found (damage, truncation, no
strides; a file that cannot be read at all is listed with ``status = 'failed'`` and its error).

Incremental: a file whose size and mtime equal its row's is skipped unread; one whose size or
mtime changed is hashed, and skipped too when its content hash is the row's (only its mtime is
updated); everything else is (re-)indexed, in parallel through
:func:`jerboa_lab.analysis.batch.run_pool`. Rows of files that no longer exist are dropped.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jerboa_lab.errors import ConfigError, InputFormatError, JerboaError

TABLE = "runs"
CATALOG_VERSION = 1


def _gain_names() -> tuple[str, ...]:
    from jerboa_lab.model.profile import GAIN_NAMES

    return tuple(GAIN_NAMES)


def columns() -> dict[str, str]:
    """Catalogue columns and their DuckDB types (docs/cli.md lists their meaning)."""
    return {
        "path": "VARCHAR",
        "name": "VARCHAR",
        "size_bytes": "BIGINT",
        "mtime_ns": "BIGINT",
        "sha256": "VARCHAR",
        "status": "VARCHAR",  # ok | warned | empty | failed
        "format": "VARCHAR",
        "profile": "VARCHAR",
        "profile_hash": "VARCHAR",
        "body": "VARCHAR",
        "tail_mass_kg": "DOUBLE",
        "seed": "BIGINT",
        "source": "VARCHAR",
        **dict.fromkeys(_gain_names(), "DOUBLE"),
        "t0_unix": "DOUBLE",
        "duration_s": "DOUBLE",
        "strides": "BIGINT",
        "strides_valid": "BIGINT",
        "speed_mean_mps": "DOUBLE",
        "kappa_mean": "DOUBLE",
        "problems": "VARCHAR[]",
        "error": "VARCHAR",
        "metadata_json": "VARCHAR",
        "indexed_unix_s": "DOUBLE",
    }


@dataclass(frozen=True)
class CatalogJob:
    """Options of the per-file indexing job (picklable)."""

    profile: str | None = None
    mapping: str | None = None  # mapping file for MCAP topics of decoded signals (--mapping)
    settings: tuple[tuple[str, Any], ...] = ()  # body parameters, dotted keys (--set)
    sidecar: bool = True  # also read each log's <log>.jerboa.toml


@dataclass
class CatalogRow:
    """One catalogue row (``values``), or the file's error inside it."""

    path: str
    values: dict[str, Any] = field(default_factory=dict)

    @property
    def error(self) -> str:
        return str(self.values.get("error") or "")


def _finite(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _meta(md: dict[str, str], key: str) -> str | None:
    """A session metadata value by its last two name parts (``session.body``), any record."""
    for k, v in md.items():
        if k.endswith(key) and str(v) != "":
            return str(v)
    return None


def _body(md: dict[str, str], tel: Any, table: Any) -> str | None:
    b = _meta(md, "session.body")
    if b:
        return b
    if table is not None and len(table) and "body" in table:
        labels = table["body"].astype(str)
        known = labels[labels != "unknown"]
        if len(known):
            return str(known.mode().iloc[0])
    import numpy as np

    from jerboa_lab.model.frames import Body

    col = np.asarray(tel.columns.get("body", np.empty(0)))
    col = col[col > 0]
    if col.size:
        return Body(int(np.bincount(col).argmax())).label
    return None


def _gains_at_start(tel: Any) -> dict[str, float | None]:
    import numpy as np

    out: dict[str, float | None] = {}
    for g in _gain_names():
        a = np.asarray(tel.columns.get(f"gain_{g}", np.empty(0)), np.float64)
        k = np.flatnonzero(np.isfinite(a))
        out[g] = float(a[k[0]]) if k.size else None
    return out


def _stats(table: Any) -> dict[str, Any]:
    if table is None or not len(table):
        return {"strides": 0, "strides_valid": 0, "speed_mean_mps": None, "kappa_mean": None}
    v = table[table["valid"].astype(bool)]
    return {
        "strides": int(len(table)),
        "strides_valid": int(len(v)),
        "speed_mean_mps": _finite(v["speed_mean"].mean()) if len(v) else None,
        "kappa_mean": _finite(v["kappa"].mean()) if len(v) else None,
    }


def _stat_values(path: Path, sha: str | None = None) -> dict[str, Any]:
    st = path.stat()
    from jerboa_lab.analysis.batch import file_sha256

    return {
        "path": str(path.resolve()),
        "name": path.name,
        "size_bytes": int(st.st_size),
        "mtime_ns": int(st.st_mtime_ns),
        "sha256": sha or file_sha256(path),
    }


def index_file(path: str | Path, job: CatalogJob = CatalogJob()) -> CatalogRow:
    """One file's catalogue row. Never raises for a bad file: it is listed with its error."""
    import jerboa_lab
    from jerboa_lab.analysis.batch import StrideJob, _without_path, analyze_telemetry

    p = Path(path)
    values: dict[str, Any] = dict.fromkeys(columns())
    values.update(problems=[], indexed_unix_s=round(time.time(), 3))
    try:
        values.update(_stat_values(p))
    except OSError as e:
        values.update(path=str(p.resolve()), name=p.name, status="failed", error=str(e))
        return CatalogRow(str(p), values)
    try:
        tel = jerboa_lab.load(
            p,
            profile=job.profile,
            mapping=job.mapping,
            settings=dict(job.settings),
            sidecar=job.sidecar,
        )
        res = analyze_telemetry(tel, StrideJob(profile=job.profile), str(p))
    except JerboaError as e:
        values.update(status="failed", error=_without_path(str(e), p))
        return CatalogRow(str(p), values)
    except Exception as e:  # a bug on one file: listed, and the catalogue goes on
        values.update(status="failed", error=f"internal error {type(e).__name__}: {e}")
        return CatalogRow(str(p), values)
    md = dict(tel.meta.extra.get("recording_metadata") or {})
    values.update(
        status=res.status,
        format=str(tel.meta.extra.get("format", "")),
        profile=_meta(md, "profile.name") or tel.meta.profile_name or None,
        profile_hash=_meta(md, "profile.hash") or tel.meta.profile_hash or None,
        body=_body(md, tel, res.table),
        tail_mass_kg=_finite(_meta(md, "session.tail_mass_kg")),
        seed=int(s) if (s := _meta(md, "session.seed")) and s.lstrip("-").isdigit() else None,
        source=_meta(md, "session.source"),
        t0_unix=_finite(tel.meta.t0_unix) if len(tel) else None,
        duration_s=float(tel.duration_s),
        problems=list(res.warnings),
        metadata_json=json.dumps(md, sort_keys=True) if md else None,
        **_gains_at_start(tel),
        **_stats(res.table),
    )
    return CatalogRow(str(p), values)


def _index_worker(path: str | Path, job: Any) -> Any:
    """:func:`index_file` in the batch pool's worker signature."""
    return index_file(path, job)


# ====================================================================================== storage


def parquet_beside(db: str | Path) -> Path:
    """Where the Parquet copy of a catalogue lives: ``lab.duckdb`` -> ``lab.parquet``."""
    return Path(db).with_suffix(".parquet")


def _connect(db: Path, read_only: bool = False) -> Any:
    import duckdb

    try:
        return duckdb.connect(str(db), read_only=read_only)
    except duckdb.Error as e:
        raise InputFormatError(f"{db}: not a DuckDB catalogue ({e})") from e


def read_catalog(db: str | Path) -> Any:
    """All rows of a catalogue (DuckDB file, or its Parquet copy) as a pandas DataFrame."""
    return query_catalog(db, None)


def _is_catalog(con: Any) -> bool:
    rows = con.execute(
        "select count(*) from information_schema.tables where table_name = ?", [TABLE]
    ).fetchone()
    return bool(rows and rows[0])


def query_catalog(db: str | Path, where: str | None, order_by: str = "path") -> Any:
    """Rows matching the SQL condition ``where`` (any DuckDB expression over the columns)."""
    import duckdb

    db = Path(db)
    if not db.exists():
        raise InputFormatError(f"{db}: no such catalogue")
    if db.suffix.lower() == ".parquet":
        con, src = duckdb.connect(), f"read_parquet('{_sql_str(db)}')"
    else:
        con, src = _connect(db, read_only=True), TABLE
        if not _is_catalog(con):
            con.close()
            raise InputFormatError(
                f"{db}: a DuckDB file without a '{TABLE}' table (not a catalogue)"
            )
    sql = f"select * from {src}" + (f" where ({where})" if where else "") + f" order by {order_by}"
    try:
        return con.execute(sql).df()
    except duckdb.Error as e:
        raise ConfigError(f"--where {where!r}: {str(e).splitlines()[0]}") from e
    finally:
        con.close()


def _sql_str(p: Path) -> str:
    return str(p).replace("'", "''")


def _existing(con: Any) -> dict[str, dict[str, Any]]:
    if not _is_catalog(con):
        return {}
    cur = con.execute(f"select * from {TABLE}")
    names = [d[0] for d in cur.description]
    return {r[0]: dict(zip(names, r, strict=True)) for r in cur.fetchall()}


def _frame(rows: Sequence[dict[str, Any]]) -> Any:
    import pandas as pd

    cols = list(columns())
    return pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)


def _store(con: Any, rows: Sequence[dict[str, Any]], db: Path) -> None:
    """Replace the table by ``rows`` in one transaction, then its Parquet copy (atomically)."""
    df = _frame(rows)  # noqa: F841 - read by DuckDB's replacement scan below
    cols = ", ".join(f'"{c}" {t}' for c, t in columns().items())
    sel = ", ".join(f'cast("{c}" as {t}) as "{c}"' for c, t in columns().items())
    con.execute("begin transaction")
    try:
        con.execute(f"create or replace table {TABLE} ({cols})")
        con.execute(f"insert into {TABLE} select {sel} from df")
        con.execute(
            "create or replace table catalog_info as select ? as version, ? as written_unix_s",
            [CATALOG_VERSION, time.time()],
        )
        con.execute("commit")
    except Exception:
        con.execute("rollback")
        raise
    pq = parquet_beside(db)
    tmp = pq.with_name(f".{pq.name}.tmp")
    con.execute(f"copy (select * from {TABLE} order by path) to '{_sql_str(tmp)}' (format parquet)")
    os.replace(tmp, pq)


# ====================================================================================== building


@dataclass
class CatalogReport:
    """What :func:`build_catalog` did (counts of files)."""

    db: Path
    parquet: Path
    indexed: list[str] = field(default_factory=list)  # read and (re-)indexed this time
    skipped: int = 0  # unchanged (size + mtime, or content hash): not read
    touched: int = 0  # of the skipped: mtime changed, content hash equal
    removed: list[str] = field(default_factory=list)  # rows of files that no longer exist
    failed: list[str] = field(default_factory=list)  # indexed with status 'failed'
    total: int = 0  # rows in the catalogue now


def build_catalog(
    inputs: Sequence[str | Path],
    db: str | Path,
    *,
    job: CatalogJob = CatalogJob(),
    jobs: int | None = None,
    progress: bool = False,
    rebuild: bool = False,
    dask: str | None = None,
) -> CatalogReport:
    """Index every log under ``inputs`` (files, folders, globs) into the catalogue ``db``.

    An existing catalogue is updated incrementally (module docstring); ``rebuild`` re-indexes
    every file. A ``db`` that exists but is not a catalogue is refused (InputFormatError).
    ``dask``: a scheduler address; the files are indexed on its workers (they must see the
    paths) instead of ``jobs`` local processes.
    """
    from jerboa_lab.analysis.batch import expand_inputs, file_sha256, run_dask, run_pool

    db = Path(db)
    pq = parquet_beside(db)
    paths = expand_inputs(inputs, exclude=[db, pq])
    if not paths:
        raise ConfigError("no logs found among the inputs (.mcap .log .asc .blf .trc .csv)")
    db.parent.mkdir(parents=True, exist_ok=True)
    fresh = not db.exists()
    con = _connect(db)
    try:
        if not fresh and not _is_catalog(con) and con.execute("show tables").fetchall():
            raise InputFormatError(f"{db}: a DuckDB file that holds other tables, not a catalogue")
        old = {} if rebuild else _existing(con)
        rep = CatalogReport(db, pq)
        keep: dict[str, dict[str, Any]] = {}
        todo: list[Path] = []
        for p in paths:
            key = str(p.resolve())
            row = old.get(key)
            if row is not None:
                st = p.stat()
                if row["size_bytes"] == st.st_size and row["mtime_ns"] == st.st_mtime_ns:
                    keep[key] = row
                    rep.skipped += 1
                    continue
                if row["size_bytes"] == st.st_size and row["sha256"] == file_sha256(p):
                    keep[key] = {**row, "mtime_ns": int(st.st_mtime_ns)}
                    rep.skipped += 1
                    rep.touched += 1
                    continue
            todo.append(p)
        results: list[Any] = []
        if todo and dask:
            results = run_dask(
                todo,
                job,
                address=dask,
                progress=progress,
                worker=_index_worker,
                desc="catalog (dask)",
            )
        elif todo:
            results = run_pool(
                todo,
                job,
                jobs=jobs,
                progress=progress,
                worker=_index_worker,
                desc="catalog",
            )
        for r in results:
            v = r.values
            keep[v["path"]] = v
            rep.indexed.append(v["path"])
            if v["status"] == "failed":
                rep.failed.append(v["path"])
        for key in old:
            if key not in keep and not Path(key).exists():
                rep.removed.append(key)
            elif key not in keep:
                keep[key] = old[key]  # a file indexed earlier from other folders: kept
        rows = [keep[k] for k in sorted(keep)]
        rep.total = len(rows)
        _store(con, rows, db)
    finally:
        con.close()
    return rep
