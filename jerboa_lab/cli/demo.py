"""``jerboa-lab demo``: the simulated robot (a child process, over socketcand), recorded, with the dashboard."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from jerboa_lab.cli._common import add_force, refuse_existing
from jerboa_lab.errors import ConfigError
from jerboa_lab.webui.pacing import PAGE_RATE_HZ, PAGE_RATE_RANGE

HELP = "simulated robot on a local CAN bus + live dashboard (no hardware)"
DESCRIPTION = """\
Start everything with one command, no hardware needed: the simulated Jerboa (point-mass body by
default), the live ingest and its MCAP recorder, and the web dashboard. The robot runs in a
process of its own and talks to the app over TCP on 127.0.0.1 with the socketcand protocol, as a
robot behind a socketcand daemon would (so it keeps real time however busy the page is); it stops
when the demo stops. The demo arms its own simulated robot, so it hops within seconds; open the
printed URL.

The page shows the robot, its time series, the template panel and bus health to anyone on this
machine. Changing gains, arming and trial markers are locked until you paste the control token
printed here (or the one you set with --token). The red E-STOP works without it.
A software e-stop does not replace the robot's hardware kill switch.

The server listens on 127.0.0.1 only, unless you pass --host. If the recording cannot be
written (disk full), the demo says so at once, the page shows it, and the demo exits 1.

examples:
  jerboa-lab demo                              # http://127.0.0.1:8080
  jerboa-lab demo --port 8090 --body planar
  jerboa-lab demo --record demo.mcap --duration 60
