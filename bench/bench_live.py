"""Live ingest benchmark: lossless receive + recording + telemetry on python-can's virtual bus.

One run measures:

1. **CPU** at the profile's own rate (its 500 Hz and slower messages: about 5.1k frames/s) for
   ``--cpu-seconds``: CPU time of the process (``time.process_time``: every thread, so receive,
   pump, recorder and a dashboard's telemetry reads) minus the sender thread's own CPU time, over
   wall time, as a percentage of one core. Per-interval figures (every few seconds) give the
   spread. Process CPU time, not wall time, is the measure: the machine is shared.
2. **Soak** at ``--rate`` frames/s (default 18k, twice what a saturated 1 Mbit/s bus can carry)
   for ``--minutes`` with recording and live telemetry on: frames sent = received = recorded =
   decoded (read back from the MCAP and decoded with the profile's codec), receive-buffer
   overflow, counter drops, CPU, and resident memory sampled every few seconds.
3. **References, same run**: python-can's virtual-bus throughput through a bare ``can.Notifier``
   and a counting listener (frames/s it carries when frames arrive faster than it drains them,
   and its CPU per frame), our whole ingest (receive, ring, pump, accounting, telemetry,
   recorder) measured the same way, and the physical limit of the bus from bit timing: 1 Mbit/s
   classic CAN, 8-byte 11-bit-ID frames, 111 bits without stuffing, 135 with worst-case stuffing.

The sender emulates a robot's interface: each frame carries its ideal send time (as hardware
timestamps would) and is put straight onto the receiving virtual bus's queue, so the frames take
python-can's real receive path (``VirtualBus.recv``) without the sender's per-frame deepcopy
dominating the process. Usage::

    python bench/bench_live.py                       # 60 s CPU phase + 10 min at 18k frames/s
    python bench/bench_live.py --minutes 1 --cpu-seconds 20   # quick look

``run(repeats=5)`` (what ``bench/run.py`` calls) does a 60 s CPU phase and a 60 s soak.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Result  # noqa: E402

TARGET_CPU_PCT = 25.0
REFERENCE_SECONDS = 15.0  # bare-Notifier reference phases, at most this long each
BITRATE_BPS = 1_000_000


# ------------------------------------------------------------------------------ measuring


def process_cpu_s() -> float:
    """CPU seconds of this process, all threads (user + system)."""
    return time.process_time()


def thread_cpu_s(native_id: int | None) -> float:
    """CPU seconds of one thread of this process (Linux /proc; 10 ms resolution), 0 if unknown."""
    if native_id is None:
        return 0.0
    try:
        with open(f"/proc/self/task/{native_id}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def can_frame_bits(data_bytes: int = 8, *, stuffed: bool) -> int:
    """Bits on the wire of a classic CAN data frame with an 11-bit ID, interframe space included.

    SOF 1 + ID 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 8n + CRC 15 + CRC delimiter 1 + ACK 1 +
    ACK delimiter 1 + EOF 7 + IFS 3. Stuffing inserts a bit after every 5 equal bits from SOF to
    the CRC; in the worst case (the first stuff bit after 5, then one every 4) that region of
    34 + 8n bits gains (34 + 8n - 1) // 4 bits.
    """
    stuffed_region = 1 + 11 + 1 + 1 + 1 + 4 + 8 * data_bytes + 15
    fixed_tail = 1 + 1 + 1 + 7 + 3
    bits = stuffed_region + fixed_tail
    return bits + ((stuffed_region - 1) // 4 if stuffed else 0)


def bus_limit_fps(bitrate_bps: int = BITRATE_BPS, data_bytes: int = 8) -> tuple[float, float]:
    """Frames/s a saturated bus carries: (without stuffing, with worst-case stuffing)."""
    return (
        bitrate_bps / can_frame_bits(data_bytes, stuffed=False),
        bitrate_bps / can_frame_bits(data_bytes, stuffed=True),
    )


def profile_bus_load(profile) -> tuple[float, float, float]:
    """The profile's own traffic: (frames/s, bus load % without and with worst-case stuffing)."""
    codec = profile.codec
    rate = bits = bits_st = 0.0
    for lay in codec.messages.values():
        if not lay.cycle_time_s:
            continue
        f = 1.0 / lay.cycle_time_s
        rate += f
        bits += f * can_frame_bits(lay.length, stuffed=False)
        bits_st += f * can_frame_bits(lay.length, stuffed=True)
    bps = float(profile.bus.bitrate_bps)
    return rate, 100.0 * bits / bps, 100.0 * bits_st / bps


