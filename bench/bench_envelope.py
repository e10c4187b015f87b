"""A 100-point stability envelope, 20 s a point, on 2 worker processes: wall time.

The grid is the point-mass body over the profile's bounds (xdot_star 10 values x k_p 10 values,
inside the envelope, so every point hops the full 20 s: 2,000 simulated seconds), run as
``jerboa-lab envelope`` runs it (``jerboa_lab.sim2d.envelope.run_grid``, ``jobs=2``, no progress
bar). Beside it, measured in the same run: the reference, the sum of the points' own CPU seconds
over 2 (a perfect split of the same work on 2 cores, without process start-up, imports and
scheduling); and the physics + controller's real-time factor over the grid (simulated seconds /
CPU seconds). The machine is shared, so the note gives the load average too. One run (the task
runs it once): ``repeats`` is accepted and ignored beyond 1.

Run: python bench/bench_envelope.py [--jobs 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Result  # noqa: E402

TARGET_S = 15.0
DURATION_S = 20.0


def run(repeats: int = 1, jobs: int = 2) -> list[Result]:
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.sim2d.envelope import grid, parse_axis, run_grid

    prof = load_profile()
    axes = [parse_axis("xdot_star=-0.27:0.27:0.06", prof), parse_axis("k_p=0.25:0.295:0.005", prof)]
    points = grid("point-mass", axes, duration_s=DURATION_S, profile=prof)
    assert len(points) == 100, len(points)
    load0 = os.getloadavg()[0]
    t = time.perf_counter()
    table = run_grid(points, jobs=jobs)
    wall = time.perf_counter() - t
    cpu = float(table["cpu_s"].sum())
    simulated = float(sum(r.fell_at_s if r.fell else r.duration_s for r in table.itertuples()))
    fell = int(table["fell"].sum())
    note = (
        f"{len(table)} points, {simulated:.0f} simulated s ({fell} fell), {jobs} workers; "
        f"physics + controller {simulated / cpu:.0f}x real time per core over the grid; "
        f"load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    )
    return [
        Result(
            name=f"stability envelope, 100 points x {DURATION_S:g} s, point-mass, --jobs {jobs}",
            ours=wall,
            unit="s wall",
            reference=cpu / jobs,
            reference_name=f"the points' CPU seconds / {jobs} (a perfect split)",
            target=f"<= {TARGET_S:g} s",
            passed=wall <= TARGET_S,
            note=note,
        )
    ]


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    for r in run(1, a.jobs):
        verdict = "PASS" if r.passed else "SHORT"
        print(
            f"{r.name}: {r.ours:.1f} {r.unit} (ref {r.reference:.1f} {r.reference_name}) {verdict}"
        )
        print(f"    {r.note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
