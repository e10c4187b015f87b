"""Any MCAP into frames or telemetry: our recordings, third-party CAN frames, mapped signals.

Recognised CAN frame channels (one message per frame):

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

import base64
import json
import re
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jerboa_lab.errors import ConfigError, InputFormatError, TruncatedFileError
from jerboa_lab.ingest.mapping import SignalMapping, as_seconds, get_field, load_mapping
from jerboa_lab.ingest.mcap_recover import ChannelRec, McapScan, MessageBlock, SchemaRec, scan_mcap
from jerboa_lab.model.frames import FrameBatch, FrameFlags

ROS2_FRAME_SCHEMAS = ("can_msgs/msg/Frame", "can_msgs/Frame")
ROS2_FDFRAME_SCHEMAS = (
    "can_msgs/msg/FdFrame",
    "can_msgs/FdFrame",
    "ros2_socketcan_msgs/msg/FdFrame",
    "ros2_socketcan_msgs/FdFrame",
)
"""CAN FD frames (``header``, ``id``, ``is_extended``, ``is_error``, ``len``, ``uint8[] data``);
read through the schema's own definition, one message at a time."""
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


# ====================================================================================== protobuf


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
    id_key = next((k for k in _ID_KEYS if k in by), None)
    if id_key is None or "data" not in by or by["data"].field.type not in (_PB_BYTES, _PB_STRING):
        return None
    data_len = by["data"].val_len
    if data_len > 8:
        return None
    data = np.zeros((n, 8), np.uint8)
    data[:, :data_len] = _pb_column(m, by["data"])
    t = log_time.astype(np.float64) * 1e-9
    for tk in _T_KEYS:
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
        (_EXT_KEYS, FrameFlags.EXTENDED),
        (_ERR_KEYS, FrameFlags.ERROR),
        (_RTR_KEYS, FrameFlags.REMOTE),
    ):
        k = next((k for k in keys if k in by), None)
        if k is not None:
            fl |= np.where(_pb_column(m, by[k]) != 0, np.uint8(bit), np.uint8(0))
    dlc = (
        _pb_column(m, by["dlc"]).astype(np.uint8) if "dlc" in by else np.full(n, data_len, np.uint8)
    )
    ids = _pb_column(m, by[id_key]).astype(np.uint32)
    return FrameBatch(t, ids, dlc, data, fl)


# ====================================================================================== ROS 2 CDR

_ROS_PRIMS = {
    "bool": ("?", 1),
    "byte": ("B", 1),
    "char": ("B", 1),
    "int8": ("b", 1),
    "uint8": ("B", 1),
    "int16": ("h", 2),
    "uint16": ("H", 2),
    "int32": ("i", 4),
    "uint32": ("I", 4),
    "int64": ("q", 8),
    "uint64": ("Q", 8),
    "float32": ("f", 4),
    "float64": ("d", 8),
}
_ROS_BUILTIN = {
    "builtin_interfaces/Time": [("int32", "sec", None), ("uint32", "nanosec", None)],
    "builtin_interfaces/Duration": [("int32", "sec", None), ("uint32", "nanosec", None)],
    "std_msgs/Header": [("builtin_interfaces/Time", "stamp", None), ("string", "frame_id", None)],
}
_ARRAY = re.compile(r"^(?P<base>[^\[]+)(?:\[(?P<bound><=)?(?P<n>\d*)\])?$")


