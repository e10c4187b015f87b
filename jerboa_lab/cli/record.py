"""``jerboa-lab record --can SPEC -o run.mcap``: every frame of a live bus, losslessly, to MCAP."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from jerboa_lab.errors import ConfigError

HELP = "record every frame of a live CAN bus to MCAP, losslessly"
DESCRIPTION = """\
Record every frame of a live CAN bus, with its receive timestamp, to an MCAP file (zstd, chunks
of at most 1 s, so a crash loses at most the last second). The file also holds what it takes to
decode it years later: the profile's DBC and calibration as attachments, and session metadata
(profile name and hash, the body configuration and tail mass you declare, your notes, the tool
version). The profile's gain set/ack, arm and e-stop frames (the Jerboa's GainSet, GainAck,
Arm and EStop) are also written as readable events.

Stop with Ctrl-C (or --duration); the status line shows frames received, drops seen in the
robot's rolling counters, receive-buffer overflow (should stay 0), bus load and file size.
If the file cannot be written (disk full, I/O error) recording stops at once with the reason,
the file is cut back to its last complete chunk (readable; 'jerboa-lab recover' completes it)
and the command exits 1.

CAN interfaces are written INTERFACE:CHANNEL (docs/can-interfaces.md):
  socketcan:can0                    Linux SocketCAN (set the bitrate with 'ip link')
  pcan:PCAN_USBBUS1 --bitrate 1000000
  virtual:jerboa                    python-can's in-process virtual bus
  socketcand:127.0.0.1:29536        a socketcand server, e.g. 'jerboa-lab sim --serve 127.0.0.1:29536'

examples:
  jerboa-lab record --can socketcan:can0 -o session.mcap --body planar --tail-mass 0.15 \\
      --note "k_t sweep, new battery"
  jerboa-lab record --can socketcand:127.0.0.1:29536 -o sim.mcap --duration 60
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--can", required=True, metavar="SPEC", help="CAN interface, INTERFACE:CHANNEL (see above)"
    )
    p.add_argument("-o", "--output", required=True, metavar="FILE.mcap", help="recording to write")
    p.add_argument(
        "--bitrate",
        type=int,
        help="bitrate in bit/s for interfaces that set it (default: profile's)",
    )
    p.add_argument("--profile", help="robot profile name or TOML path (default: jerboa-boom-v1)")
    p.add_argument("--body", help="body configuration you set up: vertical, point-mass or planar")
    p.add_argument(
        "--tail-mass", type=float, metavar="KG", help="tail mass in kg (e.g. 0.15 or 0.10)"
    )
    p.add_argument(
        "--note", action="append", default=[], help="a note stored in the file (repeatable)"
    )
    p.add_argument(
        "--duration", type=float, metavar="S", help="stop after S seconds (default: Ctrl-C)"
    )
    p.add_argument("-f", "--force", action="store_true", help="replace the output if it exists")


def metadata_from_args(args: argparse.Namespace) -> dict[str, str]:
    """Session metadata the experimenter declares (validated)."""
    from jerboa_lab.model.frames import Body

    md: dict[str, str] = {}
    if args.body:
        try:
            md["body"] = Body.parse(args.body).label
        except ValueError as e:
            raise ConfigError(f"--body: {e}") from None
    if args.tail_mass is not None:
        if not 0.0 < args.tail_mass < 10.0:
            raise ConfigError(f"--tail-mass is in kg and must be in (0, 10), got {args.tail_mass}")
        md["tail_mass_kg"] = repr(float(args.tail_mass))
    if args.note:
        md["notes"] = "\n".join(args.note)
    return md


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from jerboa_lab.ingest.livebus import LiveBusSource

    out = Path(args.output)
    if out.suffix.lower() != ".mcap":
        raise ConfigError(f"{out}: recordings are MCAP files; name it *.mcap")
    if out.exists() and not args.force:
        from jerboa_lab.cli._common import refuse_existing

        refuse_existing(out, args.force)  # the one overwrite rule (docs/cli.md)
    if args.duration is not None and args.duration <= 0:
        raise ConfigError("--duration must be positive")
    md = metadata_from_args(args)
    src = LiveBusSource(
        args.can, args.profile, bitrate=args.bitrate, record_path=out, metadata=md, telemetry=False
    )
    t_start = time.monotonic()
    print(f"recording {args.can} -> {out} (Ctrl-C to stop)", file=sys.stderr)
    bar = tqdm(
        total=args.duration,
        unit="s",
        desc="recording",
        file=sys.stderr,
        bar_format="{desc}: {elapsed} {postfix}"
        if args.duration is None
        else "{desc}: {n:.1f}/{total:.0f} s |{bar:20}| {postfix}",
    )
    src.start()
    try:
        while args.duration is None or time.monotonic() - t_start < args.duration:
            time.sleep(
                min(0.5, args.duration - (time.monotonic() - t_start)) if args.duration else 0.5
            )
            st = src.stats()
            bar.set_postfix_str(
                f"{st.received} frames, {st.frames_per_s:.0f}/s, dropped {st.dropped}, "
                f"overflow {st.overflow}, load {st.bus_load_pct:.0f}%, "
                f"{src.recording_bytes / 1e6:.1f} MB",
                refresh=False,
            )
            el = time.monotonic() - t_start
            bar.update((min(el, args.duration) if args.duration else el) - bar.n)
            if st.source_error or st.recorder_error:
                break
    except KeyboardInterrupt:
        pass
    finally:
        bar.close()
        src.stop()
    st = src.stats()
    print(
        f"{out}: {st.recorded_frames} frames in {st.duration_s:.1f} s, {src.recording_bytes / 1e6:.2f} MB; "
        f"dropped (counters) {st.dropped}, receive overflow {st.overflow}",
        file=sys.stderr,
    )
    if st.source_error:
        print(f"jerboa-lab: error: {args.can}: {st.source_error}", file=sys.stderr)
        return 1
    if st.recorder_error:
        print(f"jerboa-lab: error: {st.recorder_error}", file=sys.stderr)
        return 1
    return 0
