"""Simulator real-time factor against physics rate (1, 2, 4, 8 kHz), per body.

For each rate and body, two figures from the same run:

- ``sim -o run.mcap``: the command's own pipeline (``jerboa_lab.sim2d.tofile.simulate_to_file`` with
  the CLI's default bus options, ``--keep-going``), physics + firmware + frames + MCAP + truth;
- the reference: physics + controller alone (``SimLoop.advance``, 500 Hz control), the bare model.

Real-time factor = simulated seconds / CPU seconds of this process (one core's work; the machine
is shared, so wall-clock figures are reported beside them in the notes). Median of ``repeats``.
Gains are the command's defaults; each note says how many strides a run hopped and whether the
robot fell (after a fall the physics does different work). The control rate stays 500 Hz: 2, 4,
8 or 16 physics substeps per control tick at 1-8 kHz. The simulator (``SimParams``) refuses physics rates below 2 kHz, so the 1 kHz point is reported as
not measurable, with the simulator's own message.
Plot: docs/bench_sim_scaling.png.

Run: python bench/bench_sim_scaling.py [--duration 10] [--repeats 5] [--rates 2000,4000]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Result  # noqa: E402

BODIES = ("vertical", "point-mass", "planar")
RATES_HZ = (1000, 2000, 4000, 8000)
GAINS: dict[str, dict[str, float]] = {}  # per-body gain overrides: none, the CLI's defaults
DEFAULT_HZ = 2000  # the simulator's own physics rate: the one the >= 20x target is set at
TARGET_RTF = 20.0
PLOT = Path(__file__).resolve().parent.parent / "docs" / "bench_sim_scaling.png"


def _cpu_wall(fn) -> tuple[float, float]:
    c, w = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c, time.perf_counter() - w


def _loop_seconds(profile, body: str, hz: float, duration_s: float) -> tuple[float, float]:
    """CPU and wall seconds of ``duration_s`` of physics + controller alone."""
    from jerboa_lab.sim2d.headless import SimLoop

    loop = SimLoop(profile, body, gains=GAINS.get(body), physics_hz=hz)
    n = int(round(duration_s * loop.params.control_hz))

    def go() -> None:
        for _ in range(n):
            loop.advance()

    return _cpu_wall(go)


def measure(
    rates: tuple[int, ...] = RATES_HZ,
    bodies: tuple[str, ...] = BODIES,
    duration_s: float = 10.0,
    repeats: int = 5,
) -> tuple[dict[tuple[str, int], dict[str, float]], dict[int, str]]:
    """Per (body, rate): median CPU/wall RTF of sim -o and of the loop alone; refused rates."""
    from jerboa_lab.cli.sim import add_arguments, bus_options
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.sim2d.params import SimParams
    from jerboa_lab.sim2d.tofile import simulate_to_file

    profile = load_profile()
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    options = bus_options(parser.parse_args([]))  # the CLI's defaults (sensor noise on)
    refused: dict[int, str] = {}
    usable = []
    for hz in rates:
        try:
            SimParams.from_profile(profile, "vertical", physics_hz=float(hz))
            usable.append(hz)
        except ConfigError as e:
            refused[hz] = str(e)
    out: dict[tuple[str, int], dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"

        def sim_file(body: str, hz: float, d: float) -> dict:
            return simulate_to_file(
                path, profile, body, duration_s=d, gains=GAINS.get(body, {}), seed=0, options=options,
                overrides={"physics_hz": float(hz)}, t0_unix=1765000000.0, stop_on_fall=False,
            )  # fmt: skip

        sim_file("vertical", DEFAULT_HZ, 1.0)  # warm imports and first-call paths
        for body in bodies:
            for hz in usable:
                cpus, walls, lcpus, lwalls = [], [], [], []
                sim_s = duration_s
                for _ in range(max(1, repeats)):
                    summary: dict = {}
                    c, w = _cpu_wall(lambda: summary.update(sim_file(body, hz, duration_s)))  # noqa: B023
                    sim_s = summary["duration_s"]
                    strides, fell = summary["strides"], summary["fell_at_s"]
                    cpus.append(c)
                    walls.append(w)
                    lc, lw = _loop_seconds(profile, body, hz, duration_s)
                    lcpus.append(lc)
                    lwalls.append(lw)
                rtf = [sim_s / c for c in cpus]
                out[(body, hz)] = {
                    "sim_s": sim_s,
                    "rtf_cpu": statistics.median(rtf),
                    "rtf_cpu_min": min(rtf),
                    "rtf_cpu_max": max(rtf),
                    "rtf_wall": sim_s / statistics.median(walls),
                    "loop_rtf_cpu": duration_s / statistics.median(lcpus),
                    "loop_rtf_wall": duration_s / statistics.median(lwalls),
                    "runs": len(cpus),
                    "strides": strides,
                    "fell_at_s": float("nan") if fell is None else fell,
                }
    return out, refused


def plot(
    data: dict[tuple[str, int], dict[str, float]],
    refused: dict[int, str] | None = None,
    path: Path = PLOT,
) -> Path | None:
    """RTF against physics rate, one colour per body; solid sim -o, dashed physics alone."""
    if not data:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    fig, ax = plt.subplots(figsize=(9, 4.2), dpi=110)
    bodies = sorted({b for b, _ in data}, key=BODIES.index)
    for i, body in enumerate(bodies):
        rates = sorted(hz for b, hz in data if b == body)
        col = f"C{i}"
        rtf = [data[(body, hz)]["rtf_cpu"] for hz in rates]
        lo = [data[(body, hz)]["rtf_cpu_min"] for hz in rates]
        hi = [data[(body, hz)]["rtf_cpu_max"] for hz in rates]
        ax.plot(rates, rtf, "o-", color=col, label=f"{body}: sim -o run.mcap")
        ax.fill_between(rates, lo, hi, color=col, alpha=0.15, lw=0)
        loop = [data[(body, hz)]["loop_rtf_cpu"] for hz in rates]
        ax.plot(rates, loop, "s--", color=col, alpha=0.7, label=f"{body}: physics + controller")
    ax.axhline(TARGET_RTF, color="k", lw=0.8, ls=":", label=f"target {TARGET_RTF:g}x")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xticks(sorted({hz for _, hz in data}))
    ax.set_xticklabels([f"{hz / 1000:g} kHz" for hz in sorted({hz for _, hz in data})])
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    xlabel = "physics rate (500 Hz control)"
    if refused:
        skipped = ", ".join(f"{hz / 1000:g} kHz" for hz in sorted(refused))
        xlabel += f"; not run: {skipped} (below the simulator's minimum)"
    ax.set_xlabel(xlabel)
    ax.set_ylabel("real-time factor (simulated s / CPU s)")
    ax.set_title("Simulator real-time factor against physics rate")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def results(data: dict[tuple[str, int], dict[str, float]], refused: dict[int, str]) -> list[Result]:
    out = []
    for hz, why in sorted(refused.items()):
        out.append(
            Result(
                name=f"sim real-time factor at {hz / 1000:g} kHz physics",
                ours=float("nan"),
                unit="x real time (CPU)",
                reference_name="physics + controller alone",
                note=f"not measurable: the simulator refuses this rate ({why})",
            )
        )
    for (body, hz), d in sorted(data.items(), key=lambda kv: (BODIES.index(kv[0][0]), kv[0][1])):
        at_default = hz == DEFAULT_HZ
        out.append(
            Result(
                name=f"sim -o run.mcap, {body}, {hz / 1000:g} kHz physics: real-time factor",
                ours=d["rtf_cpu"],
                unit="x real time (CPU)",
                reference=d["loop_rtf_cpu"],
                reference_name="physics + controller alone",
                target=f">= {TARGET_RTF:g}" if at_default else "",
                passed=(d["rtf_cpu"] >= TARGET_RTF) if at_default else None,
                spread=f"min {d['rtf_cpu_min']:.1f} / max {d['rtf_cpu_max']:.1f} over "
                f"{int(d['runs'])} runs",
                note=f"{d['sim_s']:.0f} s simulated per run ({int(d['strides'])} strides, "
                + (
                    "no fall"
                    if d["fell_at_s"] != d["fell_at_s"]
                    else f"fell at {d['fell_at_s']:.1f} s"
                )
                + f"); wall-clock {d['rtf_wall']:.1f}x "
                f"(physics alone {d['loop_rtf_wall']:.1f}x) on a shared machine",
                extra=dict(d),
            )
        )
    return out


def run(
    repeats: int = 5, duration_s: float = 10.0, rates: tuple[int, ...] = RATES_HZ
) -> list[Result]:
    data, refused = measure(rates, BODIES, duration_s, repeats)
    plot(data, refused)
    return results(data, refused)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rates", default=",".join(map(str, RATES_HZ)), help="physics rates, Hz")
    a = ap.parse_args()
    rates = tuple(int(float(v)) for v in a.rates.split(","))
    for r in run(a.repeats, a.duration, rates):
        ref = f"  (ref {r.reference:,.1f} {r.reference_name})" if r.reference is not None else ""
        verdict = "" if r.passed is None else ("  PASS" if r.passed else "  SHORT")
        print(f"{r.name}: {r.ours:,.1f} {r.unit}{ref}{verdict}")
        if r.note:
            print(f"    {r.note}")
    print(f"plot: {PLOT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
