"""Our recording format: CAN frames packed into MCAP for lossless, crash-safe, fast recordings.

The layout is specified in ``docs/recording-format.md``. In short:

- ``/jerboa/can/frames``: one message per chunk (at most ``chunk_s`` = 1 s of frames) holding a
  *frame block*: every frame's receive time (float64 bits, delta-coded), ID, DLC, flags and 8 data
  bytes as columns. An hour (18M frames) is 3,600 messages, so reading is zstd + ``np.frombuffer``
  and no Python runs per frame.
- ``/jerboa/events``: GainSet/GainAck/EStop/trial markers/notes as JSON (jsonschema).
- ``/jerboa/decoded/<DBC message>``: physical DBC signals as JSON with a jsonschema, decimated to
  ``decoded_rate_hz`` (50 Hz), in their own chunks, for Foxglove / PlotJuggler; Jerboa Lab never
  reads them (it decodes the frames).
- user JSON topics, tables (Arrow IPC), attachments: the profile's DBC and calibration TOML.
- metadata records ``jerboa.recording``, ``jerboa.profile``, ``jerboa.session``.

Chunks are closed every ``chunk_s`` of frame time and every ``chunk_s`` of wall-clock time and
flushed to the OS, so ``kill -9`` loses at most the last second. Reading validates CRCs and
recovers truncated or damaged files through :mod:`jerboa_lab.ingest.mcap_recover`.
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
import threading
import time
import tomllib
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from jerboa_lab.errors import InputFormatError, TruncatedFileError
from jerboa_lab.ingest.mcap_recover import (
    _CHUNK_HEAD,
    _MSG,
    _REC,
    MAGIC,
    OP_ATTACHMENT,
    OP_ATTACHMENT_INDEX,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    OP_SUMMARY_OFFSET,
    ChunkRef,
    McapScan,
    MessageBlock,
    in_channels,
    scan_mcap,
)
from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import Profile

FORMAT_VERSION = "1"
FRAMES_TOPIC = "/jerboa/can/frames"
EVENTS_TOPIC = "/jerboa/events"
DECODED_PREFIX = "/jerboa/decoded/"
TABLES_PREFIX = "/jerboa/tables/"
FOXGLOVE_PREFIX = (
    "/jerboa/foxglove/"  # view channels (jerboa_lab.exports.foxglove): never read back
)
FRAME_BLOCK_SCHEMA = "jerboa.CanFrameBlock"
FRAME_BLOCK_ENCODING = "jerboa-frame-block-v1"
EVENT_SCHEMA = "jerboa.Event"
TABLE_SCHEMA = "jerboa.ArrowTable"
TABLE_ENCODING = "arrow-ipc-stream"

BLOCK_MAGIC = b"JFB1"
_BLOCK_HEAD = struct.Struct("<4sIII")  # magic, n, flags, reserved
BLOCK_T_DELTA = 1  # flag bit: the time column is delta-coded (uint64, wrapping)
BYTES_PER_FRAME = 8 + 4 + 1 + 1 + 8
MAX_RATIO = 64  # compression ratio beyond which a chunk's uncompressed size is not trusted up front

FRAME_BLOCK_DOC = b"""jerboa.CanFrameBlock v1 (little-endian), see docs/recording-format.md
header: char[4] magic 'JFB1'; uint32 n; uint32 flags (bit0: t delta-coded); uint32 reserved
t:      uint64[n]  IEEE float64 bit patterns of receive time, Unix seconds; if bit0, element 0 is
                   raw and element i>0 is bits[i]-bits[i-1] modulo 2^64