class Ros2Schema:
    """A ``ros2msg`` schema (the message definition plus its dependencies) and a CDR decoder."""

    def __init__(self, name: str, text: str):
        self.types: dict[str, list[tuple[str, str, int | None]]] = dict(_ROS_BUILTIN)
        self.root = _norm(name)
        sections = re.split(r"^=+\s*$", text, flags=re.M)
        self._define(self.root, sections[0])
        for sec in sections[1:]:
            m = re.search(r"^\s*MSG:\s*(\S+)", sec, flags=re.M)
            if m:
                body = sec[m.end() :]
                self._define(_norm(m.group(1)), body)

    def _define(self, name: str, body: str) -> None:
        pkg = name.split("/")[0]
        fields: list[tuple[str, str, int | None]] = []
        for line in body.splitlines():
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            parts = line.split()
            if len(parts) < 2 or "=" in parts[1] or (len(parts) > 2 and parts[2].startswith("=")):
                continue  # constants
            typ, fname = parts[0], parts[1]
            m = _ARRAY.match(typ)
            if m is None:
                raise ValueError(f"{name}: cannot parse field type {typ!r}")
            base = m.group("base")
            if base.startswith("string<=") or base.startswith("wstring<="):
                base = base.split("<=")[0]
            if base not in _ROS_PRIMS and base not in ("string", "wstring"):
                base = _norm(
                    base
                    if "/" in base
                    else ("std_msgs/Header" if base == "Header" else f"{pkg}/{base}")
                )
            count: int | None = None
            if m.group(3) is not None or typ.endswith("]"):
                count = int(m.group("n")) if m.group("n") and not m.group("bound") else -1
            fields.append((base, fname, count))
        self.types[name] = fields

    def decode(self, buf: bytes) -> dict[str, Any]:
        """One CDR-encoded message (with its 4-byte encapsulation header) as a dict."""
        if len(buf) < 4:
            raise ValueError("CDR message shorter than its encapsulation header")
        little = buf[1] & 1 == 1
        if buf[1] > 0x03 and buf[1] not in (0x06, 0x07):
            raise ValueError(
                f"CDR encapsulation {buf[0]:02x}{buf[1]:02x} (mutable/delimited XCDR2) is not supported"
            )
        # plain XCDR2 (0x0006/0x0007) aligns 8-byte primitives to 4 only
        cur = _Cdr(buf, 4, "<" if little else ">", 4 if buf[1] >= 0x06 else 8)
        return self._struct(cur, self.root)

    def _struct(self, cur: _Cdr, name: str) -> dict[str, Any]:
        spec = self.types.get(name)
        if spec is None:
            raise ValueError(f"type {name!r} is not defined in the schema")
        out: dict[str, Any] = {}
        for base, fname, count in spec:
            if count is None:
                out[fname] = self._one(cur, base)
            else:
                n = cur.prim("I", 4) if count < 0 else count
                if base in ("uint8", "byte", "char"):
                    out[fname] = list(cur.raw(n))
                else:
                    out[fname] = [self._one(cur, base) for _ in range(n)]
        return out

    def _one(self, cur: _Cdr, base: str) -> Any:
        p = _ROS_PRIMS.get(base)
        if p is not None:
            return cur.prim(*p)
        if base == "string":
            n = cur.prim("I", 4)
            return cur.raw(n)[:-1].decode("utf-8", "replace") if n else ""
        if base == "wstring":
            raise ValueError("wstring fields are not supported")
        return self._struct(cur, base)


def _norm(name: str) -> str:
    parts = name.strip().split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) >= 2 else name.strip()


class _Cdr:
    __slots__ = ("buf", "pos", "e", "max_align")

    def __init__(self, buf: bytes, pos: int, e: str, max_align: int = 8):
        self.buf, self.pos, self.e, self.max_align = buf, pos, e, max_align

    def prim(self, fmt: str, size: int) -> Any:
        rel = self.pos - 4  # alignment counts from the end of the encapsulation header
        self.pos += (-rel) % min(size, self.max_align)
        v = struct.unpack_from(self.e + fmt, self.buf, self.pos)[0]
        self.pos += size
        return v

    def raw(self, n: int) -> bytes:
        if self.pos + n > len(self.buf):
            raise ValueError("CDR field runs past the end of the message")
        b = self.buf[self.pos : self.pos + n]
        self.pos += n
        return bytes(b)


