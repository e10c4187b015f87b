"""Live ingest loss and CPU against frame rate (1k to 20k frames/s), recording and telemetry on.

At each rate the profile's periodic messages are sent (their relative rates kept, scaled to the
total) onto python-can's virtual bus for ``--seconds`` (default 20) into ``LiveBusSource`` with
an MCAP recording and live telemetry, exactly as in bench/bench_live.py: frames lost = sent minus
the frames decoded back from the recording (receive-buffer overflow and counter drops counted
too), and ingest CPU = this process's CPU time (``time.process_time``, all threads) minus the
sender thread's, over wall time, as a percentage of one core (intervals of 5 s, or a quarter of
a shorter phase, give the spread). Beside it, measured in the same run at each rate for ``--ref-seconds`` (default 5): the same
sender into a bare ``can.Notifier`` + counting listener. A classic 1 Mbit/s bus carries at most
9,009 8-byte frames/s (7,407 with worst-case stuffing): the rates above it test headroom.
Plot: docs/bench_live_scaling.png.

Run: python bench/bench_live_scaling.py [--seconds 20] [--rates 1000,5000,20000]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_live as live  # noqa: E402
from common import Result  # noqa: E402

RATES_FPS = (1000, 2000, 5000, 10000, 15000, 20000)
TARGET_CPU_PCT = live.TARGET_CPU_PCT  # set at the profile's ~5k frames/s
PLOT = Path(__file__).resolve().parent.parent / "docs" / "bench_live_scaling.png"


def measure(
    rates: tuple[int, ...] = RATES_FPS, seconds: float = 20.0, ref_seconds: float = 5.0
) -> list[dict]:
    """One dict per rate: the ingest phase's figures (bench_live.run_phase) plus the reference."""
    from jerboa_lab.model.profile import load_profile

    profile = load_profile()
    points = []
    with tempfile.TemporaryDirectory(prefix="bench-live-scaling-") as tmp:
        rec = Path(tmp) / "warm.mcap"
        live.run_phase(profile, None, 3.0, record=rec, telemetry=True, quiet=True)  # warm-up
        for rate in rates:
            print(f"  {rate:,} frames/s for {seconds:g} s", file=sys.stderr, flush=True)
            rec = Path(tmp) / f"r{rate}.mcap"
            r = live.run_phase(
                profile, float(rate), seconds, record=rec, telemetry=True, quiet=True,
                sample_s=max(1.0, min(5.0, seconds / 4)),
            )  # fmt: skip
            r["recorded_on_disk"], r["decoded"] = live.decoded_count(rec, profile)
            rec.unlink()
            if ref_seconds > 0:
                r["notifier"] = live.notifier_phase(profile, float(rate), ref_seconds)
            points.append(r)
    return points


def lost(r: dict) -> int:
    return r["sent"] - min(r["received"], r["recorded_on_disk"], r["decoded"])


