"""``jerboa-lab convert IN -o OUT``: between CAN logs, our MCAP and telemetry tables."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from jerboa_lab.cli._common import add_log_inputs, add_no_progress
from jerboa_lab.errors import ConfigError

HELP = "convert logs: CAN logs -> MCAP, MCAP -> candump/asc/blf, telemetry -> csv/parquet/mat"
DESCRIPTION = """\
Convert a log; the output format is chosen by the suffix of OUT.

  OUT suffix          what is written
  .mcap               every CAN frame, in Jerboa Lab's MCAP recording layout (docs/mcap-format.md),
                      with the profile's DBC and calibration attached
  .log .asc .blf      every CAN frame as candump -L, Vector ASC or Vector BLF (.log.gz/.asc.gz too)
  .csv .parquet .mat  the decoded telemetry table (one row per 2 ms sample, SI units in the
                      column names; .mat for MATLAB via scipy.io.savemat, one variable per column)

IN may be any supported input: MCAP (.mcap), candump -L (.log), Vector (.asc, .blf), PCAN (.trc),
python-can CSV frames (.csv), gzip'd text logs. Note that .csv means CAN frames as an input and
a telemetry table as an output.

A telemetry table is refused (exit 1) when no frame of IN matches the profile: the message
lists IN's ten most frequent IDs and the messages the profile expects. When a quantity the
stride analysis needs never arrives (no boom frame, say), the table is written and the exit
code is 2, naming it. --set KEY=VALUE and a sidecar IN.jerboa.toml (see strides --help) are
applied to the profile; they are kept in the table's metadata.

examples:
  jerboa-lab convert capture.asc -o capture.mcap            # a lab's old log into our format
  jerboa-lab convert run.mcap -o run.log                    # for can-utils (canplayer -I run.log)
  jerboa-lab convert run.mcap -o run.parquet                # telemetry for pandas/duckdb
  jerboa-lab convert run.mcap -o run.mat                    # telemetry for MATLAB
  jerboa-lab convert run.mcap --ros2 -o run-ros2.mcap       # a ROS 2 bag (rosbags, ros2 bag)
  jerboa-lab convert bag.mcap --mapping map.toml -o bag.csv # an MCAP of decoded signals