# ------------------------------------------------------------------------------ the robot


def schedule(profile, rate_fps: float | None):
    """One 'cycle' of the bus: (names, periods) of every periodic message, and its frame rate."""
    codec = profile.codec
    names = [n for n, lay in codec.messages.items() if lay.cycle_time_s]
    periods = np.array([codec.messages[n].cycle_time_s for n in names])
    natural = float((1.0 / periods).sum())
    scale = (rate_fps / natural) if rate_fps else 1.0
    return names, periods / scale, natural * scale


def hyperperiod(periods: np.ndarray) -> tuple[float, list[float], list[int]]:
    """One hyperperiod (the slowest period) of sends in time order: (length, offsets, message)."""
    hyper = float(periods.max())
    offs: list[float] = []
    which: list[int] = []
    for j, p in enumerate(periods):
        k = int(round(hyper / p))
        offs += list(p * np.arange(k) + 1e-6 * j)
        which += [j] * k
    order = np.argsort(offs, kind="stable")
    return hyper, np.asarray(offs)[order].tolist(), np.asarray(which)[order].tolist()


def payloads(profile, names: list[str]) -> tuple[list[int], list[list[bytes]]]:
    """Arbitration IDs and 256 encoded payloads per message (one per counter value)."""
    codec = profile.codec
    ids, out = [], []
    for n in names:
        lay = codec.messages[n]
        kw = {"counter": np.arange(256)} if "counter" in lay.signals else {}
        data = codec.encode(n, 256, **kw)
        out.append([bytes(d[: lay.length]) for d in data])
        ids.append(lay.frame_id)
    return ids, out


def burst_messages(profile, n: int, t0: float) -> list:
    """``n`` profile frames with rolling counters and ideal timestamps from ``t0``, prebuilt."""
    import can

    names, periods, _ = schedule(profile, None)
    ids, pay = payloads(profile, names)
    hyper, offs, which = hyperperiod(periods)
    count = [0] * len(names)
    out = []
    cycle = 0
    while len(out) < n:
        for off, j in zip(offs, which, strict=True):
            if len(out) >= n:
                break
            k = count[j]
            out.append(
                can.Message(
                    timestamp=t0 + cycle * hyper + off,
                    arbitration_id=ids[j],
                    data=pay[j][k & 255],
                    is_extended_id=False,
                )
            )
            count[j] = k + 1
        cycle += 1
    return out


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
        self.ids, self.payloads = payloads(profile, self.names)

    def run(self) -> None:
        from can.interfaces import virtual

        cpu0 = time.thread_time()
        queues = list(virtual.channels[self.channel])
        message = self.can.Message
        hyper, offs_l, which_l = hyperperiod(self.periods)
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


# ------------------------------------------------------------------------------ phases


def run_phase(
    profile,
    rate,
    seconds,
    *,
    record: Path | None,
    telemetry: bool,
    sample_s: float = 5.0,
    quiet: bool = False,
):
    """Ingest ``seconds`` of traffic at ``rate`` frames/s (None: the profile's own rates)."""
    from jerboa_lab.ingest.livebus import LiveBusSource

    ch = f"bench-{uuid.uuid4().hex[:8]}"
    src = LiveBusSource(f"virtual:{ch}", profile, record_path=record, telemetry=telemetry)
    src.start()
    sender = Sender(profile, ch, rate, seconds)
    mem = [rss_mb()]
    cpu0, wall0 = process_cpu_s(), time.monotonic()
    sender.start()
    interval_pct: list[float] = []
    last = (cpu0, 0.0, wall0)
    while sender.is_alive():
        sender.join(timeout=sample_s)
        if telemetry:
            src.telemetry_window(10.0)  # a dashboard reads the newest window now and then
        st = src.stats()
        mem.append(rss_mb())
        now = (process_cpu_s(), thread_cpu_s(sender.native_id), time.monotonic())
        if sender.is_alive() and now[2] - last[2] > 0.5 * sample_s:
            interval_pct.append(
                100.0 * ((now[0] - last[0]) - (now[1] - last[1])) / (now[2] - last[2])
            )
        last = now
        if not quiet:
            print(
                f"  t={now[2] - wall0:6.1f}s sent={sender.sent} received={st.received} "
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
    mem.append(rss_mb())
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
        "cpu_ingest_s": cpu - sender_cpu,
        "cpu_ingest_pct_of_one_core": 100.0 * (cpu - sender_cpu) / wall,
        "cpu_ingest_pct_intervals": interval_pct,
        "cpu_ingest_us_per_frame": 1e6 * (cpu - sender_cpu) / max(sender.sent, 1),
        "cpu_sender_pct": 100.0 * sender_cpu / wall,
        "rss_mb_start": mem[0],
        "rss_mb_peak": max(mem),
        "rss_mb_end": mem[-1],
        "recording_bytes": st.recording_bytes,
    }


