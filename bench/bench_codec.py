"""Frame decoding: our vectorised numpy codec vs cantools one frame at a time, same frames.

Run: python bench/bench_codec.py [--frames N]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Result, spread, timed  # noqa: E402

from jerboa_lab.model.profile import MOTORS, load_profile, motor_message  # noqa: E402


def run(repeats: int = 5, n_frames: int = 1_000_000) -> list[Result]:
    prof = load_profile()
    codec = prof.codec
    rng = np.random.default_rng(0)
    names = ["Boom", *(motor_message("MotorStatus", m) for m in MOTORS)]
    per = n_frames // len(names)
    data = {n: rng.integers(0, 256, (per, 8), dtype=np.uint8) for n in names}

    def ours() -> None:
        for n in names:
            codec.decode(n, data[n])

    t_ours, times = timed(ours, repeats)
    # cantools on a slice, scaled
    k = 20_000 // len(names)
    msgs = {n: prof.db.get_message_by_name(n) for n in names}
    blobs = {n: [bytes(r) for r in data[n][:k]] for n in names}

    def ref() -> None:
        for n in names:
            dec = msgs[n].decode
            for b in blobs[n]:
                dec(b)

    t_ref, _ = timed(ref, max(1, repeats // 2))
    ours_fps = per * len(names) / t_ours
    ref_fps = k * len(names) / t_ref
    return [
        Result(
            name="decode: vectorised codec (frames/s)",
            ours=ours_fps,
            unit="frames/s",
            reference=ref_fps,
            reference_name="cantools Message.decode per frame",
            target=">= 10x cantools",
            passed=ours_fps >= 10 * ref_fps,
            spread=spread(times, per * len(names)),
        )
    ]


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    for r in run(a.repeats, a.frames):
        print(
            f"{r.name}: {r.ours:,.0f} {r.unit}; {r.reference_name}: {r.reference:,.0f} ({r.ratio:.0f}x)"
        )
