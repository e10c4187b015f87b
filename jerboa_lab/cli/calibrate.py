"""``jerboa-lab calibrate``: encoder zero offsets from a stationary pose -> a calibration TOML."""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.errors import ConfigError, InputFormatError

HELP = "zero offsets from a stationary pose -> calibration file"
DESCRIPTION = """\
Compute encoder zero offsets while the robot stands still in its calibration fixture, whose
joint angles are known, and write them into a copy of the profile's calibration TOML.

For each motor (hip_left, hip_right, tail_a, tail_b) the calibrated angle is
direction * (encoder - zero_rad), so zero_rad = mean(encoder) - direction * known_angle; for the
boom encoders (yaw, elevation, pitch) angle = encoder - zero, so zero = mean(encoder) - known.
Known angles are 0 unless given with --angle (radians, in Jerboa Lab's sign conventions:
counter-clockwise positive seen from the robot's right side).

The pose must be still: any encoder moving more than --max-motion (peak to peak) over the window
is refused, as is an encoder with too few frames. The frames come from a live bus (--can) or from
a file recorded in the fixture (--from, optionally --start/--stop in seconds from its start).
The DBC is copied next to the output so the new profile loads on its own; use it with
--profile calib.toml.

examples:
  jerboa-lab calibrate --can socketcan:can0 -o lab-jerboa.toml
  jerboa-lab calibrate --can socketcand:127.0.0.1:29536 --seconds 3 -o sim.toml \\
      --angle tail_a=-0.5 --angle tail_b=-0.5
  jerboa-lab calibrate --from fixture.mcap --start 1 --stop 4 -o lab-jerboa.toml
"""

BOOM_KEYS = {"yaw": "yaw_zero_rad", "elevation": "elevation_zero_rad", "pitch": "pitch_zero_rad"}
MIN_FRAMES = 20


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--can", metavar="SPEC", help="live CAN interface, INTERFACE:CHANNEL")
    g.add_argument("--from", dest="from_file", metavar="FILE", help="a log recorded in the fixture")
    p.add_argument(
        "-o", "--output", required=True, metavar="FILE.toml", help="calibration file to write"
    )
    p.add_argument("--profile", help="profile to start from (default: jerboa-boom-v1)")
    p.add_argument(
        "--seconds", type=float, default=2.0, help="live: seconds to average (default 2)"
    )
    p.add_argument("--start", type=float, help="file: window start, seconds from the first frame")
    p.add_argument("--stop", type=float, help="file: window end, seconds from the first frame")
    p.add_argument("--bitrate", type=int, help="live: bitrate in bit/s where the interface sets it")
    p.add_argument(
        "--angle",
        action="append",
        default=[],
        metavar="NAME=RAD",
        help="known fixture angle (hip_left hip_right tail_a tail_b yaw elevation pitch); repeatable",
    )
    p.add_argument(
        "--max-motion",
        type=float,
        default=0.005,
        metavar="RAD",
        help="largest peak-to-peak encoder motion accepted as still (default 0.005 rad)",
    )
    p.add_argument("-f", "--force", action="store_true", help="overwrite the output if it exists")


@dataclass
class Encoder:
    name: str  # motor name or boom axis
    mean: float  # rad, raw encoder
    ptp: float  # rad, peak to peak
    frames: int


