"""Real-time factor of the simulator's physics + emulated firmware alone, per body.

Runs ``SimLoop.tick`` (sensors, 500 Hz firmware, 2 kHz pymunk physics) on one core without any
frame encoding or recording, and ``simulate`` (the same plus per-tick recording and the stride
table). Target: >= 100x real time for the loop alone. Real-time factors are simulated seconds per
second of this process's CPU time (one core; on a shared machine wall time would mostly measure
the neighbours), with wall-clock figures beside them. Run by hand:

    /tmp/venv/bin/python bench/bench_sim_physics.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import time

from jerboa_lab.model.profile import load_profile
from jerboa_lab.sim2d.headless import SimLoop, simulate

BODIES = ("vertical", "point-mass", "planar")
GAINS = {"planar": {"k_t": 5.0, "k_g": 15.0}}  # as in tests/sim2d/test_behaviour.py


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per body")
    args = ap.parse_args()
    profile = load_profile()
    print(
        f"{'body':12s} {'loop RTF (cpu/wall)':>22s} {'simulate RTF (cpu/wall)':>26s} {'strides':>8s}"
    )
    for body in BODIES:
        loop = SimLoop(profile, body, gains=GAINS.get(body))
        n = int(args.seconds * loop.params.control_hz)
        c0, w0 = time.process_time(), time.perf_counter()
        for _ in range(n):
            loop.tick()
        loop_cpu = args.seconds / (time.process_time() - c0)
        loop_wall = args.seconds / (time.perf_counter() - w0)
        c0, w0 = time.process_time(), time.perf_counter()
        run = simulate(profile, body, duration_s=args.seconds, gains=GAINS.get(body))
        sim_cpu = args.seconds / (time.process_time() - c0)
        sim_wall = args.seconds / (time.perf_counter() - w0)
        print(
            f"{body:12s} {loop_cpu:10.1f}x /{loop_wall:7.1f}x {sim_cpu:13.1f}x /{sim_wall:7.1f}x"
            f" {run.n_strides:8d}"
        )


if __name__ == "__main__":
    main()
