"""``jerboa-lab fidelity``: the templates against the simulated robot, one table (docs/fidelity.md)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from jerboa_lab.cli._common import add_no_progress

HELP = "templates vs full model vs the simulated robot: one proposition table (markdown/csv)"
DESCRIPTION = """\
For each body (vertical, point-mass, planar) and operating point (the profile's default gains and
the --point overrides), hop the simulated robot for --duration seconds and measure, from its
ground-truth stride table, what the app measures (the vertical cycle's size |x|_TD, kappa*, the
return maps' eigenvalues with 95 % bootstrap intervals); compute the templates' predictions at
that measured operating point, the paper's and the corrected one (docs/fidelity.md), and the
full model's own return map (kick experiments on the sim, jerboa_lab.sim2d.returnmap). One table:
proposition -> template (paper / corrected) -> full model -> measured [95 %] -> agrees?

agrees? is "T" for the corrected template and "F" for the full model: yes when the prediction
lies within the test's tolerance of the measurement (radius 5 %, kappa* 0.02) or, for an
eigenvalue, when its spectral radius lies in the measured interval; a miss names the assumption.

examples:
  jerboa-lab fidelity --bodies vertical --duration 20   # one body, shorter runs
  jerboa-lab fidelity --jobs 2 -o fidelity.md           # the table of docs/fidelity.md
  jerboa-lab fidelity --bodies point-mass --point k_t=10,k_p=0.3 -o fidelity.csv
"""

BODIES = ("vertical", "point-mass", "planar")
DEFAULT_POINTS = ("", "k_t=10,k_p=0.3", "k=20,k_g=15")
KAPPA_TOL = 0.02
RADIUS_TOL = 0.05


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bodies", nargs="+", choices=BODIES, default=list(BODIES), metavar="BODY",
                   help="bodies to run (default: all three)")  # fmt: skip
    p.add_argument("--point", action="append", metavar="GAINS", default=None,
                   help="an operating point as gain=value[,gain=value] (repeatable; default: the "
                        "profile's gains, k_t=10,k_p=0.3, k=20,k_g=15; '' is the default gains)")  # fmt: skip
    p.add_argument("--duration", type=float, default=30.0, metavar="S",
                   help="simulated seconds per measurement run (default 30)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="seed of the measurement runs")
    p.add_argument("--profile", metavar="PROFILE", help="robot profile name or TOML")
    p.add_argument("--jobs", "-j", type=int, default=1, metavar="N",
                   help="processes (default 1)")  # fmt: skip
    p.add_argument("-o", "--output", metavar="OUT", help="table: .md or .csv (default: stdout)")
    p.add_argument("-f", "--force", action="store_true", help="replace OUT if it exists")
    add_no_progress(p)


def parse_point(text: str) -> dict[str, float]:
    """'k_t=10,k=25' -> {'k_t': 10.0, 'k': 25.0} ('' -> {})."""
    from jerboa_lab.errors import ConfigError

    out: dict[str, float] = {}
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        name, eq, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            eq = ""
        if not eq:
            raise ConfigError(f"--point wants gain=value[,gain=value], not {text!r}")
    return out


@dataclass
class Row:
    """One line of the table."""

    body: str
    point: str
    proposition: str
    paper: str
    corrected: str
    full_model: str
    measured: str
    agrees: str
    why: str = ""


def _f(v: float, nd: int = 3) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.{nd}f}"


def _eigs(e: Any) -> str:
    from jerboa_lab.analysis.returnmaps import format_eigenvalues

    if e is None:
        return "-"
    e = np.atleast_1d(np.asarray(e))
    return format_eigenvalues(e) if np.isfinite(np.abs(e)).all() else "-"


def _mean_ci(x: np.ndarray) -> tuple[float, float, float]:
    x = x[np.isfinite(x)]
    if len(x) < 3:
        return math.nan, math.nan, math.nan
    m, h = float(x.mean()), 1.96 * float(x.std(ddof=1)) / math.sqrt(len(x))
    return m, m - h, m + h


def _yn(v: bool | None) -> str:
    return "-" if v is None else ("yes" if v else "no")


def _in_ci(e: Any, ci: tuple[float, float]) -> bool | None:
    if e is None or not np.isfinite(ci[0]):
        return None
    r = float(np.max(np.abs(np.atleast_1d(np.asarray(e)))))
    return bool(ci[0] <= r <= ci[1]) if np.isfinite(r) else None


def measure_point(task: tuple) -> list[Row]:
    """All rows of one body at one operating point (module level: it runs in a worker)."""
    from jerboa_lab import templates as tp
    from jerboa_lab.analysis.returnmaps import ASSUMPTIONS, template_return_maps
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.sim2d.headless import simulate
    from jerboa_lab.sim2d.returnmap import FullModelError, full_model_return_maps
    from jerboa_lab.templates.composition import LoadedVertical, hir_contraction, slip_w_jacobian

    profile, body, point, duration, seed = task
    prof = load_profile(profile)
    asked = prof.default_gains() | parse_point(point)
    label = point or "default"
    run = simulate(prof, body, duration_s=duration, gains=asked, seed=seed)
    gains = {k: float(v) for k, v in run.gains.items()}  # as the firmware took them (bounds)
    changed = [f"{k}={gains[k]:g}" for k in asked if abs(gains.get(k, asked[k]) - asked[k]) > 1e-12]
    if changed:
        label += f" (firmware ran {','.join(changed)}: the profile's bounds)"
    tab = run.strides
    tab = tab[tab["t_td"] > 3.0]
    v = tab[tab["valid"]]
    rows: list[Row] = []

    def add(prop: str, paper: str, corr: str, full: str, meas: str, t_ok: bool | None,
            f_ok: bool | None, why: str = "") -> None:  # fmt: skip
        reasons = [why] if t_ok is False and why else []
        if f_ok is False:
            reasons.append("full model outside the interval (fidelity.md#the-full-model)")
        rows.append(Row(body, label, prop, paper, corr, full, meas,
                        f"T {_yn(t_ok)} / F {_yn(f_ok)}", "; ".join(reasons)))  # fmt: skip

    if len(v) < 10:
        fell = f"fell at {run.fell_at:.1f} s" if run.fell_at is not None else "too few strides"
        add("(hopping)", "-", "-", "-", f"{len(v)} valid strides, {fell}", None, None)
        return rows
    try:
        fm = full_model_return_maps(prof, body, gains, seed=seed)
    except FullModelError:
        fm = {}
    maps = template_return_maps(tab, group_by=None, profile=prof, n_boot=500)["all"]
    w = prof.leg.omega_radps
    paper_v = tp.VerticalTemplate.from_profile(prof, gains)
    loaded = LoadedVertical.from_profile(prof, gains)

    # Prop. 1: the cycle's size at touchdown
    r_m, r_lo, r_hi = _mean_ci(-v["w_rad"].to_numpy(float) / w)
    fmr = fm.get("w_rad")
    r_full = -float(fmr.fixed_point[0]) / w if fmr is not None and fmr.ok else math.nan

    def close(pred: float, meas: float, tol: float, rel: bool) -> bool | None:
        if not (np.isfinite(pred) and np.isfinite(meas)):
            return None
        return bool(abs(pred - meas) <= (tol * abs(meas) if rel else tol))

    add("Prop. 1: cycle size ‖x‖_TD (mm)", _f(paper_v.radius_m * 1e3, 1),
        _f(loaded.radius_m * 1e3, 1), _f(r_full * 1e3, 1),
        f"{r_m * 1e3:.1f} [{r_lo * 1e3:.1f}, {r_hi * 1e3:.1f}]",
        close(loaded.radius_m, r_m, RADIUS_TOL, True), close(r_full, r_m, RADIUS_TOL, True),
        "gravity + damper + tail (fidelity.md#vertical)")  # fmt: skip
    # Prop. 2: kappa* and the vertical map's slope
    k_m, k_lo, k_hi = _mean_ci(v["kappa"].to_numpy(float))
    fmk = fm.get("kappa")
    k_full = float(fmk.fixed_point[0]) if fmk is not None and fmk.ok else math.nan
    add("Prop. 2: kappa*", "1.000", _f(loaded.kappa_star), _f(k_full),
        f"{k_m:.3f} [{k_lo:.3f}, {k_hi:.3f}]", close(loaded.kappa_star, k_m, KAPPA_TOL, False),
        close(k_full, k_m, KAPPA_TOL, False), "tail's push in flight (fidelity.md#vertical)")  # fmt: skip
    for name, prop, paper_e, corr_e, full_name in _eig_rows(prof, gains, v, paper_v, loaded, tp,
                                                            slip_w_jacobian, hir_contraction):  # fmt: skip
        rm = maps.get(name)
        f = fm.get(full_name)
        f_e = f.eigenvalues if f is not None and f.ok else None
        if rm is None or rm.degenerate is not None or (f is not None and f.degenerate):
            why_na = (rm.degenerate if rm is not None and rm.degenerate else
                      (f.degenerate if f is not None else "no map"))  # fmt: skip
            add(prop, "n/a", "n/a", "n/a", f"n/a ({why_na})", None, None)
            continue
        meas = (f"{_eigs(rm.eigenvalues)}; ρ [{rm.radius_ci[0]:.2f}, {rm.radius_ci[1]:.2f}]"
                if np.isfinite(rm.radius_ci[0]) else rm.verdict)  # fmt: skip
        full = _eigs(f_e)
        if f is not None and f.ok and np.isfinite(f.radius_ci[0]):
            full += f" (ρ [{f.radius_ci[0]:.2f}, {f.radius_ci[1]:.2f}])"
        add(prop, _eigs(paper_e), _eigs(corr_e), full, meas, _in_ci(corr_e, rm.radius_ci),
            _in_ci(f_e, rm.radius_ci), ASSUMPTIONS.get(name, ""))  # fmt: skip
    # Props. 8-9: the attitude stays on U = {phi1 = phi2 = 0} (light, high-inertia tail)
    a_m, a_lo, a_hi = _mean_ci(v["a2_td"].to_numpy(float) * 1e3)
    fms = fm.get("shape")
    a_full = float(fms.fixed_point[0]) * 1e3 if fms is not None and fms.ok else math.nan
    add("Props. 8-9: a2 at TD on U (g m^2)", "0", "0", _f(a_full, 2),
        f"{a_m:.2f} [{a_lo:.2f}, {a_hi:.2f}]", bool(a_lo <= 0 <= a_hi),
        bool(a_lo <= a_full <= a_hi) if np.isfinite(a_full) else None,
        "pump's disturbance delta-bar != 0 (fidelity.md#props-8-9)")  # fmt: skip
    return rows


def _eig_rows(prof: Any, gains: Mapping[str, float], v: Any, paper_v: Any, loaded: Any, tp: Any,
              slip_w_jacobian: Any, hir_contraction: Any) -> list[tuple]:  # fmt: skip
    """(map, proposition, paper's eigenvalues, corrected eigenvalues, full-model map) rows."""
    out: list[tuple] = []
    try:
        s_paper = -paper_v.stance_map_slope()
    except (tp.TemplateError, ValueError, ArithmeticError):
        s_paper = math.nan
    s_corr = loaded.stride_map_slope()
    out.append(("kappa", "Prop. 2: kappa map", [s_paper], [s_corr], "kappa"))
    xd, zd = float(v["xdot_td"].median()), float(v["zdot_td"].median())
    fa = tp.ForeAftTemplate.from_profile(prof, gains)
    iso = fa.eigenvalues_at_fixed_point(zd)
    out.append(("speed", "Prop. 4: MBHop speed", [iso[1]], [iso[1]], "speed"))
    pw = slip_w_jacobian(fa, np.array([xd, zd]), s_paper, paper_p=True).eigenvalues
    cw = slip_w_jacobian(fa, np.array([xd, zd]), s_corr).eigenvalues
    out.append(("w", "Prop. 6: SLIP w map", pw, cw, "w"))
    ts, tf = float(v["stance_s"].median()), float(v["flight_s"].median())
    hir = hir_contraction(gains["k"], gains["k_g"], ts, tf)
    for name in ("pitch", "shape"):
        out.append((name, f"Prop. 7: HIR {name}", [hir[name].zeta_high_gain],
                    hir[name].eigenvalues, f"{name}2"))  # fmt: skip
    return out


def format_markdown(rows: Sequence[Row]) -> str:
    head = ("| body | point | proposition | template (paper) | template (corrected) | full model "
            "| measured on the sim [95 %] | agrees? | why not |")  # fmt: skip
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        lines.append(f"| {r.body} | {r.point} | {r.proposition} | {r.paper} | {r.corrected} | "
                     f"{r.full_model} | {r.measured} | {r.agrees} | {r.why} |")  # fmt: skip
    return "\n".join(lines)


def write_csv(rows: Sequence[Row], path: str) -> None:
    import csv
    from dataclasses import asdict, fields

    with open(path, "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=[f.name for f in fields(Row)])
        wr.writeheader()
        for r in rows:
            wr.writerow(asdict(r))


def run(args: argparse.Namespace) -> int:
    from jerboa_lab.cli._common import refuse_existing
    from jerboa_lab.errors import ConfigError

    if args.jobs < 1:
        raise ConfigError("--jobs must be at least 1")
    if args.duration < 8:
        raise ConfigError("--duration must be at least 8 s (3 s settle + strides to fit)")
    points = args.point if args.point is not None else list(DEFAULT_POINTS)
    for p in points:
        parse_point(p)
    if args.output:
        if not args.output.lower().endswith((".md", ".csv")):
            raise ConfigError("-o wants a .md or .csv file")
        refuse_existing(args.output, args.force)
    tasks = [(args.profile, b, p, args.duration, args.seed) for b in args.bodies for p in points]
    from tqdm import tqdm

    bar = tqdm(total=len(tasks), desc="fidelity", unit="point", file=sys.stderr,
               disable=args.no_progress)  # fmt: skip
    results: list[list[Row]] = [[] for _ in tasks]
    if args.jobs == 1:
        for i, t in enumerate(tasks):
            results[i] = measure_point(t)
            bar.update(1)
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=args.jobs) as ex:
            futs = {ex.submit(measure_point, t): i for i, t in enumerate(tasks)}
            for fut in as_completed(futs):
                results[futs[fut]] = fut.result()
                bar.update(1)
    bar.close()
    rows = [r for rs in results for r in rs]
    if args.output and args.output.lower().endswith(".csv"):
        write_csv(rows, args.output)
    else:
        text = format_markdown(rows)
        if args.output:
            with open(args.output, "w") as fh:
                fh.write(text + "\n")
        else:
            print(text)
    if args.output:
        print(f"{len(rows)} rows -> {args.output}")
    return 0