def decode_ros2_frames(blk: MessageBlock) -> tuple[FrameBatch, list[str]]:
    """ROS 2 can_msgs/msg/Frame messages of one block to frames, vectorised by message length."""
    parts: list[FrameBatch] = []
    order: list[np.ndarray] = []
    problems: list[str] = []
    lengths = blk.length
    for ln in np.unique(lengths).tolist():
        sel = np.flatnonzero(lengths == ln)
        sub = blk.select(sel)
        m = sub.matrix(int(ln))
        if ln < 4 + 12 + 16:
            problems.append(
                f"{blk.where}: {len(sel)} can_msgs/Frame message(s) of {ln} bytes are too short: skipped"
            )
            continue
        for little in (True, False):
            rows = np.flatnonzero((m[:, 1] & 1) == (1 if little else 0))
            if not len(rows):
                continue
            mm = m[rows, 4:]
            e = "<" if little else ">"
            k = np.ascontiguousarray(mm[:, 8:12]).view(e + "u4")[:, 0]
            for kk in np.unique(k).tolist():
                r = np.flatnonzero(k == kk)
                p4 = (12 + kk + 3) & ~3
                if p4 + 16 > mm.shape[1]:
                    problems.append(
                        f"{blk.where}: {len(r)} can_msgs/Frame message(s) with a bad frame_id length: skipped"
                    )
                    continue
                x = mm[r]
                sec = np.ascontiguousarray(x[:, 0:4]).view(e + "i4")[:, 0].astype(np.float64)
                nsec = np.ascontiguousarray(x[:, 4:8]).view(e + "u4")[:, 0].astype(np.float64)
                t = sec + nsec * 1e-9
                log_t = sub.log_time[rows[r]].astype(np.float64) * 1e-9
                t = np.where((sec == 0) & (nsec == 0), log_t, t)
                ids = np.ascontiguousarray(x[:, p4 : p4 + 4]).view(e + "u4")[:, 0]
                fl = (
                    np.where(x[:, p4 + 5] != 0, FrameFlags.EXTENDED, 0)
                    | np.where(x[:, p4 + 6] != 0, FrameFlags.ERROR, 0)
                    | np.where(x[:, p4 + 4] != 0, FrameFlags.REMOTE, 0)
                ).astype(np.uint8)
                parts.append(
                    FrameBatch(
                        t,
                        ids.astype(np.uint32),
                        x[:, p4 + 7].copy(),
                        np.ascontiguousarray(x[:, p4 + 8 : p4 + 16]),
                        fl,
                    )
                )
                order.append(sel[rows[r]])
    if not parts:
        return FrameBatch.empty(), problems
    fb = FrameBatch.concat(parts)
    if len(parts) > 1:
        fb = fb.take(np.argsort(np.concatenate(order), kind="stable"))  # back to file order
    return fb, problems


# ====================================================================================== JSON frames

_T_KEYS = ("timestamp", "t", "time", "stamp", "t_unix_s")
_ID_KEYS = ("id", "arbitration_id", "can_id", "arb_id")
_EXT_KEYS = ("is_extended", "is_extended_id", "extended")
_ERR_KEYS = ("is_error", "is_error_frame", "error")
_RTR_KEYS = ("is_rtr", "is_remote", "is_remote_frame", "remote")


def _first(d: dict[str, Any], keys: tuple[str, ...], default: Any = None) -> Any:
    for k in keys:
        if k in d:
            return d[k]
    return default


def _payload(v: Any) -> bytes:
    if isinstance(v, bytes | bytearray):
        return bytes(v)
    if isinstance(v, list):
        return bytes(v)
    if isinstance(v, str):
        s = v.replace(" ", "")
        try:
            return bytes.fromhex(s)
        except ValueError:
            return base64.b64decode(v, validate=True)
    raise ValueError(f"data must be a list of bytes, hex or base64 text, not {type(v).__name__}")


def looks_like_json_frame(obj: Any) -> bool:
    return isinstance(obj, dict) and _first(obj, _ID_KEYS) is not None and "data" in obj


def _unix_seconds(v: float) -> float:
    """A numeric frame time as Unix seconds: values beyond 1e11 are taken as ms, us or ns."""
    a = abs(v)
    if a < 1e11:
        return v
    return v * (1e-3 if a < 1e14 else 1e-6 if a < 1e17 else 1e-9)


def dicts_to_frames(objs: list[dict[str, Any]], log_t: np.ndarray) -> FrameBatch:
    """Frame dicts (JSON or protobuf) to a FrameBatch; raises ValueError on a bad entry."""
    n = len(objs)
    t = np.empty(n, np.float64)
    ids = np.empty(n, np.uint32)
    dlc = np.empty(n, np.uint8)
    fl = np.zeros(n, np.uint8)
    data = np.zeros((n, 8), np.uint8)
    for i, o in enumerate(objs):
        ts = _first(o, _T_KEYS)
        sec = _unix_seconds(as_seconds(ts)) if ts is not None and ts != {} else 0.0
        t[i] = sec if sec != 0.0 else log_t[i]  # absent or zero time: the MCAP log time
        ids[i] = int(_first(o, _ID_KEYS))
        p = _payload(o["data"])[:8]
        data[i, : len(p)] = np.frombuffer(p, np.uint8)
        dlc[i] = int(o.get("dlc", len(p)) or len(p))
        fl[i] = (
            (FrameFlags.EXTENDED if _first(o, _EXT_KEYS, False) else 0)
            | (FrameFlags.ERROR if _first(o, _ERR_KEYS, False) else 0)
            | (FrameFlags.REMOTE if _first(o, _RTR_KEYS, False) else 0)
        )
    return FrameBatch(t, ids, dlc, data, fl)


