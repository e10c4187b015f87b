"""``jerboa-lab report``: composition figure, return maps and stride summary -> html/pdf/png."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from jerboa_lab.cli._common import add_log_inputs, add_no_progress

HELP = "composition figure, return maps and stride summary -> html/pdf/png"
DESCRIPTION = """\
Analyse one or more logs and write the paper-style report:

  - the composition figure: one row per body (or group), one column per template (vertical phase
    plane, leg angle, pitch a1, shape a2), mean +- std of the valid strides aligned at touchdown
    (drawn only where at least N strides contribute, N printed in each row's label; --min-strides),
    stance shaded, and each 1-DOF template's prediction dashed black (the vertical limit cycle
    with the static sag g/omega^2, the fore-aft sweep, the HIR attitude system);
  - the return maps x[n+1] vs x[n] for kappa, w, pitch, shape, speed and apex height with the
    fitted map, bootstrap intervals and a verdict (stable / unstable / inconclusive /
    not enough strides), next to the templates' predicted eigenvalues;
  - the stride summary table per group (mean +- std in display units: ms, mm, g·m²·rad).

Every figure uses one colour per body and one legend, and the same unit for the same quantity.
.html embeds everything in one file; .pdf has one page per figure plus the tables; .png is the
composition figure alone (200 dpi).

Each input that fails, holds no frame of the profile, gives no strides or is damaged is named on
stderr and on the report page; the report is built from the rest and the exit code is 2
(partial). An existing OUT is replaced only with --force (docs/cli.md). --set KEY=VALUE and a
sidecar LOG.jerboa.toml give body parameters a log lacks (see strides --help); the report lists
them with the input.

examples:
  jerboa-lab report run.mcap -o report.html
  jerboa-lab report vertical.mcap point-mass.mcap planar.mcap --group-by body -o fig.pdf
  jerboa-lab report logs/ --group-by gain_k_t --align phase -o gains.png
  jerboa-lab report logs/ --group-by file --strides 5 -o last5.html   # the paper's 5 strides
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG", help="log files, folders or glob patterns")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="report.html, .pdf or .png")
    p.add_argument(
        "--group-by",
        default="body",
        metavar="COLUMN",
        help="stride-table column that makes the groups (body, file, gain_k_t, ...); default body",
    )
    p.add_argument(
        "--align",
        choices=("time", "phase"),
        default="time",
        help="time: seconds from TD (default, as the paper); phase: stance [0,1), flight [1,2)",
    )
    p.add_argument("--samples", type=int, default=100, help="grid points per phase (--align phase)")
    p.add_argument(
        "--strides",
        type=int,
        default=None,
        metavar="N",
        help="average the last N valid strides per group",
    )
    p.add_argument(
        "--min-strides",
        type=int,
        default=None,
        metavar="N",
        help="draw a mean only where at least N strides contribute (default half of each group)",
    )
    p.add_argument("--events", choices=("kinematic", "robot"), default="kinematic")
    p.add_argument("--fit-leg", action="store_true", help="fit the leg's omega, damping per file")
    p.add_argument("--profile", metavar="PROFILE", help="robot profile name or TOML")
    add_log_inputs(p)
    p.add_argument(
        "--jobs", "-j", type=int, default=None, metavar="N", help="processes (default all cores)"
    )
    p.add_argument(
        "--full-model", action="store_true",
        help="add the simulated robot's own return maps (kick experiments at each body's gains, "
             "a few seconds a body) to the verdicts and the return-map figure (group-by body)",
    )  # fmt: skip
    p.add_argument("--title", default="Jerboa Lab report")
    add_no_progress(p)
    p.add_argument(
        "--strict",
        action="store_true",
        help="fail a CAN log with any damaged or cut line (default: skip those lines, warn)",
    )
    p.add_argument("-f", "--force", action="store_true", help="replace OUT if it exists")


