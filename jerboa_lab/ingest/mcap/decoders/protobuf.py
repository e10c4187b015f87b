"""Protobuf CAN frames: a minimal wire-format decoder driven by the channel's FileDescriptorSet."""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from jerboa_lab.ingest.mcap.decoders.framedicts import (
    ERR_KEYS,
    EXT_KEYS,
    ID_KEYS,
    RTR_KEYS,
    T_KEYS,
    frames_from_dicts,
    per_message,
)
from jerboa_lab.ingest.mcap.scan import ChannelRec, MessageBlock, SchemaRec
from jerboa_lab.model.frames import FrameBatch, FrameFlags


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        if pos >= len(buf):
            raise ValueError("varint runs past the end of the message")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise ValueError("varint longer than 10 bytes")


def pb_fields(buf: bytes) -> Iterable[tuple[int, int, Any]]:
    """(field number, wire type, raw value) of a protobuf message; values are int or bytes."""
    pos, n = 0, len(buf)
    while pos < n:
        key, pos = _varint(buf, pos)
        fno, wt = key >> 3, key & 7
        if wt == 0:
            v, pos = _varint(buf, pos)
        elif wt == 1:
            if pos + 8 > n:
                raise ValueError("fixed64 runs past the end")
            v, pos = buf[pos : pos + 8], pos + 8
        elif wt == 2:
            ln, pos = _varint(buf, pos)
            if pos + ln > n:
                raise ValueError("length-delimited field runs past the end")
            v, pos = buf[pos : pos + ln], pos + ln
        elif wt == 5:
            if pos + 4 > n:
                raise ValueError("fixed32 runs past the end")
            v, pos = buf[pos : pos + 4], pos + 4
        else:
            raise ValueError(f"unsupported wire type {wt} (field {fno})")
        yield fno, wt, v


# FieldDescriptorProto.type values
_PB_DOUBLE, _PB_FLOAT, _PB_INT64, _PB_UINT64, _PB_INT32, _PB_FIXED64, _PB_FIXED32, _PB_BOOL = range(
    1, 9
)
_PB_STRING, _PB_GROUP, _PB_MESSAGE, _PB_BYTES, _PB_UINT32, _PB_ENUM = range(9, 15)
_PB_SFIXED32, _PB_SFIXED64, _PB_SINT32, _PB_SINT64 = range(15, 19)
_PB_FIXED = {
    _PB_DOUBLE: "<d",
    _PB_FIXED64: "<Q",
    _PB_SFIXED64: "<q",
    _PB_FLOAT: "<f",
    _PB_FIXED32: "<I",
    _PB_SFIXED32: "<i",
}


@dataclass(frozen=True)
class PbField:
    name: str
    number: int
    type: int
    repeated: bool
    type_name: str  # fully qualified, leading dot, for messages/enums