def notifier_phase(profile, rate, seconds: float) -> dict[str, float]:
    """The reference for CPU: the same sender into a bare ``can.Notifier`` + counting listener."""
    import can

    ch = f"bench-ref-{uuid.uuid4().hex[:8]}"
    bus = can.Bus(interface="virtual", channel=ch)

    class Count(can.Listener):
        count = 0

        def on_message_received(self, msg: can.Message) -> None:
            self.count += 1

    listener = Count()
    notifier = can.Notifier(bus, [listener], timeout=0.05)
    sender = Sender(profile, ch, rate, seconds)
    try:
        cpu0, wall0 = process_cpu_s(), time.monotonic()
        sender.start()
        sender.join()
        deadline = time.monotonic() + 30
        while listener.count < sender.sent and time.monotonic() < deadline:
            time.sleep(0.01)
        wall, cpu = time.monotonic() - wall0, process_cpu_s() - cpu0
    finally:
        notifier.stop()
        bus.shutdown()
    return {
        "rate_target_fps": sender.rate,
        "seconds": seconds,
        "sent": sender.sent,
        "received": listener.count,
        "cpu_pct_of_one_core": 100.0 * (cpu - sender.cpu_s) / wall,
        "cpu_us_per_frame": 1e6 * (cpu - sender.cpu_s) / max(sender.sent, 1),
    }


def decoded_count(path: Path, profile) -> tuple[int, int]:
    """(frames in the recording, frames the codec decodes) read back from disk."""
    from jerboa_lab.ingest.mcap import read_recording

    rec = read_recording(path, profile=profile)
    split = profile.codec.split(rec.frames)
    return len(rec.frames), sum(len(t) for t, _ in split.by_name.values())


def _put_cost_s(msgs: list) -> float:
    """CPU seconds the main thread spends putting ``msgs`` on a queue nobody reads."""
    import queue

    q: queue.Queue = queue.Queue()
    put = q.put_nowait
    c = process_cpu_s()
    for m in msgs:
        put(m)
    return process_cpu_s() - c


def notifier_throughput(msgs: list) -> tuple[float, float]:
    """python-can's own receive path: a bare ``can.Notifier`` + counting listener on a virtual
    bus, fed ``msgs`` faster than it drains them. Returns (frames/s, CPU us per frame)."""
    import can

    ch = f"bench-ref-{uuid.uuid4().hex[:8]}"
    bus = can.Bus(interface="virtual", channel=ch)
    done = threading.Event()
    n = len(msgs)

    class Count(can.Listener):
        count = 0

        def on_message_received(self, msg: can.Message) -> None:
            self.count += 1
            if self.count >= n:
                done.set()

    listener = Count()
    notifier = can.Notifier(bus, [listener], timeout=0.05)
    try:
        put = bus.queue.put_nowait
        put_cpu = _put_cost_s(msgs)
        c, w = process_cpu_s(), time.perf_counter()
        for m in msgs:
            put(m)
        done.wait(120.0)
        wall, cpu = time.perf_counter() - w, process_cpu_s() - c
    finally:
        notifier.stop()
        bus.shutdown()
    if listener.count < n:
        raise RuntimeError(f"bare Notifier carried {listener.count} of {n} frames in 120 s")
    return n / wall, 1e6 * max(cpu - put_cpu, 0.0) / n