"""

FRAME_OUTPUTS = (".log", ".asc", ".blf")
TABLE_OUTPUTS = (".csv", ".parquet", ".mat")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", metavar="IN", help="input log (.mcap .log .asc .blf .trc .csv, .gz)")
    p.add_argument(
        "-o", "--output", required=True, metavar="OUT", help="output file; suffix picks the format"
    )
    p.add_argument(
        "--profile",
        help="robot profile name or TOML path (default: the recording's, else jerboa-boom-v1)",
    )
    add_log_inputs(p)
    p.add_argument(
        "--rate-hz",
        type=float,
        help="telemetry grid rate for table outputs (default: profile's, 500 Hz)",
    )
    p.add_argument(
        "--channel", help="CAN channel written to candump/ASC/BLF outputs (default can0 / 1)"
    )
    p.add_argument("-f", "--force", action="store_true", help="replace OUT if it exists")
    add_no_progress(p)
    p.add_argument(
        "--strict",
        action="store_true",
        help="refuse a CAN log with any damaged or cut line (default: skip those lines, note them)",
    )
    p.add_argument(
        "--foxglove",
        action="store_true",
        help="with .mcap OUT: add the Foxglove-native channels (calibrated telemetry, template "
        "coordinates, strides, log, 3D robot; docs/foxglove.md)",
    )
    p.add_argument(
        "--foxglove-rate",
        type=float,
        metavar="HZ",
        help="rate of the Foxglove telemetry and template channels (default: every row, 500 Hz)",
    )
    p.add_argument(
        "--ros2",
        action="store_true",
        help="with .mcap OUT: write a ROS 2 bag instead (can_msgs/msg/Frame for every frame, "
        "sensor_msgs/JointState and geometry_msgs/PoseStamped telemetry; docs/ros2.md)",
    )


def _out_kind(out: Path) -> str:
    sfx = [s.lower() for s in out.suffixes]
    if sfx and sfx[-1] == ".gz":
        sfx = sfx[:-1]
    last = sfx[-1] if sfx else ""
    if last == ".mcap":
        return "mcap"
    if last in FRAME_OUTPUTS:
        return "frames"
    if last in TABLE_OUTPUTS and out.suffix.lower() != ".gz":
        return "table"
    raise ConfigError(
        f"{out}: cannot tell the output format from {out.suffix or 'no suffix'}; use .mcap, "
        ".log, .asc, .blf (frames) or .csv, .parquet, .mat (telemetry)"
    )


def run(args: argparse.Namespace) -> int:
    src, out = Path(args.input), Path(args.output)
    kind = _out_kind(out)
    from jerboa_lab.cli._common import refuse_existing

    refuse_existing(out, args.force)
    progress = not args.no_progress
    if out.resolve() == src.resolve():
        raise ConfigError("input and output are the same file")
    if args.foxglove and kind != "mcap":
        raise ConfigError("--foxglove writes Foxglove channels into an .mcap OUT")
    if args.foxglove_rate is not None and not args.foxglove_rate > 0:
        raise ConfigError("--foxglove-rate must be positive")
    if args.ros2 and (kind != "mcap" or args.foxglove):
        raise ConfigError("--ros2 writes a ROS 2 bag into an .mcap OUT (not with --foxglove)")
    if kind == "table":
        from jerboa_lab.cli._common import Stages, load_log

        with Stages(["reading and converting", "writing"], "convert", progress) as st:
            with st.step("reading and converting"):
                tel = load_log(
                    args, src, rate_hz=args.rate_hz, progress=progress, strict=args.strict,
                    require="frames",  # nothing of the profile: refused
                )  # fmt: skip
            with st.step("writing"):
                write_table(tel, out, progress=progress)
        print(f"{out}: {len(tel)} rows x {len(tel.columns)} columns ({tel.duration_s:.1f} s)")
        if tel.meta.extra.get("truncated"):
            print(f"note: {src} is truncated: its end is missing")
        for p in tel.meta.extra.get("problems", ()) or ():
            print(f"note: {p}")
        missing = tel.meta.extra.get("missing_quantities")
        if missing:  # written, but the stride analysis could not use it
            print(f"jerboa-lab: warning: {missing['message']}", file=sys.stderr)
            return 2
        return 0
    from jerboa_lab.ingest import read_frames

    frames, info = read_frames(
        src, profile=args.profile, progress=progress, mapping=args.mapping, strict=args.strict
    )
    if not len(frames):
        raise ConfigError(f"{src} holds no CAN frames; convert it to .csv/.parquet/.mat instead")
    frames = frames.sorted_by_time()
    if kind == "frames":
        from jerboa_lab.ingest.canlog import write_log

        ch: Any = args.channel
        if ch is not None and str(ch).isdigit():
            ch = int(ch) - 1 if out.suffix.lower() in (".asc", ".blf") else int(ch)
        n = write_log(out, frames, channel=ch, progress=progress and len(frames) > 200_000)
    elif args.ros2:
        n = write_ros2_bag(out, frames, args.profile, info, src, args.rate_hz, progress)
    else:
        fox = None
        if args.foxglove:
            fox = {"telemetry_rate_hz": args.rate_hz, "rate_hz": args.foxglove_rate}
        n = write_mcap(out, frames, args.profile, info, src, progress=progress, foxglove=fox)
    print(f"{out}: {n} frames")
    for p in info.problems:
        print(f"note: {p}")
    return 0


def write_mcap(
    out: Path,
    frames: Any,
    profile: Any,
    info: Any,
    src: Path,
    progress: bool = True,
    foxglove: dict[str, Any] | None = None,
) -> int:
    """Frames into our MCAP layout, in 1 s of frames per write, with a progress bar.

    ``foxglove``: also the Foxglove-native channels (jerboa_lab.exports.foxglove), options
    ``telemetry_rate_hz`` and ``rate_hz``; each second's messages follow its frames.
    """
    import numpy as np
    from tqdm import tqdm

    from jerboa_lab.ingest.mcap import RecordingWriter
    from jerboa_lab.model.profile import load_profile

    prof = load_profile(profile) if profile is not None else (info.profile or load_profile())
    md = {k: str(v) for k, v in info.metadata.items()}
    md.update({"converted_from": str(src), "source_format": info.format})
    w = RecordingWriter(out, prof, metadata=md)
    fx = sink = None
    if foxglove is not None:
        from jerboa_lab.exports.foxglove import export_frames, writer_sink

        fx = export_frames(frames, prof, info=info, source=str(src), **foxglove)
        sink = writer_sink(w)
    cuts = np.searchsorted(frames.t, np.arange(frames.t[0], frames.t[-1] + 1.0, 1.0)[1:])
    bounds = [0, *cuts.tolist(), len(frames)]
    try:
        with tqdm(
            delay=1.0,
            total=len(frames),
            unit="frame",
            unit_scale=True,
            desc=f"writing {out.name}",
            disable=not progress or len(frames) < 200_000,
            file=sys.stderr,
        ) as bar:
            for a, b in zip(bounds[:-1], bounds[1:], strict=True):
                if b > a:
                    w.write_frames(frames.take(slice(a, b)))
                    if fx is not None:
                        fx.write_until(sink, float(frames.t[b - 1]))
                    bar.update(b - a)
            if fx is not None:
                fx.write_until(sink)
    finally:
        w.close()
    return len(frames)


def write_ros2_bag(
    out: Path, frames: Any, profile: Any, info: Any, src: Path, rate_hz: Any, progress: bool
) -> int:
    """Every frame plus the calibrated telemetry as a ROS 2 bag (jerboa_lab.exports.ros2)."""
    from jerboa_lab.exports.ros2 import write_ros2
    from jerboa_lab.model.convert import frames_to_telemetry
    from jerboa_lab.model.profile import load_profile

    prof = load_profile(profile) if profile is not None else (info.profile or load_profile())
    split = prof.codec.split(frames)
    tel = frames_to_telemetry(split, prof, source=str(src), rate_hz=rate_hz)
    md = {k: str(v) for k, v in info.metadata.items()}
    md.update({"converted_from": str(src), "source_format": info.format, "profile": prof.name})
    return write_ros2(out, frames, tel if len(tel) else None, metadata=md, progress=progress).frames


def write_table(tel: Any, out: Path, progress: bool = True) -> None:
    """Telemetry to CSV, Parquet or MATLAB .mat (metadata as JSON alongside the columns)."""
    sfx = out.suffix.lower()
    meta_json = json.dumps(tel.meta.to_dict(), default=str)
    if sfx == ".csv":
        from tqdm import tqdm

        df = tel.to_pandas()
        step = 100_000
        with (
            out.open("w", newline="") as fh,
            tqdm(
                delay=1.0,
                total=len(df),
                unit="row",
                unit_scale=True,
                desc=f"writing {out.name}",
                disable=not progress or len(df) < 2 * step,
                file=sys.stderr,
            ) as bar,
        ):
            for i in range(0, max(len(df), 1), step):
                df.iloc[i : i + step].to_csv(fh, header=i == 0, float_format="%.9g")
                bar.update(min(step, len(df) - i))
        out.with_name(out.name + ".meta.json").write_text(meta_json)
    elif sfx == ".parquet":
        import pyarrow.parquet as pq

        from jerboa_lab.model.arrow import telemetry_arrow

        # NULL where a value is unknown, units in the field metadata (docs/telemetry.md)
        table = telemetry_arrow(tel, {"jerboa_lab.meta": meta_json})
        pq.write_table(table, out, compression="zstd")
    elif sfx == ".mat":
        from scipy.io import savemat

        cols = {k: v for k, v in tel.columns.items()}
        cols["meta_json"] = meta_json
        savemat(out, cols, do_compression=True, long_field_names=True, oned_as="column")
    else:
        raise ConfigError(f"{out}: telemetry tables are written as .csv, .parquet or .mat")
