"""``jerboa-lab info FILE``: what a log holds, and how healthy its bus was."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

from jerboa_lab.cli._common import add_log_inputs, add_no_progress

HELP = "summarise a log: duration, channels, per-ID counts, rates, drops"
DESCRIPTION = """\
Summarise a log file without converting it: duration and time span, CAN channels (or MCAP
topics), per-ID frame counts, measured and nominal rates, timing jitter, frames dropped (from each
message's rolling counter), unknown IDs (the ten most frequent with their counts) and frames
with the wrong length, bus load, and whether the file was truncated (a recorder that died) and
how much was recovered. A log with no frame of the profile's messages says so, with the
messages the profile expects (info still exits 0: it describes any log).

Reads MCAP (.mcap) and CAN logs: candump -L (.log), Vector (.asc, .blf), PCAN (.trc),
python-can CSV (.csv), and gzip'd text logs (.log.gz, .asc.gz ...).

Bus load is given twice: without bit stuffing (a lower bound) and with worst-case stuffing
(an upper bound); the true load lies between.

examples:
  jerboa-lab info run.mcap
  jerboa-lab info capture.asc --bitrate 500000      # bus load at 500 kbit/s
  jerboa-lab info run.log --json > run-info.json    # machine-readable
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="log file (.mcap .log .asc .blf .trc .csv, .gz)")
    p.add_argument("--profile", help="robot profile name or TOML path (default: jerboa-boom-v1)")
    p.add_argument(
        "--bitrate", type=int, help="bus bitrate in bit/s for the load figure (default: profile's)"
    )
    add_log_inputs(p, body=False)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument(
        "--strict",
        action="store_true",
        help="refuse a CAN log with any damaged or cut line (default: skip and report them)",
    )
    add_no_progress(p)


def _fmt_time(t: float) -> str:
    if not math.isfinite(t):
        return "-"
    if t > 1e8:  # absolute Unix time
        return time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(t)) + f".{int(t % 1 * 1000):03d} UTC"
    return f"{t:.3f} s"


def summarise(
    path: Path,
    profile: Any,
    bitrate: int | None,
    mapping: Any = None,
    strict: bool = False,
    progress: bool = False,
) -> dict[str, Any]:
    """Everything ``info`` prints, as a dict (also used by tests); ``progress``: bars on stderr."""
    from jerboa_lab.cli._common import Stages
    from jerboa_lab.ingest import read_frames
    from jerboa_lab.ingest.accounting import account
    from jerboa_lab.model.profile import load_profile

    big = path.stat().st_size > 20e6  # the reader's own bar only where reading takes a while
    with Stages(["reading", "accounting"], f"info {path.name}", progress) as st:
        with st.step("reading"):
            frames, info = read_frames(
                path, profile=profile, progress=progress and big, mapping=mapping, strict=strict
            )
        with st.step("accounting"):
            prof = (
                load_profile(profile) if profile is not None else (info.profile or load_profile())
            )
            stats = account(frames, prof, bitrate_bps=bitrate)
    out: dict[str, Any] = {
        "file": str(path),
        "format": info.format,
        "size_bytes": path.stat().st_size,
        "profile": prof.name,
        "frames": stats.frames,
        "duration_s": stats.duration_s,
        "t_first": stats.t_first,
        "t_last": stats.t_last,
        "channels": info.channels,
        "truncated": info.truncated,
        "recovered": info.recovered,
        "problems": info.problems,
        "metadata": {k: str(v) for k, v in info.metadata.items()},
        "stats": stats,
    }
    from jerboa_lab.ingest.coverage import TOP_IDS, expected_messages

    unknown = sorted(stats.unknown_ids.items(), key=lambda kv: (-kv[1], kv[0]))
    out["unknown_ids_top"] = [{"id": f"0x{a:03X}", "frames": n} for a, n in unknown[:TOP_IDS]]
    out["unknown_ids_more"] = max(len(unknown) - TOP_IDS, 0)
    out["matches_profile"] = (
        bool(stats.decodable_frames) or getattr(info.raw, "telemetry", None) is not None
    )
    if not out["matches_profile"]:
        out["profile_expects"] = [f"{n} 0x{a:03X}" for n, a in expected_messages(prof)]
    if info.channel_index is not None and len(info.channels) > 1:
        import numpy as np

        counts = np.bincount(info.channel_index, minlength=len(info.channels))
        out["frames_per_channel"] = dict(zip(info.channels, counts.tolist(), strict=True))
    return out