def ingest_throughput(profile, msgs: list, record: Path) -> tuple[float, float]:
    """Our whole ingest (receive, ring, pump, accounting, telemetry, recorder) fed ``msgs`` the
    same way: (frames/s until every frame is recorded, CPU us per frame)."""
    from jerboa_lab.ingest.livebus import LiveBusSource

    ch = f"bench-burst-{uuid.uuid4().hex[:8]}"
    src = LiveBusSource(f"virtual:{ch}", profile, record_path=record, telemetry=True)
    src.start()
    n = len(msgs)
    try:
        from can.interfaces import virtual

        queues = list(virtual.channels[ch])
        put_cpu = _put_cost_s(msgs)
        c, w = process_cpu_s(), time.perf_counter()
        for m in msgs:
            for q in queues:
                q.put_nowait(m)
        deadline = time.monotonic() + 120.0
        while src.stats().recorded_frames < n and time.monotonic() < deadline:
            time.sleep(0.002)
        wall, cpu = time.perf_counter() - w, process_cpu_s() - c
        st = src.stats()
    finally:
        src.stop()
    if st.recorded_frames < n or st.overflow:
        raise RuntimeError(f"ingest recorded {st.recorded_frames} of {n} frames in 120 s")
    return n / wall, 1e6 * max(cpu - put_cpu, 0.0) / n


def references(profile, repeats: int, n_frames: int, out_dir: Path) -> dict[str, list[float]]:
    """Bare Notifier and our ingest fed the same burst, alternately, ``repeats`` times each."""
    msgs = burst_messages(profile, n_frames, 1.765e9)
    ref = {"notifier_fps": [], "notifier_us": [], "ingest_fps": [], "ingest_us": []}
    for i in range(max(1, repeats)):
        fps, us = notifier_throughput(msgs)
        ref["notifier_fps"].append(fps)
        ref["notifier_us"].append(us)
        rec = out_dir / f"burst{i}.mcap"
        fps, us = ingest_throughput(profile, msgs, rec)
        rec.unlink()
        ref["ingest_fps"].append(fps)
        ref["ingest_us"].append(us)
    return ref


def measure(
    *,
    cpu_seconds: float = 60.0,
    minutes: float = 1.0,
    rate: float = 18000.0,
    repeats: int = 5,
    burst_frames: int = 100_000,
    out_dir: Path | None = None,
    quiet: bool = False,
) -> dict[str, dict]:
    """All phases; figures as plain dicts (see :func:`run_phase`)."""
    from jerboa_lab.model.profile import load_profile

    profile = load_profile()
    out = Path(out_dir or tempfile.mkdtemp(prefix="bench-live-"))
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict] = {}
    ref_s = min(cpu_seconds, REFERENCE_SECONDS)
    if cpu_seconds > 0 or minutes > 0:
        # warm-up, not measured: lazy imports (recorder, telemetry) and first-call costs
        rec = out / "warm.mcap"
        run_phase(profile, None, 3.0, record=rec, telemetry=True, quiet=True)
        rec.unlink()
    if cpu_seconds > 0:
        print(f"reference: bare Notifier at the profile rate for {ref_s:.0f} s", file=sys.stderr)
        results["notifier_profile_rate"] = notifier_phase(profile, None, ref_s)
        rec = out / "cpu.mcap"
        print(
            f"phase 1: profile rate for {cpu_seconds:.0f} s, recording + telemetry",
            file=sys.stderr,
        )
        r = run_phase(profile, None, cpu_seconds, record=rec, telemetry=True, quiet=quiet)
        r["recorded_on_disk"], r["decoded"] = decoded_count(rec, profile)
        results["profile_rate"] = r
        rec.unlink()
    if minutes > 0:
        ref_soak = min(minutes * 60, REFERENCE_SECONDS)
        print(
            f"reference: bare Notifier at {rate:.0f} frames/s for {ref_soak:.0f} s", file=sys.stderr
        )
        results["notifier_soak"] = notifier_phase(profile, rate, ref_soak)
        rec = out / "soak.mcap"
        print(
            f"phase 2: {rate:.0f} frames/s for {minutes:g} min, recording + telemetry",
            file=sys.stderr,
        )
        r = run_phase(profile, rate, minutes * 60, record=rec, telemetry=True, quiet=quiet)
        r["recorded_on_disk"], r["decoded"] = decoded_count(rec, profile)
        results["soak"] = r
        rec.unlink()
    if repeats > 0 and burst_frames > 0:
        print(f"references: {burst_frames:,}-frame bursts x {repeats}", file=sys.stderr)
        results["references"] = references(profile, repeats, burst_frames, out)
    nat, load, load_st = profile_bus_load(profile)
    lim, lim_st = bus_limit_fps(profile.bus.bitrate_bps)
    results["bus"] = {
        "bitrate_bps": profile.bus.bitrate_bps,
        "limit_fps": lim,
        "limit_stuffed_fps": lim_st,
        "bits": can_frame_bits(8, stuffed=False),
        "bits_stuffed": can_frame_bits(8, stuffed=True),
        "profile_fps": nat,
        "profile_load_pct": load,
        "profile_load_stuffed_pct": load_st,
    }
    return results


