"""ROS 2 CDR: can_msgs/msg/Frame vectorised, FdFrame and mapped messages through their schema."""

from __future__ import annotations

import re
import struct
from collections.abc import Callable
from typing import Any

import numpy as np

from jerboa_lab.ingest.mcap.decoders.framedicts import dicts_to_frames, per_message
from jerboa_lab.ingest.mcap.scan import ChannelRec, MessageBlock, SchemaRec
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


FRAME_MSG = """\
std_msgs/Header header
uint32 id
bool is_rtr
bool is_extended
bool is_error
uint8 dlc
uint8[8] data
"""
"""``can_msgs/msg/Frame`` as ros_canopen / ros2_socketcan define it (classical CAN)."""

ROS2_FRAME_MSGDEF = (
    FRAME_MSG
    + """\
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
)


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


# ------------------------------------------------------------------------------ decoders

ENCODING = "cdr"


class Ros2FrameDecoder:
    """``can_msgs/msg/Frame``: every field a column slice of the messages' byte matrix."""

    role = "ros2-frame"

    def __call__(self, blk: MessageBlock, problems: list[str]) -> FrameBatch:
        fb, probs = decode_ros2_frames(blk)
        problems.extend(probs)
        return fb


class Ros2FdFrameDecoder:
    """CAN FD frame messages through the file's own schema; payloads over 8 bytes skipped, noted."""

    role = "ros2-fdframe"

    def __init__(self, topic: str, schema: Ros2Schema):
        self.topic = topic
        self.dicts = per_message(schema.decode)

    def __call__(self, sub: MessageBlock, problems: list[str]) -> FrameBatch:
        topic = self.topic
        objs, keep, long_ = [], [], 0
        for i, o in enumerate(self.dicts(sub)):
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
            problems.append(
                f"{sub.where}: {len(sub) - len(keep) - long_} undecodable FdFrame message(s) on {topic!r}: skipped"
            )
        if long_:
            problems.append(
                f"{sub.where}: {long_} CAN FD frame(s) with more than 8 data bytes on {topic!r}: "
                "skipped (the robot's bus is classical CAN)"
            )
        log_t = sub.log_time.astype(np.float64) * 1e-9
        try:
            return dicts_to_frames(objs, log_t[np.asarray(keep, np.int64)])
        except (ValueError, TypeError, KeyError) as e:
            problems.append(f"{sub.where}: bad FdFrame message on {topic!r} ({e}): block skipped")
            return FrameBatch.empty()


def frame_decoder(
    channel: ChannelRec, schema: SchemaRec | None, sample: bytes
) -> Ros2FrameDecoder | Ros2FdFrameDecoder | None:
    """A decoder for ``can_msgs`` Frame / FdFrame channels; raises ValueError or
    UnicodeDecodeError for an FdFrame schema that does not parse."""
    if schema is None:
        return None
    if schema.name in ROS2_FRAME_SCHEMAS:
        return Ros2FrameDecoder()
    if schema.name in ROS2_FDFRAME_SCHEMAS:
        return Ros2FdFrameDecoder(
            channel.topic, Ros2Schema(schema.name, schema.data.decode("utf-8"))
        )
    return None


def message_decoder(schema: SchemaRec | None) -> Callable[[MessageBlock], list[Any]] | None:
    """Messages as dicts through a ``ros2msg`` schema (mapped signals); None without one."""
    if schema is None or schema.encoding != "ros2msg":
        return None
    return per_message(Ros2Schema(schema.name, schema.data.decode("utf-8")).decode)
