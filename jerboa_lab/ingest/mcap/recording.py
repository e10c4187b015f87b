"""Reading our recordings back: frames (lossless), events, JSON topics, tables, the embedded profile."""

from __future__ import annotations

import json
import os
import threading
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.errors import InputFormatError, TruncatedFileError
from jerboa_lab.ingest.mcap.channels import (
    DECODED_PREFIX,
    EVENTS_TOPIC,
    FOXGLOVE_PREFIX,
    FRAMES_TOPIC,
    TABLE_ENCODING,
    TABLES_PREFIX,
)
from jerboa_lab.ingest.mcap.decoders.frameblock import (
    BYTES_PER_FRAME,
    FRAME_BLOCK_ENCODING,
    MAX_RATIO,
    block_count,
    decode_frame_block_into,
)
from jerboa_lab.ingest.mcap.scan import (
    ChunkRef,
    McapScan,
    MessageBlock,
    in_channels,
    progress_bar,
    scan_mcap,
)
from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import Profile

# ------------------------------------------------------------------------------ events


@dataclass
class Event:
    """A recorded experiment event (GainSet, GainAck, EStop, trial marker, note)."""

    t: float  # Unix seconds
    kind: str
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class Recording:
    """Everything a Jerboa Lab recording holds, as read back (possibly from a damaged file)."""

    frames: FrameBatch
    events: list[Event] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    json_topics: dict[str, list[tuple[float, dict[str, Any]]]] = field(default_factory=dict)
    tables: dict[str, Any] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    truncated: bool = False
    bytes_total: int = 0
    bytes_recovered: int = 0
    source: str = ""
    topics: list[str] = field(default_factory=list)  # every channel's topic, in channel-id order
    message_counts: dict[str, int] = field(default_factory=dict)  # topic -> messages read
    _profile: Profile | None = None

    @property
    def session(self) -> dict[str, str]:
        """The session metadata as declared when recording (body, tail mass, notes, ...)."""
        return dict(self.metadata.get("jerboa.session", {}))

    def profile(self) -> Profile:
        """The profile the recording was made with, rebuilt from its DBC + calibration attachments.

        A profile passed to :func:`read_recording` overrides the embedded one.
        """
        if self._profile is not None:
            return self._profile
        self._profile = embedded_profile(self.metadata, self.attachments, self.source)
        return self._profile


def embedded_profile(
    metadata: Mapping[str, Mapping[str, str]], attachments: Mapping[str, bytes], source: str = ""
) -> Profile:
    """Rebuild a :class:`Profile` from a recording's attachments; checks the recorded hash.

    The files are extracted (once per profile hash) under the temp directory, because a Profile
    refers to its TOML and DBC by path.
    """
    import tempfile

    from jerboa_lab.errors import ProfileError
    from jerboa_lab.model.profile import load_profile

    pm = metadata.get("jerboa.profile")
    if not pm:
        raise InputFormatError(
            f"{source}: no jerboa.profile metadata record: pass a profile explicitly"
        )
    toml_name = pm.get("calibration_attachment", "")
    dbc_names = [pm.get("dbc_attachment", "")]
    if pm.get("dbc_attachments"):  # a profile of several DBC files: one attachment each
        try:
            dbc_names = [str(n) for n in json.loads(pm["dbc_attachments"])]
        except (ValueError, TypeError):
            raise InputFormatError(
                f"{source}: unreadable dbc_attachments in jerboa.profile: pass a profile explicitly"
            ) from None
    missing = [n for n in (toml_name, *dbc_names) if n not in attachments]
    if missing:
        raise InputFormatError(
            f"{source}: profile attachment(s) {missing} missing (damaged file?): pass a profile explicitly"
        )
    rels = [Path(n) for n in dbc_names]
    if any(r.is_absolute() for r in rels) or Path(toml_name).name != toml_name or not toml_name:
        raise InputFormatError(
            f"{source}: the embedded profile cannot be rebuilt from attachments {toml_name!r} and "
            f"{dbc_names!r} (absolute DBC path): pass a profile explicitly"
        )
    blob = attachments[toml_name] + b"".join(attachments[n] for n in dbc_names)
    key = pm.get("hash") or f"{zlib.crc32(blob):08x}"
    root = (
        Path(tempfile.gettempdir()) / "jerboa-lab-profiles" / "".join(c for c in key if c.isalnum())
    )
    # The TOML names its DBCs relative to itself ("x.dbc", "dbc/x.dbc", "../dbc/x.dbc"); the
    # bytes must stay unchanged (they are hashed), so the TOML goes deep enough for "..".
    ups = max(sum(1 for part in r.parts if part == "..") for r in rels)
    toml_dir = root.joinpath(*(["p"] * ups))
    files = [(toml_dir / toml_name, toml_name)]
    for rel, name in zip(rels, dbc_names, strict=True):
        dbc_path = (toml_dir / rel).resolve()
        if not dbc_path.is_relative_to(root.resolve()):
            raise InputFormatError(f"{source}: unsafe DBC attachment name {name!r}")
        files.append((dbc_path, name))
    for dst, name in files:
        dst.parent.mkdir(parents=True, exist_ok=True)
        if not dst.exists() or dst.read_bytes() != attachments[name]:
            tmp = dst.with_name(dst.name + f".{os.getpid()}.{threading.get_ident()}.tmp")
            tmp.write_bytes(attachments[name])
            tmp.replace(dst)
    toml_path = toml_dir / toml_name
    prof = load_profile(toml_path)
    if pm.get("hash") and prof.hash != pm["hash"]:
        raise ProfileError(
            toml_path,
            f"rebuilt profile hash {prof.hash} differs from the recorded {pm['hash']}",
        )
    return prof


