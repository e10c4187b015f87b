"""Any MCAP into frames or telemetry: our recordings, third-party CAN frames, mapped signals.

Each channel's decoder is looked up by message encoding in :mod:`jerboa_lab.ingest.mcap.decoders`
(``FRAME_DECODERS``; ``MESSAGE_DECODERS`` with a mapping). Recognised CAN frame channels (one
message per frame):

- **ROS 2 ``can_msgs/msg/Frame``** (message encoding ``cdr``, as ros2_socketcan and rosbag2 write
  it): ``std_msgs/Header header; uint32 id; bool is_rtr; bool is_extended; bool is_error;
  uint8 dlc; uint8[8] data``. Decoded vectorised: messages of equal length are gathered into a
  byte matrix and every field is a column slice, so reading runs at about mcap's own iteration
  speed. Time: ``header.stamp`` when non-zero, else the MCAP log time.
- **ROS 2 CAN FD frames** (``can_msgs/msg/FdFrame``, ``ros2_socketcan_msgs/msg/FdFrame``:
  ``header``, ``id``, ``is_extended``, ``is_error``, ``len``, ``uint8[] data``): decoded one by
  one through the file's own schema; payloads over 8 bytes are skipped and noted.
- **JSON frames** (``json``): ``{"timestamp": s, "id": int, "data": [bytes] | "hex" | "base64",
  "dlc"?, "is_extended"?, "is_error"?, "is_rtr"?}`` (aliases listed in docs/recording-format.md);
  a chunk's messages are parsed with one ``json.loads``.
- **protobuf frames** (``protobuf``, schema = FileDescriptorSet): any message type with fields
  named ``id`` and ``data`` (plus optional ``timestamp``, ``dlc``, ``is_extended``, ``is_error``,
  ``is_rtr``). No protobuf package is needed: a minimal hand-rolled wire-format decoder reads the
  schema's FileDescriptorSet and the messages (proto3 scalars, strings, bytes, nested, repeated).
  Messages that share one byte layout (verified per message, vectorised) are decoded as columns
  of a byte matrix; the others one by one.

Decoded-signal MCAP (JSON, protobuf or ROS 2 CDR messages of physical values) goes through a
mapping file (:mod:`jerboa_lab.ingest.mapping`) and ``convert.signals_to_telemetry``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jerboa_lab.errors import ConfigError, InputFormatError, TruncatedFileError
from jerboa_lab.ingest.mapping import SignalMapping, as_seconds, get_field, load_mapping
from jerboa_lab.ingest.mcap.decoders import (
    MESSAGE_DECODERS,
    SCHEMA_ERRORS,
    FrameDecoder,
    MessageDecoder,
    frame_decoder,
    message_decoder,
)
from jerboa_lab.ingest.mcap.decoders.frameblock import FRAME_BLOCK_ENCODING
from jerboa_lab.ingest.mcap.recording import is_recording, recording_from_scan
from jerboa_lab.ingest.mcap.scan import (
    ChannelRec,
    McapScan,
    MessageBlock,
    SchemaRec,
    progress_bar,
    scan_mcap,
)
from jerboa_lab.model.frames import FrameBatch

KIND_RECORDING = "jerboa-recording"
KIND_FRAMES = "can-frames"
KIND_SIGNALS = "signals"
KIND_NONE = "no-frames"


# ====================================================================================== results


@dataclass
class ChannelSummary:
    """One channel of a scanned MCAP and what Jerboa Lab made of it."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    messages: int = 0
    role: str = (
        "ignored"  # jerboa-frames | ros2-frame | json-frame | protobuf-frame | mapped | ignored
    )


