"""The live converter's cost per call, as the dashboard pays it on every page update.

A simulated 20 s point-mass recording (the demo's body and rates: ~5,100 frames/s) is fed to
:class:`jerboa_lab.model.convert.LiveTelemetry` in batches of ``--batch-ms`` (33 ms: a page
update at 30 Hz, 40 ms at the dashboard's 25 Hz), each followed by ``provisional_window(5.2)``
(what ``Dashboard.update`` asks for). Figures: CPU milliseconds per call and the share of a core
this costs at 25 calls per second.

The reference, measured in the same run on the same batches, is the converter as it was before
issue 15's work: every grid histogrammed in ``count_at_or_before`` (``SEARCH_BELOW = 2``) and the
per-message drop/duplicate/gap accounting done on every call (``accounting=True``), both of
which the live path threw away or did not need. (The ID lookup table is not undone.)

    python bench/bench_live_convert.py
    python bench/bench_live_convert.py --batch-ms 40 --seconds 30
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Result, machine, sim_recording  # noqa: E402

WINDOW_S = 5.2  # Dashboard.update: max(window_s, TRACE_S) + 0.2


def _per_call_ms(frames, profile, batch_s: float) -> list[float]:
    import numpy as np

    from jerboa_lab.model.convert import LiveTelemetry

    live = LiveTelemetry(profile)
    edges = np.searchsorted(frames.t, np.arange(frames.t[0], frames.t[-1], batch_s))
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        live.feed(frames.take(slice(int(a), int(b))))
        t = time.process_time()
        live.provisional_window(WINDOW_S)
        out.append(1000.0 * (time.process_time() - t))
    return out[int(1.0 / batch_s) :]  # the first second fills the window


def run(seconds: float = 20.0, batch_ms: float = 33.0, repeats: int = 3) -> list[Result]:
    from jerboa_lab.ingest import read_frames
    from jerboa_lab.model import convert
    from jerboa_lab.model.profile import load_profile

    profile = load_profile()
    frames, _ = read_frames(sim_recording("point-mass", seconds, "live-convert"))
    frames = frames.sorted_by_time()
    batch_s = batch_ms / 1000.0

    original = convert.frames_to_telemetry, convert.SEARCH_BELOW

    def as_before(*args, **kwargs):
        kwargs["accounting"] = True
        return original[0](*args, **kwargs)

    ours, before = [], []
    for _ in range(repeats):  # interleaved, so the machine's drift hits both alike
        ours.append(statistics.median(_per_call_ms(frames, profile, batch_s)))
        convert.frames_to_telemetry, convert.SEARCH_BELOW = as_before, 2
        try:
            before.append(statistics.median(_per_call_ms(frames, profile, batch_s)))
        finally:
            convert.frames_to_telemetry, convert.SEARCH_BELOW = original
    o, r = statistics.median(ours), statistics.median(before)
    return [
        Result(
            name=f"live conversion per page update ({batch_ms:g} ms of frames)",
            ours=round(o, 2),
            unit="CPU ms a call",
            reference=round(r, 2),
            reference_name="before issue 15 (histogram on every grid, accounting every call)",
            spread=f"ours {min(ours):.2f}-{max(ours):.2f}, before {min(before):.2f}-"
            f"{max(before):.2f} over {repeats} interleaved runs",
            note=f"median over the calls of {seconds:g} s of frames; at 25 updates/s: "
            f"{25 * o / 1000:.3f} of a core (before {25 * r / 1000:.3f}); {machine()}",
        )
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="recording length (s)")
    ap.add_argument("--batch-ms", type=float, default=33.0, help="frames per call (ms)")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved runs of each")
    a = ap.parse_args()
    for r in run(a.seconds, a.batch_ms, a.repeats):
        print(f"{r.name}: {r.ours} {r.unit} (reference {r.reference}: {r.reference_name})")
        print(f"  {r.spread}; {r.note}")


if __name__ == "__main__":
    main()
