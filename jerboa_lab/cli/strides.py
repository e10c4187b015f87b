"""``jerboa-lab strides``: batch stride analysis of many logs -> one stride table."""

from __future__ import annotations

import argparse
import sys
from typing import Any

HELP = "batch stride analysis of many logs -> stride table (csv/parquet)"
DESCRIPTION = """\
Segment every log into strides (touchdown -> liftoff -> next touchdown) and write one row per
stride with the template coordinates: TD angle beta, leg-frame TD velocity w = (w_tan, w_rad),
velocity gain kappa, attitude a = M2 (phi1, phi2) at TD and LO, apex height, speed, gains in
force, and whether the stride is valid (and why not). Columns: docs/strides.md.

Touchdown and liftoff come from the kinematics (toe height; leg spring + damper force), refined
to sub-sample precision with ballistic fits of the flights. Where the robot reports its mode the
per-stride disagreement is in td_robot_dt / lo_robot_dt; --events robot uses the robot's events.
After the table, a verdict per template (kappa, w, pitch, shape, speed, apex) says whether its
stride-to-stride return map is stable, from the valid strides.

--jobs N runs the files in N worker processes (default: all cores), largest files first; the
same workers then format the CSV rows and compute the templates' predicted eigenvalues. The
table and the verdicts are the same for any N.

examples:
  jerboa-lab strides run.mcap -o strides.csv
  jerboa-lab strides logs/ 'archive/**/*.log' -o strides.parquet --jobs 2
  jerboa-lab strides logs/ -o dataset/                 # partitioned Parquet (one folder per file)
  jerboa-lab strides run.mcap --fit-leg -o strides.csv # fit the leg's omega, damping first
  jerboa-lab strides archive/ --dask tcp://127.0.0.1:8786 -o dataset/
  duckdb -c "select body, avg(kappa) from read_parquet('dataset/**/*.parquet',
             hive_partitioning = true) where valid group by body"
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG", help="log files, folders or glob patterns")
    p.add_argument(
        "-o", "--output", metavar="OUT",
        help="stride table: .csv, .parquet, or a folder for a partitioned Parquet dataset",
    )  # fmt: skip
    p.add_argument(
        "--jobs", "-j", type=int, default=None, metavar="N", help="processes (default: all cores)"
    )
    p.add_argument(
        "--events", choices=("kinematic", "robot"), default="kinematic",
        help="what defines TD/LO: the kinematics (default) or the robot's reported mode",
    )  # fmt: skip
    p.add_argument(
        "--fit-leg",
        action="store_true",
        help="fit the leg's omega and damping ratio per file first",
    )
    p.add_argument(
        "--profile", metavar="PROFILE", help="robot profile name or TOML (default jerboa-boom-v1)"
    )
    p.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run the per-file jobs on a Dask scheduler, e.g. tcp://host:8786",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-verdicts", action="store_true", help="skip the return-map verdicts")


def _summary(results: list[Any], df: Any, out: Any) -> None:
    ok = [r for r in results if r.table is not None]
    n_valid = int(df["valid"].sum()) if len(df) else 0
    print(f"{len(ok)} file(s), {len(df)} strides ({n_valid} valid)", end="")
    print(f" -> {out}" if out else "")
    if len(df) and df["reason"].astype(str).ne("").any():
        counts = df.loc[~df["valid"], "reason"].astype(str).str.split("+").explode().value_counts()
        print("  invalid: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    if len(df) and "near_singular" in df and df["near_singular"].astype(bool).any():
        n_sing = int(df["near_singular"].astype(bool).sum())
        print(f"  {n_sing} strides near the singular line of h_w (column near_singular)")
    for r in ok:
        if r.leg_fit:
            lf = r.leg_fit
            print(
                f"  {r.path}: leg omega = {lf['omega_radps']:.2f} rad/s, damping ratio = {lf['damping_ratio']:.3f}"
            )
    if len(df) and df["td_robot_dt"].notna().any():
        td = df["td_robot_dt"].abs().median() * 1e3
        lo = df["lo_robot_dt"].abs().median() * 1e3
        miss = int(df["td_robot_dt"].isna().sum())
        print(
            f"  robot vs kinematic events: median |dTD| {td:.2f} ms, |dLO| {lo:.2f} ms, {miss} strides unmatched"
        )


def _finish(args: argparse.Namespace, results: list[Any], out_dir: Any, executor: Any) -> int:
    """Stack, write and summarise the tables, and print the verdicts. With ``executor`` (the
    pool of the files) the templates' predictions run there meanwhile."""
    from jerboa_lab.analysis.batch import concat_results, write_table

    failed = [r for r in results if r.error]
    for r in failed:
        print(f"jerboa-lab: {r.path}: {r.error}", file=sys.stderr)
    df = concat_results(results)
    verdicts = not args.no_verdicts and len(df)
    pending = None
    if verdicts and executor is not None:
        from jerboa_lab.analysis.returnmaps import submit_predictions

        pending = submit_predictions(df, executor)
    if args.output and out_dir is None:
        write_table(df, args.output, results)
    _summary(results, df, args.output)
    if verdicts:
        from jerboa_lab.analysis.returnmaps import format_verdicts, template_return_maps

        print(format_verdicts(template_return_maps(df, predictions=pending)))
    if failed and len(failed) == len(results):
        return 1
    return 2 if failed else 0


def run(args: argparse.Namespace) -> int:
    from jerboa_lab.analysis.batch import StrideJob, expand_inputs, open_pool, run_dask, run_pool
    from jerboa_lab.errors import ConfigError

    paths = expand_inputs(args.logs, exclude=[args.output] if args.output else [])
    if not paths:
        raise ConfigError("no log files found in " + " ".join(args.logs))
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError("--jobs must be at least 1")
    csv_rows = bool(args.output) and args.output.lower().endswith(".csv") and not args.dask
    job = StrideJob(
        profile=args.profile, events=args.events, fit_leg=args.fit_leg, csv_rows=csv_rows
    )
    progress = not args.no_progress
    if args.dask:
        out_dir = (
            args.output if args.output and not args.output.endswith((".csv", ".parquet")) else None
        )
        results = run_dask(paths, job, address=args.dask, out_dir=out_dir, progress=progress)
        return _finish(args, results, out_dir, None)
    # one pool for the files and then the verdicts' template predictions
    with open_pool(args.jobs, len(paths)) as ex:
        results = run_pool(paths, job, jobs=args.jobs, progress=progress, executor=ex)
        return _finish(args, results, None, ex)