def run(args: argparse.Namespace) -> int:

    from jerboa_lab.analysis.averages import StrideSamples, group_averages
    from jerboa_lab.analysis.batch import StrideJob, concat_results, expand_inputs, run_pool
    from jerboa_lab.analysis.report import write_report
    from jerboa_lab.analysis.returnmaps import format_verdicts, template_return_maps
    from jerboa_lab.cli._common import (
        Stages,
        batch_exit,
        describe_body_parameters,
        job_inputs,
        name_inputs,
        refuse_existing,
    )
    from jerboa_lab.errors import ConfigError

    if args.min_strides is not None and args.min_strides < 1:
        raise ConfigError(f"--min-strides must be at least 1, got {args.min_strides}")
    paths = expand_inputs(args.logs, exclude=[args.output])
    if not paths:
        raise ConfigError("no log files found in " + " ".join(args.logs))
    refuse_existing(args.output, args.force)
    t_max = 1.0
    n = args.samples if args.align == "phase" else int(round(t_max / 0.002)) + 1
    job = StrideJob(
        args.profile, args.events, args.fit_leg, args.align, n, t_max, strict=args.strict,
        **job_inputs(args),
    )  # fmt: skip
    results = run_pool(paths, job, jobs=args.jobs, progress=not args.no_progress)
    notes = name_inputs(results, args)
    ok = [r for r in results if r.table is not None and len(r.table)]
    if not ok:
        raise ConfigError(
            f"no strides in any of the {len(results)} input(s) (each is named above); "
            "give logs of the robot hopping"
        )
    table = concat_results(ok)
    if args.group_by not in table:
        raise ConfigError(
            f"--group-by {args.group_by}: no such stride-table column (try body, file, gain_k_t)"
        )
    samples = [r.samples for r in ok if r.samples is not None]
    if args.align == "time":  # trim the common window to the longest group's typical stride
        valid = table[table["valid"]]
        dur = (valid["t_next_td"] - valid["t_td"]).groupby(valid[args.group_by]).median()
        cut = float(dur.max()) if len(dur) else t_max
        keep = samples[0].grid <= cut + 1e-9 if samples else None
        samples = [
            StrideSamples(
                s.grid[keep], s.align, {k: v[:, keep] for k, v in s.data.items()}, s.table, s.file
            )
            for s in samples
        ]
    stages = Stages(["averages", "return maps", "figures"], "report", not args.no_progress)
    with stages:
        with stages.step("averages"):
            averages = group_averages(samples, args.group_by, max_strides=args.strides)
        with stages.step("return maps"):
            full = None
            if getattr(args, "full_model", False) and args.group_by == "body":
                from jerboa_lab.sim2d.returnmap import full_model_for_table

                full = full_model_for_table(table, args.profile)
            maps = template_return_maps(table, group_by=args.group_by, profile=args.profile,
                                        full_model=full)  # fmt: skip
        with stages.step("figures"):
            out = _write_atomic(
                write_report,
                Path(args.output),
                averages,
                table,
                maps,
                profile=args.profile,
                group_by=args.group_by,
                title=args.title,
                sources=[_source(r, describe_body_parameters) for r in ok],
                notes=notes,
                min_strides=args.min_strides,
            )
    print(f"{len(ok)} file(s), {len(table)} strides ({int(table['valid'].sum())} valid) -> {out}")
    print(format_verdicts(maps))
    return batch_exit(results)


def _source(r: Any, describe: Any) -> str:
    """An input as the report lists it: its path, and the body parameters given for it."""
    bp = describe(r.body_parameters)
    return f"{r.path} (body parameters: {bp})" if bp else str(r.path)


def _write_atomic(writer: Any, out: Path, *a: Any, **kw: Any) -> Path:
    """``writer(tmp, ...)`` to a hidden name beside ``out`` (same suffix), then renamed onto it:
    an existing report is never left half-written."""
    import contextlib
    import os

    tmp = out.with_name(f".{out.stem}.tmp-{os.getpid()}{out.suffix}")
    try:
        writer(tmp, *a, **kw)
        os.replace(tmp, out)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return out