id:     uint32[n]  arbitration id
dlc:    uint8[n]
flags:  uint8[n]   bit0 extended, bit1 error, bit2 remote, bit3 FD, bit4 sent by this host
data:   uint8[n][8] payload, zero-padded
"""

EVENT_JSONSCHEMA = {
    "title": "jerboa.Event",
    "description": "Experiment event: GainSet, GainAck, EStop, trial markers, notes",
    "type": "object",
    "properties": {
        "t_unix_s": {"type": "number", "description": "event time, Unix seconds"},
        "kind": {
            "type": "string",
            "description": "GainSet, GainAck, EStop, TrialStart, TrialEnd, Note, ...",
        },
        "data": {"type": "object", "description": "kind-specific fields, SI units"},
    },
    "required": ["t_unix_s", "kind", "data"],
}


def _tool_version() -> str:
    from jerboa_lab import __version__

    return __version__


# ------------------------------------------------------------------------------ records


def _s(text: str) -> bytes:
    b = text.encode("utf-8")
    return struct.pack("<I", len(b)) + b


def _map(d: Mapping[str, str]) -> bytes:
    body = b"".join(_s(str(k)) + _s(str(v)) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return _REC.pack(op, len(body)) + body


def encode_frame_block(frames: FrameBatch) -> bytes:
    """One frame block (the payload of a ``/jerboa/can/frames`` message)."""
    n = len(frames)
    bits = np.ascontiguousarray(frames.t, dtype=np.float64).view(np.uint64)
    delta = np.empty(n, "<u8")
    if n:
        delta[0] = bits[0]
        np.subtract(bits[1:], bits[:-1], out=delta[1:])
    parts = [
        _BLOCK_HEAD.pack(BLOCK_MAGIC, n, BLOCK_T_DELTA, 0),
        delta.tobytes(),
        np.ascontiguousarray(frames.arb_id, "<u4").tobytes(),
        np.ascontiguousarray(frames.dlc, np.uint8).tobytes(),
        np.ascontiguousarray(frames.flags, np.uint8).tobytes(),
        np.ascontiguousarray(frames.data, np.uint8).tobytes(),
    ]
    return b"".join(parts)


def block_count(buf: Any, offset: int, length: int) -> int:
    """Frames in the block at ``buf[offset:offset+length]``; raises ValueError if malformed."""
    if length < _BLOCK_HEAD.size:
        raise ValueError("frame block shorter than its header")
    magic, n, _flags, _ = _BLOCK_HEAD.unpack_from(buf, offset)
    if magic != BLOCK_MAGIC:
        raise ValueError(f"frame block magic {magic!r}, expected {BLOCK_MAGIC!r}")
    if length != _BLOCK_HEAD.size + BYTES_PER_FRAME * n:
        raise ValueError(f"frame block of {length} bytes cannot hold {n} frames")
    return int(n)


def decode_frame_block_into(buf: Any, offset: int, length: int, out: FrameBatch, at: int) -> int:
    """Decode one frame block into ``out`` rows ``[at, at+n)``; returns n. Vectorised."""
    n = block_count(buf, offset, length)
    flags = _BLOCK_HEAD.unpack_from(buf, offset)[2]
    p = offset + _BLOCK_HEAD.size
    tb = np.frombuffer(buf, "<u8", n, p)
    dst_t = out.t[at : at + n].view(np.uint64)
    if flags & BLOCK_T_DELTA:
        np.cumsum(tb, out=dst_t)  # wraps modulo 2^64: exact inverse of the writer's differences
    else:
        dst_t[:] = tb
    p += 8 * n
    out.arb_id[at : at + n] = np.frombuffer(buf, "<u4", n, p)
    p += 4 * n
    out.dlc[at : at + n] = np.frombuffer(buf, np.uint8, n, p)
    p += n
    out.flags[at : at + n] = np.frombuffer(buf, np.uint8, n, p)
    p += n
    out.data[at : at + n] = np.frombuffer(buf, np.uint8, 8 * n, p).reshape(n, 8)
    return n


# ------------------------------------------------------------------------------ events


@dataclass
class Event:
    """A recorded experiment event (GainSet, GainAck, EStop, trial marker, note)."""

    t: float  # Unix seconds
    kind: str
    data: dict[str, Any] = field(default_factory=dict)


class _Chunk:
    """Records of one open chunk plus its message index."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.index: dict[int, list[tuple[int, int]]] = {}
        self.t0: int | None = None
        self.t1 = 0

    def add(self, cid: int, seq: int, log_ns: int, data: bytes) -> None:
        off = len(self.buf)
        self.buf += _REC.pack(OP_MESSAGE, _MSG.size + len(data))
        self.buf += _MSG.pack(cid, seq & 0xFFFFFFFF, log_ns, log_ns)
        self.buf += data
        self.index.setdefault(cid, []).append((log_ns, off))
        self.t0 = log_ns if self.t0 is None else min(self.t0, log_ns)
        self.t1 = max(self.t1, log_ns)

    def __bool__(self) -> bool:
        return bool(self.buf)


