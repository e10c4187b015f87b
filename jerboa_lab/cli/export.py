"""``jerboa-lab export``: a log -> a Rerun recording (.rrd) to scrub in the Rerun viewer."""

from __future__ import annotations

import argparse
import sys

from jerboa_lab.cli._common import add_log_inputs, add_no_progress

HELP = "export a log to a Rerun recording (.rrd)"
DESCRIPTION = """\
Analyse a log and write a Rerun recording: the telemetry time series on a 'time' timeline and a
'stride' timeline, a text event at every touchdown and liftoff, the stride table (kappa, w, beta,
apex, ...) one value per stride, the template coordinates (vertical x = (chi, chidot/omega) and its
phase, the attitude a = M2 (phi1, phi2)) and the planar robot (body, leg, tail) drawn from the
telemetry, so the log can be scrubbed stride by stride. An existing OUT.rrd is replaced only with --force.

examples:
  jerboa-lab export run.mcap --rrd run.rrd
  rerun run.rrd                                   # open it in the Rerun viewer
  jerboa-lab export run.log --rrd run.rrd --draw-hz 100 --events robot
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG", help="a log file (.mcap .log .asc .blf .trc .csv)")
    p.add_argument("--rrd", required=True, metavar="OUT.rrd", help="the Rerun recording to write")
    p.add_argument(
        "--draw-hz", type=float, default=50.0, help="rate of the robot drawing (default 50)"
    )
    p.add_argument("--events", choices=("kinematic", "robot"), default="kinematic")
    p.add_argument("--profile", metavar="PROFILE", help="robot profile name or TOML")
    add_log_inputs(p)
    p.add_argument("-f", "--force", action="store_true", help="replace OUT.rrd if it exists")
    add_no_progress(p)


def run(args: argparse.Namespace) -> int:
    from jerboa_lab.analysis.rerun_export import export_rrd
    from jerboa_lab.analysis.strides import analyze
    from jerboa_lab.cli._common import Stages, describe_body_parameters, load_log, refuse_existing
    from jerboa_lab.errors import ConfigError

    if not args.rrd.lower().endswith(".rrd"):
        raise ConfigError(f"{args.rrd}: the Rerun recording must end in .rrd")
    if args.draw_hz < 0:
        raise ConfigError("--draw-hz must be >= 0")
    refuse_existing(args.rrd, args.force)
    progress = not args.no_progress
    with Stages(["reading", "strides", "writing"], "export", progress) as st:
        with st.step("reading"):
            tel = load_log(args, args.log, progress=progress)
        with st.step("strides"):
            a = analyze(tel, args.profile, events=args.events, file=str(args.log))
        with st.step("writing"):
            out = export_rrd(a, args.rrd, draw_hz=args.draw_hz)
    print(f"{args.log}: {len(a.table)} strides, {tel.duration_s:.1f} s -> {out}")
    bp = describe_body_parameters(tel.meta.extra.get("body_parameters") or {})
    if bp:
        print(f"  body parameters {bp}")
    if not len(a.table):
        from jerboa_lab.analysis.batch import no_strides_reason

        why = no_strides_reason(tel, len(a.events))
        print(f"jerboa-lab: {args.log}: warning: 0 strides: {why}", file=sys.stderr)
    return 0
