"""``jerboa-lab recover IN -o OUT``: a damaged or killed MCAP rewritten whole, nothing intact lost."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from jerboa_lab.errors import ConfigError

HELP = "rewrite a damaged or killed MCAP as a complete file, keeping everything intact"
DESCRIPTION = """\
Rewrite an MCAP whose writer was killed (no summary, a half-written last chunk) or whose bytes
were damaged (a flipped bit in a chunk, a cut file) as a complete, indexed MCAP that every tool
opens (mcap CLI, Foxglove, the mcap Python reader), keeping everything that is still intact:

  - every channel and schema, also those whose messages were all lost;
  - every message of every intact chunk, in the order it was written (frames, events such as
    GainSet/GainAck/EStop/trial markers/notes, decoded signals, tables, any other topic);
  - every attachment whose CRC holds (a recording's DBC and calibration) and every metadata
    record (profile, session).

What could not be kept (a corrupt chunk, the cut tail) is listed, with byte offsets and log
times. IN is never modified; OUT is written to a temporary file beside it and renamed when
complete, and an existing OUT is refused unless you pass --force. Works on any MCAP, ours or
third-party. (convert MCAP -> MCAP re-encodes the frames only; recover keeps everything.)

examples:
  jerboa-lab recover killed.mcap -o killed-recovered.mcap
  jerboa-lab recover session.mcap -o session-fixed.mcap --force --json
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from jerboa_lab.cli._common import add_force, add_no_progress

    p.add_argument("input", metavar="IN", help="the damaged or killed recording (.mcap)")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="where to write (.mcap)")
    add_force(p, "OUT")
    add_no_progress(p)
    p.add_argument("--json", action="store_true", help="print what was kept as one JSON object")


def run(args: argparse.Namespace) -> int:
    from jerboa_lab.cli._common import bar, refuse_existing
    from jerboa_lab.ingest.mcap import recover_mcap

    src, out = Path(args.input), Path(args.output)
    if out.suffix.lower() != ".mcap":
        raise ConfigError(f"{out}: recover writes MCAP; name it *.mcap")
    if not src.is_file():
        raise ConfigError(f"{src}: no such file")
    if out.exists() and out.resolve() == src.resolve():
        raise ConfigError(f"{src}: input and output are the same file; choose another OUT")
    refuse_existing(out, args.force)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    progress = bar(src.stat().st_size, "recovering", not args.no_progress, unit="B", delay=1.0)
    progress.unit_scale = True
    try:
        with tmp.open("wb") as f:
            rep = recover_mcap(src, f, progress=progress)
        os.replace(tmp, out)
    finally:
        progress.close()
        tmp.unlink(missing_ok=True)
    rep.output = str(out)
    if args.json:
        print(json.dumps(rep.to_dict(), indent=2))
        return 0
    kept = ", ".join(f"{t} {n}" for t, n in rep.messages.items())
    print(
        f"{out}: {rep.total_messages} messages on {len(rep.channels)} channels ({kept}); "
        f"{len(rep.attachments)} attachments, {len(rep.metadata)} metadata records"
    )
    if rep.truncated:
        pct = 100.0 * rep.bytes_recovered / rep.bytes_total if rep.bytes_total else 0.0
        print(
            f"{src}: truncated: bytes 0-{rep.bytes_recovered} of {rep.bytes_total} "
            f"({pct:.1f} %) were intact",
            file=sys.stderr,
        )
    for p in rep.problems:
        print(f"{src}: damage: {p}", file=sys.stderr)
    return 0