def is_recording(scan: McapScan) -> bool:
    """Whether a scanned MCAP is a Jerboa Lab recording (it has the frame-block channel)."""
    return any(
        c.message_encoding == FRAME_BLOCK_ENCODING and c.topic == FRAMES_TOPIC
        for c in scan.channels.values()
    )


def read_recording(
    path: Any, *, profile: Profile | None = None, progress: bool = False
) -> Recording:
    """Read a Jerboa Lab recording: frames (lossless), events, metadata, attachments, topics, tables.

    CRCs are validated; a truncated or damaged file yields every intact chunk, with ``problems``,
    ``truncated`` and ``bytes_recovered`` saying what was lost. Raises :class:`InputFormatError` if
    the file is not MCAP or not one of our recordings (use :func:`read_mcap` for any MCAP).
    """
    scan = scan_mcap(path)
    try:
        return recording_from_scan(scan, profile, progress)
    finally:
        scan.close()


def recording_from_scan(scan: McapScan, profile: Profile | None, progress: bool) -> Recording:
    """The Recording of an already scanned file (shared by read_recording and read_mcap)."""
    if not is_recording(scan):
        if scan.truncated and not scan.channels:
            raise TruncatedFileError(
                f"{scan.source}: truncated MCAP: it ends at byte {scan.bytes_total}, before any "
                "channel was written; nothing to recover",
                recovered=0,
            )
        raise InputFormatError(
            f"{scan.source}: not a Jerboa Lab recording (no {FRAMES_TOPIC} channel of encoding "
            f"{FRAME_BLOCK_ENCODING}); third-party MCAP is read by read_mcap"
        )
    decoded_ids = {
        c.id
        for c in scan.channels.values()
        if c.topic.startswith((DECODED_PREFIX, FOXGLOVE_PREFIX))
    }
    wanted = set(scan.channels) - decoded_ids
    frame_ids = {c.id for c in scan.channels.values() if c.message_encoding == FRAME_BLOCK_ENCODING}
    # Frame count bound from the uncompressed chunk sizes: one allocation, usually no regrowth.
    # Those sizes are not CRC-protected, so each is trusted only up to a plausible compression
    # ratio (a damaged one claiming 2^62 bytes must not become an allocation): beyond it, the
    # arrays grow as the chunks actually decode.
    cap = sum(
        min(c.uncompressed_size, MAX_RATIO * c.data_len) // BYTES_PER_FRAME
        for c in scan.chunks
        if c.channel_ids is None or c.channel_ids & frame_ids
    ) + sum(
        int(b.length[in_channels(b.channel_id, frame_ids)].sum()) // BYTES_PER_FRAME
        for b in scan.items
        if isinstance(b, MessageBlock)
    )
    out = FrameBatch(
        np.empty(cap, np.float64),
        np.empty(cap, np.uint32),
        np.empty(cap, np.uint8),
        np.empty((cap, 8), np.uint8),
        np.empty(cap, np.uint8),
    )
    rec = Recording(FrameBatch.empty(), source=scan.source, _profile=profile)
    counts: dict[int, int] = {}
    n = 0
    bar = progress_bar(progress, scan.bytes_total, "reading")
    try:
        for blk in scan.blocks(wanted, progress=bar):
            cids = blk.channel_id
            for c in cids.tolist():
                counts[c] = counts.get(c, 0) + 1
            is_frames = in_channels(cids, frame_ids)
            if is_frames.all():
                rows: list[int] = []
                frame_rows = range(len(blk))
            else:
                frame_rows = np.flatnonzero(is_frames).tolist()
                rows = np.flatnonzero(~is_frames).tolist()
            offs, lens = blk.offset.tolist(), blk.length.tolist()
            for i in frame_rows:
                try:
                    need = n + block_count(blk.buf, offs[i], lens[i])
                    if need > len(out):
                        out = _grown(out, n, max(need, 2 * len(out)))
                    n += decode_frame_block_into(blk.buf, offs[i], lens[i], out, n)
                except ValueError as e:
                    rec.problems.append(f"{blk.where}: frame block skipped: {e}")
            for i in rows:
                _other_message(scan, blk, i, rec)
    finally:
        if bar is not None:
            bar.close()
    rec.frames = out.take(slice(0, n)) if n < len(out) else out
    rec.problems[:0] = scan.problems
    if scan.skipped:
        rec.problems.insert(0, damage_summary(scan, frame_ids, n))
    rec.truncated = scan.truncated
    rec.bytes_total = scan.bytes_total
    rec.bytes_recovered = scan.bytes_recovered
    for name, d in scan.metadata:
        rec.metadata.setdefault(name, {}).update(d)
    rec.attachments = {a.name: a.data for a in scan.attachments}
    rec.topics = [c.topic for c in sorted(scan.channels.values(), key=lambda c: c.id)]
    rec.message_counts = {
        scan.channels[c].topic: k for c, k in counts.items() if c in scan.channels
    }
    rec.events.sort(key=lambda e: e.t)
    for v in rec.json_topics.values():
        v.sort(key=lambda x: x[0])
    return rec