def _first_time(t: np.ndarray) -> float:
    finite = t[np.isfinite(t)]
    return float(finite.min()) if len(finite) else 0.0


def _json_default(o: Any) -> Any:
    """numpy scalars and arrays in event data become plain JSON numbers and lists."""
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _dumps(obj: Any) -> bytes:
    return json.dumps(obj, default=_json_default).encode()


def _ns(t: float) -> int:
    """Unix seconds -> MCAP log time (ns); non-finite or negative times become 0."""
    t = float(t)
    return max(int(round(t * 1e9)), 0) if np.isfinite(t) else 0


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = json.dumps(v) if not isinstance(v, str) else v
    return out


# ------------------------------------------------------------------------------ writer


class RecordingWriter:
    """Write a Jerboa Lab recording (MCAP). Thread-safe; see the module docstring for the layout.

    ``metadata`` is the session as the experimenter declares it (body, tail_mass_kg, notes, ...),
    stored as the ``jerboa.session`` metadata record. ``chunk_s`` bounds the data a crash can lose.
    ``decoded`` adds the Foxglove/PlotJuggler channels at ``decoded_rate_hz``. ``clock`` is the
    wall clock used for the per-second flush (injectable for tests).
    """

    def __init__(
        self,
        path_or_stream: str | Path | IO[bytes],
        profile: Profile,
        *,
        metadata: Mapping[str, str] = {},  # noqa: B006 - read-only default, part of the public API
        chunk_s: float = 1.0,
        compression: str = "zstd",
        decoded: bool = True,
        decoded_rate_hz: float = 50.0,
        clock: Any = time.monotonic,
    ):
        if compression not in ("zstd", "lz4", ""):
            raise ValueError(f"compression must be 'zstd', 'lz4' or '' (none), not {compression!r}")
        if not chunk_s > 0:
            raise ValueError("chunk_s must be > 0")
        self._path: Path | None = None
        if hasattr(path_or_stream, "write"):
            self._f: IO[bytes] = path_or_stream  # type: ignore[assignment]
            self._owns = False
        else:
            self._path = Path(path_or_stream)  # type: ignore[arg-type]
            self._f = self._path.open("wb")  # noqa: SIM115
            self._owns = True
        self.profile = profile
        self.chunk_s = float(chunk_s)
        self.compression = compression
        self.decoded = decoded
        self.decoded_rate_hz = float(decoded_rate_hz)
        self._clock = clock
        self._lock = threading.RLock()
        self._compress = self._compressor(compression)
        self.frames_written = 0
        self.bytes_written = 0
        self._durable = 0  # bytes_written at the last successful flush to the OS
        self._crc = 0
        self._closed = False
        self._schemas: list[bytes] = []
        self._channels: dict[str, int] = {}
        self._channel_records: list[bytes] = []
        self._seq: dict[int, int] = {}
        self._counts: dict[int, int] = {}
        self._chunk_index: list[bytes] = []
        self._attach_index: list[bytes] = []
        self._meta_index: list[bytes] = []
        self._t_start: int | None = None
        self._t_end = 0
        self._main = _Chunk()
        self._aux = _Chunk()
        self._pending: list[FrameBatch] = []
        self._pending_n = 0
        self._chunk_t0: float | None = None  # frame time that opened the current chunk
        self._chunk_wall = clock()
        self._last_bin: dict[str, int] = {}
        self._templates: dict[str, tuple[str, list[str]]] = {}

        self._write(MAGIC)
        self._write(_record(OP_HEADER, _s("") + _s(f"jerboa-lab {_tool_version()}")))
        self._frames_cid = self._channel(
            FRAMES_TOPIC,
            FRAME_BLOCK_SCHEMA,
            FRAME_BLOCK_ENCODING,
            FRAME_BLOCK_DOC,
            FRAME_BLOCK_ENCODING,
        )
        self._events_cid = self._channel(
            EVENTS_TOPIC, EVENT_SCHEMA, "jsonschema", json.dumps(EVENT_JSONSCHEMA).encode(), "json"
        )
        toml_bytes = profile.toml_bytes or profile.path.read_bytes()
        dbc_rel = str(tomllib.loads(toml_bytes.decode("utf-8"))["profile"]["dbc"])
        self._metadata(
            "jerboa.recording",
            {
                "format_version": FORMAT_VERSION,
                "tool": "jerboa-lab",
                "tool_version": _tool_version(),
                "created_unix_s": f"{time.time():.6f}",
                "frames_topic": FRAMES_TOPIC,
                "chunk_s": str(self.chunk_s),
                "decoded_rate_hz": str(self.decoded_rate_hz) if decoded else "0",
            },
        )
        prof_meta = {
            "name": profile.name,
            "hash": profile.hash,
            "description": profile.description,
            "calibration_attachment": profile.path.name,
            "dbc_attachment": dbc_rel,
        }
        prof_meta.update(
            {f"calibration.{k}": v for k, v in _flatten(tomllib.loads(toml_bytes.decode())).items()}
        )
        self._metadata("jerboa.profile", prof_meta)
        self._metadata("jerboa.session", {str(k): str(v) for k, v in metadata.items()})
        self.attach(profile.path.name, toml_bytes, "application/toml")
        self.attach(
            dbc_rel, profile.dbc_bytes or profile.dbc_path.read_bytes(), "application/x-dbc"
        )
        self._flush_os()

    # --------------------------------------------------------------------------- plumbing
    @staticmethod
    def _compressor(compression: str) -> Any:
        if compression == "zstd":
            import zstandard

            return zstandard.ZstdCompressor(level=3).compress
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.compress
        return bytes

    def _write(self, data: bytes) -> None:
        self._f.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self.bytes_written += len(data)

    def _channel(
        self, topic: str, schema_name: str, schema_enc: str, schema_data: bytes, msg_enc: str
    ) -> int:
        cid = self._channels.get(topic)
        if cid is not None:
            return cid
        sid = 0
        if schema_name:
            sid = len(self._schemas) + 1
            rec = _record(
                OP_SCHEMA,
                struct.pack("<H", sid)
                + _s(schema_name)
                + _s(schema_enc)
                + struct.pack("<I", len(schema_data))
                + schema_data,
            )
            self._schemas.append(rec)
            self._write(rec)
        cid = len(self._channels) + 1
        rec = _record(OP_CHANNEL, struct.pack("<HH", cid, sid) + _s(topic) + _s(msg_enc) + _map({}))
        self._channel_records.append(rec)
        self._channels[topic] = cid
        self._write(rec)
        return cid

    def _metadata(self, name: str, d: Mapping[str, str]) -> None:
        off = self.bytes_written
        rec = _record(OP_METADATA, _s(name) + _map(d))
        self._write(rec)
        self._meta_index.append(
            _record(OP_METADATA_INDEX, struct.pack("<QQ", off, len(rec)) + _s(name))
        )

    def _add(self, chunk: _Chunk, cid: int, log_ns: int, data: bytes) -> None:
        seq = self._seq.get(cid, 0)
        self._seq[cid] = seq + 1
        self._counts[cid] = self._counts.get(cid, 0) + 1
        chunk.add(cid, seq, log_ns, data)
        self._t_start = log_ns if self._t_start is None else min(self._t_start, log_ns)
        self._t_end = max(self._t_end, log_ns)

    def _flush_os(self) -> None:
        self._f.flush()
        self._durable = self.bytes_written

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError("recording is closed")

    def _maybe_wall_flush(self) -> None:
        if self._clock() - self._chunk_wall >= self.chunk_s:
            self._finish_chunk()

    # --------------------------------------------------------------------------- public API
    def write_frames(self, batch: FrameBatch) -> None:
        """Record frames losslessly (receive time, ID, DLC, flags, data) in arrival order."""
        with self._lock:
            self._check_open()
            n = len(batch)
            i = 0
            t = batch.t
            monotonic = n < 2 or bool(np.all(t[1:] >= t[:-1]))
            while i < n:
                if self._chunk_t0 is None:
                    self._chunk_t0 = float(t[i])
                limit = self._chunk_t0 + self.chunk_s
                if monotonic:
                    j = (
                        int(np.searchsorted(t, limit, side="left", sorter=None))
                        if t[n - 1] >= limit
                        else n
                    )
                    j = max(j, i)
                else:
                    past = np.flatnonzero(t[i:] >= limit)
                    j = i + int(past[0]) if len(past) else n
                if j == i and not self._pending:
                    j = i + 1  # a chunk holds at least one frame (even one at t = inf)
                if j > i:
                    part = batch if (i == 0 and j == n) else batch.take(slice(i, j))
                    self._pending.append(part)
                    self._pending_n += j - i
                i = j
                if i < n:
                    self._finish_chunk()
            self._maybe_wall_flush()

    def write_event(self, t: float, kind: str, data: Mapping[str, Any]) -> None:
        """Record an event (GainSet, GainAck, EStop, TrialStart/TrialEnd, Note, ...)."""
        with self._lock:
            self._check_open()
            body = _dumps({"t_unix_s": float(t), "kind": str(kind), "data": dict(data)})
            self._add(self._main, self._events_cid, _ns(t), body)
            self._maybe_wall_flush()

    def write_json(self, topic: str, t: float, obj: Mapping[str, Any]) -> None:
        """Record a JSON object on a (schemaless) JSON topic of the caller's choice."""
        with self._lock:
            self._check_open()
            reserved = topic in (FRAMES_TOPIC, EVENTS_TOPIC) or topic.startswith(
                (DECODED_PREFIX, TABLES_PREFIX)
            )
            if reserved:
                raise ValueError(f"topic {topic!r} is reserved by the recording format")
            cid = self._channel(topic, "", "", b"", "json")
            self._add(self._main, cid, _ns(t), _dumps(dict(obj)))
            self._maybe_wall_flush()

    def write_message(
        self,
        topic: str,
        log_time_ns: int,
        data: bytes,
        *,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
    ) -> None:
        """Record one message of a view channel under ``FOXGLOVE_PREFIX`` (the Foxglove-native
        channels). They go to the side chunks, which reading a recording skips undecompressed."""
        with self._lock:
            self._check_open()
            if not topic.startswith(FOXGLOVE_PREFIX):
                raise ValueError(f"view channels live under {FOXGLOVE_PREFIX}, not {topic!r}")
            cid = self._channel(topic, schema_name, schema_encoding, schema_data, message_encoding)
            self._add(self._aux, cid, int(log_time_ns), bytes(data))
            self._maybe_wall_flush()

    def write_table(self, topic: str, table: Any) -> None:
        """Record a pandas DataFrame (e.g. the simulator's ground-truth stride table), lossless."""
        import pyarrow as pa

        with self._lock:
            self._check_open()
            tab = pa.Table.from_pandas(table, preserve_index=True)
            sink = pa.BufferOutputStream()
            with pa.ipc.new_stream(sink, tab.schema) as w:
                w.write_table(tab)
            payload = sink.getvalue().to_pybytes()
            name = topic if topic.startswith(TABLES_PREFIX) else TABLES_PREFIX + topic.lstrip("/")
            cid = self._channel(
                name, TABLE_SCHEMA, "", b"Apache Arrow IPC stream of one table", TABLE_ENCODING
            )
            t_ns = self._t_end or _ns(time.time())
            self._add(self._main, cid, t_ns, payload)
            self._finish_chunk()

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        """Store a file (DBC, calibration, notes, ...) as an MCAP attachment, written at once."""
        with self._lock:
            self._check_open()
            now = _ns(time.time())
            body = (
                struct.pack("<QQ", now, now)
                + _s(name)
                + _s(media_type)
                + struct.pack("<Q", len(data))
                + data
            )
            body += struct.pack("<I", zlib.crc32(body))
            off = self.bytes_written
            self._write(_record(OP_ATTACHMENT, body))
            self._attach_index.append(
                _record(
                    OP_ATTACHMENT_INDEX,
                    struct.pack("<QQQQQ", off, 9 + len(body), now, now, len(data))
                    + _s(name)
                    + _s(media_type),
                )
            )
            self._flush_os()

    def flush(self) -> None:
        """Close the open chunk now and hand it to the OS (the recorder may call this on a timer)."""
        with self._lock:
            if not self._closed:
                self._finish_chunk()

    def flush_if_due(self) -> bool:
        """Close the open chunk if it was opened ``chunk_s`` of wall-clock time ago; True if so.

        The recorder calls this on a timer, so a bus that goes silent still gets its last frames
        to disk within ``chunk_s`` (the check in the write calls only runs when data arrives).
        A chunk's wall-clock age counts from the first call that saw it holding data.
        """
        with self._lock:
            if self._closed:
                return False
            if not (self._pending or self._main or self._aux):
                self._chunk_wall = self._clock()
                return False
            if self._clock() - self._chunk_wall >= self.chunk_s:
                self._finish_chunk()
                return True
            return False

    def abandon(self) -> None:
        """Close the file after a failed write, keeping only what reached the OS intact.

        Nothing more is written (on a full disk the summary could not be); the file is cut back
        to the end of the last chunk that was flushed whole, so it reads as a recording that
        ended there (``truncated=True``) with every complete chunk, instead of one ending in
        the half of a record the failed write left.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if not self._owns:
                return
            with contextlib.suppress(OSError, ValueError):
                os.ftruncate(self._f.fileno(), self._durable)
            with contextlib.suppress(OSError, ValueError):
                self._f.close()  # may flush (part of) the buffer once more: cut again below
            if self._path is not None:
                with contextlib.suppress(OSError):
                    os.truncate(self._path, self._durable)

    def close(self) -> None:
        """Write the last chunk, the summary and the footer."""
        with self._lock:
            if self._closed:
                return
            self._finish_chunk()
            self._write(_record(OP_DATA_END, struct.pack("<I", self._crc)))
            self._write_summary()
            self._f.flush()
            if self._owns:
                self._f.close()
            self._closed = True

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --------------------------------------------------------------------------- chunks
    def _finish_chunk(self) -> None:
        if self._pending:
            frames = FrameBatch.concat(self._pending)
            self._pending, self._pending_n = [], 0
            self._add(
                self._main, self._frames_cid, _ns(_first_time(frames.t)), encode_frame_block(frames)
            )
            self.frames_written += len(frames)
            if self.decoded:
                self._decoded_messages(frames)
        for chunk in (self._main, self._aux):
            if chunk:
                self._write_chunk(chunk)
        self._main, self._aux = _Chunk(), _Chunk()
        self._chunk_t0 = None
        self._chunk_wall = self._clock()
        self._flush_os()

    def _write_chunk(self, c: _Chunk) -> None:
        records = bytes(c.buf)
        comp = self._compress(records) if self.compression else records
        body = (
            _CHUNK_HEAD.pack(c.t0 or 0, c.t1, len(records), zlib.crc32(records))
            + _s(self.compression)
            + struct.pack("<Q", len(comp))
            + comp
        )
        chunk_off = self.bytes_written
        self._write(_record(OP_CHUNK, body))
        chunk_len = self.bytes_written - chunk_off
        mi_start = self.bytes_written
        offsets: dict[int, int] = {}
        for cid, entries in sorted(c.index.items()):
            entries.sort()
            arr = struct.pack(f"<{2 * len(entries)}Q", *(x for e in entries for x in e))
            offsets[cid] = self.bytes_written
            self._write(_record(OP_MESSAGE_INDEX, struct.pack("<HI", cid, len(arr)) + arr))
        mi_len = self.bytes_written - mi_start
        omap = b"".join(struct.pack("<HQ", k, v) for k, v in offsets.items())
        self._chunk_index.append(
            _record(
                OP_CHUNK_INDEX,
                struct.pack("<QQQQ", c.t0 or 0, c.t1, chunk_off, chunk_len)
                + struct.pack("<I", len(omap))
                + omap
                + struct.pack("<Q", mi_len)
                + _s(self.compression)
                + struct.pack("<QQ", len(comp), len(records)),
            )
        )

    def _decoded_messages(self, frames: FrameBatch) -> None:
        """Physical DBC signals for plotting tools, decimated to ``decoded_rate_hz`` per message."""
        codec = self.profile.codec
        split = codec.split(frames)
        rate = self.decoded_rate_hz
        for name, (tf, data) in split.by_name.items():
            fin = np.isfinite(tf)
            if not fin.all():
                tf, data = tf[fin], data[fin]
            if not len(tf):
                continue
            b = np.floor(tf * rate).astype(np.int64)
            keep = np.empty(len(b), bool)
            keep[0] = b[0] != self._last_bin.get(name)
            keep[1:] = b[1:] != b[:-1]
            self._last_bin[name] = int(b[-1])
            if not keep.any():
                continue
            tk = tf[keep]
            phys = codec.decode(name, data[keep])
            template, sigs = self._template(name)
            cid = self._channels[DECODED_PREFIX + name]
            vals = np.column_stack([tk] + [phys[s] for s in sigs])
            finite = np.isfinite(vals).all(axis=1)
            for row, ok, t in zip(vals.tolist(), finite.tolist(), tk.tolist(), strict=True):
                if ok:
                    body = (template % tuple(row)).encode()
                else:
                    body = json.dumps(
                        {
                            "t_unix_s": row[0],
                            **{
                                s: (v if np.isfinite(v) else None)
                                for s, v in zip(sigs, row[1:], strict=True)
                            },
                        }
                    ).encode()
                self._add(self._aux, cid, _ns(t), body)

    def _template(self, name: str) -> tuple[str, list[str]]:
        got = self._templates.get(name)
        if got is not None:
            return got
        lay = self.profile.codec.messages[name]
        sigs = list(lay.signals)
        props: dict[str, Any] = {
            "t_unix_s": {"type": "number", "description": "frame receive time, Unix seconds"}
        }
        for s in sigs:
            unit = lay.signals[s].unit
            props[s] = {
                "type": ["number", "null"],
                "description": f"{name}.{s}" + (f" [{unit}]" if unit else ""),
            }
        schema = {
            "title": f"jerboa.decoded.{name}",
            "type": "object",
            "properties": props,
            "required": list(props),
        }
        self._channel(
            DECODED_PREFIX + name,
            f"jerboa.decoded.{name}",
            "jsonschema",
            json.dumps(schema).encode(),
            "json",
        )
        template = '{"t_unix_s":%.9f' + "".join(f',"{s}":%.10g' for s in sigs) + "}"
        self._templates[name] = (template, sigs)
        return template, sigs

    # --------------------------------------------------------------------------- summary
    def _write_summary(self) -> None:
        summary_start = self.bytes_written
        self._crc = 0  # from here on the running CRC is the summary CRC
        groups: list[tuple[int, int, int]] = []

        def group(op: int, records: list[bytes]) -> None:
            if not records:
                return
            start = self.bytes_written
            for r in records:
                self._write(r)
            groups.append((op, start, self.bytes_written - start))

        group(OP_SCHEMA, self._schemas)
        group(OP_CHANNEL, self._channel_records)
        cmap = b"".join(struct.pack("<HQ", k, v) for k, v in sorted(self._counts.items()))
        stats = _record(
            OP_STATISTICS,
            struct.pack(
                "<QHIIIIQQ",
                sum(self._counts.values()),
                len(self._schemas),
                len(self._channel_records),
                len(self._attach_index),
                len(self._meta_index),
                len(self._chunk_index),
                self._t_start or 0,
                self._t_end,
            )
            + struct.pack("<I", len(cmap))
            + cmap,
        )
        group(OP_STATISTICS, [stats])
        group(OP_CHUNK_INDEX, self._chunk_index)
        group(OP_ATTACHMENT_INDEX, self._attach_index)
        group(OP_METADATA_INDEX, self._meta_index)
        offsets_start = self.bytes_written
        for op, start, length in groups:
            self._write(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, start, length)))
        self._write(_REC.pack(OP_FOOTER, 20) + struct.pack("<QQ", summary_start, offsets_start))
        self._write(struct.pack("<I", self._crc) + MAGIC)


# ------------------------------------------------------------------------------ reader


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
    toml_name, dbc_name = pm.get("calibration_attachment", ""), pm.get("dbc_attachment", "")
    missing = [n for n in (toml_name, dbc_name) if n not in attachments]
    if missing:
        raise InputFormatError(
            f"{source}: profile attachment(s) {missing} missing (damaged file?): pass a profile explicitly"
        )
    rel = Path(dbc_name)
    if rel.is_absolute() or Path(toml_name).name != toml_name or not toml_name:
        raise InputFormatError(
            f"{source}: the embedded profile cannot be rebuilt from attachments {toml_name!r} and "
            f"{dbc_name!r} (absolute DBC path): pass a profile explicitly"
        )
    key = pm.get("hash") or f"{zlib.crc32(attachments[toml_name] + attachments[dbc_name]):08x}"
    root = (
        Path(tempfile.gettempdir()) / "jerboa-lab-profiles" / "".join(c for c in key if c.isalnum())
    )
    # The TOML names its DBC relative to itself ("x.dbc", "dbc/x.dbc", "../dbc/x.dbc"); the
    # bytes must stay unchanged (they are hashed), so the TOML goes deep enough for "..".
    ups = sum(1 for part in rel.parts if part == "..")
    toml_dir = root.joinpath(*(["p"] * ups))
    dbc_path = (toml_dir / rel).resolve()
    if not dbc_path.is_relative_to(root.resolve()):
        raise InputFormatError(f"{source}: unsafe DBC attachment name {dbc_name!r}")
    for dst, name in ((toml_dir / toml_name, toml_name), (dbc_path, dbc_name)):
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


def progress_bar(enabled: bool, total: int, desc: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="B", unit_scale=True, desc=desc, leave=False)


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


def read_mcap(
    path: Any, *, profile: Any = None, mapping: Any = None, progress: bool = False
) -> Any:
    """Any MCAP (ours, third-party frames, or decoded signals via ``mapping``): see mcap_thirdparty."""
    from jerboa_lab.ingest.mcap_thirdparty import read_mcap as _read

    return _read(path, profile=profile, mapping=mapping, progress=progress)
