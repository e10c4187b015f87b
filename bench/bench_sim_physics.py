"""Real-time factor of the simulator's physics + emulated firmware alone, per body.

Runs ``SimLoop.advance`` (sensors, quantisation, 500 Hz firmware, 2 kHz pymunk physics) on one
core without any frame encoding or recording; beside it ``SimLoop.tick`` (the same, returning
``TrueState``/``Sensors``/command objects, the live CAN loop's form) and ``simulate`` (per-tick
recording and the stride table). Target: >= 100x real time for the loop alone. The reference, measured in the
same run, is pymunk stepping the bare model: the same space (bodies, joints, locks, contact) at
the same 2 kHz, with no controller, no shank force and no Python between the steps, i.e. the
floor that pymunk itself sets. Real-time factors are simulated seconds per second of this
process's CPU time (one core; on a shared machine wall time would mostly measure the
neighbours). Run by hand:

    /tmp/venv/bin/python bench/bench_sim_physics.py [--seconds 20]

or through ``bench/run.py`` (``run(repeats)``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Result  # noqa: E402

from jerboa_lab.model.profile import load_profile  # noqa: E402
from jerboa_lab.sim2d.headless import SimLoop, simulate  # noqa: E402

BODIES = ("vertical", "point-mass", "planar")
TARGET_RTF = 100.0


def loop_rtf(body: str, seconds: float, profile=None, *, objects: bool = False) -> float:
    """Simulated seconds per CPU second of ``SimLoop.advance`` (``tick`` with ``objects``), after
    a 0.2 s warm-up."""
    loop = SimLoop(profile, body)
    step = loop.tick if objects else loop.advance
    for _ in range(100):
        step()
    n = int(seconds * loop.params.control_hz)
    c0 = time.process_time()
    for _ in range(n):
        step()
    return seconds / (time.process_time() - c0)


def bare_pymunk_rtf(body: str, seconds: float, profile=None) -> float:
    """The reference: the same pymunk space stepped at the same rate with nothing else."""
    loop = SimLoop(profile, body)
    for _ in range(100):
        loop.tick()  # a hopping state: the toe on or near the ground, as in the loop
    space = loop.sim.space
    h = 1.0 / loop.params.physics_hz
    n = int(seconds * loop.params.physics_hz)
    c0 = time.process_time()
    for _ in range(n):
        space.step(h)
    return seconds / (time.process_time() - c0)


def run(repeats: int = 5, seconds: float = 10.0) -> list[Result]:
    """bench/run.py entry: loop RTF per body beside the bare pymunk stepping, median of repeats.

    Each repeat times ours and then the reference, so a slow spell of the machine (a shared VM)
    hits both; 10 simulated seconds (~0.1 s of CPU) per run keep one-off stalls from dominating.
    """
    profile = load_profile()
    out = []
    for body in BODIES:
        ours, ref = [], []
        for _ in range(repeats):
            ours.append(loop_rtf(body, seconds, profile))
            ref.append(bare_pymunk_rtf(body, seconds, profile))
        med = statistics.median(ours)
        out.append(
            Result(
                name=f"sim physics + firmware RTF ({body})",
                ours=med,
                unit="x real time (CPU)",
                reference=statistics.median(ref),
                reference_name="pymunk stepping of the bare model",
                target=f">= {TARGET_RTF:.0f}",
                passed=med >= TARGET_RTF,
                spread=f"min {min(ours):.0f} / max {max(ours):.0f} over {repeats} runs",
                note="SimLoop.advance: sensors, quantisation, firmware, 4 physics steps with the "
                "shank force; the reference steps the same space with nothing in between",
            )
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per body")
    args = ap.parse_args()
    profile = load_profile()
    print(
        f"{'body':12s} {'advance RTF (cpu/wall)':>23s} {'tick RTF (cpu)':>15s}"
        f" {'simulate RTF (cpu/wall)':>24s} {'bare pymunk RTF':>16s} {'strides':>8s}"
    )
    for body in BODIES:
        loop = SimLoop(profile, body)
        n = int(args.seconds * loop.params.control_hz)
        c0, w0 = time.process_time(), time.perf_counter()
        for _ in range(n):
            loop.advance()
        loop_cpu = args.seconds / (time.process_time() - c0)
        loop_wall = args.seconds / (time.perf_counter() - w0)
        tick_cpu = loop_rtf(body, args.seconds, profile, objects=True)
        c0, w0 = time.process_time(), time.perf_counter()
        run_ = simulate(profile, body, duration_s=args.seconds)
        sim_cpu = args.seconds / (time.process_time() - c0)
        sim_wall = args.seconds / (time.perf_counter() - w0)
        bare = bare_pymunk_rtf(body, args.seconds, profile)
        print(
            f"{body:12s} {loop_cpu:11.1f}x /{loop_wall:7.1f}x {tick_cpu:14.1f}x"
            f" {sim_cpu:12.1f}x /{sim_wall:7.1f}x {bare:15.0f}x {run_.n_strides:8d}"
        )


if __name__ == "__main__":
    main()
