"""Recovery: rewrite what survives of a damaged or killed MCAP as a complete, indexed file."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from jerboa_lab.errors import TruncatedFileError
from jerboa_lab.ingest.mcap.scan import (
    scan_mcap,
)


@dataclass
class RecoveryReport:
    """What :func:`recover_mcap` kept of a damaged or killed MCAP, and what the scan found wrong."""

    source: str
    output: str
    messages: dict[str, int] = field(default_factory=dict)  # topic -> messages written
    channels: list[str] = field(default_factory=list)  # every channel's topic, in id order
    attachments: list[str] = field(default_factory=list)
    metadata: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    truncated: bool = False
    bytes_total: int = 0
    bytes_recovered: int = 0

    @property
    def total_messages(self) -> int:
        return sum(self.messages.values())

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "output": self.output,
            "messages": dict(self.messages),
            "channels": list(self.channels),
            "attachments": list(self.attachments),
            "metadata": list(self.metadata),
            "problems": list(self.problems),
            "truncated": self.truncated,
            "bytes_total": self.bytes_total,
            "bytes_recovered": self.bytes_recovered,
        }


def recover_mcap(
    source: str | os.PathLike[str],
    output: str | os.PathLike[str] | IO[bytes],
    *,
    progress: Any = None,
) -> RecoveryReport:
    """Rewrite everything intact in a damaged or killed MCAP as a complete, indexed MCAP file.

    Every schema and channel (also those without a surviving message), every intact message in
    file order (not re-sorted: the order the recorder wrote), every attachment whose CRC holds
    and every metadata record are written with the official ``mcap`` writer (chunked, zstd,
    CRCs, summary and indexes), so any MCAP tool reads the result. What the scan could not keep
    (a corrupt chunk, a cut tail) is listed in ``problems``, exactly as :func:`scan_mcap` reports
    it. Works on any MCAP, ours or third-party. ``progress``: tqdm-like, advanced by bytes.

    Raises :class:`TruncatedFileError` when the file holds no channel at all (nothing to keep).
    """
    if not hasattr(output, "write"):
        with Path(output).open("wb") as f:  # type: ignore[arg-type]
            return recover_mcap(source, f, progress=progress)
    from mcap.writer import CompressionType, Writer

    scan = scan_mcap(source)
    try:
        if not scan.channels and not scan.items:
            raise TruncatedFileError(
                f"{scan.source}: no channel or message survives ({scan.bytes_total} bytes): "
                "nothing to recover",
                recovered=0,
            )
        report = RecoveryReport(
            source=scan.source,
            output=str(getattr(output, "name", output)),
            truncated=scan.truncated,
            bytes_total=scan.bytes_total,
            bytes_recovered=scan.bytes_recovered,
        )
        w = Writer(output, compression=CompressionType.ZSTD)  # type: ignore[arg-type]
        w.start(profile=scan.profile, library=scan.library or "jerboa-lab recover")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}

        def channel(cid: int) -> int | None:
            new = channel_ids.get(cid)
            if new is not None:
                return new
            ch = scan.channels.get(cid)
            if ch is None:
                return None
            sid = 0
            if ch.schema_id:
                sid = schema_ids.get(ch.schema_id, 0)
                sch = scan.schemas.get(ch.schema_id)
                if not sid and sch is not None:
                    sid = schema_ids[ch.schema_id] = w.register_schema(
                        sch.name, sch.encoding, sch.data
                    )
            new = channel_ids[cid] = w.register_channel(
                ch.topic, ch.message_encoding, sid, dict(ch.metadata)
            )
            return new

        for cid in sorted(scan.channels):
            channel(cid)
        for name, d in scan.metadata:
            w.add_metadata(name, dict(d))
            report.metadata.append(name)
        for a in scan.attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
            report.attachments.append(a.name)
        counts: dict[int, int] = {}
        unknown = 0
        for blk in scan.blocks(progress=progress):
            cids = blk.channel_id.tolist()
            logs, pubs, seqs = (
                blk.log_time.tolist(),
                blk.publish_time.tolist(),
                blk.sequence.tolist(),
            )
            offs, lens = blk.offset.tolist(), blk.length.tolist()
            for i, cid in enumerate(cids):
                new = channel(cid)  # may be defined inside a chunk: registered when first met
                if new is None:
                    unknown += 1
                    continue
                w.add_message(
                    new, logs[i], bytes(blk.buf[offs[i] : offs[i] + lens[i]]), pubs[i], seqs[i]
                )
                counts[cid] = counts.get(cid, 0) + 1
        for cid in sorted(scan.channels):  # channels defined inside chunks are known by now
            channel(cid)
        w.finish()
        report.channels = [scan.channels[c].topic for c in sorted(scan.channels)]
        report.messages = {scan.channels[c].topic: counts.get(c, 0) for c in sorted(scan.channels)}
        report.problems = list(scan.problems)
        if unknown:
            report.problems.append(f"{unknown} message(s) on channels never defined: not kept")
        return report
    finally:
        scan.close()
