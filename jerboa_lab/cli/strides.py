"""``jerboa-lab strides``: batch stride analysis of many logs -> one stride table."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from jerboa_lab.cli._common import add_log_inputs, add_no_progress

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
stride-to-stride return map is stable, from the valid strides, beside the templates'
predictions and (--full-model) the simulated robot's own; the table's first line names the
event source used.

Each input that fails, holds no frame of the profile (the message lists its ten most frequent
IDs and the messages the profile expects), lacks a quantity the strides need, gives no strides
(and why: not hopping, no touchdown found) or is damaged is named on stderr (and in the
output's metadata); the table is built from the rest and the exit code is 2 (partial); 1 when
no input gives a stride. An existing output is replaced only with --force (docs/cli.md).

A log without session metadata (candump, ASC, BLF) lacks the body parameters an MCAP declares:
give them with --set robot.com_offset_m=[FWD,UP] or --set session.tail_mass_kg=KG (repeatable),
or in a sidecar file LOG.jerboa.toml beside the log (run.log -> run.log.jerboa.toml, tables
[robot] / [session]); what was used is printed and kept in the Parquet metadata.

A folder OUT is a partitioned Parquet dataset with one partition per input, keyed by its name
and content hash (file=run.mcap-<sha256[:12]>), so day1/run.mcap and day2/run.mcap never
collide; every row carries source_path and source_sha256. Writing into an existing dataset adds
the new inputs' partitions; replacing the partitions of inputs given before needs --force; old
partitions of inputs not given are kept and listed (--clean removes them).

--jobs N runs the files in N worker processes (default: all cores), largest files first; the
same workers then format the CSV rows and compute the templates' predicted eigenvalues. The
table and the verdicts are the same for any N.

examples:
  jerboa-lab strides run.mcap -o strides.csv
  jerboa-lab strides logs/ 'archive/**/*.log' -o strides.parquet --jobs 2
  jerboa-lab strides logs/ -o dataset/                 # partitioned Parquet (one folder per file)
  jerboa-lab strides day2/ -o dataset/                 # add day 2's files to the dataset
  jerboa-lab strides run.mcap --fit-leg -o strides.csv # fit the leg's omega, damping first
  jerboa-lab strides run.log --set 'robot.com_offset_m=[0.004,0.01]' -o strides.csv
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
    add_log_inputs(p)
    p.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run the per-file jobs on a Dask scheduler, e.g. tcp://host:8786",
    )
    add_no_progress(p)
    p.add_argument(
        "--strict",
        action="store_true",
        help="fail a CAN log with any damaged or cut line (default: skip those lines, warn)",
    )
    p.add_argument("--no-verdicts", action="store_true", help="skip the return-map verdicts")
    p.add_argument(
        "--full-model", action="store_true",
        help="add the full model's prediction to the verdicts: kick experiments on the simulated "
             "robot at each body's gains (a few seconds a body; docs/fidelity.md)",
    )  # fmt: skip
    p.add_argument(
        "-f", "--force", action="store_true",
        help="replace an existing table, or the dataset partitions of inputs given before",
    )  # fmt: skip
    p.add_argument(
        "--clean", action="store_true",
        help="dataset: remove the partitions of inputs not given this time",
    )  # fmt: skip


def _summary(results: list[Any], df: Any, out: Any) -> None:
    ok = [r for r in results if r.table is not None and len(r.table)]
    n_valid = int(df["valid"].sum()) if len(df) else 0
    skipped = len(results) - len(ok)
    more = f" ({skipped} of {len(results)} input(s) failed or gave none)" if skipped else ""
    print(f"{len(ok)} file(s), {len(df)} strides ({n_valid} valid){more}", end="")
    print(f" -> {out}" if out else "")
    if len(df) and df["reason"].astype(str).ne("").any():
        counts = df.loc[~df["valid"], "reason"].astype(str).str.split("+").explode().value_counts()
        print("  invalid: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    if len(df) and "near_singular" in df and df["near_singular"].astype(bool).any():
        n_sing = int(df["near_singular"].astype(bool).sum())
        print(f"  {n_sing} strides near the singular line of h_w (column near_singular)")
    from jerboa_lab.cli._common import describe_body_parameters

    for r in results:
        if r.body_parameters:
            print(f"  {r.path}: body parameters {describe_body_parameters(r.body_parameters)}")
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


def _finish(args: argparse.Namespace, results: list[Any], executor: Any) -> int:
    """Stack, write and summarise the tables, and print the verdicts. With ``executor`` (the
    pool of the files) the templates' predictions run there meanwhile."""
    from jerboa_lab.analysis.batch import concat_results, write_dataset, write_table
    from jerboa_lab.cli._common import batch_exit, name_inputs

    name_inputs(results, args)
    df = concat_results(results)
    verdicts = not args.no_verdicts and len(df)
    pending = None
    if verdicts and executor is not None:
        from jerboa_lab.analysis.returnmaps import submit_predictions

        pending = submit_predictions(df, executor)
    out = args.output
    if out and _is_dataset(out):
        _say_dataset(write_dataset(out, results, clean=args.clean))
    elif out and not len(df):  # no input gave a stride: no empty table that looks like a result
        print(f"jerboa-lab: no strides in any input: {out} not written", file=sys.stderr)
        out = None
    elif out:
        write_table(df, out, results)
    _summary(results, df, out)
    if verdicts:
        from jerboa_lab.analysis.returnmaps import format_verdicts, template_return_maps

        full = None
        if getattr(args, "full_model", False):
            from jerboa_lab.sim2d.returnmap import full_model_for_table

            full = full_model_for_table(df, args.profile)
        print(format_verdicts(template_return_maps(df, predictions=pending, full_model=full)))
    return batch_exit(results)


