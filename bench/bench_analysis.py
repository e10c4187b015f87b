"""Benchmarks of the stride analysis (run by hand; figures go to docs/benchmarks.md).

1. One core: segmentation + template coordinates + stride table of one hour of telemetry
   (a 60 s simulated point-mass log, through its CAN frames and frames_to_telemetry, tiled to an
   hour: about 13,000 strides). Target <= 2 s.
2. Process pool: ``jerboa-lab strides`` on 20 MCAP files of 10 minutes each with --jobs 1 and
   --jobs 2 (load + analysis per file). Target speed-up >= 1.7x on 2 cores.

usage: python bench/bench_analysis.py [--part 1|2|all] [--files 20] [--minutes 10] [--repeat 3]
       [--dir /dev/shm]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def _base(seconds: float = 60.0, seed: int = 3):
    from jerboa_lab.model.convert import frames_to_telemetry
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.sim2d.canbus import BusOptions, FrameGenerator, SensorNoise, TickBlock
    from jerboa_lab.sim2d.headless import simulate

    prof = load_profile()
    run = simulate(prof, "point-mass", duration_s=seconds, seed=seed)
    opts = BusOptions(noise=SensorNoise(), drop_fraction=0.01, seed=seed)
    frames = FrameGenerator(prof, "point-mass", options=opts).frames(
        TickBlock.from_simrun(run), gains=run.gains
    )
    return prof, run, frames, frames_to_telemetry(frames, prof)


def tile_telemetry(tel, copies: int):
    """``copies`` back-to-back repeats of a table on one uniform time base (x kept continuous)."""
    from jerboa_lab.model.telemetry import Telemetry

    n = len(tel)
    dt = 1.0 / tel.meta.rate_hz
    cols = {}
    span_x = float(np.nanmax(tel["x_m"]) - np.nanmin(tel["x_m"]))
    for k, v in tel.columns.items():
        if k == "t_s":
            cols[k] = np.arange(n * copies) * dt
        elif k == "x_m":
            cols[k] = np.concatenate([v + i * span_x for i in range(copies)])
        else:
            cols[k] = np.tile(v, copies)
    return Telemetry(cols, tel.meta)


def part1(repeat: int) -> tuple[float, float, int]:
    from jerboa_lab.analysis.strides import analyze

    _, _, _, tel = _base()
    hour = tile_telemetry(tel, int(np.ceil(3600.0 / tel.duration_s)))
    print(
        f"telemetry: {len(hour):,} rows, {hour.duration_s / 3600:.2f} h, {hour.nbytes / 1e6:.0f} MB"
    )
    best, best_cpu = np.inf, np.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        a = analyze(hour)
        a.table  # noqa: B018 - build the DataFrame too
        _ = a.series  # template coordinates as time series
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    print(
        f"part 1: one hour, {len(a.table):,} strides: {best:.2f} s wall, {best_cpu:.2f} s CPU "
        f"(best of {repeat}; target <= 2 s)"
    )
    return best, best_cpu, len(a.table)


def _write_files(folder: Path, n_files: int, minutes: float) -> list[Path]:
    from jerboa_lab.ingest.mcapfmt import RecordingWriter
    from jerboa_lab.model.frames import FrameBatch

    prof, _, frames, _ = _base()
    span = float(frames.t[-1] - frames.t[0]) + 0.002
    copies = int(np.ceil(minutes * 60.0 / span))
    paths = []
    for f in range(n_files):
        p = folder / f"bench_{f:02d}.mcap"
        paths.append(p)
        if p.exists():
            continue
        with RecordingWriter(p, prof, metadata={"body": "point-mass"}, decoded=False) as w:
            for i in range(copies):
                b = frames
                w.write_frames(FrameBatch(b.t + i * span, b.arb_id, b.dlc, b.data, b.flags))
    return paths


def part2(
    n_files: int, minutes: float, repeat: int = 2, where: str | None = None
) -> tuple[float, float]:
    from jerboa_lab.analysis.batch import StrideJob, run_pool

    folder = Path(where or tempfile.gettempdir()) / f"jerboa_bench_{n_files}x{minutes:g}min"
    folder.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    paths = _write_files(folder, n_files, minutes)
    print(
        f"{n_files} files of {minutes:g} min in {folder} ({time.perf_counter() - t0:.0f} s to write)"
    )
    times: dict[int, float] = {1: np.inf, 2: np.inf}
    for _ in range(repeat):  # interleaved, best of: the machine is shared
        for jobs in (1, 2):
            t0 = time.perf_counter()
            res = run_pool(paths, StrideJob(), jobs=jobs, progress=False)
            times[jobs] = min(times[jobs], time.perf_counter() - t0)
            n = sum(len(r.table) for r in res if r.table is not None)
            errs = [r.error for r in res if r.error]
            print(
                f"  --jobs {jobs}: {time.perf_counter() - t0:.1f} s, {n:,} strides"
                + (f", errors: {errs[:2]}" if errs else "")
            )
    print(f"part 2: speed-up --jobs 2 vs 1: {times[1] / times[2]:.2f}x (target >= 1.7x)")
    return times[1], times[2]


def _sort_work(_: int) -> float:
    a = np.random.default_rng(0).random(1_000_000)
    for _ in range(20):
        a = np.sort(a)
    return float(a[0])


def control() -> float:
    """The machine's own parallelism: a pure CPU-bound numpy job in 1 and 2 processes. On a
    shared machine this bounds what --jobs 2 can show."""
    from concurrent.futures import ProcessPoolExecutor

    times = {}
    for n in (1, 2):
        t0 = time.perf_counter()
        with ProcessPoolExecutor(n) as ex:
            list(ex.map(_sort_work, range(4)))
        times[n] = time.perf_counter() - t0
    print(f"control: CPU-bound numpy in 2 vs 1 processes: {times[1] / times[2]:.2f}x")
    return times[1] / times[2]


def run(repeats: int = 5, n_files: int = 20, minutes: float = 10.0) -> list:
    """Entry point of bench/run.py: one-core analysis of an hour, and --jobs 2 vs --jobs 1."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from common import Result

    wall, cpu, n = part1(max(1, repeats))
    t1, t2 = part2(n_files, minutes, repeat=max(1, min(repeats, 2)))
    ctl = control()
    return [
        Result(
            name=f"analysis of one hour of telemetry ({n:,} strides), one core",
            ours=cpu,
            unit="CPU s",
            target="<= 2 s",
            passed=cpu <= 2.0,
            note=f"best of {repeats}; wall {wall:.2f} s",
        ),
        Result(
            name=f"strides --jobs 2 vs --jobs 1, {n_files} files of {minutes:g} min",
            ours=t1 / t2,
            unit="x speed-up",
            reference=ctl,
            reference_name="pure numpy job in 2 vs 1 processes on this machine now",
            target=">= 1.7x",
            passed=t1 / t2 >= 1.7,
            note=f"--jobs 1 {t1:.1f} s, --jobs 2 {t2:.1f} s (best of interleaved runs)",
        ),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--part", choices=("1", "2", "control", "all"), default="all")
    ap.add_argument("--files", type=int, default=20)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--dir",
        default=None,
        help="where the part-2 files go (default the temp dir; /dev/shm "
        "takes a slow shared disk out of the measurement)",
    )
    a = ap.parse_args()
    if a.part in ("1", "all"):
        part1(a.repeat)
    if a.part in ("control", "all"):
        control()
    if a.part in ("2", "all"):
        part2(a.files, a.minutes, a.repeat, a.dir)


if __name__ == "__main__":
    main()
