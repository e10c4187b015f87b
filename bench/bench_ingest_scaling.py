"""Ingest time against log length: a recording of 1, 5, 15, 30 and 60 minutes -> telemetry.

For each length: CPU seconds of ``read_recording`` (CRC-validated) and of ``frames_to_telemetry``,
median of the repeats (stopped at a time budget for the long logs), and the throughput. A linear
fit through the points gives the cost per minute of log; the figure checks that ingest scales
linearly (no per-file quadratic term) and that an hour stays under the 4 s target. The curve is
saved as docs/bench_ingest_scaling.png. The synthetic recordings are the cached ones of
bench_ingest_batch.py (generated on first use, then reused).

    python bench/bench_ingest_scaling.py                  # 1, 5, 15, 30, 60 min
    python bench/bench_ingest_scaling.py --minutes 1 5    # a quick look
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_ingest_batch import recording  # noqa: E402
from common import Result  # noqa: E402

PNG = HERE.parent / "docs" / "bench_ingest_scaling.png"
LENGTHS_MIN = (1.0, 5.0, 15.0, 30.0, 60.0)


def measure(
    minutes: float, profile, repeats: int, budget_s: float
) -> tuple[int, list[float], list[float]]:
    """Frames, and CPU seconds of read and of telemetry conversion per repeat."""
    from jerboa_lab.ingest.mcap import read_recording
    from jerboa_lab.model.convert import frames_to_telemetry

    path, n = recording(profile, minutes)
    reads: list[float] = []
    convs: list[float] = []
    t_end = time.perf_counter() + budget_s
    for _ in range(max(1, repeats)):
        c = time.process_time()
        rec = read_recording(path)
        c1 = time.process_time()
        frames_to_telemetry(rec.frames, profile, source=str(path))
        c2 = time.process_time()
        assert len(rec.frames) == n and not rec.problems, rec.problems
        reads.append(c1 - c)
        convs.append(c2 - c1)
        del rec
        if time.perf_counter() > t_end:
            break
    return n, reads, convs


def plot(rows: list[tuple[float, int, float, float]], fit: tuple[float, float]) -> Path:
    """Time against length (with the linear fit and the 1 h target) and throughput against length."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = np.array([r[0] for r in rows])
    n = np.array([r[1] for r in rows], float)
    rd = np.array([r[2] for r in rows])
    cv = np.array([r[3] for r in rows])
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=100)
    ax.plot(m, rd + cv, "o-", label="read + telemetry (total)")
    ax.plot(m, rd, "s--", label="read_recording (CRC-validated)")
    ax.plot(m, cv, "^--", label="frames_to_telemetry")
    xs = np.linspace(0, m.max(), 50)
    ax.plot(xs, fit[0] + fit[1] * xs, ":", color="grey", label=f"linear fit: {fit[1]:.3f} s/min")
    ax.axhline(4.0, color="red", lw=0.8, label="target for 1 h: 4 s")
    ax.set_xlabel("log length [min]")
    ax.set_ylabel("CPU time [s] (median)")
    ax.set_title("Ingest time against log length")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    bx.plot(m, n / (rd + cv) / 1e6, "o-", label="read + telemetry")
    bx.plot(m, n / rd / 1e6, "s--", label="read_recording")
    bx.axhline(4.5, color="red", lw=0.8, label="target 4.5M frames/s")
    bx.set_xscale("log")
    bx.set_xticks(m, [f"{x:g}" for x in m])
    bx.set_yscale("log")
    bx.set_xlabel("log length [min]")
    bx.set_ylabel("M frames per CPU-s")
    bx.set_title("Throughput (flat = linear scaling)")
    bx.grid(alpha=0.3, which="both")
    bx.legend(fontsize=8)
    fig.suptitle("Batch ingest of a synthetic Jerboa bus recording (~5,100 frames/s)", fontsize=10)
    fig.tight_layout()
    PNG.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(PNG)
    plt.close(fig)
    return PNG


def run(
    repeats: int = 5, lengths_min: tuple[float, ...] = LENGTHS_MIN, budget_s: float = 20.0
) -> list[Result]:
    """One Result per log length (frames/CPU-s, total time in the note) and the linear fit."""
    from jerboa_lab.ingest.mcap import read_recording
    from jerboa_lab.model.convert import frames_to_telemetry
    from jerboa_lab.model.profile import load_profile

    prof = load_profile()
    # warm-up: imports and first-call costs are not part of the curve
    path, _ = recording(prof, min(lengths_min))
    frames_to_telemetry(read_recording(path).frames, prof)
    rows: list[tuple[float, int, float, float]] = []
    out: list[Result] = []
    for minutes in lengths_min:
        n, reads, convs = measure(minutes, prof, repeats, budget_s)
        rd, cv = statistics.median(reads), statistics.median(convs)
        rows.append((minutes, n, rd, cv))
        totals = [a + b for a, b in zip(reads, convs, strict=True)]
        out.append(
            Result(
                name=f"ingest scaling: {minutes:g} min log ({n / 1e6:.2f}M frames), read + telemetry",
                ours=n / (rd + cv),
                unit="frames/CPU-s",
                target=">= 4.5e6 frames/s",
                passed=n / (rd + cv) >= 4.5e6,
                spread=f"total min {min(totals):.3g} / max {max(totals):.3g} CPU s over {len(totals)} runs",
                note=f"{rd + cv:.2f} CPU s: read {rd:.2f} s + telemetry {cv:.2f} s",
            )
        )
    m = np.array([r[0] for r in rows])
    tot = np.array([r[2] + r[3] for r in rows])
    slope, icpt = np.polyfit(m, tot, 1) if len(rows) > 1 else (tot[0] / m[0], 0.0)
    per_frame = tot / np.array([r[1] for r in rows])
    growth = float(
        per_frame[-1] / np.median(per_frame)
    )  # > 1: the longest log costs more per frame
    png = plot(rows, (float(icpt), float(slope)))
    hour = icpt + slope * 60.0
    out.append(
        Result(
            name="ingest scaling: linear fit, CPU s per minute of log",
            ours=float(slope),
            unit="CPU s/min",
            target="1 h <= 4 s (<= 0.067 s/min); longest log <= 1.25x the median cost per frame",
            passed=bool(hour <= 4.0 and growth <= 1.25),
            note=(
                f"intercept {icpt:.3f} s; fitted hour {hour:.2f} s; cost per frame of the "
                f"{m[-1]:g} min log = {growth:.2f}x the median over the lengths; plot {png.name}"
            ),
        )
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--minutes", type=float, nargs="+", default=list(LENGTHS_MIN))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--budget", type=float, default=20.0, help="seconds of repeats per length")
    a = ap.parse_args()
    for r in run(a.repeats, tuple(a.minutes), a.budget):
        print(f"{r.name}: {r.ours:,.4g} {r.unit} ({r.target}: {r.passed}) {r.spread}; {r.note}")
    print(f"wrote {PNG}")


if __name__ == "__main__":
    main()