def _shown_metadata(md: dict[str, str]) -> dict[str, str]:
    """Our recordings: the session as declared plus the profile identity; others: everything."""
    if not any(k.startswith("jerboa.") for k in md):
        return md
    out = {
        k.removeprefix("jerboa.session."): v
        for k, v in md.items()
        if k.startswith("jerboa.session.")
    }
    for k in ("jerboa.profile.name", "jerboa.profile.hash", "jerboa.recording.tool_version"):
        if k in md:
            out[k.removeprefix("jerboa.")] = md[k]
    return out


def run(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if path.is_dir():
        from jerboa_lab.analysis.batch import expand_inputs
        from jerboa_lab.errors import ConfigError

        logs = expand_inputs([path])
        raise ConfigError(
            f"{path} is a folder of {len(logs)} log file(s); give one of them, "
            f"e.g. jerboa-lab info {logs[0]}"
            if logs
            else f"{path} is a folder with no log file in it; give a log file"
        )
    s = summarise(
        path,
        args.profile,
        args.bitrate,
        args.mapping,
        getattr(args, "strict", False),
        progress=not args.no_progress,
    )
    st = s.pop("stats")
    if args.json:
        d = dict(s)
        d["bus"] = st.to_dict()
        print(json.dumps(d, indent=2, default=str))
        return 0
    mb = s["size_bytes"] / 1e6
    print(f"file        {s['file']}  ({s['format']}, {mb:.2f} MB, profile {s['profile']})")
    print(
        f"duration    {s['duration_s']:.3f} s  ({_fmt_time(s['t_first'])} .. {_fmt_time(s['t_last'])})"
    )
    per_ch = s.get("frames_per_channel")
    chans = (
        ", ".join(f"{c} ({n})" for c, n in per_ch.items()) if per_ch else ", ".join(s["channels"])
    )
    print(f"channels    {chans or '-'}")
    print(
        f"frames      {st.frames}  (dropped {st.dropped}, unknown IDs {sum(st.unknown_ids.values())}, "
        f"wrong DLC {sum(st.wrong_dlc.values())}, error frames {st.error_frames}, "
        f"remote {st.remote_frames})"
    )
    if s["unknown_ids_top"]:
        more = s["unknown_ids_more"]
        top = ", ".join(f"{u['id']} {u['frames']}" for u in s["unknown_ids_top"])
        print(f"unknown IDs {top}" + (f" and {more} more" if more else ""))
    if not s["matches_profile"] and st.frames:
        exp = s["profile_expects"]
        print(
            f"warning     no frame matches the profile {s['profile']}: it expects "
            + ", ".join(exp[:10])
            + (f" and {len(exp) - 10} more" if len(exp) > 10 else "")
            + " (is this the robot's bus and profile?)"
        )
    print(
        f"bus load    {st.bus_load_pct:.1f} % without stuffing, {st.bus_load_max_pct:.1f} % with "
        f"worst-case stuffing, at {st.bitrate_bps / 1e3:g} kbit/s ({st.frames_per_s:.0f} frames/s)"
    )
    if st.fd_frames:
        print(f"CAN FD      {st.fd_frames} frames (counted as classic frames of <= 8 bytes)")
    if s["truncated"]:
        print(f"truncated   YES: recovered {s['recovered'] or '?'}, {st.frames} frames read")
    else:
        print("truncated   no")
    for k, v in _shown_metadata(s["metadata"]).items():
        print(f"meta        {k} = {v}")
    for p in s["problems"]:
        print(f"problem     {p}")
    if st.per_id:
        print()
        print(st.table())
    return 0
