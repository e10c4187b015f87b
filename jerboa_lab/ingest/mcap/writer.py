"""RecordingWriter: our recording format written as MCAP, chunked by time, crash-safe.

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
recovers truncated or damaged files (:mod:`jerboa_lab.ingest.mcap.scan`, :mod:`.recover`).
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
from pathlib import Path
from typing import IO, Any

import numpy as np

from jerboa_lab.ingest.bodyparams import flatten_keys
from jerboa_lab.ingest.mcap.channels import (
    DECODED_PREFIX,
    EVENT_JSONSCHEMA,
    EVENT_SCHEMA,
    EVENTS_TOPIC,
    FORMAT_VERSION,
    FOXGLOVE_PREFIX,
    FRAMES_TOPIC,
    TABLE_ENCODING,
    TABLE_SCHEMA,
    TABLES_PREFIX,
)
from jerboa_lab.ingest.mcap.decoders.frameblock import (
    FRAME_BLOCK_DOC,
    FRAME_BLOCK_ENCODING,
    FRAME_BLOCK_SCHEMA,
    encode_frame_block,
)
from jerboa_lab.ingest.mcap.records import (
    CHUNK_HEAD,
    MAGIC,
    MSG,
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
    REC,
)
from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import Profile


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
    return REC.pack(op, len(body)) + body


class _Chunk:
    """Records of one open chunk plus its message index."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.index: dict[int, list[tuple[int, int]]] = {}
        self.t0: int | None = None
        self.t1 = 0

    def add(self, cid: int, seq: int, log_ns: int, data: bytes) -> None:
        off = len(self.buf)
        self.buf += REC.pack(OP_MESSAGE, MSG.size + len(data))
        self.buf += MSG.pack(cid, seq & 0xFFFFFFFF, log_ns, log_ns)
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


def _flatten(d: Mapping[str, Any]) -> dict[str, str]:
    """Dotted keys with string values (MCAP metadata holds strings; others as JSON)."""
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in flatten_keys(d).items()}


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
        # one attachment per DBC file, named as the TOML names it (a list for several files)
        dbc_v = tomllib.loads(toml_bytes.decode("utf-8"))["profile"]["dbc"]
        dbc_rels = [str(x) for x in dbc_v] if isinstance(dbc_v, list) else [str(dbc_v)]
        dbc_blobs = _dbc_blobs(profile, len(dbc_rels))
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
            "dbc_attachment": dbc_rels[0],
            **({"dbc_attachments": json.dumps(dbc_rels)} if len(dbc_rels) > 1 else {}),
        }
        prof_meta.update(
            {f"calibration.{k}": v for k, v in _flatten(tomllib.loads(toml_bytes.decode())).items()}
        )
        self._metadata("jerboa.profile", prof_meta)
        self._metadata("jerboa.session", {str(k): str(v) for k, v in metadata.items()})
        self.attach(profile.path.name, toml_bytes, "application/toml")
        for rel, blob in zip(dbc_rels, dbc_blobs, strict=True):
            self.attach(rel, blob, "application/x-dbc")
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

    def write_view_message(self, m: Any) -> None:
        """:meth:`write_message` of a message that carries its channel: ``m.channel`` (topic and
        schema), ``m.log_time_ns`` and ``m.data`` (the Foxglove exporter's messages)."""
        c = m.channel
        self.write_message(
            c.topic,
            m.log_time_ns,
            m.data,
            schema_name=c.schema_name,
            schema_encoding=c.schema_encoding,
            schema_data=c.schema_data,
            message_encoding=c.message_encoding,
        )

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
            CHUNK_HEAD.pack(c.t0 or 0, c.t1, len(records), zlib.crc32(records))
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
        self._write(REC.pack(OP_FOOTER, 20) + struct.pack("<QQ", summary_start, offsets_start))
        self._write(struct.pack("<I", self._crc) + MAGIC)


def _dbc_blobs(profile: Any, n: int) -> list[bytes]:
    """The bytes of each of the profile's ``n`` DBC files, as loaded (``dbc_bytes`` joins them
    with NUL, which no DBC text holds), so the attachments hash to the recorded profile hash."""
    if profile.dbc_bytes:
        blobs = profile.dbc_bytes.split(b"\0")
        if len(blobs) == n:
            return blobs
    paths = tuple(profile.dbc_paths) or (profile.dbc_path,)
    return [Path(p).read_bytes() for p in paths]
