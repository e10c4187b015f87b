"""The ``--foxglove`` options shared by ``demo`` and ``dashboard`` (not a subcommand).

The live Foxglove channels (jerboa_lab.exports.foxglove_live) are composed into a session here,
so the ingest package (source, recorder) never imports analysis or exports.
"""

from __future__ import annotations

import argparse
from typing import Any

from jerboa_lab.errors import ConfigError


def add_foxglove_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("Foxglove (docs/foxglove.md)")
    g.add_argument(
        "--foxglove",
        action="store_true",
        help="also serve the session live over the Foxglove WebSocket protocol (read-only) and "
        "write the Foxglove-native channels into the recording",
    )
    g.add_argument(
        "--foxglove-host",
        default="127.0.0.1",
        help="address the Foxglove server listens on (default 127.0.0.1: this machine only)",
    )
    g.add_argument(
        "--foxglove-port",
        type=int,
        default=8765,
        help="Foxglove WebSocket port (default 8765; 0: any free)",
    )
    g.add_argument(
        "--foxglove-rate",
        type=float,
        metavar="HZ",
        help="rate of the telemetry and template channels (default: every telemetry row, 500 Hz)",
    )


def start_foxglove(
    args: argparse.Namespace, profile: Any, source: Any
) -> tuple[Any, Any, list[str]]:
    """(live feed, server, announce lines) when ``--foxglove`` was given, else (None, None, [])."""
    if not getattr(args, "foxglove", False):
        return None, None, []
    if args.foxglove_rate is not None and not args.foxglove_rate > 0:
        raise ConfigError("--foxglove-rate must be positive")
    from jerboa_lab.exports.foxglove_live import start_live

    try:
        live, server = start_live(
            profile,
            source,
            host=args.foxglove_host,
            port=args.foxglove_port,
            rate_hz=args.foxglove_rate,
        )
    except (OSError, RuntimeError) as e:
        raise ConfigError(
            f"cannot start the Foxglove server on {args.foxglove_host}:{args.foxglove_port}: {e}"
        ) from None
    lines = [f"  Foxglove (read-only):  {server.url}  (open connection -> Foxglove WebSocket)"]
    return live, server, lines


def stop_foxglove(live: Any, server: Any) -> None:
    if live is not None:
        live.stop()
    if server is not None:
        server.stop()
