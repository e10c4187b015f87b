"""Cost of the Foxglove-native channels on a live recording (docs/foxglove.md).

The same live ingest as bench/bench_live.py (python-can virtual bus, the profile's own message
rates: about 5.1k frames/s, the sender emulating the robot's interface), recorded to MCAP, with
and without the live Foxglove feed (jerboa_lab.exports.foxglove_live: telemetry and template
channels at every row, transforms and 3D scene at 30 Hz, the stride analysis every 2 s),
which writes its channels into the same recording and, with ``--serve``, to a Foxglove
WebSocket server with no client. Measured: process CPU time (every thread) minus the sender's,
over wall time, per phase; phases alternate without/with so that load from other processes on
a shared machine hits both alike; the figure is the median of each. Then one phase at 18k
frames/s (twice what a saturated 1 Mbit/s bus carries) with the feed on: frames sent = received =
recorded, 0 lost.

    python bench/bench_foxglove.py                    # 4 x 30 s pairs + a 30 s phase at 18k/s
    python bench/bench_foxglove.py --seconds 10 --pairs 2 --soak-seconds 10   # quick look

``run(repeats)`` is what bench/run.py calls.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_live import Sender, process_cpu_s  # noqa: E402
from common import Result  # noqa: E402

TARGET_OVERHEAD_PCT = 20.0
SOAK_RATE_FPS = 18000.0


def phase(profile, seconds: float, out: Path, *, foxglove: bool, serve: bool, rate=None) -> dict:
    """One live phase: ingest + recording (+ the Foxglove feed); CPU and frame counts."""
    from jerboa_lab.ingest.livebus import LiveBusSource

    ch = f"bench-fox-{uuid.uuid4().hex[:8]}"
    src = LiveBusSource(f"virtual:{ch}", profile, record_path=out).start()
    live = server = None
    if foxglove:
        from jerboa_lab.exports.foxglove_live import start_live

        live, server = start_live(profile, src, serve=serve, port=0)
    sender = Sender(profile, ch, rate, seconds)
    cpu0, wall0 = process_cpu_s(), time.monotonic()
    sender.start()
    while sender.is_alive():
        sender.join(timeout=5.0)
        src.telemetry_window(10.0)  # a dashboard reads the newest window now and then
    deadline = time.monotonic() + 60
    while src.stats().received < sender.sent and time.monotonic() < deadline:
        time.sleep(0.05)
    if live is not None:
        live.stop()
    wall = time.monotonic() - wall0
    cpu = process_cpu_s() - cpu0 - sender.cpu_s
    src.stop()
    if server is not None:
        server.stop()
    st = src.stats()
    rec = src.recorder
    return {
        "foxglove": foxglove,
        "rate_fps": sender.rate,
        "sent": sender.sent,
        "received": st.received,
        "recorded": st.recorded_frames,
        "overflow": st.overflow,
        "cpu_pct_of_one_core": 100.0 * cpu / wall,
        "foxglove_messages": dict(live.counts) if live is not None else {},
        "foxglove_messages_recorded": rec.messages_written if rec is not None else 0,
        "foxglove_errors": live.errors if live is not None else 0,
        "feed_thread_cpu_pct": 100.0 * live.cpu_s / wall if live is not None else 0.0,
        "recording_bytes": out.stat().st_size,
    }


def measure(
    seconds: float = 30.0,
    pairs: int = 4,
    soak_seconds: float = 30.0,
    serve: bool = True,
    quiet=False,
) -> dict:
    from jerboa_lab.model.profile import load_profile

    profile = load_profile()
    out = Path(tempfile.mkdtemp(prefix="bench-foxglove-"))
    runs: dict[bool, list[dict]] = {False: [], True: []}
    for i in range(pairs):
        for fox in (False, True):
            r = phase(profile, seconds, out / f"p{i}-{int(fox)}.mcap", foxglove=fox, serve=serve)
            runs[fox].append(r)
            if not quiet:
                print(f"  pair {i} foxglove={fox}: {r['cpu_pct_of_one_core']:.2f} % CPU "
                      f"(feed thread {r['feed_thread_cpu_pct']:.2f} %), "
                      f"{r['foxglove_messages_recorded']} Foxglove messages recorded",
                      file=sys.stderr, flush=True)  # fmt: skip
    base = statistics.median(r["cpu_pct_of_one_core"] for r in runs[False])
    with_fx = statistics.median(r["cpu_pct_of_one_core"] for r in runs[True])
    pair_overheads = [
        100.0 * (b["cpu_pct_of_one_core"] / a["cpu_pct_of_one_core"] - 1.0)
        for a, b in zip(runs[False], runs[True], strict=True)
    ]
    soak = None
    if soak_seconds > 0:
        soak = phase(
            profile, soak_seconds, out / "soak.mcap", foxglove=True, serve=serve, rate=SOAK_RATE_FPS
        )
    return {
        "seconds": seconds,
        "pairs": pairs,
        "serve": serve,
        "cpu_without_pct": base,
        "cpu_with_pct": with_fx,
        "overhead_pct": 100.0 * (with_fx / base - 1.0),
        "pair_overheads_pct": pair_overheads,
        "runs": runs,
        "soak": soak,
    }


def to_results(m: dict) -> list[Result]:
    runs = m["runs"][True]
    msgs = statistics.median(r["foxglove_messages_recorded"] for r in runs) / m["seconds"]
    spread = f"per pair {min(m['pair_overheads_pct']):.1f} .. {max(m['pair_overheads_pct']):.1f} % over {m['pairs']} pairs"
    out = [
        Result(
            name=f"live profile rate, {runs[0]['rate_fps']:,.0f} frames/s, {m['seconds']:.0f} s: "
            "recording + telemetry with the Foxglove channels (feed + server, no client)",
            ours=m["cpu_with_pct"],
            unit="% of one core",
            reference=m["cpu_without_pct"],
            reference_name="the same without the Foxglove channels, alternating phases",
            target=f"<= {1 + TARGET_OVERHEAD_PCT / 100:.2f}x (at most {TARGET_OVERHEAD_PCT:.0f} % more CPU)",
            passed=m["overhead_pct"] <= TARGET_OVERHEAD_PCT,
            spread=spread,
            note=f"{msgs:,.0f} Foxglove messages/s written into the recording",
        )
    ]
    s = m["soak"]
    if s is not None:
        lost = s["sent"] - min(s["received"], s["recorded"])
        out.append(
            Result(
                name=f"live {s['rate_fps']:,.0f} frames/s (2x the bus limit), {m['seconds']:.0f} s, "
                "Foxglove channels on: frames lost (sent - recorded)",
                ours=float(lost),
                unit="frames",
                target="0",
                passed=lost == 0 and s["overflow"] == 0 and s["foxglove_errors"] == 0,
                note=f"sent {s['sent']}, received {s['received']}, recorded {s['recorded']}, "
                f"CPU {s['cpu_pct_of_one_core']:.1f} % of one core",
            )
        )
    return out


def run(repeats: int = 5) -> list[Result]:
    """Results for bench/run.py (``repeats`` alternating pairs of 30 s phases)."""
    return to_results(measure(pairs=max(2, min(repeats, 4)), quiet=True))


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seconds", type=float, default=30.0, help="length of each phase (default 30)")
    ap.add_argument("--pairs", type=int, default=4, help="without/with pairs (default 4)")
    ap.add_argument(
        "--soak-seconds", type=float, default=30.0, help="phase at 18k frames/s (0: skip)"
    )
    ap.add_argument("--no-serve", action="store_true", help="no WebSocket server, recording only")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    a = ap.parse_args()
    m = measure(a.seconds, a.pairs, a.soak_seconds, serve=not a.no_serve)
    if a.json:
        print(json.dumps(m, indent=1, default=str))
    for r in to_results(m):
        print(f"{r.name}: {r.ours:.2f} {r.unit} (reference {r.reference}) target {r.target} "
              f"{'pass' if r.passed else 'SHORT'}; {r.spread} {r.note}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
