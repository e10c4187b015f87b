"""``jerboa-lab catalog``: index recordings and logs into a DuckDB catalogue, or query one."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from jerboa_lab.errors import ConfigError

HELP = "experiment catalogue: index every recording and log -> DuckDB + Parquet; query it"
DESCRIPTION = """\
Index every recording and CAN log under the given folders (files and glob patterns too) into
a catalogue, one row per file: path, size, mtime, content SHA-256, format, profile, the session
metadata (body, tail_mass_kg, seed, source), the gains in force at the start (one column per
gain: k_t k_p xdot_star k k_g eps t_s leap), t0_unix, duration_s, the stride statistics
(strides, strides_valid, speed_mean_mps and kappa_mean of the valid strides), the problems
found, and status (ok, warned, empty, failed) with the error of a file that cannot be read.

The catalogue is a DuckDB file (table 'runs'); the same rows are written as Parquet beside it
(lab.duckdb -> lab.parquet) for pandas, Polars or any SQL engine. Indexing is incremental: a
file with the size and mtime of its row is skipped unread, one whose content hash is unchanged
is skipped too; the others are indexed in --jobs worker processes (or on a Dask cluster with
--dask ADDRESS). Rows of files that no longer exist are dropped. OUT is updated in place when
it is a catalogue; a file that is not one is replaced only with --force. --rebuild re-indexes every file. Exit 2 when some file could not
be read (each is named on stderr and listed in the catalogue with status 'failed').

Given one catalogue (.duckdb or its .parquet) and no -o, lists its runs: --where takes any
SQL condition over the columns (DuckDB syntax), --columns chooses what is shown, --csv
prints CSV.

examples:
  jerboa-lab catalog logs/ day2/ -o lab.duckdb
  jerboa-lab catalog logs/ 'archive/**/*.log' -o lab.duckdb --jobs 2
  jerboa-lab catalog archive/ -o lab.duckdb --dask tcp://127.0.0.1:8786
  jerboa-lab catalog lab.duckdb --where "body='planar' and k_p>0.2"
  jerboa-lab catalog lab.duckdb --where "strides_valid > 5" --columns name,body,kappa_mean --csv
  duckdb lab.duckdb -c "select body, avg(kappa_mean) from runs group by body"
"""

SHOWN = (
    "name", "status", "body", "tail_mass_kg", "k_p", "xdot_star", "duration_s", "strides",
    "strides_valid", "speed_mean_mps", "kappa_mean", "path",
)  # fmt: skip
"""Columns listed by default."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from jerboa_lab.cli._common import add_log_inputs, add_no_progress

    p.add_argument(
        "inputs", nargs="+", metavar="DIR",
        help="folders, files or glob patterns to index; or one catalogue to query",
    )  # fmt: skip
    p.add_argument("-o", "--output", metavar="CATALOG", help="catalogue to write (.duckdb)")
    p.add_argument(
        "--jobs", "-j", type=int, default=None, metavar="N", help="processes (default: all cores)"
    )
    p.add_argument("--profile", metavar="PROFILE", help="robot profile for logs that carry none")
    add_log_inputs(p)
    p.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="index on a Dask scheduler's workers, e.g. tcp://host:8786 (they must see the paths)",
    )
    p.add_argument("--rebuild", action="store_true", help="re-index every file, changed or not")
    p.add_argument(
        "-f", "--force", action="store_true",
        help="replace an OUT that is not a catalogue (default: refuse)",
    )  # fmt: skip
    add_no_progress(p)
    p.add_argument("--where", metavar="SQL", help="query: SQL condition over the columns")
    p.add_argument(
        "--columns", metavar="A,B,...", help=f"query: columns to list (default: {','.join(SHOWN)})"
    )
    p.add_argument("--csv", action="store_true", help="query: print CSV")


def _is_catalog_file(p: Path) -> bool:
    return p.is_file() and p.suffix.lower() in (".duckdb", ".parquet", ".db")