def damage_summary(scan: McapScan, frame_ids: set[int], frames_read: int) -> str:
    """One line saying how much of a recording its corrupt chunks cost (first in ``problems``)."""
    lost_ids = {id(c) for c in scan.skipped}

    def has_frames(c: ChunkRef) -> bool:
        return c.channel_ids is None or bool(c.channel_ids & frame_ids)

    framed = [c for c in scan.chunks if has_frames(c)]
    framed_lost = sum(1 for c in framed if id(c) in lost_ids)
    share = framed_lost / max(len(framed), 1)
    return (
        f"{len(scan.skipped)} of {len(scan.chunks)} chunks corrupt and skipped: {framed_lost} of "
        f"{len(framed)} chunks of CAN frames lost ({100.0 * share:.0f} %), {frames_read} frames "
        "read"
    )


def _grown(out: FrameBatch, n: int, cap: int) -> FrameBatch:
    """``out`` with room for ``cap`` frames, its first ``n`` rows kept."""
    new = FrameBatch(
        np.empty(cap, np.float64),
        np.empty(cap, np.uint32),
        np.empty(cap, np.uint8),
        np.empty((cap, 8), np.uint8),
        np.empty(cap, np.uint8),
    )
    for a, b in zip(
        (new.t, new.arb_id, new.dlc, new.data, new.flags),
        (out.t, out.arb_id, out.dlc, out.data, out.flags),
        strict=True,
    ):
        a[:n] = b[:n]
    return new


def _other_message(scan: McapScan, blk: Any, i: int, rec: Recording) -> None:
    ch = scan.channels.get(int(blk.channel_id[i]))
    if ch is None:
        rec.problems.append(
            f"{blk.where}: message on unknown channel {int(blk.channel_id[i])}: skipped"
        )
        return
    payload = blk.payload(i)
    t = int(blk.log_time[i]) / 1e9
    try:
        if ch.topic == EVENTS_TOPIC:
            d = json.loads(bytes(payload))
            rec.events.append(
                Event(float(d["t_unix_s"]), str(d["kind"]), dict(d.get("data") or {}))
            )
        elif ch.message_encoding == TABLE_ENCODING:
            import pyarrow as pa

            rec.tables[ch.topic.removeprefix(TABLES_PREFIX)] = (
                pa.ipc.open_stream(bytes(payload)).read_all().to_pandas()
            )
        elif ch.message_encoding == "json":
            rec.json_topics.setdefault(ch.topic, []).append((t, json.loads(bytes(payload))))
    except Exception as e:  # malformed JSON / Arrow in a CRC-valid chunk: report, keep the rest
        rec.problems.append(
            f"{blk.where}: bad {ch.topic} message at log time {t:.6f}: {type(e).__name__}: {e}"
        )