@dataclass
class McapResult:
    """What :func:`read_mcap` found: frames and/or telemetry, plus everything that went wrong."""

    source: str
    kind: str
    frames: FrameBatch
    telemetry: Any = None  # Telemetry, for mapped decoded-signal files
    recording: Any = None  # Recording, for our own files
    channels: list[ChannelSummary] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    truncated: bool = False
    bytes_total: int = 0
    bytes_recovered: int = 0
    profile: Any = None
    signals: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """Mapped signals as read (column -> (t_unix, values)), for merging with the frames."""

    @property
    def topics(self) -> list[str]:
        return [c.topic for c in self.channels]

    def to_telemetry(self, profile: Any = None) -> Any:
        """The telemetry table: mapped signals as read, or frames through ``frames_to_telemetry``."""
        if self.telemetry is not None:
            return self.telemetry
        if self.kind == KIND_NONE:
            raise InputFormatError(
                f"{self.source}: {self.problems[-1] if self.problems else 'no CAN frames'}"
            )
        from jerboa_lab.model.convert import frames_to_telemetry
        from jerboa_lab.model.profile import load_profile

        prof = profile or self.profile
        if prof is None:
            prof = self.recording.profile() if self.recording is not None else load_profile()
        tel = frames_to_telemetry(self.frames, load_profile(prof), source=self.source)
        tel.meta.extra.update(truncated=self.truncated, problems=list(self.problems))
        return tel


class _Channels:
    """Per-channel role and decoder, looked up in the decoder tables on first sight of the channel."""

    def __init__(self, scan: McapScan, mapping: SignalMapping | None):
        self.scan = scan
        self.mapping = mapping
        self.roles: dict[int, str] = {}
        self.frames: dict[int, FrameDecoder] = {}
        self.messages: dict[int, MessageDecoder] = {}

    def role(self, cid: int, blk: MessageBlock) -> str:
        got = self.roles.get(cid)
        if got is not None:
            return got
        ch = self.scan.channels.get(cid)
        role = "ignored"
        if ch is not None:
            sch = self.scan.schemas.get(ch.schema_id)
            try:
                role = self._classify(ch, sch, blk)
            except SCHEMA_ERRORS as e:
                self.scan.problems.append(
                    f"channel {ch.topic!r}: cannot read its {sch.encoding if sch else ''} schema: {e}"
                )
        self.roles[cid] = role
        return role

    def _classify(self, ch: ChannelRec, sch: SchemaRec | None, blk: MessageBlock) -> str:
        enc = ch.message_encoding
        if self.mapping is None:
            fdec = frame_decoder(ch, sch, bytes(blk.payload(0)))
            if fdec is None:
                return "ignored"
            self.frames[ch.id] = fdec
            return fdec.role
        if ch.topic not in self.mapping.topics:  # CAN frames beside mapped topics: both kept
            fdec = frame_decoder(ch, sch, bytes(blk.payload(0)))
            if fdec is None:
                return "ignored"
            self.frames[ch.id] = fdec
            return fdec.role
        mdec = message_decoder(ch, sch)
        if mdec is not None:
            self.messages[ch.id] = mdec
            return "mapped"
        if enc == "cdr":
            self.scan.problems.append(
                f"channel {ch.topic!r}: mapped CDR channel needs a ros2msg schema"
            )
        elif enc in MESSAGE_DECODERS:
            self.scan.problems.append(f"channel {ch.topic!r}: mapped {enc} channel needs a schema")
        else:
            self.scan.problems.append(
                f"channel {ch.topic!r}: mapped, but message encoding {enc!r} is not JSON, protobuf or ROS 2 CDR"
            )
        return "ignored"