def json_batch(blk: MessageBlock) -> list[Any]:
    """All payloads of a block as JSON values, in one ``json.loads`` call when possible."""
    payloads = blk.payloads()
    try:
        return json.loads(b"[" + b",".join(payloads) + b"]")
    except ValueError:
        out = []
        for p in payloads:
            try:
                out.append(json.loads(p))
            except ValueError:
                out.append(None)
        return out


# ====================================================================================== reading


class _Decoder:
    """Per-channel role and decoder, decided on first sight of the channel."""

    def __init__(self, scan: McapScan, mapping: SignalMapping | None):
        self.scan = scan
        self.mapping = mapping
        self.roles: dict[int, str] = {}
        self.proto: dict[int, tuple[ProtoSchema, str]] = {}
        self.ros: dict[int, Ros2Schema] = {}

    def schema(self, ch: ChannelRec) -> SchemaRec | None:
        return self.scan.schemas.get(ch.schema_id)

    def role(self, cid: int, blk: MessageBlock, first_row: int) -> str:
        got = self.roles.get(cid)
        if got is not None:
            return got
        ch = self.scan.channels.get(cid)
        role = "ignored"
        if ch is not None:
            role = self._classify(ch, blk, first_row)
        self.roles[cid] = role
        return role

    def _classify(self, ch: ChannelRec, blk: MessageBlock, first_row: int) -> str:
        sch = self.schema(ch)
        enc = ch.message_encoding
        mapped = self.mapping is not None and ch.topic in self.mapping.topics
        try:
            if enc == "protobuf" and sch is not None:
                ps = ProtoSchema(sch.data)
                self.proto[ch.id] = (ps, ps.resolve(sch.name))
            elif enc == "cdr" and sch is not None and sch.encoding == "ros2msg" and mapped:
                self.ros[ch.id] = Ros2Schema(sch.name, sch.data.decode("utf-8"))
        except (ValueError, KeyError, UnicodeDecodeError) as e:
            self.scan.problems.append(
                f"channel {ch.topic!r}: cannot read its {sch.encoding if sch else ''} schema: {e}"
            )
            return "ignored"
        if mapped:
            if enc not in ("json", "protobuf", "cdr"):
                self.scan.problems.append(
                    f"channel {ch.topic!r}: mapped, but message encoding {enc!r} is not JSON, protobuf or ROS 2 CDR"
                )
                return "ignored"
            if enc == "cdr" and ch.id not in self.ros:
                self.scan.problems.append(
                    f"channel {ch.topic!r}: mapped CDR channel needs a ros2msg schema"
                )
                return "ignored"
            return "mapped"
        if self.mapping is not None:
            return "ignored"
        if enc == "cdr" and sch is not None and sch.name in ROS2_FRAME_SCHEMAS:
            return "ros2-frame"
        if enc == "cdr" and sch is not None and sch.name in ROS2_FDFRAME_SCHEMAS:
            try:
                self.ros[ch.id] = Ros2Schema(sch.name, sch.data.decode("utf-8"))
            except (ValueError, UnicodeDecodeError) as e:
                self.scan.problems.append(f"channel {ch.topic!r}: cannot read its schema: {e}")
                return "ignored"
            return "ros2-fdframe"
        if enc == "json":
            try:
                obj = json.loads(bytes(blk.payload(first_row)))
            except ValueError:
                return "ignored"
            return "json-frame" if looks_like_json_frame(obj) else "ignored"
        if enc == "protobuf" and ch.id in self.proto:
            ps, tname = self.proto[ch.id]
            names = {f.name for f in ps.messages[tname].values()}
            if names & set(_ID_KEYS) and "data" in names:
                return "protobuf-frame"
        return "ignored"

    def dicts(self, cid: int, blk: MessageBlock) -> list[Any]:
        """Messages of one channel as dicts (None where a message does not decode)."""
        ch = self.scan.channels[cid]
        if ch.message_encoding == "json":
            return json_batch(blk)
        dec: Callable[[bytes], Any]
        if ch.message_encoding == "protobuf":
            ps, tname = self.proto[cid]

            def dec(b: bytes) -> Any:
                return ps.decode(b, tname)
        else:
            dec = self.ros[cid].decode
        out: list[Any] = []
        for p in blk.payloads():
            try:
                out.append(dec(p))
            except (ValueError, KeyError, struct.error, UnicodeDecodeError):
                out.append(None)
        return out


