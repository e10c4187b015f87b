"""``jerboa-lab calibrate``: encoder zero offsets from a stationary pose -> a calibration TOML."""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.analysis.calibration import (
    BOOM_KEYS,
    MIN_DURATION_S,
    calibration_values,
    check_still,
    edit_toml,
    encoder_means,
    encoders,
    zero_offsets,
)
from jerboa_lab.cli._common import add_log_inputs, add_no_progress
from jerboa_lab.errors import ConfigError, InputFormatError

HELP = "zero offsets from a stationary pose -> calibration file"
DESCRIPTION = """\
Compute encoder zero offsets while the robot stands still in its calibration fixture, whose
joint angles are known, and write them into a copy of the profile's calibration TOML.

The encoders are the profile's: the boom's yaw, elevation and pitch and each motor whose
position it maps (the Jerboa's hip_left, hip_right, tail_a, tail_b), read from whichever
message and signal the profile names, in radians before the zero. For each motor the calibrated
angle is direction * (encoder - zero_rad) / gear_ratio, so zero_rad = mean(encoder) - direction *
gear_ratio * known_angle; for the boom encoders angle = encoder - zero, so zero = mean(encoder) -
known.
Known angles are 0 unless given with --angle (radians, in Jerboa Lab's sign conventions:
counter-clockwise positive seen from the robot's right side).

The pose must be still: any encoder moving more than --max-motion (peak to peak) over the window
is refused, as is a file window shorter than 0.5 s or an encoder with too few frames; the message names
the encoder and the figure that failed, and nothing is written. The math is
jerboa_lab.analysis.calibration. The frames come from a live bus (--can) or from
a file recorded in the fixture (--from, optionally --start/--stop in seconds from its start).
The DBC is copied next to the output so the new profile loads on its own; use it with
--profile calib.toml.

examples:
  jerboa-lab calibrate --can socketcan:can0 -o lab-jerboa.toml
  jerboa-lab calibrate --can socketcand:127.0.0.1:29536 --seconds 3 -o sim.toml \\
      --angle tail_a=-0.5 --angle tail_b=-0.5
  jerboa-lab calibrate --from fixture.mcap --start 1 --stop 4 -o lab-jerboa.toml
  jerboa-lab sim --still --duration 3 -o still.mcap && jerboa-lab calibrate --from still.mcap -o sim.toml
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--can", metavar="SPEC", help="live CAN interface, INTERFACE:CHANNEL")
    g.add_argument("--from", dest="from_file", metavar="FILE", help="a log recorded in the fixture")
    p.add_argument(
        "-o", "--output", required=True, metavar="FILE.toml", help="calibration file to write"
    )
    p.add_argument("--profile", help="profile to start from (default: jerboa-boom-v1)")
    add_log_inputs(p)  # --set keys are written into the calibration file too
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
        help="known fixture angle of a motor's joint or a boom axis (the Jerboa's hip_left "
        "hip_right tail_a tail_b; yaw elevation pitch); repeatable",
    )
    p.add_argument(
        "--max-motion",
        type=float,
        default=0.005,
        metavar="RAD",
        help="largest peak-to-peak encoder motion accepted as still (default 0.005 rad)",
    )
    p.add_argument(
        "-f", "--force", action="store_true",
        help="replace the output (and a differing DBC beside it) if it exists",
    )  # fmt: skip
    add_no_progress(p)


def _override_values(overrides: Any) -> dict[tuple[str, str], str]:
    """The ``--set`` / sidecar profile keys as ``edit_toml`` values, so the file keeps them."""
    import json

    out = {}
    for key, value in overrides.items():
        sec, _, name = str(key).rpartition(".")
        if not sec or "." in sec:
            raise ConfigError(
                f"--set {key}: calibrate writes keys of one table, e.g. robot.com_offset_m"
            )
        out[(sec, name)] = json.dumps(value)
    return out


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
            disable=args.no_progress,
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

    frames, _ = read_frames(
        args.from_file, profile=profile, progress=not args.no_progress, mapping=args.mapping
    )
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
    from jerboa_lab.cli._common import log_profile, refuse_existing
    from jerboa_lab.model.profile import load_profile

    out = Path(args.output)
    if out.suffix.lower() != ".toml":
        raise ConfigError(f"{out}: calibration files are TOML; name it *.toml")
    refuse_existing(out, args.force)
    profile = log_profile(args, args.from_file)
    angles = parse_angles(args.angle, set(encoders(profile)))
    frames = _frames_live(args, profile) if args.can else _frames_file(args, profile)
    enc = encoder_means(frames, profile)
    # a file's window is checked for length; live, the window is --seconds of the bus
    check_still(enc, args.max_motion, 0.0 if args.can else MIN_DURATION_S)
    zeros = zero_offsets(enc, profile, angles)
    values = calibration_values(zeros)
    # the DBC files travel with the calibration so the new profile loads on its own
    dbc_names = []
    for dbc in profile.dbc_paths or (profile.dbc_path,):
        dbc_dst = out.parent / dbc.name
        dbc_names.append(dbc_dst.name)
        if dbc_dst.resolve() == dbc.resolve():
            continue
        if dbc_dst.exists() and dbc_dst.read_bytes() != dbc.read_bytes() and not args.force:
            raise ConfigError(
                f"{dbc_dst} exists and differs from the profile's DBC; pass --force to replace it"
            )
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(dbc, dbc_dst)
    quoted = [f'"{n}"' for n in dbc_names]
    values[("profile", "dbc")] = quoted[0] if len(quoted) == 1 else f"[{', '.join(quoted)}]"
    values.update(_override_values(profile.overrides))
    src_desc = args.can or args.from_file
    stamp = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    header = (
        f"# Calibrated by 'jerboa-lab calibrate' on {stamp} from {src_desc}\n"
        f"# (known fixture angles: {angles or 'all 0'}; based on profile {profile.name})\n"
    )
    text = header + edit_toml(profile.calibration_text(), values)
    tmp = out.with_name(f".{out.stem}.tmp{out.suffix}")
    tmp.write_text(text, encoding="utf-8")
    try:
        load_profile(tmp)  # the written file must load before it replaces anything
    except Exception:
        tmp.unlink()
        raise
    tmp.replace(out)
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