def plot(points: list[dict], path: Path = PLOT) -> Path | None:
    """CPU % of one core (ours and bare Notifier) and frames lost, against frame rate."""
    if not points:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = [p["rate_target_fps"] for p in points]
    fig, (ax, ax2) = plt.subplots(
        2, 1, figsize=(7, 5.6), dpi=110, sharex=True, gridspec_kw={"height_ratios": [3, 1.3]}
    )
    cpu = [p["cpu_ingest_pct_of_one_core"] for p in points]
    lo = [min(p["cpu_ingest_pct_intervals"] or [c]) for p, c in zip(points, cpu, strict=True)]
    hi = [max(p["cpu_ingest_pct_intervals"] or [c]) for p, c in zip(points, cpu, strict=True)]
    ax.plot(rates, cpu, "o-", color="C0", label="ours: receive + telemetry + MCAP recording")
    ax.fill_between(
        rates, lo, hi, color="C0", alpha=0.15, lw=0, label="ours, spread over intervals"
    )
    if all("notifier" in p for p in points):
        ref = [p["notifier"]["cpu_pct_of_one_core"] for p in points]
        ax.plot(rates, ref, "s--", color="C1", label="bare python-can Notifier + listener")
    ax.axhline(
        TARGET_CPU_PCT,
        color="k",
        lw=0.8,
        ls=":",
        label=f"target {TARGET_CPU_PCT:g} % (at the profile's rate)",
    )
    lim, lim_st = live.bus_limit_fps()
    for a in (ax, ax2):
        a.axvspan(lim_st, lim, color="0.5", alpha=0.2, lw=0)
        a.grid(True, alpha=0.3)
    ax.set_ylabel("CPU, % of one core (process time)")
    ax.set_ylim(0, max(1.4 * TARGET_CPU_PCT, 1.1 * max(hi)))
    ax.text(
        lim, ax.get_ylim()[1] * 0.45, " 1 Mbit/s bus limit\n (with/without stuffing)", fontsize=7
    )
    ax.set_title("Live ingest on the virtual bus against frame rate")
    ax.legend(fontsize=7, loc="upper left")
    losses = [lost(p) for p in points]
    ax2.plot(rates, losses, "o-", color="C3", label="frames lost")
    ax2.plot(rates, [p["overflow"] for p in points], "x:", color="C4", label="ring overflow")
    ax2.set_ylabel("frames")
    ax2.set_ylim(-0.5, max(2.0, 1.15 * max(losses)))
    if max(losses) == 0:
        ax2.text(0.5, 0.6, "no frame lost at any rate", transform=ax2.transAxes, ha="center")
    ax2.set_xlabel("frames/s offered (profile messages, rates scaled)")
    ax2.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def results(points: list[dict]) -> list[Result]:
    out = []
    for p in points:
        rate = p["rate_target_fps"]
        head = f"live scaling, {rate:,.0f} frames/s, {p['seconds']:.0f} s, recording on"
        pct = p["cpu_ingest_pct_of_one_core"]
        ref = p.get("notifier")
        iv = p["cpu_ingest_pct_intervals"]
        out.append(
            Result(
                name=f"{head}: ingest CPU",
                ours=pct,
                unit="% of one core",
                reference=None if ref is None else ref["cpu_pct_of_one_core"],
                reference_name="bare Notifier + counting listener, same sender",
                spread=f"min {min(iv):.1f} / max {max(iv):.1f} over {len(iv)} intervals"
                if iv
                else "",
                note=f"{p['cpu_ingest_us_per_frame']:.1f} us CPU per frame; wall {p['wall_s']:.1f} s"
                + ("" if ref is None else f"; Notifier {ref['cpu_us_per_frame']:.1f} us per frame"),
                extra={k: v for k, v in p.items() if k != "notifier"},
            )
        )
        ok = live.lossless(p)
        out.append(
            Result(
                name=f"{head}: frames lost",
                ours=float(lost(p)),
                unit="frames",
                reference=float(p["sent"]),
                reference_name="frames sent",
                target="= 0",
                passed=ok,
                note=live._counts(p),
            )
        )
    return out


def run(
    repeats: int = 5,
    seconds: float = 20.0,
    rates: tuple[int, ...] = RATES_FPS,
    ref_seconds: float = 5.0,
) -> list[Result]:
    """Results for bench/run.py (``repeats`` is unused: each point is one timed phase, and the
    spread is over its sampling intervals)."""
    points = measure(rates, seconds, ref_seconds)
    plot(points)
    return results(points)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seconds", type=float, default=20.0, help="seconds per rate (default 20)")
    ap.add_argument("--ref-seconds", type=float, default=5.0, help="Notifier reference per rate")
    ap.add_argument("--rates", default=",".join(map(str, RATES_FPS)), help="frames/s list")
    a = ap.parse_args()
    rates = tuple(int(float(v)) for v in a.rates.split(","))
    rs = run(seconds=a.seconds, rates=rates, ref_seconds=a.ref_seconds)
    for r in rs:
        ref = f"  (ref {r.reference:,.1f}: {r.reference_name})" if r.reference is not None else ""
        verdict = "" if r.passed is None else ("  PASS" if r.passed else "  SHORT")
        print(f"{r.name}: {r.ours:,.1f} {r.unit}{ref}{verdict}")
        for extra in (r.spread, r.note):
            if extra:
                print(f"    {extra}")
    print(f"plot: {PLOT}")
    return 0 if all(r.passed is not False for r in rs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