def lossless(r: dict) -> bool:
    return (
        r["sent"] == r["received"] == r["recorded_on_disk"] == r["decoded"]
        and r["overflow"] == 0
        and r["counter_drops"] == 0
    )


# ------------------------------------------------------------------------------ Results


def _counts(r: dict) -> str:
    return (
        f"sent {r['sent']:,} = received {r['received']:,} = recorded {r['recorded_on_disk']:,} = "
        f"decoded {r['decoded']:,}"
        if lossless(r)
        else f"sent {r['sent']:,}, received {r['received']:,}, recorded {r['recorded_on_disk']:,}, "
        f"decoded {r['decoded']:,}, overflow {r['overflow']:,}, counter drops {r['counter_drops']:,}"
    )


def _intervals(r: dict) -> str:
    v = r["cpu_ingest_pct_intervals"]
    return f"min {min(v):.1f} / max {max(v):.1f} over {len(v)} intervals" if v else ""


def to_results(m: dict[str, dict]) -> list[Result]:
    out: list[Result] = []
    bus = m["bus"]
    ref = m.get("references")
    for key, label in (("profile_rate", "profile rate"), ("soak", "soak")):
        r = m.get(key)
        if r is None:
            continue
        head = f"live {label}, {r['rate_target_fps']:,.0f} frames/s, {r['seconds']:.0f} s"
        pct = r["cpu_ingest_pct_of_one_core"]
        nref = m.get(f"notifier_{key}")
        out.append(
            Result(
                name=f"{head}: ingest CPU (recording + telemetry)",
                ours=pct,
                unit="% of one core",
                reference=None if nref is None else nref["cpu_pct_of_one_core"],
                reference_name="bare Notifier + counting listener, same sender"
                + ("" if nref is None else f", {nref['seconds']:.0f} s"),
                target=f"<= {TARGET_CPU_PCT:g}" if key == "profile_rate" else "",
                passed=(pct <= TARGET_CPU_PCT) if key == "profile_rate" else None,
                spread=_intervals(r),
                note=f"process CPU time {r['cpu_ingest_s']:.1f} s (sender thread excluded: "
                f"{r['cpu_sender_pct']:.1f} % of a core) over {r['wall_s']:.1f} s wall = "
                f"{r['cpu_ingest_us_per_frame']:.1f} us CPU per frame"
                + (
                    ""
                    if nref is None
                    else f" (Notifier {nref['cpu_us_per_frame']:.1f} us; it counted "
                    f"{nref['received']:,} of {nref['sent']:,} frames)"
                ),
                extra=r,
            )
        )
        lost = r["sent"] - min(r["received"], r["recorded_on_disk"], r["decoded"])
        out.append(
            Result(
                name=f"{head}: frames lost (sent - decoded from the recording)",
                ours=float(lost),
                unit="frames",
                reference=float(r["sent"]),
                reference_name="frames sent",
                target="= 0",
                passed=lossless(r),
                note=_counts(r)
                + f"; receive-ring high water {r['ring_high_water_frames']:,} frames; "
                f"recording {r['recording_bytes'] / 1e6:.1f} MB",
            )
        )
        out.append(
            Result(
                name=f"{head}: resident memory, peak",
                ours=r["rss_mb_peak"],
                unit="MB",
                note=f"RSS {r['rss_mb_start']:.0f} MB at start -> {r['rss_mb_end']:.0f} MB at the "
                f"end (growth {r['rss_mb_end'] - r['rss_mb_start']:+.0f} MB, whole benchmark process)",
            )
        )
        if key == "soak":
            carried = r["decoded"] / r["wall_s"] if lossless(r) else 0.0
            out.append(
                Result(
                    name=f"{head}: frames/s carried losslessly",
                    ours=carried,
                    unit="frames/s",
                    reference=bus["limit_fps"],
                    reference_name="1 Mbit/s classic CAN limit, 8-byte frames, no stuffing",
                    target=f">= {bus['limit_fps']:,.0f}",
                    passed=carried >= bus["limit_fps"],
                    note=f"decoded frames over wall time including the final drain; 0 if any "
                    f"frame was lost; with worst-case stuffing the bus carries "
                    f"{bus['limit_stuffed_fps']:,.0f} frames/s",
                )
            )
    if ref:
        fps = statistics.median(ref["ingest_fps"])
        fps_ref = statistics.median(ref["notifier_fps"])
        out.append(
            Result(
                name="live ingest throughput, bursts (receive, telemetry, recording)",
                ours=fps,
                unit="frames/s",
                reference=fps_ref,
                reference_name="python-can virtual bus through a bare Notifier + listener",
                target=f">= {bus['limit_fps']:,.0f} (the bus limit)",
                passed=fps >= bus["limit_fps"],
                spread=f"min {min(ref['ingest_fps']):,.0f} / max {max(ref['ingest_fps']):,.0f} "
                f"over {len(ref['ingest_fps'])} runs (Notifier min {min(ref['notifier_fps']):,.0f}"
                f" / max {max(ref['notifier_fps']):,.0f})",
                note="the same profile frames put on the virtual bus queue as fast as the main "
                "thread can, timed until every frame is counted (Notifier) or recorded (ours); "
                f"CPU per frame {statistics.median(ref['ingest_us']):.1f} us ours, "
                f"{statistics.median(ref['notifier_us']):.1f} us Notifier (enqueueing excluded)",
            )
        )
    out.append(
        Result(
            name="physical bus limit: 1 Mbit/s classic CAN, 8-byte frames",
            ours=bus["limit_fps"],
            unit="frames/s",
            reference=bus["limit_stuffed_fps"],
            reference_name="with worst-case bit stuffing",
            note=f"{bus['bits']} bits per 11-bit-ID frame with interframe space, "
            f"{bus['bits_stuffed']} with worst-case stuffing; the profile's own traffic is "
            f"{bus['profile_fps']:,.0f} frames/s = {bus['profile_load_pct']:.0f} % bus load "
            f"({bus['profile_load_stuffed_pct']:.0f} % worst case) at "
            f"{bus['bitrate_bps'] / 1e6:g} Mbit/s",
        )
    )
    return out


