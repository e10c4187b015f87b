"""``jerboa-lab bench``: run every benchmark and rewrite docs/benchmarks.md (source checkouts)."""

from __future__ import annotations

import argparse

HELP = "run every benchmark and rewrite docs/benchmarks.md"
DESCRIPTION = """\
Run every benchmark of bench/ in one go on this machine: our figure beside the reference measured
in the same run (mcap's raw iteration, cantools per-frame decoding, python-can's virtual bus,
bare pymunk stepping, the physical CAN bus limit), the ratio, the target and pass/short, median of
--repeats runs. Rewrites docs/benchmarks.md and its PNG curves. Needs a source checkout (the
benchmarks are not installed with the package). Takes tens of minutes at the defaults.

  jerboa-lab bench                    # everything
  jerboa-lab bench --only codec       # just bench/bench_codec.py
  jerboa-lab bench --repeats 3 --no-write
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--only", default="", help="run only benchmarks whose file name contains this")
    p.add_argument("--repeats", type=int, default=5, help="runs per figure (median reported)")
    p.add_argument("--no-write", action="store_true", help="print only; leave docs/benchmarks.md")


def run(args: argparse.Namespace) -> int:
    import subprocess
    import sys
    from pathlib import Path

    import jerboa_lab
    from jerboa_lab.errors import ConfigError

    script = Path(jerboa_lab.__file__).resolve().parents[1] / "bench" / "run.py"
    if not script.exists():
        raise ConfigError(
            "the benchmarks live in the source checkout's bench/ folder, which this install "
            "does not have (clone the repository and pip install -e .)"
        )
    cmd = [sys.executable, str(script), "--repeats", str(args.repeats)]
    if args.only:
        cmd += ["--only", args.only]
    if args.no_write:
        cmd.append("--no-write")
    return subprocess.call(cmd)