def parse_angles(items: list[str], known: set[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for it in items:
        name, sep, val = it.partition("=")
        name = name.strip()
        if not sep or name not in known:
            raise ConfigError(
                f"--angle {it!r}: write NAME=RAD with NAME one of {', '.join(sorted(known))}"
            )
        try:
            v = float(val)
        except ValueError:
            raise ConfigError(f"--angle {it!r}: {val!r} is not a number (radians)") from None
        if not np.isfinite(v) or abs(v) > 2 * np.pi:
            raise ConfigError(f"--angle {it!r}: must be finite radians within +-2 pi")
        out[name] = v
    return out


def encoder_means(frames: Any, profile: Any) -> dict[str, Encoder]:
    """Raw (uncalibrated) mean angle of every encoder in the frames, unwrapped before averaging."""
    from jerboa_lab.model.convert import unwrap_counts
    from jerboa_lab.model.profile import MOTORS, motor_message

    codec = profile.codec
    split = codec.split(frames)
    want: dict[str, tuple[str, str]] = {
        m: (motor_message("MotorStatus", m), "position") for m in MOTORS
    }
    want.update({axis: ("Boom", axis) for axis in BOOM_KEYS})
    out: dict[str, Encoder] = {}
    for name, (msg, sig) in want.items():
        tf, data = split.by_name.get(msg, (np.empty(0), np.empty((0, 8), np.uint8)))
        if len(tf) < MIN_FRAMES:
            raise InputFormatError(
                f"only {len(tf)} {msg} frames in the window (need {MIN_FRAMES}): is the robot "
                "powered and on this bus?"
            )
        lay = codec.messages[msg].signals[sig]
        raw = codec.decode_raw(msg, data[np.argsort(tf, kind="stable")])[sig]
        counts = unwrap_counts(raw, 1 << lay.length)
        rad = counts * lay.scale + lay.offset
        out[name] = Encoder(name, float(rad.mean()), float(np.ptp(rad)), len(rad))
    return out


def zero_offsets(
    enc: Mapping[str, Encoder], profile: Any, angles: Mapping[str, float]
) -> dict[str, float]:
    """New zero offsets: motors zero = enc - direction * known; boom zero = enc - known."""
    out: dict[str, float] = {}
    for name, e in enc.items():
        known = angles.get(name, 0.0)
        if name in BOOM_KEYS:
            out[name] = e.mean - known
        else:
            out[name] = e.mean - profile.motors[name].direction * known
    return out


def edit_toml(text: str, values: Mapping[tuple[str, str], str]) -> str:
    """Set ``key = value`` in ``[section]`` of TOML text, keeping comments and layout."""
    lines = text.splitlines()
    todo = dict(values)
    section = ""
    header_line: dict[str, int] = {}
    for i, line in enumerate(lines):
        m = re.match(r"^\s*\[([^\[\]]+)\]\s*(#.*)?$", line)
        if m:
            section = m.group(1).strip()
            header_line[section] = i
            continue
        m = re.match(r"^(\s*)([A-Za-z0-9_]+)(\s*=\s*)([^#]*?)(\s*#.*)?$", line)
        if m and (section, m.group(2)) in todo:
            new = todo.pop((section, m.group(2)))
            comment = m.group(5) or ""
            lines[i] = f"{m.group(1)}{m.group(2)}{m.group(3)}{new}{comment}"
    for (sec, key), val in todo.items():  # keys not present: add under their section
        if sec in header_line:
            lines.insert(header_line[sec] + 1, f"{key} = {val}")
            header_line = {
                s: (j + 1 if j > header_line[sec] else j) for s, j in header_line.items()
            }
        else:
            lines += ["", f"[{sec}]", f"{key} = {val}"]
            header_line[sec] = len(lines) - 2
    return "\n".join(lines) + "\n"


def _frames_live(args: argparse.Namespace, profile: Any) -> Any:
    from tqdm import tqdm

    from jerboa_lab.ingest.livebus import LiveBusSource
    from jerboa_lab.model.frames import FrameBatch

    if not 0.1 <= args.seconds <= 600:
        raise ConfigError("--seconds must be between 0.1 and 600")
    parts: list[Any] = []
    src = LiveBusSource(args.can, profile, bitrate=args.bitrate, telemetry=False)
    src.add_batch_tap(parts.append)
    with (
        src,
        tqdm(
            total=args.seconds,
            unit="s",
            desc="averaging",
            file=sys.stderr,
            bar_format="{desc}: {n:.1f}/{total:.1f} s {bar}",
        ) as bar,
    ):
        t0 = time.monotonic()
        while (el := time.monotonic() - t0) < args.seconds:
            time.sleep(min(0.1, args.seconds - el))
            bar.update(min(time.monotonic() - t0, args.seconds) - bar.n)
            if src.error:
                break
    if src.error:
        raise InputFormatError(f"{args.can}: {src.error}")
    return FrameBatch.concat(parts)


def _frames_file(args: argparse.Namespace, profile: Any) -> Any:
    from jerboa_lab.ingest import read_frames

    frames, _ = read_frames(args.from_file, profile=profile, progress=True)
    frames = frames.sorted_by_time()
    if not len(frames):
        raise InputFormatError(f"{args.from_file}: no CAN frames")
    t0 = float(frames.t[0])
    lo = t0 + (args.start or 0.0)
    hi = t0 + args.stop if args.stop is not None else np.inf
    if hi <= lo:
        raise ConfigError("--stop must be after --start")
    return frames.take((frames.t >= lo) & (frames.t <= hi))


def run(args: argparse.Namespace) -> int:
    from jerboa_lab.model.profile import MOTORS, load_profile

    out = Path(args.output)
    if out.suffix.lower() != ".toml":
        raise ConfigError(f"{out}: calibration files are TOML; name it *.toml")
    if out.exists() and not args.force:
        raise ConfigError(f"{out} exists; pass --force to overwrite it")
    profile = load_profile(args.profile)
    angles = parse_angles(args.angle, set(MOTORS) | set(BOOM_KEYS))
    frames = _frames_live(args, profile) if args.can else _frames_file(args, profile)
    enc = encoder_means(frames, profile)
    moving = [e for e in enc.values() if e.ptp > args.max_motion]
    if moving:
        desc = ", ".join(f"{e.name} moved {e.ptp:.4f} rad" for e in moving)
        raise InputFormatError(
            f"the robot is not still: {desc} (limit --max-motion {args.max_motion} rad); "
            "fix it in the fixture and try again"
        )
    zeros = zero_offsets(enc, profile, angles)
    values: dict[tuple[str, str], str] = {}
    for name, z in zeros.items():
        if name in BOOM_KEYS:
            values[("boom", BOOM_KEYS[name])] = f"{z:.6f}"
        else:
            values[(f"motors.{name}", "zero_rad")] = f"{z:.6f}"
    # the DBC travels with the calibration so the new profile loads on its own
    dbc_dst = out.parent / profile.dbc_path.name
    if dbc_dst.resolve() != profile.dbc_path.resolve():
        if (
            dbc_dst.exists()
            and dbc_dst.read_bytes() != profile.dbc_path.read_bytes()
            and not args.force
        ):
            raise ConfigError(f"{dbc_dst} exists and differs from the profile's DBC; pass --force")
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(profile.dbc_path, dbc_dst)
    values[("profile", "dbc")] = f'"{dbc_dst.name}"'
    src_desc = args.can or args.from_file
    stamp = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    header = (
        f"# Calibrated by 'jerboa-lab calibrate' on {stamp} from {src_desc}\n"
        f"# (known fixture angles: {angles or 'all 0'}; based on profile {profile.name})\n"
    )
    text = header + edit_toml(profile.calibration_text(), values)
    out.write_text(text, encoding="utf-8")
    load_profile(out)  # the written file must load
    print(
        f"{'encoder':<10} {'frames':>7} {'mean rad':>10} {'p-p rad':>9} {'old zero':>9} {'new zero':>9}"
    )
    for name, e in enc.items():
        old = (
            getattr(profile.boom, BOOM_KEYS[name])
            if name in BOOM_KEYS
            else profile.motors[name].zero_rad
        )
        print(
            f"{name:<10} {e.frames:>7} {e.mean:>10.5f} {e.ptp:>9.5f} {old:>9.5f} {zeros[name]:>9.5f}"
        )
    print(f"wrote {out} (use it with --profile {out})")
    return 0
