"""The ``jerboa-lab`` command line.

Each subcommand is its own module in this package exposing ``HELP`` (one line), ``DESCRIPTION``
(the --help text; may be multi-line with examples), ``add_arguments(parser)`` and
``run(args) -> int``. Modules are imported only when their subcommand runs, so ``--help`` stays
instant. Library code raises :class:`~jerboa_lab.errors.JerboaError`; this is the one place that
turns errors into a one-line message and a non-zero exit (a traceback only with ``--debug``).

Exit codes (docs/cli.md): 0 done; 1 error (nothing usable written, including a bad command
line); 2 partial (some inputs failed or gave nothing; each is named, the output is built from
the rest); 3 internal error (a bug: rerun with --debug and report it); 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# name -> (module, one-line help). Kept here, not in the modules, so --help imports nothing.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "simulated robot on a virtual CAN bus + live dashboard (no hardware)"),
    "dashboard": ("dashboard", "live dashboard against a real bus, or --replay a recording"),
    "sim": ("sim", "run the simulated Jerboa: on a CAN bus in real time, or to a file"),
    "envelope": (
        "envelope",
        "stability envelope: hop the simulated robot from rest over a grid of gains -> figure, table",
    ),
    "fidelity": (
        "fidelity",
        "templates vs full model vs the simulated robot: one proposition table (markdown/csv)",
    ),
    "experiment": (
        "experiment",
        "the paper's experiments, one command each, on the sim or on --logs -> figure, table",
    ),
    "record": ("record", "record every frame of a live CAN bus to MCAP, losslessly"),
    "info": ("info", "summarise a log: duration, channels, per-ID counts, rates, drops"),
    "convert": (
        "convert",
        "convert logs: CAN logs -> MCAP, MCAP -> candump/asc/blf, telemetry -> csv/parquet/mat",
    ),
    "recover": (
        "recover",
        "rewrite a damaged or killed MCAP as a complete file, keeping everything intact",
    ),
    "strides": ("strides", "batch stride analysis of many logs -> stride table (csv/parquet)"),
    "catalog": (
        "catalog",
        "experiment catalogue: index every recording and log -> DuckDB + Parquet; query it",
    ),
    "report": ("report", "composition figure, return maps and stride summary -> html/pdf/png"),
    "export": ("export", "export a log to a Rerun recording (.rrd)"),
    "calibrate": ("calibrate", "zero offsets from a stationary pose -> calibration file"),
    "inertia": ("inertia", "estimate i_b/i_t from a hanging-at-CoM tail-swing log"),
    "profile": ("profile_cmd", "show or check a robot profile (DBC + calibration)"),
    "bench": ("bench", "run every benchmark and rewrite docs/benchmarks.md"),
}

EPILOG = """\
examples:
  jerboa-lab demo                                  # simulated robot + dashboard at http://127.0.0.1:8080
  jerboa-lab sim --body planar --duration 60 -o run.mcap
  jerboa-lab info run.mcap
  jerboa-lab strides logs/ -o strides.csv
  jerboa-lab record --can socketcan:can0 -o session.mcap

CAN interfaces are written INTERFACE:CHANNEL, e.g. socketcan:can0, pcan:PCAN_USBBUS1,
virtual:jerboa, socketcand:127.0.0.1:29536 (see docs/can-interfaces.md).
Run 'jerboa-lab COMMAND --help' for a command's options. A command that seems stuck prints
every thread's stack and goes on when sent SIGUSR1 (kill -USR1 PID).
"""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    from jerboa_lab import __version__

    parser = argparse.ArgumentParser(
        prog="jerboa-lab",
        description="Telemetry, logging and experiment analysis for the Penn Jerboa hopping robot.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"jerboa-lab {__version__}")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (mod_name, help_) in COMMANDS.items():
        if only is None or name != only:
            sub.add_parser(name, help=help_, add_help=False)
            continue
        mod = importlib.import_module(f"jerboa_lab.cli.{mod_name}")
        p = sub.add_parser(
            name,
            help=help_,
            description=getattr(mod, "DESCRIPTION", help_),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        p.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _find_command(argv: Sequence[str]) -> str | None:
    for a in argv:
        if a in COMMANDS:
            return a
        if not a.startswith("-"):
            return None
    return None


def _terminate_like_ctrl_c() -> None:
    """SIGTERM takes the same path as Ctrl-C, so recordings are closed and robots stopped."""
    import signal
    import threading

    def _raise(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise)
        _stacks_on_sigusr1()


def _stacks_on_sigusr1() -> None:
    """``kill -USR1 PID`` prints every thread's stack to stderr and the command goes on: what a
    dashboard that seems stuck is doing, without stopping the session."""
    import contextlib
    import faulthandler
    import signal

    if not hasattr(signal, "SIGUSR1"):
        return
    # stderr that is not a file (main() called in-process under a capture) has no stacks
    with contextlib.suppress(OSError, ValueError, AttributeError):
        faulthandler.register(signal.SIGUSR1, all_threads=True, chain=False)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    cmd = _find_command(argv)
    debug = "--debug" in argv
    _terminate_like_ctrl_c()
    try:
        parser = build_parser(cmd)
        try:
            args = parser.parse_args(argv)
        except SystemExit as e:  # argparse: --help/--version exit 0; a bad command line is 1
            if e.code in (0, None):
                raise
            return 1
        if cmd is None or not hasattr(args, "_run"):
            parser.print_help()
            return 0 if not argv else 1
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("jerboa-lab: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # the one place errors become exit codes
        from jerboa_lab.errors import JerboaError

        if debug:
            raise
        if isinstance(e, JerboaError):
            print(f"jerboa-lab: error: {e}", file=sys.stderr)
            return 1
        if isinstance(e, OSError) and e.filename:
            print(f"jerboa-lab: error: {e.filename}: {e.strerror}", file=sys.stderr)
            return 1
        print(
            f"jerboa-lab: internal error: {type(e).__name__}: {e} (rerun with --debug for details)",
            file=sys.stderr,
        )
        return 3
