"""``jerboa-lab report``: composition figure, return maps and stride summary -> html/pdf/png."""

from __future__ import annotations

import argparse
import sys

HELP = "composition figure, return maps and stride summary -> html/pdf/png"
DESCRIPTION = """\
Analyse one or more logs and write the paper-style report:

  - the composition figure: one column per template (vertical phase plane, leg angle, pitch a1,
    shape a2), one row per group, mean +- std of the valid strides aligned at touchdown, stance
    shaded, and each 1-DOF template's prediction in black (the vertical limit cycle offset by the
    static sag g/omega^2, the fore-aft sweep, the HIR attitude system);
  - the return maps x[n+1] vs x[n] for kappa, w, pitch, shape, speed and apex height with the
    fitted map, bootstrap intervals and a verdict (stable / unstable / inconclusive /
    not enough strides), next to the templates' predicted eigenvalues;
  - the stride summary table per group.

.html embeds everything in one file; .pdf has one page per figure plus the tables; .png is the
composition figure alone (200 dpi).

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
    p.add_argument("--events", choices=("kinematic", "robot"), default="kinematic")
    p.add_argument("--fit-leg", action="store_true", help="fit the leg's omega, damping per file")
    p.add_argument("--profile", metavar="PROFILE", help="robot profile name or TOML")
    p.add_argument(
        "--jobs", "-j", type=int, default=None, metavar="N", help="processes (default all cores)"
    )
    p.add_argument("--title", default="Jerboa Lab report")
    p.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:

    from jerboa_lab.analysis.averages import StrideSamples, group_averages
    from jerboa_lab.analysis.batch import StrideJob, concat_results, expand_inputs, run_pool
    from jerboa_lab.analysis.report import write_report
    from jerboa_lab.analysis.returnmaps import format_verdicts, template_return_maps
    from jerboa_lab.errors import ConfigError

    paths = expand_inputs(args.logs, exclude=[args.output])
    if not paths:
        raise ConfigError("no log files found")
    t_max = 1.0
    n = args.samples if args.align == "phase" else int(round(t_max / 0.002)) + 1
    job = StrideJob(args.profile, args.events, args.fit_leg, args.align, n, t_max)
    results = run_pool(paths, job, jobs=args.jobs, progress=not args.no_progress)
    for r in results:
        if r.error:
            print(f"jerboa-lab: {r.path}: {r.error}", file=sys.stderr)
    ok = [r for r in results if r.table is not None]
    if not ok:
        return 1
    table = concat_results(ok)
    if not len(table):
        raise ConfigError("no strides found in " + ", ".join(str(p) for p in paths))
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
    averages = group_averages(samples, args.group_by, max_strides=args.strides)
    maps = template_return_maps(table, group_by=args.group_by, profile=args.profile)
    out = write_report(
        args.output,
        averages,
        table,
        maps,
        profile=args.profile,
        group_by=args.group_by,
        title=args.title,
        sources=[str(p) for p in paths],
    )
    print(f"{len(ok)} file(s), {len(table)} strides ({int(table['valid'].sum())} valid) -> {out}")
    print(format_verdicts(maps))
    return 0 if len(ok) == len(results) else 2
