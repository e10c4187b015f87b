"""Benchmarks of the stride analysis (run by hand; figures go to docs/benchmarks.md).

1. One core: segmentation + template coordinates + stride table of one hour of telemetry
   (a 60 s simulated point-mass log, through its CAN frames and frames_to_telemetry, tiled to an
   hour: about 13,000 strides). Target <= 2 s.
2. Process pool: the real ``jerboa-lab strides FOLDER -o out.parquet`` CLI (a fresh process:
   imports, pool, load + analysis per file, Parquet, verdicts) on 20 MCAP files of 10 minutes
   each with --jobs 1 and --jobs 2, interleaved with a pure-numpy control in 1 and 2
   processes. Target speed-up >= 1.7x on 2 cores.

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
    from jerboa_lab.ingest.mcap import RecordingWriter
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


def _cli(folder: Path, jobs: int, out: Path) -> tuple[float, float]:
    """One real ``jerboa-lab strides FOLDER -o OUT --jobs N`` (a fresh interpreter, as a user
    runs it: start-up, imports, pool, tables, Parquet, verdicts): wall and CPU seconds (the
    CLI and its workers)."""
    import resource
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "jerboa_lab", "strides", str(folder), "-o", str(out)]
    cmd += ["--jobs", str(jobs), "--no-progress", "--force"]  # each repeat replaces its table
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}): {done.stderr[-500:]}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return wall, cpu


_STARTUP = """
import time
t0 = time.perf_counter()
from jerboa_lab.analysis import batch
batch._preload()
t1 = time.perf_counter()
with batch.open_pool(2, 2) as ex:
    t2 = time.perf_counter()
    ex.submit(int).result()
    t3 = time.perf_counter()
t4 = time.perf_counter()
print(t1 - t0, t3 - t2, t4 - t3)
"""


def pool_startup() -> dict[str, float]:
    """Fixed costs of a pool in a fresh interpreter: importing the job's modules (once, before
    the fork), forking 2 workers + a first round trip, and shutting them down."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", _STARTUP], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(done.stderr[-500:])
    imports, first, stop = (float(v) for v in done.stdout.split())
    print(
        f"pool fixed costs: imports {imports:.2f} s, fork 2 workers + first task {first * 1e3:.0f} ms,"
        f" shut down {stop * 1e3:.0f} ms"
    )
    return {"imports": imports, "first": first, "stop": stop}


def part2(
    n_files: int, minutes: float, repeat: int = 2, where: str | None = None
) -> dict[str, float]:
    """``jerboa-lab strides`` --jobs 1 and --jobs 2 on the same files, interleaved with the
    control (best of ``repeat`` each: the machine is shared); the two tables must agree."""
    import pandas as pd

    folder = Path(where or tempfile.gettempdir()) / f"jerboa_bench_{n_files}x{minutes:g}min"
    folder.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    _write_files(folder, n_files, minutes)
    print(
        f"{n_files} files of {minutes:g} min in {folder} ({time.perf_counter() - t0:.0f} s to write)"
    )
    best: dict[str, float] = {f"pool_{k}": v for k, v in pool_startup().items()}
    with tempfile.TemporaryDirectory() as tmp:
        outs = {j: Path(tmp) / f"strides_j{j}.parquet" for j in (1, 2)}
        for _ in range(repeat):
            ctl = control()
            best["control"] = max(best.get("control", 0.0), ctl)
            for jobs in (1, 2):
                wall, cpu = _cli(folder, jobs, outs[jobs])
                if wall < best.get(f"wall{jobs}", np.inf):
                    best[f"wall{jobs}"], best[f"cpu{jobs}"] = wall, cpu
                print(f"  strides --jobs {jobs}: {wall:.2f} s wall, {cpu:.2f} s CPU")
        t1, t2 = pd.read_parquet(outs[1]), pd.read_parquet(outs[2])
        pd.testing.assert_frame_equal(t1, t2)  # the same table whatever the pool
        best["strides"] = float(len(t1))
    print(
        f"part 2: {len(t1):,} strides; --jobs 1 {best['wall1']:.2f} s wall ({best['cpu1']:.2f} s "
        f"CPU), --jobs 2 {best['wall2']:.2f} s wall ({best['cpu2']:.2f} s CPU): speed-up "
        f"{best['wall1'] / best['wall2']:.2f}x (target >= 1.7x; control {best['control']:.2f}x)"
    )
    return best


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
    b = part2(n_files, minutes, repeat=max(1, min(repeats, 3)))
    t1, t2 = b["wall1"], b["wall2"]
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
            name=f"jerboa-lab strides --jobs 2 vs --jobs 1, {n_files} files of {minutes:g} min",
            ours=t1 / t2,
            unit="x speed-up",
            reference=b["control"],
            reference_name="pure numpy job in 2 vs 1 processes on this machine, same run",
            target=">= 1.7x",
            passed=t1 / t2 >= 1.7,
            note=(
                f"the real CLI to Parquet with verdicts, {b['strides']:,.0f} strides; --jobs 1 "
                f"{t1:.2f} s wall / {b['cpu1']:.2f} s CPU, --jobs 2 {t2:.2f} s wall / "
                f"{b['cpu2']:.2f} s CPU (best of interleaved runs); pool fixed costs: imports "
                f"{b['pool_imports']:.2f} s, fork + first task {b['pool_first'] * 1e3:.0f} ms"
            ),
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
    if a.part == "control":
        control()
    if a.part in ("2", "all"):
        part2(a.files, a.minutes, a.repeat, a.dir)


if __name__ == "__main__":
    main()
