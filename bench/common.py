"""Shared helpers for the benchmarks: results, timing (median of repeats) and the machine."""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class Result:
    """One benchmark figure beside its reference measured in the same run."""

    name: str
    ours: float
    unit: str
    reference: float | None = None
    reference_name: str = ""
    target: str = ""  # e.g. ">= 4.5e6" or "<= 4 s"
    passed: bool | None = None
    spread: str = ""  # e.g. "min 3.1 / max 3.4 over 5 runs"
    note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ratio(self) -> float | None:
        if self.reference in (None, 0):
            return None
        return self.ours / self.reference  # type: ignore[operator]

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ratio"] = self.ratio
        return d


def timed(fn: Callable[[], Any], repeats: int = 5) -> tuple[float, list[float]]:
    """Median wall time of ``repeats`` calls, and all the times."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), times


def spread(times: list[float], scale: float = 1.0, fmt: str = "{:.3g}") -> str:
    vals = [scale / t if scale != 1.0 else t for t in times]
    return f"min {fmt.format(min(vals))} / max {fmt.format(max(vals))} over {len(vals)} runs"


def percentile(v: list[float], q: float) -> float:
    """The ``q`` th percentile (0-100) of ``v``: the nearest sample, no interpolation."""
    s = sorted(v)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))]


@contextmanager
def busy_loops(n: int) -> Iterator[None]:
    """``n`` processes spinning on a core each while the block runs (a loaded machine)."""
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for sp in spinners:
            sp.kill()
            sp.wait()


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem = ""
    try:
        with open("/proc/meminfo") as f:
            mem = f"{int(f.readline().split()[1]) / 2**20:.0f} GiB"
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {mem} RAM, Python {platform.python_version()}, {platform.system()}"


SIM_T0 = 1_765_000_000.0  # the fixed start time of the benchmarks' simulated recordings


def sim_recording(body: str, seconds: float, tag: str) -> Path:
    """A simulated recording (seed 1, start ``SIM_T0``) in the temp directory, made once per
    ``tag``, ``body`` and length and reused by later runs."""
    from jerboa_lab.cli import main

    p = Path(tempfile.gettempdir()) / f"jerboa-bench-{tag}-{body}-{int(seconds)}.mcap"
    if not p.exists():
        argv = ["sim", "--body", body, "--duration", str(seconds), "--seed", "1",
                "--start-time", str(SIM_T0), "--no-progress", "-o", str(p)]  # fmt: skip
        if main(argv) != 0:
            raise RuntimeError(f"could not simulate {p}")
    return p


def start_demo(
    args: list[str], tmp: Path, timeout_s: float = 60.0, entry: list[str] | None = None
) -> subprocess.Popen:
    """``python -m jerboa_lab demo ARGS`` logging to ``tmp/demo.log``, once its dashboard is up
    (RuntimeError with the log if it exits or does not start within ``timeout_s``); ``entry``
    replaces ``-m jerboa_lab`` (an instrumented entry point)."""
    log_path = tmp / "demo.log"
    with open(log_path, "w") as log:
        cmd = [sys.executable, *(entry or ["-m", "jerboa_lab"]), "demo", *args]
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    end = time.monotonic() + timeout_s
    while "Jerboa Lab dashboard:" not in log_path.read_text():
        if time.monotonic() > end or proc.poll() is not None:
            proc.kill()
            raise RuntimeError(log_path.read_text())
        time.sleep(0.2)
    return proc