def read_mcap(
    path: Any, *, profile: Any = None, mapping: Any = None, progress: bool = False
) -> McapResult:
    """Read any MCAP: our recording, third-party CAN frames, or decoded signals via ``mapping``.

    Never raises for damage inside a readable file: truncation, CRC errors and undecodable
    messages are in ``problems``. Raises :class:`InputFormatError` for a non-MCAP file and
    :class:`ConfigError` for a bad mapping file.
    """
    smap = load_mapping(mapping) if mapping is not None else None
    scan = scan_mcap(path)
    try:
        if scan.truncated and not scan.channels and not scan.items:
            raise TruncatedFileError(
                f"{scan.source}: truncated MCAP: it ends at byte {scan.bytes_total}, before any "
                "channel was written; nothing to recover",
                recovered=0,
            )
        if smap is None and is_recording(scan):
            rec = recording_from_scan(
                scan, profile if profile is None else _profile(profile), progress
            )
            res = _result(scan, KIND_RECORDING, rec.frames)
            res.recording, res.problems = rec, list(rec.problems)
            res.profile = rec._profile
            for c in res.channels:  # decoded channels are not read: keep the summary's count
                c.messages = rec.message_counts.get(c.topic, c.messages)
            return res
        chans = _Channels(scan, smap)
        frames: list[FrameBatch] = []
        series: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {}
        counts: dict[int, int] = {}
        bar = progress_bar(progress, scan.bytes_total, "reading")
        for blk in scan.blocks(progress=bar):
            _one_block(blk, chans, frames, series, counts, scan)
        if bar is not None:
            bar.close()
        kind = KIND_FRAMES if frames else KIND_NONE
        fb = FrameBatch.concat(frames)
        res = _result(scan, kind, fb)
        for c in res.channels:
            c.messages = counts.get(c.id, 0)
            c.role = chans.roles.get(c.id, c.role)
        if smap is not None:
            res.kind = KIND_SIGNALS
            if profile is None and is_recording(scan):  # our frames beside mapped topics
                res.profile = _embedded(res)
            res.telemetry = _mapped_telemetry(smap, series, res, profile or res.profile)
        elif kind == KIND_NONE:
            topics = ", ".join(
                f"{c.topic} ({c.message_encoding}, {c.schema_name or 'no schema'})"
                for c in res.channels
            )
            res.problems.append(
                "no CAN frame channels (ROS 2 can_msgs/msg/Frame, JSON or protobuf frames) among: "
                + (topics or "no channels")
                + "; for decoded signals pass a mapping file (docs/recording-format.md)"
            )
        return res
    finally:
        scan.close()


def _profile(p: Any) -> Any:
    from jerboa_lab.model.profile import load_profile

    return load_profile(p)


def _result(scan: McapScan, kind: str, frames: FrameBatch) -> McapResult:
    chans = []
    for c in sorted(scan.channels.values(), key=lambda c: c.id):
        s = scan.schemas.get(c.schema_id)
        chans.append(
            ChannelSummary(
                c.id, c.topic, c.message_encoding, s.name if s else "", s.encoding if s else ""
            )
        )
    meta: dict[str, dict[str, str]] = {}
    for name, d in scan.metadata:
        meta.setdefault(name, {}).update(d)
    stats = scan.statistics or {}
    for c in chans:
        c.messages = int(stats.get("channel_message_counts", {}).get(c.id, 0))
        if kind == KIND_RECORDING:
            c.role = "jerboa-frames" if c.message_encoding == FRAME_BLOCK_ENCODING else "recording"
    return McapResult(
        source=scan.source,
        kind=kind,
        frames=frames,
        channels=chans,
        metadata=meta,
        attachments={a.name: a.data for a in scan.attachments},
        problems=list(scan.problems),
        truncated=scan.truncated,
        bytes_total=scan.bytes_total,
        bytes_recovered=scan.bytes_recovered,
    )


def _one_block(
    blk: MessageBlock,
    chans: _Channels,
    frames: list[FrameBatch],
    series: dict[str, tuple[list[np.ndarray], list[np.ndarray]]],
    counts: dict[int, int],
    scan: McapScan,
) -> None:
    cids = blk.channel_id
    uniq = np.unique(cids) if len(cids) > 1 else cids
    for cid in uniq.tolist():
        sub = blk if len(uniq) == 1 else blk.select(np.flatnonzero(cids == cid))
        counts[cid] = counts.get(cid, 0) + len(sub)
        role = chans.role(cid, sub)
        if role == "mapped":
            _mapped_block(cid, sub, chans, series, scan)
        elif role != "ignored":
            frames.append(chans.frames[cid](sub, scan.problems))


