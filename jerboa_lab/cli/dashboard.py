"""``jerboa-lab dashboard``: the web dashboard against a real bus, a replay, or a comparison."""

from __future__ import annotations

import argparse
import sys

from jerboa_lab.cli._common import add_force, add_log_inputs, refuse_existing
from jerboa_lab.cli.demo import add_server_arguments, layout_options

HELP = "live dashboard against a real bus, or --replay a recording"
DESCRIPTION = """\
The web dashboard (the same page as 'jerboa-lab demo') on one of:

  --can SPEC          a live CAN bus (INTERFACE:CHANNEL, see docs/can-interfaces.md), optionally
                      recorded with --record; the gain panel, Arm/Disarm and E-STOP send frames
                      on this bus
  --replay FILE.mcap  a recording played back through the same views (read-only), --speed X;
                      it starts when the first browser connects (--paused: on Play) and stops
                      on its last frame (--loop: starts over); the Live tab's Timeline panel
                      pauses, seeks, steps and changes speed (the live buffer's too)
  --compare A B ...   recordings side by side in the Compare tab, grouped by body, tail mass,
                      file or gain (can be combined with --can or --replay)
  --compare-catalog lab.duckdb --where "body='planar'"
                      the Compare tab's runs chosen by a query of an experiment catalogue
                      (jerboa-lab catalog); with --compare, both sets

Every control that can move a motor is locked until you paste the control token printed here
(or set with --token); the red E-STOP works without it. A software e-stop does not replace the
robot's hardware kill switch. The server listens on 127.0.0.1 only unless you pass --host.

examples:
  jerboa-lab dashboard --can socketcan:can0 --record session.mcap
  jerboa-lab dashboard --can socketcand:127.0.0.1:29536
  jerboa-lab dashboard --replay session.mcap --speed 2
  jerboa-lab dashboard --compare planar.mcap point-mass.mcap --port 8081
  jerboa-lab dashboard --compare-catalog lab.duckdb --where "body='planar' and k_p>0.2"
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--can", metavar="SPEC", help="live CAN bus, INTERFACE:CHANNEL")
    src.add_argument("--replay", metavar="FILE.mcap", help="play a recording back")
    p.add_argument(
        "--compare", nargs="+", metavar="FILE.mcap", default=[], help="recordings to compare"
    )
    p.add_argument(
        "--compare-catalog",
        metavar="LAB.duckdb",
        help="choose the Compare tab's runs from this catalogue (jerboa-lab catalog)",
    )
    p.add_argument(
        "--where", metavar="SQL", help="with --compare-catalog: the runs to compare (SQL condition)"
    )
    p.add_argument("--record", metavar="FILE.mcap", help="record the live bus (with --can)")
    add_force(p, "the --record file")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed (default 1)")
    p.add_argument("--loop", action="store_true", help="replay: start over at the end")
    p.add_argument(
        "--paused", action="store_true", help="replay: wait for Play (default: the first browser)"
    )
    p.add_argument("--bitrate", type=int, help="bitrate in bit/s for interfaces that set it")
    p.add_argument("--profile", help="robot profile name or TOML path (default: jerboa-boom-v1)")
    add_log_inputs(p)  # for --replay: mapped topics, body parameters (--set, sidecar)
    p.add_argument("--body", help="body configuration (recorded with --record)")
    p.add_argument("--tail-mass", type=float, metavar="KG", help="tail mass in kg (recorded)")
    p.add_argument("--duration", type=float, metavar="S", help="exit after S seconds")
    add_server_arguments(p)
    from jerboa_lab.cli._foxglove import add_foxglove_arguments

    add_foxglove_arguments(p)


def compare_paths(args: argparse.Namespace) -> list[str]:
    """The Compare tab's recordings: ``--compare`` files, then the ``--compare-catalog`` runs
    matching ``--where`` (in the catalogue's path order; runs it lists as failed are left out)."""
    from jerboa_lab.errors import ConfigError

    paths = [str(p) for p in args.compare]
    if args.where and not args.compare_catalog:
        raise ConfigError("--where chooses runs of a catalogue: give --compare-catalog LAB.duckdb")
    if not args.compare_catalog:
        return paths
    from jerboa_lab.analysis.catalog import query_catalog

    rows = query_catalog(args.compare_catalog, args.where)
    rows = rows[rows["status"] != "failed"]
    if rows.empty:
        raise ConfigError(f"{args.compare_catalog}: no readable run matches --where {args.where!r}")
    return paths + [p for p in rows["path"].tolist() if p not in paths]


def run(args: argparse.Namespace) -> int:
    from jerboa_lab.cli import simbridge
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.webui.session import DashboardSession

    args.compare = compare_paths(args)
    if not (args.can or args.replay or args.compare):
        raise ConfigError("give --can SPEC, --replay FILE.mcap or --compare FILE.mcap ...")
    if args.record and not args.can:
        raise ConfigError("--record needs --can (a replay is already recorded)")
    if args.record:
        refuse_existing(args.record, args.force)  # a recording is irreplaceable (docs/cli.md)
    if getattr(args, "foxglove", False) and not (args.can or args.replay):
        raise ConfigError("--foxglove serves a live bus or a replay: give --can or --replay")
    profile = load_profile(args.profile)
    if args.replay:  # the replayed log's body parameters (--set, its sidecar) in every view
        from jerboa_lab.cli._common import log_profile

        profile = log_profile(args, args.replay)
    layouts = layout_options(args)
    feed = None
    bus = None
    extra: list[str] = []
    if args.can:
        from jerboa_lab.ingest.livebus import LiveBusSource
        from jerboa_lab.webui.server import check_address

        check_address(args.host, args.port)  # before --record's file exists: a refusal leaves none
        meta = {}
        if args.body:
            meta["body"] = args.body
        if args.tail_mass is not None:
            meta["tail_mass_kg"] = args.tail_mass
        feed = LiveBusSource(
            args.can, profile, bitrate=args.bitrate, record_path=args.record, metadata=meta
        ).start()
        bus = feed
        extra.append(f"  CAN bus:               {args.can}")
        extra.append(f"  recording:             {args.record or 'off'}")
    elif args.replay:
        from jerboa_lab.ingest.bodyparams import sidecar_path
        from jerboa_lab.webui.replay import ReplayFeed, load_recording_telemetry

        if (
            args.mapping
            or args.settings
            or (not args.no_sidecar and sidecar_path(args.replay).is_file())
        ):
            from jerboa_lab.cli._common import load_log

            tel = load_log(args, args.replay, require=False, progress=False)
        else:
            tel, _rec = load_recording_telemetry(
                args.replay, None if args.profile is None else profile
            )
        # a replay waits for its first browser, so a short file is not over before the page
        # has loaded; Foxglove clients do not count as browsers: with --foxglove it plays now
        start = (
            "paused" if args.paused else "now" if getattr(args, "foxglove", False) else "connect"
        )
        feed = ReplayFeed(
            tel, speed=args.speed, label=str(args.replay), loop=args.loop, start=start
        )
        how = {"paused": "press Play", "now": "playing", "connect": "starts with the first browser"}
        extra.append(
            f"  replay:                {args.replay} at {args.speed:g}x"
            f"{' (loop)' if args.loop else ''}, {how[start]}"
        )
    else:
        from jerboa_lab.model.telemetry import Telemetry
        from jerboa_lab.webui.replay import ReplayFeed

        feed = ReplayFeed(Telemetry.empty(), label="compare")
    from jerboa_lab.cli._foxglove import start_foxglove, stop_foxglove
    from jerboa_lab.cli.demo import RecorderWatch

    session = None
    fox: tuple = (None, None, [])  # Foxglove live feed, server, announce lines (--foxglove)
    watch = RecorderWatch(bus)
    try:
        session = DashboardSession(
            profile,
            feed,
            control_bus=bus,
            host=args.host,
            port=args.port,
            token=args.token,
            compare_paths=args.compare,
            compare_only=not (args.can or args.replay),
            simulator=simbridge.run_simulation,
            predictor=simbridge.predict_stride,
            full_model=simbridge.full_model_for_table,
            **layouts,
        ).start()
        fox = start_foxglove(args, profile, feed)
        session.announce(sys.stdout, [*extra, *fox[2]])
        session.wait(args.duration, alive=watch.check)
    finally:
        if session is not None:
            session.stop()
        stop_foxglove(fox[0], fox[1])  # before the bus: its last rows go into the recording
        if bus is not None:
            bus.stop()
    return watch.exit_code()