class ProtoSchema:
    """Message types of a FileDescriptorSet, decoded with a minimal wire-format reader."""

    def __init__(self, fds: bytes):
        self.messages: dict[str, dict[int, PbField]] = {}
        for fno, _wt, file_b in pb_fields(fds):
            if fno == 1:
                self._file(file_b)

    def _file(self, b: bytes) -> None:
        pkg = ""
        msgs: list[bytes] = []
        for fno, _wt, v in pb_fields(b):
            if fno == 2:
                pkg = v.decode()
            elif fno == 4:
                msgs.append(v)
        for m in msgs:
            self._message(m, "." + pkg if pkg else "")

    def _message(self, b: bytes, scope: str) -> None:
        name = ""
        fields: list[PbField] = []
        nested: list[bytes] = []
        for fno, _wt, v in pb_fields(b):
            if fno == 1:
                name = v.decode()
            elif fno == 2:
                fields.append(self._field(v))
            elif fno == 3:
                nested.append(v)
        full = f"{scope}.{name}"
        self.messages[full] = {f.number: f for f in fields}
        for n in nested:
            self._message(n, full)

    @staticmethod
    def _field(b: bytes) -> PbField:
        name, number, label, typ, tname = "", 0, 1, 0, ""
        for fno, _wt, v in pb_fields(b):
            if fno == 1:
                name = v.decode()
            elif fno == 3:
                number = v
            elif fno == 4:
                label = v
            elif fno == 5:
                typ = v
            elif fno == 6:
                tname = v.decode()
        return PbField(name, number, typ, label == 3, tname)

    def resolve(self, name: str) -> str:
        full = name if name.startswith(".") else "." + name
        if full not in self.messages:
            raise KeyError(f"message type {name!r} not in the schema's FileDescriptorSet")
        return full

    def decode(self, buf: bytes, type_name: str) -> dict[str, Any]:
        """A message as a dict (proto3 defaults for absent scalars, lists for repeated fields)."""
        spec = self.messages[type_name]
        out: dict[str, Any] = {}
        for fno, wt, raw in pb_fields(buf):
            f = spec.get(fno)
            if f is None:
                continue  # unknown field: skipped, as protobuf does
            if f.repeated and wt == 2 and f.type not in (_PB_STRING, _PB_BYTES, _PB_MESSAGE):
                vals = self._packed(raw, f.type)
                out.setdefault(f.name, []).extend(vals)
                continue
            v = self._scalar(raw, f)
            if f.repeated:
                out.setdefault(f.name, []).append(v)
            else:
                out[f.name] = v
        for f in spec.values():
            if f.name not in out:
                out[f.name] = [] if f.repeated else _pb_default(f)
        return out

    def _scalar(self, raw: Any, f: PbField) -> Any:
        t = f.type
        if t in _PB_FIXED:
            return struct.unpack(_PB_FIXED[t], raw)[0]
        if t in (_PB_INT64, _PB_INT32, _PB_ENUM):
            return raw - (1 << 64) if raw >= 1 << 63 else raw
        if t in (_PB_UINT64, _PB_UINT32):
            return raw
        if t == _PB_BOOL:
            return bool(raw)
        if t in (_PB_SINT32, _PB_SINT64):
            return (raw >> 1) ^ -(raw & 1)
        if t == _PB_STRING:
            return bytes(raw).decode("utf-8")
        if t == _PB_BYTES:
            return bytes(raw)
        if t == _PB_MESSAGE:
            return self.decode(bytes(raw), f.type_name)
        raise ValueError(f"unsupported protobuf field type {t} ({f.name})")

    def _packed(self, raw: bytes, t: int) -> list[Any]:
        if t in _PB_FIXED:
            fmt = _PB_FIXED[t]
            size = struct.calcsize(fmt)
            return [x[0] for x in struct.iter_unpack(fmt, raw[: len(raw) // size * size])]
        out, pos = [], 0
        f = PbField("", 0, t, False, "")
        while pos < len(raw):
            v, pos = _varint(raw, pos)
            out.append(self._scalar(v, f))
        return out


def _pb_default(f: PbField) -> Any:
    if f.type == _PB_STRING:
        return ""
    if f.type == _PB_BYTES:
        return b""
    if f.type == _PB_MESSAGE:
        return None
    if f.type == _PB_BOOL:
        return False
    return 0.0 if f.type in (_PB_DOUBLE, _PB_FLOAT) else 0


MAX_PB_TEMPLATES = 32  # layouts tried per message length before the per-message decoder


@dataclass(frozen=True)
class _Slot:
    """Where one field sits in a protobuf message whose layout repeats (a template)."""

    path: tuple[str, ...]
    field: PbField
    wire: int
    tag_off: int  # tag (and length prefix) bytes: tag_off .. val_off
    val_off: int
    val_len: int


def _pb_template(
    ps: ProtoSchema, tname: str, buf: bytes, base: int = 0, path: tuple[str, ...] = ()
) -> list[_Slot] | None:
    """The field layout of one message, or None if it cannot serve as a template."""
    spec = ps.messages[tname]
    slots: list[_Slot] = []
    pos, n = 0, len(buf)
    seen: set[int] = set()
    while pos < n:
        tag_off = pos
        key, pos = _varint(buf, pos)
        fno, wt = key >> 3, key & 7
        f = spec.get(fno)
        if wt == 2:
            ln, pos = _varint(buf, pos)
        else:
            ln = {0: 0, 1: 8, 5: 4}.get(wt, -1)
            if ln < 0:
                return None
            if wt == 0:
                end = pos
                while end < n and buf[end] & 0x80:
                    end += 1
                ln = end + 1 - pos
        if f is None or f.repeated or fno in seen or pos + ln > n:
            return None  # unknown, repeated or duplicated fields: the generic decoder handles them
        seen.add(fno)
        if f.type == _PB_MESSAGE:
            slots.append(
                _Slot(path + (f.name,), f, wt, base + tag_off, base + pos, 0)
            )  # prefix only
            sub = _pb_template(ps, f.type_name, buf[pos : pos + ln], base + pos, path + (f.name,))
            if sub is None:
                return None
            slots.extend(sub)
        else:
            slots.append(_Slot(path + (f.name,), f, wt, base + tag_off, base + pos, ln))
        pos += ln
    return slots


def _pb_column(m: np.ndarray, s: _Slot) -> np.ndarray:
    """One field of every row, vectorised (the rows share the template's layout)."""
    cols = m[:, s.val_off : s.val_off + s.val_len]
    t = s.field.type
    if s.wire == 0:
        v = np.zeros(len(m), np.uint64)
        for j in range(s.val_len):
            v |= (cols[:, j] & 0x7F).astype(np.uint64) << np.uint64(7 * j)
        if t in (_PB_SINT32, _PB_SINT64):
            return (v >> np.uint64(1)).astype(np.int64) ^ -(v & np.uint64(1)).astype(np.int64)
        if t in (_PB_INT32, _PB_INT64, _PB_ENUM):
            return v.view(np.int64)
        return v
    if s.wire in (1, 5):
        return np.ascontiguousarray(cols).view(_PB_FIXED[t])[:, 0]
    return cols


def pb_frames_fast(
    ps: ProtoSchema, tname: str, blk: MessageBlock
) -> tuple[list[FrameBatch], list[np.ndarray], np.ndarray]:
    """Protobuf frame messages decoded by layout templates: (batches, their rows, rows left over).

    Messages of equal length whose tags, length prefixes and varint shapes all match the first
    one share its layout, so every field is a column of the byte matrix: no Python per message.
    Anything else (repeated or unknown fields, differing layouts) is left to the generic decoder.
    """
    out: list[FrameBatch] = []
    rows_out: list[np.ndarray] = []
    left: list[np.ndarray] = []
    lengths = blk.length
    for ln in np.unique(lengths).tolist():
        rows = np.flatnonzero(lengths == ln)
        sub = blk.select(rows)
        m = sub.matrix(int(ln))
        pending = np.arange(len(m))
        for _ in range(MAX_PB_TEMPLATES):  # each try takes the first unmatched message as template
            if not len(pending):
                break
            first = m[pending[0]]
            try:
                slots = _pb_template(ps, tname, first.tobytes())
            except ValueError:
                slots = None
            mp = m[pending]
            ok = np.zeros(len(mp), bool)
            if slots:
                ok[:] = True
                for s in slots:
                    ok &= (mp[:, s.tag_off : s.val_off] == first[s.tag_off : s.val_off]).all(axis=1)
                    if s.wire == 0:
                        pat = first[s.val_off : s.val_off + s.val_len] & 0x80
                        got = mp[:, s.val_off : s.val_off + s.val_len] & 0x80
                        ok &= (got == pat).all(axis=1)
                fb = _frames_from_slots(slots, mp[ok], sub.log_time[pending[ok]])
                if fb is None:
                    ok[:] = False
                else:
                    out.append(fb)
                    rows_out.append(rows[pending[ok]])
            if not ok.any():  # no usable template: this message goes to the generic decoder
                ok[0] = True
                left.append(rows[pending[:1]])
            pending = pending[~ok]
        left.append(rows[pending])
    rest = np.sort(np.concatenate(left)) if left else np.empty(0, np.int64)
    return out, rows_out, rest


def _frames_from_slots(
    slots: list[_Slot], m: np.ndarray, log_time: np.ndarray
) -> FrameBatch | None:
    by = {".".join(s.path): s for s in slots if s.field.type != _PB_MESSAGE}
    n = len(m)
    id_key = next((k for k in ID_KEYS if k in by), None)
    if id_key is None or "data" not in by or by["data"].field.type not in (_PB_BYTES, _PB_STRING):
        return None
    data_len = by["data"].val_len
    if data_len > 8:
        return None
    data = np.zeros((n, 8), np.uint8)
    data[:, :data_len] = _pb_column(m, by["data"])
    t = log_time.astype(np.float64) * 1e-9
    for tk in T_KEYS:
        sec = next((by[f"{tk}.{a}"] for a in ("seconds", "sec", "secs") if f"{tk}.{a}" in by), None)
        if sec is not None:
            ns = next(
                (
                    by[f"{tk}.{a}"]
                    for a in ("nanos", "nanosec", "nsec", "nsecs")
                    if f"{tk}.{a}" in by
                ),
                None,
            )
            t = _pb_column(m, sec).astype(np.float64)
            if ns is not None:
                t = t + _pb_column(m, ns).astype(np.float64) * 1e-9
            break
        if tk in by and by[tk].field.type in (_PB_DOUBLE, _PB_FLOAT):
            t = _pb_column(m, by[tk]).astype(np.float64)
            break
        if any(k.startswith(tk + ".") for k in by) or tk in by:
            return None  # a time layout the template does not know: generic path
    fl = np.zeros(n, np.uint8)
    for keys, bit in (
        (EXT_KEYS, FrameFlags.EXTENDED),
        (ERR_KEYS, FrameFlags.ERROR),
        (RTR_KEYS, FrameFlags.REMOTE),
    ):
        k = next((k for k in keys if k in by), None)
        if k is not None:
            fl |= np.where(_pb_column(m, by[k]) != 0, np.uint8(bit), np.uint8(0))
    dlc = (
        _pb_column(m, by["dlc"]).astype(np.uint8) if "dlc" in by else np.full(n, data_len, np.uint8)
    )
    ids = _pb_column(m, by[id_key]).astype(np.uint32)
    return FrameBatch(t, ids, dlc, data, fl)


def _pb_varint(v: int) -> bytes:
    v &= (1 << 64) - 1
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        out.append(b | (0x80 if v else 0))
        if not v:
            return bytes(out)


def _pb_key(no: int, wt: int) -> bytes:
    return _pb_varint(no << 3 | wt)


def _pb_bytes(no: int, b: bytes) -> bytes:
    return _pb_key(no, 2) + _pb_varint(len(b)) + b


def _pb_fielddesc(name: str, number: int, typ: int, type_name: str = "") -> bytes:
    b = _pb_bytes(1, name.encode()) + _pb_key(3, 0) + _pb_varint(number)
    b += _pb_key(4, 0) + _pb_varint(1) + _pb_key(5, 0) + _pb_varint(typ)
    return b + (_pb_bytes(6, type_name.encode()) if type_name else b"")


def _pb_file(
    name: str, package: str, message: str, fields: list[bytes], deps: tuple[str, ...] = ()
) -> bytes:
    msg = _pb_bytes(1, message.encode()) + b"".join(_pb_bytes(2, f) for f in fields)
    head = _pb_bytes(1, name.encode()) + _pb_bytes(2, package.encode())
    return head + b"".join(_pb_bytes(3, d.encode()) for d in deps) + _pb_bytes(4, msg)


PROTO_FRAME_NAME = "jerboa.CanFrame"
PROTO_FRAME_FDS = _pb_bytes(
    1,
    _pb_file(
        "google/protobuf/timestamp.proto",
        "google.protobuf",
        "Timestamp",
        [_pb_fielddesc("seconds", 1, _PB_INT64), _pb_fielddesc("nanos", 2, _PB_INT32)],
    ),
) + _pb_bytes(
    1,
    _pb_file(
        "jerboa/can_frame.proto",
        "jerboa",
        "CanFrame",
        [
            _pb_fielddesc("timestamp", 1, _PB_MESSAGE, ".google.protobuf.Timestamp"),
            _pb_fielddesc("id", 2, _PB_UINT32),
            _pb_fielddesc("data", 3, _PB_BYTES),
            _pb_fielddesc("dlc", 4, _PB_UINT32),
            _pb_fielddesc("is_extended", 5, _PB_BOOL),
            _pb_fielddesc("is_error", 6, _PB_BOOL),
            _pb_fielddesc("is_rtr", 7, _PB_BOOL),
        ],
        deps=("google/protobuf/timestamp.proto",),  # so protobuf's own descriptor pool loads it
    ),
)
"""FileDescriptorSet of the documented protobuf frame schema (docs/recording-format.md)."""


def encode_protobuf_frame(t: float, arb_id: int, data: bytes, *, flags: int = 0) -> bytes:
    """One ``jerboa.CanFrame`` protobuf message (for exports, examples and benchmarks)."""
    sec = int(np.floor(t))
    nanos = min(int(round((t - sec) * 1e9)), 999_999_999)
    ts = _pb_key(1, 0) + _pb_varint(sec) + _pb_key(2, 0) + _pb_varint(nanos)
    out = _pb_bytes(1, ts) + _pb_key(2, 0) + _pb_varint(arb_id) + _pb_bytes(3, bytes(data))
    for no, bit in ((5, FrameFlags.EXTENDED), (6, FrameFlags.ERROR), (7, FrameFlags.REMOTE)):
        if flags & bit:
            out += _pb_key(no, 0) + b"\x01"
    return out


# ------------------------------------------------------------------------------ decoders

ENCODING = "protobuf"


class ProtobufFrameDecoder:
    """Protobuf CAN frame messages: shared byte layouts as columns, the rest one by one."""

    role = "protobuf-frame"

    def __init__(self, topic: str, ps: ProtoSchema, type_name: str):
        self.topic, self.ps, self.type_name = topic, ps, type_name
        self.dicts = per_message(lambda b: ps.decode(b, type_name))

    def __call__(self, blk: MessageBlock, problems: list[str]) -> FrameBatch:
        parts, rows, rest = pb_frames_fast(self.ps, self.type_name, blk)
        if len(rest):
            slow, good = frames_from_dicts(
                self.dicts(blk.select(rest)), blk.select(rest), self.topic, problems
            )
            parts.append(slow)
            rows.append(rest[good])
        fb = FrameBatch.concat(parts)
        if len(parts) > 1:
            fb = fb.take(np.argsort(np.concatenate(rows), kind="stable"))  # file order
        return fb


def _schema(schema: SchemaRec) -> tuple[ProtoSchema, str]:
    ps = ProtoSchema(schema.data)
    return ps, ps.resolve(schema.name)


def frame_decoder(
    channel: ChannelRec, schema: SchemaRec | None, sample: bytes
) -> ProtobufFrameDecoder | None:
    """A frame decoder for a message type with ``id`` and ``data`` fields; raises ValueError or
    KeyError for a FileDescriptorSet that does not parse."""
    if schema is None:
        return None
    ps, tname = _schema(schema)
    names = {f.name for f in ps.messages[tname].values()}
    if names & set(ID_KEYS) and "data" in names:
        return ProtobufFrameDecoder(channel.topic, ps, tname)
    return None


def message_decoder(schema: SchemaRec | None) -> Callable[[MessageBlock], list[Any]] | None:
    """Messages as dicts through the schema's FileDescriptorSet (mapped signals)."""
    if schema is None:
        return None
    ps, tname = _schema(schema)
    return per_message(lambda b: ps.decode(b, tname))