def read_mcap(
    path: Any, *, profile: Any = None, mapping: Any = None, progress: bool = False
) -> McapResult:
    """Read any MCAP: our recording, third-party CAN frames, or decoded signals via ``mapping``.

    Never raises for damage inside a readable file: truncation, CRC errors and undecodable
    messages are in ``problems``. Raises :class:`InputFormatError` for a non-MCAP file and
    :class:`ConfigError` for a bad mapping file.
    """
    from jerboa_lab.ingest import mcapfmt

    smap = load_mapping(mapping) if mapping is not None else None
    scan = scan_mcap(path)
    try:
        if scan.truncated and not scan.channels and not scan.items:
            raise TruncatedFileError(
                f"{scan.source}: truncated MCAP: it ends at byte {scan.bytes_total}, before any "
                "channel was written; nothing to recover",
                recovered=0,
            )
        if smap is None and mcapfmt.is_recording(scan):
            rec = mcapfmt.recording_from_scan(
                scan, profile if profile is None else _profile(profile), progress
            )
            res = _result(scan, KIND_RECORDING, rec.frames)
            res.recording, res.problems = rec, list(rec.problems)
            res.profile = rec._profile
            for c in res.channels:  # decoded channels are not read: keep the summary's count
                c.messages = rec.message_counts.get(c.topic, c.messages)
            return res
        dec = _Decoder(scan, smap)
        frames: list[FrameBatch] = []
        series: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {}
        counts: dict[int, int] = {}
        bar = mcapfmt.progress_bar(progress, scan.bytes_total, "reading")
        for blk in scan.blocks(progress=bar):
            _one_block(blk, dec, frames, series, counts, scan)
        if bar is not None:
            bar.close()
        kind = KIND_FRAMES if frames else KIND_NONE
        fb = FrameBatch.concat(frames)
        res = _result(scan, kind, fb)
        for c in res.channels:
            c.messages = counts.get(c.id, 0)
            c.role = dec.roles.get(c.id, c.role)
        if smap is not None:
            res.kind = KIND_SIGNALS
            res.telemetry = _mapped_telemetry(smap, series, res, profile)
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
            c.role = (
                "jerboa-frames" if c.message_encoding == "jerboa-frame-block-v1" else "recording"
            )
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
    dec: _Decoder,
    frames: list[FrameBatch],
    series: dict[str, tuple[list[np.ndarray], list[np.ndarray]]],
    counts: dict[int, int],
    scan: McapScan,
) -> None:
    cids = blk.channel_id
    uniq = np.unique(cids) if len(cids) > 1 else cids
    for cid in uniq.tolist():
        sel = slice(None) if len(uniq) == 1 else np.flatnonzero(cids == cid)
        sub = blk if len(uniq) == 1 else blk.select(sel)
        counts[cid] = counts.get(cid, 0) + len(sub)
        role = dec.role(cid, sub, 0)
        if role == "ros2-frame":
            fb, probs = decode_ros2_frames(sub)
            scan.problems.extend(probs)
            frames.append(fb)
        elif role in ("json-frame", "protobuf-frame"):
            parts: list[FrameBatch] = []
            rows: list[np.ndarray] = []
            rest = np.arange(len(sub))
            if role == "protobuf-frame":
                ps, tname = dec.proto[cid]
                parts, rows, rest = pb_frames_fast(ps, tname, sub)
            if len(rest):
                slow, good = _dict_frames(dec, cid, sub.select(rest), scan)
                parts.append(slow)
                rows.append(rest[good])
            fb = FrameBatch.concat(parts)
            if len(parts) > 1:
                fb = fb.take(np.argsort(np.concatenate(rows), kind="stable"))  # file order
            frames.append(fb)
        elif role == "ros2-fdframe":
            frames.append(_fd_frames(dec, cid, sub, scan))
        elif role == "mapped":
            _mapped_block(cid, sub, dec, series, scan)