def run(args: argparse.Namespace) -> int:
    if args.output is None:
        if len(args.inputs) == 1 and _is_catalog_file(Path(args.inputs[0])):
            return _query(args)
        raise ConfigError("give -o CATALOG.duckdb to index, or one catalogue file to query")
    if args.where or args.columns or args.csv:
        raise ConfigError("--where, --columns and --csv query a catalogue: give it without -o")
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError("--jobs must be at least 1")
    return _build(args)


def _build(args: argparse.Namespace) -> int:
    from jerboa_lab.analysis.catalog import CatalogJob, build_catalog, parquet_beside
    from jerboa_lab.cli._common import EXIT_ERROR, EXIT_OK, EXIT_PARTIAL, job_inputs

    out = Path(args.output)
    if out.suffix.lower() not in (".duckdb", ".db"):
        raise ConfigError(f"{out}: a catalogue is a DuckDB file: name it .duckdb")
    _refuse_non_catalog(out, args.force)
    rep = build_catalog(
        args.inputs,
        out,
        job=CatalogJob(profile=args.profile, **job_inputs(args)),
        jobs=args.jobs,
        progress=not args.no_progress,
        rebuild=args.rebuild,
        dask=args.dask,
    )
    for path in rep.failed:
        print(f"jerboa-lab: {path}: not indexed: see its row (status 'failed')", file=sys.stderr)
    touched = f", {rep.touched} of them only touched" if rep.touched else ""
    gone = f", {len(rep.removed)} removed (file gone)" if rep.removed else ""
    failed = f", {len(rep.failed)} failed" if rep.failed else ""
    print(
        f"{out}: {rep.total} run(s); indexed {len(rep.indexed)}{failed}, skipped "
        f"{rep.skipped} unchanged{touched}{gone}; also {parquet_beside(out)}"
    )
    if not rep.failed:
        return EXIT_OK
    return EXIT_PARTIAL if len(rep.failed) < rep.total else EXIT_ERROR


def _refuse_non_catalog(out: Path, force: bool) -> None:
    """The overwrite rule where it applies: an OUT (or its Parquet copy) that is not ours."""
    import duckdb

    from jerboa_lab.analysis.catalog import TABLE, parquet_beside
    from jerboa_lab.cli._common import refuse_existing

    pq = parquet_beside(out)
    if not out.exists():
        if pq.exists() and not _is_catalog_parquet(pq):
            refuse_existing(pq, force)  # a Parquet file there that is someone else's
        return
    try:
        con = duckdb.connect(str(out), read_only=True)
        try:
            tables = {r[0] for r in con.execute("show tables").fetchall()}
        finally:
            con.close()
    except duckdb.Error:
        tables = {"(not DuckDB)"}
    if tables and TABLE not in tables:
        refuse_existing(out, force)
        out.unlink()


def _is_catalog_parquet(pq: Path) -> bool:
    """A Parquet copy of a catalogue (it is rewritten with its DuckDB file)."""
    import pyarrow.parquet as papq

    try:
        names = set(papq.read_schema(pq).names)
    except (OSError, ValueError):
        return False
    return {"path", "sha256", "mtime_ns", "indexed_unix_s"} <= names


def _query(args: argparse.Namespace) -> int:
    from jerboa_lab.analysis.catalog import query_catalog

    db = Path(args.inputs[0])
    df = query_catalog(db, args.where)
    cols = [c.strip() for c in args.columns.split(",")] if args.columns else list(SHOWN)
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise ConfigError(
            f"--columns: no column {', '.join(missing)} (have: {', '.join(df.columns)})"
        )
    shown = df[cols]
    if args.csv:
        sys.stdout.write(shown.to_csv(index=False))
    elif len(shown):
        print(_text(shown))
    print(f"{len(df)} run(s)" + (f" where {args.where}" if args.where else ""), file=sys.stderr)
    return 0


def _text(df: Any) -> str:
    import pandas as pd

    def fmt(v: Any) -> str:
        if not isinstance(v, list | tuple) and pd.api.types.is_scalar(v) and pd.isna(v):
            return ""
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    return df.to_string(index=False, formatters={c: fmt for c in df.columns})
