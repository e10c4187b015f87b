"""Live ingest benchmark: lossless receive + recording + telemetry on python-can's virtual bus.

Two phases, one run:

1. **CPU** at the profile's own rate (its 500 Hz and slower messages: about 5k frames/s) for
   ``--cpu-seconds``: CPU time of the ingest threads (receive, pump, recorder) over wall time, as a
   percentage of one core. The sender's own thread is measured apart and excluded.
2. **Soak** at ``--rate`` frames/s (default 18k, twice what a saturated 1 Mbit/s bus can carry)
   for ``--minutes`` with recording and live telemetry on: frames sent = received = recorded =
   decoded (read back from the MCAP and decoded with the profile's codec), receive-buffer
   overflow, counter drops, and resident memory sampled every few seconds.

The sender emulates a robot's interface: each frame carries its ideal send time (as hardware
timestamps would) and is put straight onto the receiving virtual bus's queue, so the frames take
python-can's real receive path (``VirtualBus.recv``) without the sender's per-frame deepcopy
dominating the process. Usage::

    python bench/bench_live.py                       # 60 s CPU phase + 10 min at 18k frames/s
    python bench/bench_live.py --minutes 1 --cpu-seconds 20   # quick look
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np


def process_cpu_s() -> float:
    t = os.times()
    return t.user + t.system


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def schedule(profile, rate_fps: float | None):
    """One 'cycle' of the bus: (arb_ids, periods) of every periodic message, and its frame rate."""
    codec = profile.codec
    names = [n for n, lay in codec.messages.items() if lay.cycle_time_s]
    periods = np.array([codec.messages[n].cycle_time_s for n in names])
    natural = float((1.0 / periods).sum())
    scale = (rate_fps / natural) if rate_fps else 1.0
    return names, periods / scale, natural * scale


class Sender(threading.Thread):
    """Sends every periodic message of the profile at ``rate`` frames/s with rolling counters."""

    def __init__(self, profile, channel: str, rate_fps: float | None, seconds: float):
        super().__init__(name="bench-sender", daemon=True)
        import can

        self.can = can
        self.profile = profile
        self.channel = channel
        self.names, self.periods, self.rate = schedule(profile, rate_fps)
        self.seconds = seconds
        self.sent = 0
        self.cpu_s = 0.0
        codec = profile.codec
        # 256 payloads per message (one per counter value), encoded once
        self.payloads = []
        self.ids = []
        for n in self.names:
            lay = codec.messages[n]
            kw = {"counter": np.arange(256)} if "counter" in lay.signals else {}
            data = codec.encode(n, 256, **kw)
            self.payloads.append([bytes(d[: lay.length]) for d in data])
            self.ids.append(lay.frame_id)

    def run(self) -> None:
        from can.interfaces import virtual

        cpu0 = time.thread_time()
        queues = list(virtual.channels[self.channel])
        message = self.can.Message
        # one hyperperiod (the slowest period) of frames, in time order
        hyper = float(self.periods.max())
        offs, which = [], []
        for j, p in enumerate(self.periods):
            k = int(round(hyper / p))
            offs += list(p * np.arange(k) + 1e-6 * j)
            which += [j] * k
        order = np.argsort(offs, kind="stable")
        offs_l = np.asarray(offs)[order].tolist()
        which_l = np.asarray(which)[order].tolist()
        count = [0] * len(self.names)
        ids, payloads = self.ids, self.payloads
        t0 = time.time()
        cycle = 0
        while cycle * hyper < self.seconds:
            base = t0 + cycle * hyper
            for off, j in zip(offs_l, which_l, strict=True):
                t = base + off
                if t - t0 >= self.seconds:
                    break
                lag = t - time.time()
                if lag > 0.001:
                    time.sleep(lag)
                k = count[j]
                m = message(
                    timestamp=t,
                    arbitration_id=ids[j],
                    data=payloads[j][k & 255],
                    is_extended_id=False,
                )
                for q in queues:
                    q.put_nowait(m)
                count[j] = k + 1
                self.sent += 1
            cycle += 1
        self.cpu_s = time.thread_time() - cpu0


def run_phase(
    profile, rate, seconds, *, record: Path | None, telemetry: bool, sample_s: float = 5.0
):
    from jerboa_lab.ingest.livebus import LiveBusSource

    ch = f"bench-{uuid.uuid4().hex[:8]}"
    src = LiveBusSource(f"virtual:{ch}", profile, record_path=record, telemetry=telemetry)
    src.start()
    sender = Sender(profile, ch, rate, seconds)
    mem = [rss_mb()]
    cpu0, wall0 = process_cpu_s(), time.monotonic()
    sender.start()
    while sender.is_alive():
        sender.join(timeout=sample_s)
        mem.append(rss_mb())
        if telemetry:
            src.telemetry_window(10.0)  # a dashboard reads the newest window now and then
        st = src.stats()
        print(
            f"  t={time.monotonic() - wall0:6.1f}s sent={sender.sent} received={st.received} "
            f"overflow={st.overflow} dropped={st.dropped} rss={mem[-1]:.0f}MB "
            f"ring_high_water={src._ring.high_water}",
            file=sys.stderr,
            flush=True,
        )
    sender_cpu = sender.cpu_s
    # let the receive thread drain the virtual bus queue before stopping
    deadline = time.monotonic() + 60
    while src.stats().received < sender.sent and time.monotonic() < deadline:
        time.sleep(0.05)
    wall = time.monotonic() - wall0
    cpu = process_cpu_s() - cpu0
    src.stop()
    st = src.stats()
    return {
        "rate_target_fps": sender.rate,
        "seconds": seconds,
        "wall_s": wall,
        "sent": sender.sent,
        "received": st.received,
        "recorded": st.recorded_frames,
        "overflow": st.overflow,
        "counter_drops": st.dropped,
        "ring_high_water_frames": src._ring.high_water,
        "cpu_ingest_pct_of_one_core": 100.0 * (cpu - sender_cpu) / wall,
        "cpu_sender_pct": 100.0 * sender_cpu / wall,
        "rss_mb_start": mem[0],
        "rss_mb_peak": max(mem),
        "rss_mb_end": mem[-1],
        "recording_bytes": st.recording_bytes,
    }


def decoded_count(path: Path, profile) -> tuple[int, int]:
    """(frames in the recording, frames the codec decodes) read back from disk."""
    from jerboa_lab.ingest.mcapfmt import read_recording

    rec = read_recording(path, profile=profile)
    split = profile.codec.split(rec.frames)
    return len(rec.frames), sum(len(t) for t, _ in split.by_name.values())


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--minutes", type=float, default=10.0, help="soak duration (default 10)")
    ap.add_argument("--rate", type=float, default=18000.0, help="soak frames/s (default 18000)")
    ap.add_argument(
        "--cpu-seconds", type=float, default=60.0, help="CPU phase at the profile's rate"
    )
    ap.add_argument("--dir", default=None, help="where recordings go (default: a temp dir)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()

    from jerboa_lab.model.profile import load_profile

    profile = load_profile()
    out_dir = Path(args.dir or tempfile.mkdtemp(prefix="bench-live-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict] = {}

    if args.cpu_seconds > 0:
        rec = out_dir / "cpu.mcap"
        print(
            f"phase 1: profile rate for {args.cpu_seconds:.0f} s, recording + telemetry",
            file=sys.stderr,
        )
        r = run_phase(profile, None, args.cpu_seconds, record=rec, telemetry=True)
        r["recorded_on_disk"], r["decoded"] = decoded_count(rec, profile)
        results["profile_rate"] = r
        rec.unlink()

    if args.minutes > 0:
        rec = out_dir / "soak.mcap"
        print(
            f"phase 2: {args.rate:.0f} frames/s for {args.minutes:g} min, recording + telemetry",
            file=sys.stderr,
        )
        r = run_phase(profile, args.rate, args.minutes * 60, record=rec, telemetry=True)
        r["recorded_on_disk"], r["decoded"] = decoded_count(rec, profile)
        results["soak"] = r
        rec.unlink()

    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for name, r in results.items():
            print(f"\n[{name}] {r['rate_target_fps']:.0f} frames/s for {r['seconds']:.0f} s")
            print(
                f"  sent {r['sent']}  received {r['received']}  recorded {r['recorded_on_disk']}  "
                f"decoded {r['decoded']}  overflow {r['overflow']}  counter drops {r['counter_drops']}"
            )
            print(
                f"  CPU ingest {r['cpu_ingest_pct_of_one_core']:.1f} % of one core "
                f"(sender {r['cpu_sender_pct']:.1f} %)   RSS {r['rss_mb_start']:.0f} -> peak "
                f"{r['rss_mb_peak']:.0f} -> end {r['rss_mb_end']:.0f} MB   ring high water "
                f"{r['ring_high_water_frames']} frames   file {r['recording_bytes'] / 1e6:.1f} MB"
            )
    ok = all(
        r["sent"] == r["received"] == r["recorded_on_disk"] == r["decoded"] and r["overflow"] == 0
        for r in results.values()
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