def _is_dataset(out: str) -> bool:
    return not out.lower().endswith((".csv", ".parquet", ".pq"))


def _say_dataset(rep: Any) -> None:
    """What happened to the old partitions, on stderr."""

    def keys(ks: list[str]) -> str:
        return ", ".join(f"file={k}" for k in ks[:5]) + (
            f" and {len(ks) - 5} more" if len(ks) > 5 else ""
        )

    if rep.replaced:
        print(f"jerboa-lab: replaced {len(rep.replaced)} old partition(s) of these inputs: "
              f"{keys(rep.replaced)}", file=sys.stderr)  # fmt: skip
    if rep.kept_failed:
        print(f"jerboa-lab: kept {len(rep.kept_failed)} old partition(s) of inputs that failed "
              f"now: {keys(rep.kept_failed)}", file=sys.stderr)  # fmt: skip
    if rep.removed:
        print(f"jerboa-lab: --clean removed {len(rep.removed)} partition(s) of inputs not given: "
              f"{keys(rep.removed)}", file=sys.stderr)  # fmt: skip
    if rep.left:
        print(f"jerboa-lab: left {len(rep.left)} partition(s) of inputs not given this time: "
              f"{keys(rep.left)} (--clean removes them)", file=sys.stderr)  # fmt: skip


def _check_output(args: argparse.Namespace, paths: list[Any]) -> None:
    """The overwrite rule, before any work: an existing table, or dataset partitions of these
    inputs, are replaced only with --force."""
    from pathlib import Path

    from jerboa_lab.analysis.batch import dataset_sources
    from jerboa_lab.cli._common import refuse_existing
    from jerboa_lab.errors import ConfigError, OutputExistsError

    if not args.output:
        if args.clean:
            raise ConfigError("--clean is for a dataset folder given with -o")
        return
    if not _is_dataset(args.output):
        if args.clean:
            raise ConfigError("--clean is for a dataset folder; -o names a single table")
        refuse_existing(args.output, args.force)
        return
    before = dataset_sources(args.output)
    given = {str(Path(p).resolve()) for p in paths}
    clash = [k for k, src in before.items() if src in given]
    if clash and not args.force:
        raise OutputExistsError(
            args.output,
            f"it holds the partitions of {len(clash)} of these inputs (file={clash[0]}"
            + (", ..." if len(clash) > 1 else "")
            + "); pass --force to replace them",
        )


def run(args: argparse.Namespace) -> int:
    from jerboa_lab.analysis.batch import StrideJob, expand_inputs, open_pool, run_dask, run_pool
    from jerboa_lab.cli._common import job_inputs
    from jerboa_lab.errors import ConfigError

    paths = expand_inputs(args.logs, exclude=[args.output] if args.output else [])
    if not paths:
        raise ConfigError("no log files found in " + " ".join(args.logs))
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError("--jobs must be at least 1")
    _check_output(args, paths)
    csv_rows = bool(args.output) and args.output.lower().endswith(".csv") and not args.dask
    job = StrideJob(
        profile=args.profile,
        events=args.events,
        fit_leg=args.fit_leg,
        csv_rows=csv_rows,
        strict=args.strict,
        **job_inputs(args),
    )
    progress = not args.no_progress
    if args.dask:
        results = run_dask(paths, job, address=args.dask, progress=progress)
        return _finish(args, results, None)
    # one pool for the files and then the verdicts' template predictions
    with open_pool(args.jobs, len(paths)) as ex:
        results = run_pool(paths, job, jobs=args.jobs, progress=progress, executor=ex)
        return _finish(args, results, ex)