def run(
    repeats: int = 5,
    cpu_seconds: float = 60.0,
    minutes: float = 1.0,
    rate: float = 18000.0,
    burst_frames: int = 100_000,
) -> list[Result]:
    """Results for bench/run.py: 60 s at the profile rate, a 1 min soak, the references."""
    m = measure(
        cpu_seconds=cpu_seconds,
        minutes=minutes,
        rate=rate,
        repeats=repeats,
        burst_frames=burst_frames,
        quiet=True,
    )
    return to_results(m)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--minutes", type=float, default=10.0, help="soak duration (default 10)")
    ap.add_argument("--rate", type=float, default=18000.0, help="soak frames/s (default 18000)")
    ap.add_argument(
        "--cpu-seconds", type=float, default=60.0, help="CPU phase at the profile's rate"
    )
    ap.add_argument("--repeats", type=int, default=5, help="reference bursts (0: skip)")
    ap.add_argument("--burst-frames", type=int, default=100_000, help="frames per burst")
    ap.add_argument("--dir", default=None, help="where recordings go (default: a temp dir)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    m = measure(
        cpu_seconds=args.cpu_seconds,
        minutes=args.minutes,
        rate=args.rate,
        repeats=args.repeats,
        burst_frames=args.burst_frames,
        out_dir=Path(args.dir) if args.dir else None,
    )
    if args.json:
        print(json.dumps(m, indent=2))
    else:
        for r in to_results(m):
            ref = (
                f"  (ref {r.reference:,.1f}: {r.reference_name})" if r.reference is not None else ""
            )
            verdict = "" if r.passed is None else ("  PASS" if r.passed else "  SHORT")
            print(f"{r.name}: {r.ours:,.1f} {r.unit}{ref}{verdict}")
            for extra in (r.spread, r.note):
                if extra:
                    print(f"    {extra}")
    phases = [m[k] for k in ("profile_rate", "soak") if k in m]
    return 0 if all(lossless(r) for r in phases) else 1


if __name__ == "__main__":
    raise SystemExit(main())
