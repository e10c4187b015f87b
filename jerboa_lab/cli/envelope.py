"""``jerboa-lab envelope``: the simulated robot's stability envelope over a grid of gains."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

HELP = "stability envelope: hop the simulated robot from rest over a grid of gains -> figure, table"

DESCRIPTION = """\
Run the simulated robot (pymunk physics + the emulated controller) from rest at every point of a
grid of gains and physical parameters, for --duration seconds or until it falls, in parallel, and
draw over the grid: strides hopped (fallen points crossed), converged speed, spectral radius of
the stride-to-stride speed map (estimated from the run: the slope of the touchdown-speed
deviations from stride to stride) and the drift of the body pitch at touchdown (what ends a
planar robot whose CoM is aft of the hip). docs/sim2d.md, 'Stability envelope'.

--vary NAME=START:STOP:STEP (stop included) or NAME=V1,V2,... ; repeat it for a grid (the product
of the axes; the figure draws one or two of them). NAME is a gain (k_t, k_p, xdot_star, k, k_g,
eps, t_s, leap), tail_mass_kg, or com_x_m: the whole robot's CoM relative to the hip, forward
positive, tail level (0 is the counterbalanced robot; -0.01 is 1 cm aft). Gains outside the
profile's bounds are run as given (the envelope looks beyond them; the robot would clamp them).
--one-at-a-time sweeps each axis alone, the others at their defaults (the table's "varied"
column names the axis a row sweeps; a figure draws the first axis's sweep).

Outputs (-o, repeatable) by suffix: .png .pdf .svg (the figure), .html (the figure and the
table), .parquet .csv (the table: one row per point, the varied values then body, duration_s,
seed, strides, fell, fell_at_s, strides_to_failure, speed_mps, spectral_radius,
spectral_radius_vertical, apex_z_m, pitch_td_last_rad, pitch_drift_rad_per_stride, cpu_s).
--safe-json FILE merges, for this body and each varied quantity, the interval around the
default where no point fell into FILE: the data the tuning panel checks gains against
(jerboa_lab/model/data/jerboa-boom-v1.envelope.json; docs/sim2d.md says how it is regenerated).
An existing output is replaced only with --force (the --safe-json file is merged into).

examples:
  jerboa-lab envelope --body point-mass --vary xdot_star=-0.5:0.5:0.25 --vary k_p=0.1:0.4:0.15 --duration 10 -o pm.png -o pm.parquet
  jerboa-lab envelope --body planar --vary com_x_m=-0.02:0:0.005 --duration 10 -o aft.png
  jerboa-lab envelope --body vertical --vary k_t=6:12:2 --duration 5 -o vertical.html --jobs 2
  jerboa-lab envelope --body planar --one-at-a-time --vary k_t=8:10:1 --vary k=10:20:5 --duration 5 -o sweep.csv
"""

FIGURE_SUFFIXES = (".png", ".pdf", ".svg")
TABLE_SUFFIXES = (".parquet", ".csv")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from jerboa_lab.cli._common import add_force, add_no_progress

    p.add_argument(
        "--body", default="point-mass", choices=("vertical", "point-mass", "planar"),
        help="locked-DOF configuration (default point-mass)",
    )  # fmt: skip
    p.add_argument(
        "--vary", action="append", default=[], metavar="NAME=START:STOP:STEP",
        help="a varied quantity and its values, repeatable (NAME=V1,V2,... also works)",
    )  # fmt: skip
    p.add_argument(
        "--one-at-a-time", action="store_true",
        help="sweep each --vary axis alone (the others at their defaults) instead of the grid",
    )  # fmt: skip
    p.add_argument(
        "--gain", action="append", default=[], metavar="NAME=VALUE",
        help="a fixed gain for every point, repeatable",
    )  # fmt: skip
    p.add_argument(
        "--duration", type=float, default=60.0, metavar="S",
        help="seconds simulated per point, from rest (default 60)",
    )  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="start-state seed (default 0)")
    p.add_argument("--profile", default=None, help="robot profile: built-in name or TOML path")
    p.add_argument(
        "--jobs", "-j", type=int, default=None, metavar="N", help="processes (default: all cores)"
    )
    p.add_argument(
        "-o", "--output", action="append", default=[], metavar="OUT",
        help="figure (.png/.pdf/.svg), page (.html) or table (.parquet/.csv), repeatable",
    )  # fmt: skip
    p.add_argument("--safe-json", metavar="FILE", help="merge the safe intervals into FILE")
    add_no_progress(p)
    add_force(p, "the outputs")


def _parse_gains(items: list[str]) -> dict[str, float]:
    from jerboa_lab.errors import ConfigError

    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise ConfigError(f"--gain {item!r}: write NAME=VALUE with a number") from None
    return out


def run(args: argparse.Namespace) -> int:
    from jerboa_lab.cli._common import refuse_existing
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.sim2d import envelope as env

    prof = load_profile(args.profile)
    if not args.vary:
        raise ConfigError("give at least one --vary NAME=START:STOP:STEP")
    if not args.output and not args.safe_json:
        raise ConfigError("give an output: -o FILE (.png/.pdf/.svg/.html/.parquet/.csv)")
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError("--jobs must be at least 1")
    if not 0 < args.duration <= 600:
        raise ConfigError("--duration must be in (0, 600] s")
    known = (*FIGURE_SUFFIXES, ".html", *TABLE_SUFFIXES)
    for out in args.output:
        if Path(out).suffix.lower() not in known:
            raise ConfigError(f"{out}: unknown output type; use one of {', '.join(known)}")
        refuse_existing(out, args.force)
    gains = _parse_gains(args.gain)
    for name in gains:
        if name not in prof.gains:
            raise ConfigError(f"--gain {name!r}: unknown; known: {', '.join(prof.gains)}")
    axes = [env.parse_axis(v, prof) for v in args.vary]
    names = [a.name for a in axes]
    if (
        len(axes) > 2
        and not args.one_at_a_time
        and any(Path(o).suffix.lower() not in TABLE_SUFFIXES for o in args.output)
    ):
        raise ConfigError("the figure draws one or two --vary axes; more go to a table only")
    for a in axes:
        spec = prof.gains.get(a.name)
        if spec is not None and (min(a.values) < spec.min or max(a.values) > spec.max):
            print(
                f"jerboa-lab: note: {a.name} values outside the profile's bounds "
                f"[{spec.min:g}, {spec.max:g}] are run as given (the robot would clamp them)",
                file=sys.stderr,
            )
    if args.one_at_a_time:
        points = [
            p
            for a in axes
            for p in env.grid(
                args.body, [a], duration_s=args.duration, seed=args.seed, profile=prof, gains=gains
            )
        ]
    else:
        points = env.grid(
            args.body, axes, duration_s=args.duration, seed=args.seed, profile=prof, gains=gains
        )
    table = env.run_grid(points, jobs=args.jobs, progress=not args.no_progress)
    if args.one_at_a_time:  # which axis each row sweeps; the other axes hold their defaults
        table.insert(0, "varied", [next(iter(p.values)) for p in points])
        defaults = prof.default_gains() | gains
        for n in names:
            if n in table:
                table[n] = table[n].fillna(defaults.get(n, float("nan")))
    n_fell = int(table["fell"].sum())
    n_still = int(((table["strides"] == 0) & ~table["fell"].astype(bool)).sum())
    still = ""
    if n_still:  # too short a run to land twice (or a robot that never took off)
        still = f" ({n_still} without a whole stride: --duration {args.duration:g} s is too short?)"
    print(
        f"jerboa-lab: {len(table)} points on {args.body}, {args.duration:g} s each: "
        f"{len(table) - n_fell - n_still} hopped throughout{still}, {n_fell} fell",
        file=sys.stderr,
    )
    title = f"{prof.name}, {args.body} body, {args.duration:g} s from rest per point" + (
        f", {', '.join(f'{k}={v:g}' for k, v in gains.items())}" if gains else ""
    )
    for out in args.output:
        _write(Path(out), table, names, title, args.one_at_a_time)
        print(f"jerboa-lab: wrote {out}", file=sys.stderr)
    if args.safe_json:
        _merge_safe(Path(args.safe_json), table, names, prof, args, gains)
        print(f"jerboa-lab: merged the safe intervals into {args.safe_json}", file=sys.stderr)
    return 0


def _write(path: Path, table: Any, names: list[str], title: str, one_at_a_time: bool) -> None:
    suffix = path.suffix.lower()
    if suffix == ".parquet":
        table.to_parquet(path, index=False)
        return
    if suffix == ".csv":
        table.to_csv(path, index=False)
        return
    import io

    from jerboa_lab.sim2d.envelope import figure

    if one_at_a_time and len(names) > 1:
        # one figure per axis would need several files: draw the first axis's sweep
        fig = figure(table[table["varied"] == names[0]], names[:1], title)
    else:
        fig = figure(table, names, title)
    try:
        if suffix in FIGURE_SUFFIXES:
            fig.savefig(path, dpi=110)
            return
        buf = io.StringIO()
        fig.savefig(buf, format="svg")
        import html

        page = (
            "<!doctype html><html><head><meta charset='utf-8'>"
            f"<title>{html.escape(title)}</title></head><body>"
            f"<h1>Stability envelope</h1><p>{html.escape(title)}</p>"
            f"{buf.getvalue()}{table.to_html(index=False, float_format=lambda v: f'{v:.4g}')}"
            "</body></html>"
        )
        path.write_text(page, "utf-8")
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def _merge_safe(
    path: Path, table: Any, names: list[str], prof: Any, args: argparse.Namespace, gains: dict
) -> None:
    import json

    from jerboa_lab.model.envelope import FORMAT
    from jerboa_lab.sim2d.envelope import safe_intervals

    doc: dict[str, Any] = {"format": FORMAT, "profile": prof.name, "bodies": {}}
    if path.exists():
        doc = json.loads(path.read_text("utf-8"))
    doc["duration_s"] = args.duration
    body = doc["bodies"].setdefault(args.body, {})
    defaults = prof.default_gains() | gains
    for name in names:
        sub = table[table["varied"] == name] if args.one_at_a_time else table
        safe = safe_intervals(sub, [name], defaults)[name]
        by = sub.groupby(name)["fell"].any()
        body[name] = {
            "safe": safe,
            "values": [float(v) for v in by.index],
            "fell": [bool(v) for v in by.to_numpy()],
        }
    path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n", "utf-8")
