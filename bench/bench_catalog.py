"""Catalogue benchmark: index N one-minute recordings, re-index them, query them.

The recordings are generated once into a cache folder under the temp directory: a few distinct
one-minute simulated runs (``sim``, one per body), each copied N/k times by re-writing its frames
through the recording writer with different session metadata (seed, k_p, tail mass), so every
file has its own bytes and content hash. Then:

1. a fresh ``build_catalog`` over all N (``--jobs``): wall time, per recording;
2. the same call again: every file skipped (size + mtime), wall time;
3. ``query_catalog(db, "body='planar' and k_p>0.26")`` on the DuckDB file and on its Parquet copy.

    python bench/bench_catalog.py                    # 1,000 recordings
    python bench/bench_catalog.py --n 50 --jobs 2    # a quick look
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Result, machine  # noqa: E402

BODIES = ("planar", "point-mass", "vertical")
T0 = 1_765_000_000.0


def _distinct(cache: Path, seconds: float) -> list[Path]:
    from jerboa_lab.cli import main

    out = []
    for i, body in enumerate(BODIES):
        p = cache / f"base-{body}.mcap"
        if not p.exists():
            argv = ["sim", "--body", body, "--duration", str(seconds), "--seed", str(i + 1),
                    "--start-time", str(T0), "--no-progress", "-o", str(p)]  # fmt: skip
            assert main(argv) == 0
        out.append(p)
    return out


def generate(n: int, seconds: float = 60.0) -> tuple[Path, float]:
    """``n`` recordings of ``seconds`` in a cached folder; and the time it took (0 if cached)."""
    from jerboa_lab.cli.convert import write_mcap
    from jerboa_lab.ingest import read_frames

    cache = Path(tempfile.gettempdir()) / f"jerboa-bench-catalog-{n}-{int(seconds)}"
    runs = cache / "runs"
    done = cache / "done.json"
    if done.exists():
        return runs, 0.0
    shutil.rmtree(runs, ignore_errors=True)
    runs.mkdir(parents=True)
    t = time.perf_counter()
    bases = _distinct(cache, seconds)
    for b, base in enumerate(bases):
        frames, info = read_frames(base)
        frames = frames.sorted_by_time()
        for i in range(b, n, len(bases)):
            info.metadata["jerboa.session.seed"] = str(1000 + i)
            gains = json.loads(info.metadata["jerboa.session.gains"])
            gains["k_p"] = 0.25 + 0.05 * (i % 11) / 10
            info.metadata["jerboa.session.gains"] = json.dumps(gains)
            info.metadata["jerboa.session.tail_mass_kg"] = str((0.10, 0.15)[i % 2])
            sub = runs / f"day{i % 10}"
            sub.mkdir(exist_ok=True)
            write_mcap(sub / f"run{i:04d}.mcap", frames, None, info, base, progress=False)
    done.write_text(json.dumps({"n": n, "seconds": seconds}))
    return runs, time.perf_counter() - t


def run(n: int = 1000, jobs: int | None = None, seconds: float = 60.0) -> list[Result]:
    from jerboa_lab.analysis.catalog import build_catalog, parquet_beside, query_catalog

    runs, gen_s = generate(n, seconds)
    db = Path(tempfile.mkdtemp()) / "lab.duckdb"
    t = time.perf_counter()
    first = build_catalog([runs], db, jobs=jobs, progress=True)
    t_index = time.perf_counter() - t
    t = time.perf_counter()
    again = build_catalog([runs], db, jobs=jobs, progress=False)
    t_again = time.perf_counter() - t
    assert len(first.indexed) == n and again.skipped == n and not again.indexed
    q = "body='planar' and k_p>0.26"
    t = time.perf_counter()
    hits = query_catalog(db, q)
    t_q = time.perf_counter() - t
    t = time.perf_counter()
    hits_pq = query_catalog(parquet_beside(db), q)
    t_qpq = time.perf_counter() - t
    assert len(hits) == len(hits_pq) > 0
    w = jobs or os.cpu_count()
    note = f"{n} recordings of {seconds:.0f} s, {w} worker(s); generation {gen_s:.0f} s (cached: 0)"
    return [
        Result(
            "catalog: index (fresh), per recording",
            t_index / n,
            "s",
            note=note,
            extra={"total_s": t_index, "n": n},
        ),  # fmt: skip
        Result("catalog: re-index, all unchanged (total)", t_again, "s", note=f"{n} skipped"),
        Result(f"catalog: query {q!r} (DuckDB)", t_q, "s", note=f"{len(hits)} of {n} rows"),
        Result("catalog: same query on the Parquet copy", t_qpq, "s"),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--seconds", type=float, default=60.0)
    a = ap.parse_args()
    print(machine())
    for r in run(a.n, a.jobs, a.seconds):
        print(f"{r.name}: {r.ours:.4g} {r.unit}  {r.note}")


if __name__ == "__main__":
    main()
