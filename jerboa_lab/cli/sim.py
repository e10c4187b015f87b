"""``jerboa-lab sim``: the simulated Jerboa, live on a CAN bus or faster than real time to a file."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from jerboa_lab.cli._common import add_no_progress

HELP = "run the simulated Jerboa: on a CAN bus in real time, or to a file"

DESCRIPTION = """\
Run the simulated Jerboa on a boom: pymunk physics plus the emulated onboard controller (the
paper's four template controllers), sending every frame of the robot profile at its rate with
encoder/ADC quantisation, optional sensor noise and optional frame drops.

Two ways to run it:

  live, in real time, on a python-can bus (and/or served over TCP with the socketcand protocol):
    jerboa-lab sim --body point-mass --can virtual:jerboa
    jerboa-lab sim --serve 127.0.0.1:29536            # other processes connect with python-can:
        # can.Bus(interface="socketcand", host="127.0.0.1", port=29536, channel="can0")
    jerboa-lab sim --serve 127.0.0.1:29536 --armed --no-heartbeat --gain xdot_star=0.2
  The robot starts disarmed and waits for the lab's Arm frame (--armed starts it armed); while
  armed it disarms after 0.5 s without a LabHeartbeat unless --no-heartbeat. It obeys GainSet,
  Arm, EStop and LabHeartbeat from the bus. python-can's virtual bus links buses inside one
  process only: use --serve to reach the robot from another process. A real interface
  (socketcan:can0, pcan:...) needs --real-bus: the robot sends MotorCommand frames that real motor
  drivers on that bus would obey.

  to a file, faster than real time:
    jerboa-lab sim --body planar --duration 60 -o run.mcap
    jerboa-lab sim --body point-mass --duration 30 --gain xdot_star=-0.2 --noise 2 -o back.mcap
    jerboa-lab sim --body vertical --duration 20 --drop-fraction 0.01 -o drops.log
    jerboa-lab sim --body planar --com-offset 0.017 --duration 30 -o aft.blf   # CoM 3 mm aft
    jerboa-lab sim --body point-mass --duration 3 --leap-at 2.1 -o leap.mcap   # one-shot leap
  The file holds the robot's frames, timestamped as a bus recorder would see them, and, kept
  apart from them, the ground truth: body, parameters, gains and seed, true touchdown/liftoff
  times, the true state at every tick and the true per-stride w, kappa and a in the stride-table
  columns (docs/strides.md), so an analysis can be scored by joining on stride or t_td. Truth
  times count from the first frame of the file, like the telemetry grid.
    .mcap   tables /jerboa/tables/sim/strides, /jerboa/tables/sim/state and /jerboa/tables/sim/events
            (Arrow), JSON topic /sim/config, and the session metadata record.
    .log .asc .blf   (candump -L, Vector ASC, BLF; written with python-can) with sidecars
            beside the file: FILE.truth.json (config, metadata, events), FILE.truth.parquet
            (strides) and FILE.truth_state.parquet (true state per tick).
  An existing FILE (or sidecar) is replaced only with --force. The writing is library code,
  jerboa_lab.sim2d.tofile (simulate_to_file, load_ground_truth).

  --leap-at T schedules the paper's one-shot leap: at T the robot receives GainSet leap = RAD
  (--leap, clamped to the profile's bounds as any GainSet), adds it to the next touchdown angle
  in the direction of motion, then spends it (back to 0, with a GainReport): one stride lands
  steeper, trading forward speed for a higher apex. Send it mid-stance so the hip has the whole
  flight to reach the larger angle (docs/sim2d.md).

  a still robot to calibrate from:
    jerboa-lab sim --still --duration 3 -o still.mcap
    jerboa-lab calibrate --from still.mcap -o sim.toml
  --still leaves the robot disarmed (no torque) for 3 s to come to rest on the ground, then
  records --duration seconds of it lying still (default 5 s with --still).
"""

DEFAULT_FILE_DURATION_S = 60.0
STILL_DURATION_S = 5.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("robot")
    g.add_argument(
        "--body",
        default="point-mass",
        choices=("vertical", "point-mass", "planar"),
        help="locked-DOF configuration (default point-mass)",
    )
    g.add_argument("--profile", default=None, help="robot profile: built-in name or TOML path")
    g.add_argument(
        "--gain",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="controller gain at start, repeatable (k_t, k_p, xdot_star, k, k_g, eps, t_s, leap)",
    )
    g.add_argument(
        "--leap-at",
        action="append",
        type=float,
        default=[],
        metavar="T",
        help="file runs: at T s send the one-shot leap (GainSet leap = --leap); the firmware adds "
        "it to the next touchdown angle and resets it to 0 there (repeatable)",
    )
    g.add_argument(
        "--leap",
        type=float,
        default=None,
        metavar="RAD",
        help="extra touchdown angle of each --leap-at, rad (default the profile's bound, 0.05)",
    )
    g.add_argument("--seed", type=int, default=0, help="random seed (start state, noise, drops)")
    g.add_argument("--tail-mass", type=float, default=None, metavar="KG", help="tail mass (kg)")
    g.add_argument(
        "--com-offset",
        default=None,
        metavar="FWD[,UP]",
        help="body CoM relative to the hip, metres, body frame; aft is negative (e.g. -0.01)",
    )
    b = p.add_argument_group("bus")
    b.add_argument(
        "--noise",
        type=float,
        default=1.0,
        metavar="SCALE",
        help="sensor noise as a multiple of the default per-signal std (0 = none; default 1)",
    )
    b.add_argument(
        "--drop-fraction",
        type=float,
        default=0.0,
        metavar="F",
        help="fraction of frames dropped at random, 0 <= F < 1 (default 0)",
    )
    live = p.add_argument_group("live")
    live.add_argument("--can", default=None, metavar="INTERFACE:CHANNEL", help="python-can bus")
    live.add_argument("--bitrate", type=int, default=None, help="bitrate for a real interface")
    live.add_argument(
        "--serve",
        default=None,
        metavar="HOST:PORT",
        help="also serve the bus over TCP with the socketcand protocol (e.g. 127.0.0.1:29536)",
    )
    live.add_argument("--armed", action="store_true", help="start armed (default: wait for Arm)")
    live.add_argument(
        "--no-heartbeat", action="store_true", help="do not disarm when lab heartbeats stop"
    )
    live.add_argument(
        "--real-bus",
        action="store_true",
        help="allow a real CAN interface (the robot's MotorCommand frames reach real drivers)",
    )
    live.add_argument(
        "--serve-remote",
        action="store_true",
        help="allow --serve on a non-loopback address (anyone reaching it can arm the robot)",
    )
    # internal, for `jerboa-lab demo`, which runs the robot in a child process of its own
    live.add_argument("--lifeline", action="store_true", help=argparse.SUPPRESS)
    live.add_argument("--await-client", action="store_true", help=argparse.SUPPRESS)
    live.add_argument("--sent-json", metavar="FILE", help=argparse.SUPPRESS)
    f = p.add_argument_group("file")
    f.add_argument("-o", "--output", default=None, metavar="FILE", help=".mcap, .log, .asc, .blf")
    f.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help=f"seconds to simulate (file default {DEFAULT_FILE_DURATION_S:g}; live: until Ctrl-C)",
    )
    f.add_argument(
        "--start-time",
        type=float,
        default=None,
        metavar="UNIX_S",
        help="absolute time of the first tick in the file (default now; fix it for identical files)",
    )
    f.add_argument(
        "--keep-going", action="store_true", help="keep simulating after a fall (default: stop)"
    )
    f.add_argument(
        "--still", action="store_true",
        help="a disarmed robot lying still on its boom (a log to calibrate from)",
    )  # fmt: skip
    f.add_argument("-f", "--force", action="store_true", help="replace FILE if it exists")
    add_no_progress(f)


# ----------------------------------------------------------------------------------- parsing


def parse_gains(items: list[str], profile: Any) -> dict[str, float]:
    """``NAME=VALUE`` items -> gains, checked against the profile (name, finite, bounds)."""
    from jerboa_lab.errors import ConfigError

    gains: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise ConfigError(f"--gain {item!r}: write NAME=VALUE, e.g. --gain k_t=6")
        spec = profile.gains.get(name)
        if spec is None:
            raise ConfigError(f"--gain {name}: unknown gain; known: {', '.join(profile.gains)}")
        try:
            v = float(value)
        except ValueError:
            raise ConfigError(f"--gain {item!r}: {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ConfigError(f"--gain {name}: must be finite, got {value}")
        clamped, was = spec.clamp(v)
        if was:
            print(
                f"jerboa-lab: warning: --gain {name}={v:g} outside [{spec.min:g}, {spec.max:g}] "
                f"{spec.unit}; clamped to {clamped:g} as the controller would",
                file=sys.stderr,
            )
        gains[name] = clamped
    return gains


def parse_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """--tail-mass / --com-offset -> SimParams overrides."""
    from jerboa_lab.errors import ConfigError

    out: dict[str, Any] = {}
    if args.tail_mass is not None:
        if not (math.isfinite(args.tail_mass) and args.tail_mass > 0):
            raise ConfigError(f"--tail-mass must be a positive mass in kg, got {args.tail_mass}")
        out["tail_mass_kg"] = float(args.tail_mass)
    if args.com_offset is not None:
        try:
            parts = [float(v) for v in str(args.com_offset).split(",")]
        except ValueError:
            raise ConfigError(
                f"--com-offset {args.com_offset!r}: write FWD or FWD,UP in metres"
            ) from None
        if len(parts) not in (1, 2) or not all(math.isfinite(v) and abs(v) < 0.5 for v in parts):
            raise ConfigError(f"--com-offset {args.com_offset!r}: one or two offsets under 0.5 m")
        out["com_offset_m"] = (parts[0], parts[1] if len(parts) == 2 else 0.0)
    return out


def parse_leap(args: argparse.Namespace, profile: Any) -> tuple[tuple[float, ...], float]:
    """--leap-at / --leap -> (times in s, leap angle in rad), checked: finite times >= 0 (and
    inside --duration when given), an angle clamped to the profile's bounds with a warning."""
    from jerboa_lab.errors import ConfigError

    times = tuple(float(t) for t in getattr(args, "leap_at", []) or [])
    spec = profile.gains["leap"]
    rad = getattr(args, "leap", None)
    if rad is not None and not times:
        raise ConfigError("--leap RAD sets the angle of --leap-at: give --leap-at T too")
    for t in times:
        if not (math.isfinite(t) and t >= 0):
            raise ConfigError(f"--leap-at must be a time >= 0 in seconds, got {t}")
        if args.duration is not None and t >= args.duration:
            raise ConfigError(
                f"--leap-at {t:g}: after the end of the run (--duration {args.duration:g})"
            )
    if rad is None:
        rad = spec.max if spec.max > 0 else spec.default
    if not math.isfinite(rad) or rad <= 0:
        raise ConfigError(f"--leap must be a positive angle in rad, got {rad}")
    clamped, was = spec.clamp(float(rad))
    if was:
        print(
            f"jerboa-lab: warning: --leap {rad:g} outside [{spec.min:g}, {spec.max:g}] "
            f"{spec.unit}; clamped to {clamped:g} as the controller would",
            file=sys.stderr,
        )
    return tuple(sorted(times)), float(clamped)


def bus_options(args: argparse.Namespace) -> Any:
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.sim2d.canbus import BusOptions, SensorNoise

    if not (math.isfinite(args.noise) and args.noise >= 0):
        raise ConfigError(f"--noise must be a scale >= 0, got {args.noise}")
    if not 0.0 <= args.drop_fraction < 1.0:
        raise ConfigError(f"--drop-fraction must be in [0, 1), got {args.drop_fraction}")
    return BusOptions(
        noise=SensorNoise().scaled(args.noise), drop_fraction=args.drop_fraction, seed=args.seed
    )


# ----------------------------------------------------------------------------------- run


def run(args: argparse.Namespace) -> int:
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.model.profile import load_profile

    profile = load_profile(args.profile)
    gains = parse_gains(args.gain, profile)
    overrides = parse_overrides(args)
    options = bus_options(args)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration must be a positive number of seconds, got {args.duration}")
    leap_at, leap_rad = parse_leap(args, profile)
    if leap_at and not args.output:
        raise ConfigError(
            "--leap-at schedules the leap in a file run (-o FILE); on a live robot press the "
            "tuning panel's Leap (next stride) or send GainSet leap"
        )
    if args.still and leap_at:
        raise ConfigError("--leap-at needs a hopping robot; --still leaves it disarmed")
    args.leap_schedule = (leap_at, leap_rad)
    if args.still and not args.output:
        raise ConfigError("--still writes a file: give -o FILE (.mcap, .log, .asc, .blf)")
    if args.output:
        if args.can or args.serve:
            raise ConfigError(
                "-o runs faster than real time; it cannot be combined with --can/--serve"
            )
        return run_to_file(args, profile, gains, overrides, options)
    if not args.can and not args.serve:
        raise ConfigError(
            "nothing to do: give --can INTERFACE:CHANNEL, --serve HOST:PORT or -o FILE "
            "(see jerboa-lab sim --help)"
        )
    return run_live(args, profile, gains, overrides, options)


def run_live(
    args: argparse.Namespace, profile: Any, gains: dict, overrides: dict, options: Any
) -> int:
    from jerboa_lab.sim2d.robot import SimulatedRobot, parse_host_port
    from jerboa_lab.sim2d.socketcand import DEFAULT_PORT

    serve = parse_host_port(args.serve, DEFAULT_PORT) if args.serve else None
    robot = SimulatedRobot(
        profile,
        args.body,
        args.can,
        gains=gains,
        seed=args.seed,
        options=options,
        bitrate=args.bitrate,
        armed=args.armed,
        require_heartbeat=not args.no_heartbeat,
        serve=serve,
        allow_remote_serve=args.serve_remote,
        allow_hardware=args.real_bus,
        sim_overrides=overrides,
        await_client=bool(args.await_client and serve is not None),
    )
    sent: dict[int, int] = {}
    if args.sent_json:
        robot.add_listener(lambda fb: count_ids(sent, fb))
    robot.start()
    if args.lifeline:
        watch_lifeline(robot)
    where = []
    if args.can:
        where.append(f"bus {args.can}")
    if robot.server is not None:
        h, p = robot.server.address
        where.append(f"socketcand {h}:{p} (channel can0)")
    print(
        f"jerboa-lab: simulated {args.body} robot on {' and '.join(where)}; "
        f"{'armed' if args.armed else 'waiting for Arm'}; Ctrl-C to stop",
        file=sys.stderr,
    )
    t_end = None if args.duration is None else time.monotonic() + args.duration
    try:
        while t_end is None or time.monotonic() < t_end:
            step = 1.0 if t_end is None else max(0.0, min(1.0, t_end - time.monotonic()))
            robot.wait(step)
            if not robot.running:
                break
            if sys.stderr.isatty():
                fw, st = robot.firmware, robot.stats
                clients = robot.server.client_count if robot.server is not None else 0
                print(
                    f"\r t={robot.loop.t:7.1f} s  mode={fw.mode.name.lower():9s} "
                    f"stride={fw.stride:5d}  frames={st.frames_sent:9d}  clients={clients} ",
                    end="",
                    file=sys.stderr,
                )
    except KeyboardInterrupt:
        pass
    finally:
        robot.stop()
        if sys.stderr.isatty():
            print(file=sys.stderr)
        if args.sent_json:
            st = robot.stats
            doc = {"per_id": {str(k): v for k, v in sorted(sent.items())}}
            doc.update(frames_sent=st.frames_sent, send_errors=st.send_errors)
            Path(args.sent_json).write_text(json.dumps(doc))
    st = robot.stats
    print(
        f"jerboa-lab: stopped after {st.ticks * robot.dt:.2f} s: {st.frames_sent} frames sent, "
        f"{st.lab_frames} lab frames handled; {st.late_ticks} ticks over 2 ms late "
        f"(max lag {st.max_lag_s * 1000:.0f} ms: the machine was busy; the robot catches up)"
        + (
            f"; {st.skips} skips ahead ({st.skipped_s:.1f} s): more than "
            f"{robot.max_lag_s:g} s behind real time"
            if st.skips
            else ""
        ),
        file=sys.stderr,
    )
    return 0


def count_ids(counts: dict[int, int], fb: Any) -> None:
    """Add a block of sent frames to per-ID counts (a robot's send listener)."""
    import numpy as np

    ids, n = np.unique(fb.arb_id, return_counts=True)
    for a, c in zip(ids.tolist(), n.tolist(), strict=True):
        counts[a] = counts.get(a, 0) + c


def watch_lifeline(robot: Any) -> None:
    """Stop the robot when standard input ends: the parent that started this process closed
    it or died (even by kill -9), and a simulated robot nobody watches must not run on."""
    import threading

    def wait_eof() -> None:
        with contextlib.suppress(Exception):
            while sys.stdin.buffer.read(4096):
                pass
        robot.stop_soon()

    threading.Thread(target=wait_eof, name="sim-lifeline", daemon=True).start()


def run_to_file(
    args: argparse.Namespace, profile: Any, gains: dict, overrides: dict, options: Any
) -> int:
    from jerboa_lab.cli._common import refuse_existing
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.sim2d.tofile import simulate_to_file, truth_paths

    out = Path(args.output)
    suffix = (
        "".join(out.suffixes[-2:]).lower() if out.suffix.lower() == ".gz" else out.suffix.lower()
    )
    if suffix not in (".mcap", ".log", ".asc", ".blf", ".log.gz", ".asc.gz"):
        raise ConfigError(f"-o {out}: unknown output type; use .mcap, .log, .asc or .blf")
    if not out.parent.exists():
        raise ConfigError(f"-o {out}: folder {out.parent} does not exist")
    for p in truth_paths(out):
        refuse_existing(p, args.force)
    leap_at, leap_rad = getattr(args, "leap_schedule", None) or parse_leap(args, profile)
    default = STILL_DURATION_S if args.still else DEFAULT_FILE_DURATION_S
    duration = args.duration if args.duration is not None else default
    t0_unix = args.start_time if args.start_time is not None else round(time.time(), 6)
    sim_file = simulate_to_file(
        out,
        profile,
        args.body,
        duration_s=duration,
        gains=gains,
        seed=args.seed,
        options=options,
        overrides=overrides,
        t0_unix=t0_unix,
        stop_on_fall=not args.keep_going,
        progress=not args.no_progress,
        still=args.still,
        leap_at=leap_at,
        leap_rad=leap_rad,
    )
    fell = sim_file["fell_at_s"]
    print(
        f"jerboa-lab: wrote {out}: {sim_file['duration_s']:.1f} s of {args.body}"
        + (" lying still (disarmed), " if args.still else ", ")
        + f"{sim_file['frames']} frames"
        + ("" if args.still else f", {sim_file['strides']} strides")
        + (
            f"; leap {leap_rad:g} rad at {', '.join(f'{t:g}' for t in leap_at)} s"
            if leap_at
            else ""
        )
        + (f"; fell at {fell:.2f} s" if fell is not None and not args.still else "")
        + f" ({sim_file['rtf']:.0f}x real time)",
        file=sys.stderr,
    )
    return 0