"""


def add_server_arguments(p: argparse.ArgumentParser) -> None:
    """--host/--port/--token, shared by every dashboard entry point."""
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1: this machine only). Anything else lets "
        "other machines reach a page that can move motors",
    )
    p.add_argument("--port", type=int, default=8080, help="TCP port (default 8080)")
    p.add_argument(
        "--token", help="control token to use instead of a fresh random one (keep it secret)"
    )
    p.add_argument(
        "--layout",
        metavar="FILE.json",
        help="open the Plots tab with this saved layout (checked before the server starts)",
    )
    p.add_argument(
        "--layouts",
        metavar="DIR",
        help="folder where the Plots tab saves and lists layouts "
        "(default: ~/.config/jerboa-lab/layouts)",
    )
    p.add_argument(
        "--3d-view",
        dest="view_3d",
        action="store_true",
        help="start with the 3-D view shown (default: off, the Live tab's checkbox turns it on; "
        "a browser without a GPU pays 20-600 ms of its main thread for each of viser's "
        "once-a-second 3-D frames)",
    )
    p.add_argument(
        "--page-rate",
        metavar="HZ",
        type=float,
        default=PAGE_RATE_HZ,
        help=f"page updates a second: charts, robot drawing, clock (default {PAGE_RATE_HZ:g}; "
        f"{PAGE_RATE_RANGE[0]:g}-{PAGE_RATE_RANGE[1]:g}). Each costs a browser 10-25 ms of its "
        "main thread without a GPU; a page that cannot keep up is sent fewer (docs/webui.md)",
    )


def layout_options(args: argparse.Namespace) -> dict:
    """``layouts_dir``, ``layout`` and ``show_3d`` of a DashboardSession from --layouts /
    --layout / --3d-view (a bad layout file is a LayoutError naming the file, the key and the
    problem: exit 1)."""
    from jerboa_lab.webui.layouts import load_layout

    layout = load_layout(args.layout) if getattr(args, "layout", None) else None
    rate = float(getattr(args, "page_rate", PAGE_RATE_HZ))
    lo, hi = PAGE_RATE_RANGE
    if not lo <= rate <= hi:  # NaN fails too
        raise ConfigError(f"--page-rate {rate:g}: must be between {lo:g} and {hi:g} Hz")
    return {
        "rate_hz": rate,
        "layouts_dir": getattr(args, "layouts", None),
        "layout": layout,
        "show_3d": bool(getattr(args, "view_3d", False)),
    }


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_server_arguments(p)
    p.add_argument(
        "--body", default="point-mass", help="vertical, point-mass or planar (default point-mass)"
    )
    p.add_argument("--profile", help="robot profile name or TOML path (default: jerboa-boom-v1)")
    p.add_argument(
        "--record",
        metavar="FILE.mcap",
        help="where to record the session (default: a new file in the temp directory)",
    )
    p.add_argument("--no-record", action="store_true", help="do not record the session")
    add_force(p, "the --record file")
    p.add_argument(
        "--no-arm", action="store_true", help="leave the simulated robot disarmed at start"
    )
    p.add_argument("--duration", type=float, metavar="S", help="exit after S seconds")
    p.add_argument("--seed", type=int, default=0, help="simulator seed (default 0)")
    p.add_argument(
        "--stats-json",
        metavar="FILE",
        help="at exit, write the robot's sent and the ingest's received/recorded frame counts "
        "as JSON (for soak tests)",
    )
    from jerboa_lab.cli._foxglove import add_foxglove_arguments

    add_foxglove_arguments(p)


def run(args: argparse.Namespace) -> int:
    from jerboa_lab.cli import simbridge
    from jerboa_lab.cli._robotproc import RobotProcess
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.ingest.livebus import LiveBusSource
    from jerboa_lab.model.frames import Body
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.webui.session import DashboardSession

    if args.duration is not None and args.duration <= 0:
        raise ConfigError("--duration must be positive")
    try:
        body = Body.parse(args.body)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    profile = load_profile(args.profile)
    layouts = layout_options(args)
    record = None
    if not args.no_record:
        record = (
            Path(args.record)
            if args.record
            else Path(tempfile.gettempdir(), f"jerboa-demo-{time.strftime('%Y%m%d-%H%M%S')}.mcap")
        )
        refuse_existing(record, args.force)  # a recording is irreplaceable (docs/cli.md)
    from jerboa_lab.cli._foxglove import start_foxglove, stop_foxglove
    from jerboa_lab.webui.server import check_address

    check_address(args.host, args.port)  # before the recording exists: a refusal leaves no file

    session = None
    src = None
    robot = None
    fox: tuple = (None, None, [])  # Foxglove live feed, server, announce lines (--foxglove)
    sent: dict = {}  # what the robot sent, by its own count (with --stats-json)
    try:
        # The robot runs in a process of its own (cli/_robotproc.py): it keeps real time
        # however busy the dashboard is, and starts hopping once this app's bus listens.
        robot = RobotProcess(
            body.label,
            profile=args.profile,
            seed=args.seed,
            armed=not args.no_arm,
            count_sent=bool(args.stats_json),
        ).start()
        channel = robot.channel
        src = LiveBusSource(
            channel,
            profile,
            record_path=record,
            metadata={"body": body.label, "tail_mass_kg": profile.robot.tail_mass_kg, "demo": "1"},
        )
        session = DashboardSession(
            profile,
            src,
            control_bus=src,
            host=args.host,
            port=args.port,
            token=args.token,
            label="Jerboa Lab demo",
            **layouts,
            simulator=simbridge.run_simulation,
            predictor=simbridge.predict_stride,
            full_model=simbridge.full_model_for_table,
        ).start()
        # the bus last: the robot's clock starts when it streams, and the arming below starts
        # the lab heartbeat it needs within 0.5 s
        src.start()
        fox = start_foxglove(args, profile, src)
        if not args.no_arm:
            session.arm_locally()
        extra = [
            f"  simulated robot:       {body.label} body, its own process, on {channel}"
            + ("" if args.no_arm or not session.control.can_arm else " (armed by the demo)"),
            f"  recording:             {record}" if record else "  recording:             off",
            *fox[2],
        ]
        session.announce(sys.stdout, extra)
        watch = RecorderWatch(src)
        session.wait(args.duration, alive=lambda: watch.check() and robot.running)
        if not robot.running:
            print("jerboa-lab: the simulated robot stopped", file=sys.stderr)
    finally:
        if session is not None:
            session.stop()
        if args.stats_json and robot is not None and src is not None:
            sent = _stop_robot_first(robot, src)
        stop_foxglove(fox[0], fox[1])  # before the source: its last rows go into the recording
        if src is not None:
            src.stop()
        if args.stats_json and src is not None:
            _write_stats(Path(args.stats_json), sent, src)
        if robot is not None:
            robot.stop()
    return RecorderWatch(src).exit_code()


class RecorderWatch:
    """Says once, on stderr, that a live source's recording stopped; the exit code at the end.

    The session goes on after a failed recording (the dashboard shows a banner on every page,
    the robot may still need an E-stop), but the command must not exit 0: data was lost.
    """

    def __init__(self, src: object) -> None:
        self.src = src
        self.told = False

    def check(self) -> bool:
        err = getattr(self.src, "recorder_error", None)
        if err and not self.told:
            self.told = True
            print(f"jerboa-lab: error: {err}; the session goes on unrecorded", file=sys.stderr)
        return True

    def exit_code(self) -> int:
        err = getattr(self.src, "recorder_error", None)
        if err:
            print(f"jerboa-lab: error: {err}", file=sys.stderr)
            return 1
        return 0


def _stop_robot_first(robot: Any, src: Any) -> dict:
    """Stop the producer before the recorder, and wait (<= 3 s) until every frame it sent is in;
    the robot's own count of what it sent."""
    robot.stop()
    sent = robot.sent_report()
    total = sum(sent.get("per_id", {}).values())
    end = time.monotonic() + 3.0
    while src.stats().received < total and time.monotonic() < end:
        time.sleep(0.05)
    return sent


def _write_stats(path: Path, sent: dict, src: Any) -> None:
    """The --stats-json summary: frames sent per ID by the robot, received and recorded by us."""
    import json

    s = src.stats()
    doc = {
        "robot_sent_per_id": {str(k): v for k, v in sorted(sent.get("per_id", {}).items())},
        "robot_frames_sent": sent.get("frames_sent"),
        "robot_send_errors": sent.get("send_errors"),
        "received": s.received,
        "overflow": s.overflow,
        "recorded_frames": s.recorded_frames,
        "recording_path": s.recording_path,
        "recorder_error": s.recorder_error,
        "source_error": s.source_error,
    }
    path.write_text(json.dumps(doc, indent=1))
