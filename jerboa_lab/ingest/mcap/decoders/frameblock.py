"""Our frame-block encoding (``jerboa-frame-block-v1``): encode, count and decode whole blocks."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from jerboa_lab.ingest.mcap.scan import ChannelRec, MessageBlock, SchemaRec
from jerboa_lab.model.frames import FrameBatch

FRAME_BLOCK_SCHEMA = "jerboa.CanFrameBlock"
FRAME_BLOCK_ENCODING = "jerboa-frame-block-v1"
BLOCK_MAGIC = b"JFB1"
BLOCK_HEAD = struct.Struct("<4sIII")  # magic, n, flags, reserved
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


def encode_frame_block(frames: FrameBatch) -> bytes:
    """One frame block (the payload of a ``/jerboa/can/frames`` message)."""
    n = len(frames)
    bits = np.ascontiguousarray(frames.t, dtype=np.float64).view(np.uint64)
    delta = np.empty(n, "<u8")
    if n:
        delta[0] = bits[0]
        np.subtract(bits[1:], bits[:-1], out=delta[1:])
    parts = [
        BLOCK_HEAD.pack(BLOCK_MAGIC, n, BLOCK_T_DELTA, 0),
        delta.tobytes(),
        np.ascontiguousarray(frames.arb_id, "<u4").tobytes(),
        np.ascontiguousarray(frames.dlc, np.uint8).tobytes(),
        np.ascontiguousarray(frames.flags, np.uint8).tobytes(),
        np.ascontiguousarray(frames.data, np.uint8).tobytes(),
    ]
    return b"".join(parts)


def block_count(buf: Any, offset: int, length: int) -> int:
    """Frames in the block at ``buf[offset:offset+length]``; raises ValueError if malformed."""
    if length < BLOCK_HEAD.size:
        raise ValueError("frame block shorter than its header")
    magic, n, _flags, _ = BLOCK_HEAD.unpack_from(buf, offset)
    if magic != BLOCK_MAGIC:
        raise ValueError(f"frame block magic {magic!r}, expected {BLOCK_MAGIC!r}")
    if length != BLOCK_HEAD.size + BYTES_PER_FRAME * n:
        raise ValueError(f"frame block of {length} bytes cannot hold {n} frames")
    return int(n)


def decode_frame_block_into(buf: Any, offset: int, length: int, out: FrameBatch, at: int) -> int:
    """Decode one frame block into ``out`` rows ``[at, at+n)``; returns n. Vectorised."""
    n = block_count(buf, offset, length)
    flags = BLOCK_HEAD.unpack_from(buf, offset)[2]
    p = offset + BLOCK_HEAD.size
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


class FrameBlockDecoder:
    """Our ``jerboa-frame-block-v1`` messages: each one a whole block of frames, no per-frame Python."""

    role = "jerboa-frames"

    def __call__(self, blk: MessageBlock, problems: list[str]) -> FrameBatch:
        offs, lens = blk.offset.tolist(), blk.length.tolist()
        counts = []
        for i in range(len(blk)):
            try:
                counts.append(block_count(blk.buf, offs[i], lens[i]))
            except ValueError as e:
                problems.append(f"{blk.where}: frame block skipped: {e}")
                counts.append(-1)
        cap = sum(c for c in counts if c > 0)
        out = FrameBatch(
            np.empty(cap, np.float64),
            np.empty(cap, np.uint32),
            np.empty(cap, np.uint8),
            np.empty((cap, 8), np.uint8),
            np.empty(cap, np.uint8),
        )
        n = 0
        for i, c in enumerate(counts):
            if c < 0:
                continue
            n += decode_frame_block_into(blk.buf, offs[i], lens[i], out, n)  # sizes checked
        return out.take(slice(0, n)) if n < cap else out


def frame_decoder(
    channel: ChannelRec, schema: SchemaRec | None, sample: bytes
) -> FrameBlockDecoder | None:
    """Every channel of this encoding holds frame blocks (the schema only documents the layout)."""
    return FrameBlockDecoder()


def message_decoder(schema: SchemaRec | None) -> None:
    """Frame blocks are not signal messages: a mapping cannot read them."""
    return None