def _fd_frames(dec: _Decoder, cid: int, sub: MessageBlock, scan: McapScan) -> FrameBatch:
    """CAN FD frame messages (ROS 2) to frames; FD payloads over 8 bytes are skipped, noted."""
    topic = scan.channels[cid].topic
    objs, keep, long_ = [], [], 0
    for i, o in enumerate(dec.dicts(cid, sub)):
        if not isinstance(o, dict):
            continue
        n = int(o.get("len", len(o.get("data", ()))))
        if n > 8:
            long_ += 1
            continue
        hdr = o.get("header") or {}
        objs.append({**o, "timestamp": hdr.get("stamp"), "dlc": n, "data": o["data"][:n]})
        keep.append(i)
    if len(keep) + long_ < len(sub):
        scan.problems.append(
            f"{sub.where}: {len(sub) - len(keep) - long_} undecodable FdFrame message(s) on {topic!r}: skipped"
        )
    if long_:
        scan.problems.append(
            f"{sub.where}: {long_} CAN FD frame(s) with more than 8 data bytes on {topic!r}: "
            "skipped (the robot's bus is classical CAN)"
        )
    log_t = sub.log_time.astype(np.float64) * 1e-9
    try:
        return dicts_to_frames(objs, log_t[np.asarray(keep, np.int64)])
    except (ValueError, TypeError, KeyError) as e:
        scan.problems.append(f"{sub.where}: bad FdFrame message on {topic!r} ({e}): block skipped")
        return FrameBatch.empty()


def _dict_frames(
    dec: _Decoder, cid: int, sub: MessageBlock, scan: McapScan
) -> tuple[FrameBatch, np.ndarray]:
    """Frames from JSON / protobuf messages decoded one by one; and the rows that decoded."""
    topic = scan.channels[cid].topic
    objs = dec.dicts(cid, sub)
    good = np.array([i for i, o in enumerate(objs) if isinstance(o, dict)], np.int64)
    if len(good) < len(objs):
        scan.problems.append(
            f"{sub.where}: {len(objs) - len(good)} undecodable frame message(s) on {topic!r}: skipped"
        )
    log_t = sub.log_time.astype(np.float64) * 1e-9
    try:
        return dicts_to_frames([objs[i] for i in good.tolist()], log_t[good]), good
    except (ValueError, TypeError, KeyError) as e:
        scan.problems.append(f"{sub.where}: bad frame message on {topic!r} ({e}): block skipped")
        return FrameBatch.empty(), np.empty(0, np.int64)


def _mapped_block(
    cid: int,
    blk: MessageBlock,
    dec: _Decoder,
    series: dict[str, tuple[list[np.ndarray], list[np.ndarray]]],
    scan: McapScan,
) -> None:
    ch = scan.channels[cid]
    assert dec.mapping is not None
    objs = dec.dicts(cid, blk)
    log_t = blk.log_time.astype(np.float64) * 1e-9
    pub_t = blk.publish_time.astype(np.float64) * 1e-9
    for sm in dec.mapping.for_topic(ch.topic):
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
    tel = signals_to_telemetry(merged, prof, source=res.source)
    tel.meta.extra.update(truncated=res.truncated, problems=list(res.problems), mapping=smap.path)
    return tel


# ====================================================================================== writing

ROS2_FRAME_MSGDEF = """std_msgs/Header header
uint32 id
bool is_rtr
bool is_extended
bool is_error
uint8 dlc
uint8[8] data
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""


def encode_ros2_frame(
    t: float,
    arb_id: int,
    data: bytes,
    *,
    dlc: int | None = None,
    flags: int = 0,
    frame_id: str = "can0",
) -> bytes:
    """One ``can_msgs/msg/Frame`` as little-endian CDR (for exports, examples and tests)."""
    sec = int(np.floor(t))
    nsec = min(int(round((t - sec) * 1e9)), 999_999_999)
    fid = frame_id.encode() + b"\0"
    body = struct.pack("<iII", sec, nsec, len(fid)) + fid
    body += b"\0" * ((-len(body)) % 4)
    payload = bytes(data[:8]).ljust(8, b"\0")
    body += struct.pack(
        "<IBBBB",
        arb_id,
        bool(flags & FrameFlags.REMOTE),
        bool(flags & FrameFlags.EXTENDED),
        bool(flags & FrameFlags.ERROR),
        len(data) if dlc is None else dlc,
    )
    return b"\x00\x01\x00\x00" + body + payload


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


def _pb_file(name: str, package: str, message: str, fields: list[bytes]) -> bytes:
    msg = _pb_bytes(1, message.encode()) + b"".join(_pb_bytes(2, f) for f in fields)
    return _pb_bytes(1, name.encode()) + _pb_bytes(2, package.encode()) + _pb_bytes(4, msg)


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