def _mapped_block(
    cid: int,
    blk: MessageBlock,
    chans: _Channels,
    series: dict[str, tuple[list[np.ndarray], list[np.ndarray]]],
    scan: McapScan,
) -> None:
    ch = scan.channels[cid]
    assert chans.mapping is not None
    objs = chans.messages[cid](blk)
    log_t = blk.log_time.astype(np.float64) * 1e-9
    pub_t = blk.publish_time.astype(np.float64) * 1e-9
    for sm in chans.mapping.for_topic(ch.topic):
        tp = sm.time_path
        ts: list[float] = []
        vs: list[float] = []
        bad = 0
        first_err = ""
        for i, o in enumerate(objs):
            if o is None:
                bad += 1
                continue
            try:
                v = get_field(o, sm.field)
                if isinstance(v, dict):
                    v = as_seconds(v)
                if tp is None:
                    t = log_t[i] if sm.time == "log_time" else pub_t[i]
                else:
                    t = as_seconds(get_field(o, tp), sm.time_scale)
                vs.append(float(v) * sm.scale + sm.offset)
                ts.append(t)
            except (KeyError, ValueError, TypeError) as e:
                bad += 1
                first_err = first_err or str(e)
        if bad:
            scan.problems.append(
                f"{blk.where}: {bad} message(s) on {ch.topic!r} without a usable {sm.field_text!r}"
                + (f" ({first_err})" if first_err else "")
                + f" for {sm.column}"
            )
        t_l, v_l = series.setdefault(sm.column, ([], []))
        t_l.append(np.asarray(ts, np.float64))
        v_l.append(np.asarray(vs, np.float64))


def _mapped_telemetry(
    smap: SignalMapping,
    series: dict[str, tuple[list[np.ndarray], list[np.ndarray]]],
    res: McapResult,
    profile: Any,
) -> Any:
    from jerboa_lab.model.convert import signals_to_telemetry
    from jerboa_lab.model.profile import load_profile

    found = {c.topic for c in res.channels}
    for topic in sorted(smap.topics - found):
        res.problems.append(
            f"mapping {smap.path}: topic {topic!r} is not in the file (topics: {sorted(found)})"
        )
    merged = {k: (np.concatenate(t), np.concatenate(v)) for k, (t, v) in series.items()}
    merged = {k: tv for k, tv in merged.items() if len(tv[0])}
    if not merged:
        raise ConfigError(
            f"mapping {smap.path}: no mapped field was found in {res.source}: "
            + "; ".join(res.problems[-3:])
        )
    prof = load_profile(profile)
    res.profile = prof
    res.signals = merged
    tel = signals_to_telemetry(merged, prof, source=res.source)
    require_all_quantities(tel)
    tel.meta.extra.update(truncated=res.truncated, problems=list(res.problems), mapping=smap.path)
    return tel


def _embedded(res: McapResult) -> Any:
    """The profile our recording carries, or None (damaged: the caller uses the default)."""
    from jerboa_lab.ingest.mcap.recording import embedded_profile

    try:
        return embedded_profile(res.metadata, res.attachments, res.source)
    except Exception as e:  # noqa: BLE001 (any damage: noted, the default profile is used)
        res.problems.append(f"embedded profile not usable ({e}); using the default profile")
        return None


def require_all_quantities(tel: Any) -> None:
    """``valid`` (and ``valid_boom``) only where every quantity the analysis uses is known.

    ``signals_to_telemetry`` ANDs the validity of the columns that were mapped; a mapping that
    feeds no boom column would leave ``valid`` True with ``z_m`` NaN. Here a sample is valid
    only if every column of :data:`~jerboa_lab.ingest.coverage.ANALYSIS_QUANTITIES` is finite.
    """
    from jerboa_lab.ingest.coverage import ANALYSIS_QUANTITIES

    n = len(tel)
    c = tel.columns

    def known(names: Any) -> np.ndarray:
        ok = np.ones(n, bool)
        for name in names:
            col = c.get(name)
            ok &= np.isfinite(np.asarray(col, np.float64)) if col is not None else False
        return ok

    c["valid_boom"] = np.asarray(c["valid_boom"], bool) & known(("x_m", "z_m", "phi1_rad"))
    c["valid"] = np.asarray(c["valid"], bool) & known(ANALYSIS_QUANTITIES)
