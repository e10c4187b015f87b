"""Real-time factor of ``jerboa-lab sim -o run.mcap`` per body, frame encoding and writing included.

The whole command runs in-process (``jerboa_lab.cli.main``, after one warm-up run, so interpreter
start-up and imports are left out and reported once, separately, from a fresh process); the
real-time factor is simulated seconds / CPU seconds of the process (one core's work: the machine
is shared, so wall time is reported beside it). Beside it, measured in
the same run: the reference, physics + controller alone (``SimLoop.advance``: pymunk stepping of the
bare model plus the emulated 500 Hz firmware, nothing recorded), median of the same repeats; a
breakdown of the command's CPU (``headless.simulate`` with its per-tick recording and stride
table, frame generation, and the rest: MCAP and truth writing); our array frame generation beside
its reference, cantools encoding the same frames one message at a time; and the socketcand
server's throughput to a python-can client in another process.

``run(repeats=5)`` (what ``bench/run.py`` calls) takes a few minutes on a shared 2-core machine.

Run: python bench/bench_sim_rtf.py [--duration 20] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Result, spread  # noqa: E402

BODIES = ("vertical", "point-mass", "planar")
# per-body gain overrides (passed as --gain): none, the command's defaults. Each result's note says
# how many strides the run hopped and whether it fell (after a fall the physics does different work).
GAINS: dict[str, dict[str, float]] = {}
TARGET_RTF = 20.0


def _cantools_encode_rate(prof, frames, k: int = 20_000) -> float:
    """Frames/s cantools encodes, one message at a time, for the first k frames of a run."""
    codec = prof.codec
    split = codec.split(frames.take(slice(0, k)))
    jobs = []
    for name, (_, data) in split.by_name.items():
        msg = prof.db.get_message_by_name(name)
        dec = codec.decode(name, data)
        for i in range(len(data)):
            jobs.append((msg, {s: float(v[i]) for s, v in dec.items()}))
    t = time.perf_counter()
    for msg, sig in jobs:
        msg.encode(sig, scaling=True, strict=False)
    return len(jobs) / (time.perf_counter() - t)


def _loop_cpu_s(prof, body: str, duration_s: float) -> float:
    """CPU seconds of ``duration_s`` of physics + controller alone (the bare model, default gains)."""
    from jerboa_lab.sim2d.headless import SimLoop

    loop = SimLoop(prof, body, gains=GAINS.get(body))
    n = int(round(duration_s * loop.params.control_hz))
    c = time.process_time()
    for _ in range(n):
        loop.advance()
    return time.process_time() - c


def run(repeats: int = 5, duration_s: float = 20.0) -> list[Result]:
    from jerboa_lab.cli import main
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.sim2d.canbus import FrameGenerator, TickBlock
    from jerboa_lab.sim2d.headless import simulate

    prof = load_profile()
    repeats = max(1, repeats)
    results: list[Result] = []
    with tempfile.TemporaryDirectory() as tmp:
        # the command's fixed cost, once: a fresh interpreter, imports, a 0.1 s run
        cold = ["sim", "--body", "vertical", "--duration", "0.1", "-o", str(Path(tmp) / "c.mcap")]
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "jerboa_lab", *cold], check=True, capture_output=True)
        t_cold = time.perf_counter() - t
        results.append(
            Result(
                name="sim -o run.mcap: fixed start-up cost",
                ours=t_cold,
                unit="s",
                note="fresh interpreter, imports (pymunk, pandas, pyarrow, mcap writer) and a 0.1 s "
                "run; the real-time factors below are measured warm, in-process",
            )
        )
        # warm the in-process imports (a run with strides, so the tables' paths run too)
        main(["sim", "--body", "vertical", "--duration", "1", "-o", str(Path(tmp) / "w.mcap")])
        for body in BODIES:
            out = Path(tmp) / f"{body}.mcap"
            argv = ["sim", "--body", body, "--duration", str(duration_s), "--keep-going",
                    "--start-time", "1765000000", "--force", "-o", str(out)]  # fmt: skip
            for g, v in GAINS.get(body, {}).items():
                argv += ["--gain", f"{g}={v:g}"]
            cpus, walls, loops = [], [], []
            for _ in range(repeats):
                c, t = time.process_time(), time.perf_counter()
                if main(argv) != 0:
                    raise RuntimeError(f"jerboa-lab {' '.join(argv)} failed")
                cpus.append(time.process_time() - c)
                walls.append(time.perf_counter() - t)
                loops.append(_loop_cpu_s(prof, body, duration_s))
            cpu = statistics.median(cpus)
            wall = statistics.median(walls)
            t_loop = statistics.median(loops)
            c = time.process_time()
            sim_run = simulate(
                prof, body, duration_s=duration_s, stop_on_fall=False, gains=GAINS.get(body)
            )
            t_phys = time.process_time() - c
            sim_s = len(sim_run.t) / sim_run.params.control_hz
            c = time.process_time()
            frames = FrameGenerator(prof, body).frames(TickBlock.from_simrun(sim_run))
            t_frames = time.process_time() - c
            ref_rate = _cantools_encode_rate(prof, frames)
            rtf = sim_s / cpu
            results.append(
                Result(
                    name=f"sim -o run.mcap, {body}: real-time factor",
                    ours=rtf,
                    unit="x real time (CPU)",
                    reference=duration_s / t_loop,
                    reference_name="physics + controller alone",
                    target=f">= {TARGET_RTF:g}",
                    passed=rtf >= TARGET_RTF,
                    spread=spread(cpus, scale=sim_s, fmt="{:.1f}"),
                    note=(
                        f"{sim_s:.0f} s simulated ({sim_run.n_strides} strides, "
                        + (
                            "no fall"
                            if sim_run.fell_at is None
                            else f"fell at {sim_run.fell_at:.1f} s"
                        )
                        + (f", gains {GAINS[body]}" if body in GAINS else "")
                        + f"), {len(frames):,} frames; CPU {cpu:.2f} s = "
                        f"physics+controller with per-tick recording and stride table "
                        f"{t_phys:.2f} s (bare loop {t_loop:.2f} s) + frames {t_frames:.3f} s + "
                        f"MCAP and truth writing {max(cpu - t_phys - t_frames, 0):.2f} s; "
                        f"wall {wall:.2f} s ({sim_s / wall:.1f}x) on a shared machine"
                    ),
                    extra={
                        "cpu_s": cpu,
                        "wall_s": wall,
                        "rtf_wall": sim_s / wall,
                        "loop_s": t_loop,
                        "simulate_s": t_phys,
                        "frames_s": t_frames,
                    },
                )
            )
            results.append(
                Result(
                    name=f"sim frame generation, {body}",
                    ours=len(frames) / t_frames,
                    unit="frames/s",
                    reference=ref_rate,
                    reference_name="cantools encode, one message at a time",
                    note="quantisation, counters, timing and payloads of every profile frame",
                )
            )
    results.append(socketcand_throughput())
    return results


_CLIENT = """
import sys, time, can
bus = can.Bus(interface="socketcand", host="127.0.0.1", port=int(sys.argv[1]), channel="can0")
n, t0, t_end = 0, None, None
while True:
    m = bus.recv(2.0)
    if m is None:
        break
    if t0 is None:
        t0 = time.perf_counter()
    n += 1
    t_end = time.perf_counter()
bus.shutdown()
print(n, t_end - t0)
"""


def socketcand_throughput(seconds: float = 3.0) -> Result:
    """Frames/s a python-can socketcand client in another process takes from our server,
    fed as fast as it drains (the robot needs 5,112 frames/s)."""
    import numpy as np

    from jerboa_lab.model.frames import FrameBatch
    from jerboa_lab.sim2d.socketcand import SocketcandServer, format_frames

    rng = np.random.default_rng(0)
    block = FrameBatch.from_arrays(
        1.765e9 + np.arange(51) * 2e-4,
        rng.integers(0x100, 0x160, 51),
        rng.integers(0, 256, (51, 8)),
    )
    with SocketcandServer("127.0.0.1", 0) as srv:
        proc = subprocess.Popen(
            [sys.executable, "-c", _CLIENT, str(srv.port)], stdout=subprocess.PIPE, text=True
        )
        while srv.streaming_clients() == 0:
            time.sleep(0.02)
        sent = 0
        end = time.monotonic() + seconds
        while time.monotonic() < end:  # offer far more than the bus carries; excess is dropped
            srv.publish(block)
            sent += len(block)
            time.sleep(0.002)
        out, _ = proc.communicate(timeout=30)
    n, dt = out.split()
    rate = int(n) / float(dt)
    big = FrameBatch.concat([block] * 200)
    t = time.process_time()
    format_frames(big)
    fmt_rate = len(big) / (time.process_time() - t)
    return Result(
        name="socketcand server -> python-can client (another process)",
        ours=rate,
        unit="frames/s",
        reference=5112.0,
        reference_name="the robot's bus at the profile's rates",
        target=">= 5112",
        passed=rate >= 5112,
        note=f"{int(n):,} of {sent:,} frames offered in {seconds:g} s received"
        + (
            " (all)"
            if int(n) >= sent
            else " (the rest dropped at the server: the client is the limit)"
        )
        + f"; the server formats {fmt_rate:,.0f} frames/s",
    )


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per body")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    for r in run(a.repeats, a.duration):
        ref = f"  (ref {r.reference:,.1f} {r.reference_name})" if r.reference is not None else ""
        verdict = "" if r.passed is None else ("  PASS" if r.passed else "  SHORT")
        print(f"{r.name}: {r.ours:,.1f} {r.unit}{ref}{verdict}")
        if r.note:
            print(f"    {r.note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
