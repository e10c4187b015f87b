"""The scanner: a linear MCAP record scan with CRC validation and damage recovery.

Every MCAP reader in Jerboa Lab (our recordings, third-party frames, mapped signals) sits on
:func:`scan_mcap`. It never trusts the summary section to find data: it walks the data section
record by record, so a file whose writer was killed (no summary, no footer, a half-written last
chunk) still yields every complete chunk. Damage is reported in ``problems``, never raised as a
raw ``struct.error``:

- **truncation**: the scan stops at the last complete record; ``truncated`` is set and
  ``bytes_recovered`` says how far the good data reaches;
- **corrupt chunks** (zstd/lz4 error, CRC mismatch, inconsistent sizes) are reported and skipped;
- **corrupt record framing** (an impossible opcode or length) is skipped by re-synchronising on the
  next chunk: at the offsets of the summary's chunk index when the summary is intact, otherwise by
  searching forward for a record that parses as a chunk;
- data-section, summary, chunk and attachment CRCs are checked when the writer stored them.

Messages come out in vectorised :class:`MessageBlock` s (numpy arrays of channel id, times, and
payload offsets into one buffer), so consumers decode whole chunks without a Python object per
message. Records are described in the MCAP specification (mcap.dev/spec).
"""

from __future__ import annotations

import contextlib
import io
import mmap
import os
import struct
import threading
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from jerboa_lab.errors import InputFormatError, TruncatedFileError
from jerboa_lab.ingest.mcap.records import (
    CHUNK_HEAD,
    CI_HEAD,
    COMPRESSIONS,
    FOOTER,
    FOOTER_LEN,
    MAGIC,
    MSG,
    MSG_HEAD,
    OP_ATTACHMENT,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_NAMES,
    OP_SCHEMA,
    OP_STATISTICS,
    REC,
    U16,
    U32,
    U64,
)

# ------------------------------------------------------------------------------ field readers


class _Malformed(Exception):
    """A record body does not parse (internal; becomes a problem string)."""


class _Body:
    """Bounded little-endian reader over one record body."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, buf: Any, pos: int, end: int):
        self.buf, self.pos, self.end = buf, pos, end

    def _take(self, n: int) -> int:
        p = self.pos
        if n < 0 or p + n > self.end:
            raise _Malformed(f"field of {n} bytes overruns the record")
        self.pos = p + n
        return p

    def u8(self) -> int:
        return self.buf[self._take(1)]

    def u16(self) -> int:
        return U16.unpack_from(self.buf, self._take(2))[0]

    def u32(self) -> int:
        return U32.unpack_from(self.buf, self._take(4))[0]

    def u64(self) -> int:
        return U64.unpack_from(self.buf, self._take(8))[0]

    def raw(self, n: int) -> bytes:
        p = self._take(n)
        return bytes(self.buf[p : p + n])

    def string(self) -> str:
        n = self.u32()
        try:
            return self.raw(n).decode("utf-8")
        except UnicodeDecodeError as e:
            raise _Malformed(f"string is not UTF-8 ({e.reason})") from None

    def str_map(self) -> dict[str, str]:
        n = self.u32()
        sub = _Body(self.buf, self._take(n), self.pos)
        out: dict[str, str] = {}
        while sub.pos < sub.end:
            k = sub.string()
            out[k] = sub.string()
        return out

    def u16_u64_map(self) -> dict[int, int]:
        n = self.u32()
        sub = _Body(self.buf, self._take(n), self.pos)
        out: dict[int, int] = {}
        while sub.pos < sub.end:
            k = sub.u16()
            out[k] = sub.u64()
        return out


# ------------------------------------------------------------------------------ records


@dataclass
class SchemaRec:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class ChannelRec:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class AttachmentRec:
    name: str
    media_type: str
    log_time: int
    create_time: int
    data: bytes


@dataclass
class ChunkRef:
    """A chunk found by the scan; decompressed lazily by :meth:`McapScan.blocks`."""

    offset: int  # of the Chunk record in the file
    record_end: int
    start_time: int
    end_time: int
    uncompressed_size: int
    crc: int
    compression: str
    data_start: int
    data_len: int
    channel_ids: set[int] | None = None  # from the following MessageIndex records / chunk index


@dataclass
class MessageBlock:
    """Many messages as arrays; payload ``i`` is ``buf[offset[i] : offset[i] + length[i]]``."""

    buf: Any
    channel_id: np.ndarray  # uint16
    sequence: np.ndarray  # uint32
    log_time: np.ndarray  # uint64 ns
    publish_time: np.ndarray  # uint64 ns
    offset: np.ndarray  # int64
    length: np.ndarray  # int64
    where: str = ""  # "chunk at byte N" or "data section"

    def __len__(self) -> int:
        return len(self.channel_id)

    def payload(self, i: int) -> memoryview:
        o = int(self.offset[i])
        return memoryview(self.buf)[o : o + int(self.length[i])]

    def payloads(self) -> list[bytes]:
        mv = memoryview(self.buf)
        return [
            bytes(mv[o : o + n])
            for o, n in zip(self.offset.tolist(), self.length.tolist(), strict=True)
        ]

    def select(self, index: Any) -> MessageBlock:
        return MessageBlock(
            self.buf,
            self.channel_id[index],
            self.sequence[index],
            self.log_time[index],
            self.publish_time[index],
            self.offset[index],
            self.length[index],
            self.where,
        )

    def matrix(self, width: int | None = None) -> np.ndarray:
        """Payloads as an (N, width) uint8 matrix (width defaults to the common length)."""
        n = len(self)
        if width is None:
            width = int(self.length[0]) if n else 0
        if n == 0 or width == 0:
            return np.zeros((n, width), np.uint8)
        arr = np.frombuffer(self.buf, np.uint8)
        idx = self.offset[:, None] + np.arange(width, dtype=np.int64)[None, :]
        return arr[idx]


@dataclass
class McapScan:
    """What a linear scan of one MCAP file found, and what was wrong with it."""

    source: str
    bytes_total: int
    profile: str = ""
    library: str = ""
    schemas: dict[int, SchemaRec] = field(default_factory=dict)
    channels: dict[int, ChannelRec] = field(default_factory=dict)
    attachments: list[AttachmentRec] = field(default_factory=list)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    statistics: dict[str, Any] | None = None
    items: list[ChunkRef | MessageBlock] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    truncated: bool = False
    bytes_recovered: int = 0
    has_footer: bool = False
    data_end: int | None = None  # offset of the DataEnd record
    skipped: list[ChunkRef] = field(default_factory=list)  # chunks found corrupt by blocks()
    _buf: Any = None
    _closer: Any = None
    _trusted: set[tuple[int, int]] = field(default_factory=set)  # (opcode, id) from the summary

    @property
    def chunks(self) -> list[ChunkRef]:
        return [i for i in self.items if isinstance(i, ChunkRef)]

    def close(self) -> None:
        if self._closer is not None:
            with contextlib.suppress(BufferError, ValueError):
                self._closer()  # fails while arrays still view the mapping; the OS unmaps it then
            self._closer = None

    # --------------------------------------------------------------------------- messages
    def blocks(
        self,
        channels: set[int] | None = None,
        *,
        validate_crcs: bool = True,
        progress: Any = None,
    ) -> Iterator[MessageBlock]:
        """Message blocks in file order; chunks known to hold none of ``channels`` are skipped.

        Corrupt chunks are reported in ``problems`` and skipped. Schema and Channel records found
        inside chunks are added to :attr:`schemas` / :attr:`channels` before their block is yielded.
        ``progress`` (a tqdm-like object) is advanced by compressed bytes.
        """
        for item in self.items:
            if isinstance(item, MessageBlock):
                blk = (
                    item
                    if channels is None
                    else item.select(in_channels(item.channel_id, channels))
                )
                if len(blk):
                    yield blk
                continue
            if progress is not None:
                progress.update(item.record_end - item.offset)
            if (
                channels is not None
                and item.channel_ids is not None
                and not (item.channel_ids & channels)
            ):
                continue
            records = self._decompress(item, validate_crcs)
            if records is None:
                continue
            blk = parse_records(records, 0, len(records), self, f"chunk at byte {item.offset}")
            if channels is not None and blk is not None:
                mask = in_channels(blk.channel_id, channels)
                if not mask.all():
                    blk = blk.select(mask)
            if blk is not None and len(blk):
                yield blk

    def _decompress(self, c: ChunkRef, validate_crcs: bool) -> bytes | None:
        out = self._decompress_checked(c, validate_crcs)
        if out is None:
            self.skipped.append(c)
        return out

    def _decompress_checked(self, c: ChunkRef, validate_crcs: bool) -> bytes | None:
        raw = memoryview(self._buf)[c.data_start : c.data_start + c.data_len]
        where = (
            f"chunk at byte {c.offset} (log time {c.start_time / 1e9:.3f}-{c.end_time / 1e9:.3f} s)"
        )
        try:
            if c.compression == "":
                out = bytes(raw)
            elif c.compression == "zstd":
                out = _zstd_bounded(raw, c.uncompressed_size)
            elif c.compression == "lz4":
                out = _lz4_bounded(raw, c.uncompressed_size)
            else:
                self.problems.append(f"{where}: unsupported compression {c.compression!r}: skipped")
                return None
        except Exception as e:  # zstandard.ZstdError, lz4 RuntimeError, MemoryError on bad sizes
            self.problems.append(f"{where}: cannot decompress ({type(e).__name__}: {e}): skipped")
            return None
        if len(out) != c.uncompressed_size:
            self.problems.append(
                f"{where}: decompressed to {len(out)} bytes, header says {c.uncompressed_size}: skipped"
            )
            return None
        if validate_crcs and c.crc != 0:
            got = zlib.crc32(out)
            if got != c.crc:
                self.problems.append(
                    f"{where}: CRC mismatch (stored {c.crc:#010x}, computed {got:#010x}): skipped"
                )
                return None
        return out


def _zstd_bounded(raw: memoryview, usize: int) -> bytes:
    """Decompress one zstd chunk, never producing (or allocating) more than ``usize`` + 1 bytes.

    The chunk header's uncompressed size is not covered by any CRC: a damaged one (say 2^62) must
    not become an allocation. The frame's own content size, when present, must agree with it.
    """
    import zstandard

    fcs = zstandard.frame_content_size(raw)
    if fcs >= 0:
        if fcs != usize:
            raise ValueError(f"zstd frame holds {fcs} bytes, chunk header says {usize}")
        return _zstd_decompressor().decompress(raw, max_output_size=usize)
    return _read_bounded(zstandard.ZstdDecompressor().stream_reader(bytes(raw)), usize)


_LOCAL = threading.local()


def _zstd_decompressor() -> Any:
    """One zstd decompression context per thread, reused across chunks (an hour has 3,600):
    a context is not safe to share between threads."""
    d = getattr(_LOCAL, "zstd", None)
    if d is None:
        import zstandard

        d = _LOCAL.zstd = zstandard.ZstdDecompressor()
    return d


def _lz4_bounded(raw: memoryview, usize: int) -> bytes:
    """Decompress one lz4-frame chunk, never producing more than ``usize`` + 1 bytes."""
    import lz4.frame

    size = lz4.frame.get_frame_info(bytes(raw[:32])).get("content_size", 0)
    if size and size != usize:
        raise ValueError(f"lz4 frame holds {size} bytes, chunk header says {usize}")
    if size:  # two independent sizes agree (the frame's is under its header checksum)
        return lz4.frame.decompress(bytes(raw))
    return _read_bounded(lz4.frame.LZ4FrameFile(io.BytesIO(bytes(raw))), usize)


def _read_bounded(reader: Any, usize: int) -> bytes:
    parts: list[bytes] = []
    got = 0
    while got <= usize:
        piece = reader.read(min(usize + 1 - got, 1 << 22))
        if not piece:
            break
        parts.append(piece)
        got += len(piece)
    return b"".join(parts)


# ------------------------------------------------------------------------------ record walking


def in_channels(ids: np.ndarray, channels: set[int]) -> np.ndarray:
    """Boolean mask of ``ids`` in ``channels`` (cheaper than np.isin for the few-row blocks)."""
    if len(ids) <= 32:
        return np.array([int(c) in channels for c in ids.tolist()], bool)
    return np.isin(ids, np.fromiter(channels, np.int64, len(channels)))


def parse_records(buf: Any, pos: int, end: int, scan: McapScan, where: str) -> MessageBlock | None:
    """Messages (and Schema/Channel records) in ``buf[pos:end]``: the records of one chunk.

    Runs of equal-length Message records (one topic of fixed-size messages, the common case for
    CAN frames) are parsed in one vectorised step; anything else by a tight struct loop.
    """
    cols: list[tuple[np.ndarray, ...]] = []
    ch: list[int] = []
    sq: list[int] = []
    lt: list[int] = []
    pt: list[int] = []
    off: list[int] = []
    ln: list[int] = []
    misses = 0
    arr = None
    while pos < end:
        if pos + 9 > end:
            scan.problems.append(
                f"{where}: record header cut off at byte {pos}: rest of chunk skipped"
            )
            break
        op, n = REC.unpack_from(buf, pos)
        body, nxt = pos + 9, pos + 9 + n
        if nxt > end:
            scan.problems.append(
                f"{where}: {OP_NAMES.get(op, f'opcode {op:#04x}')} record at byte {pos} overruns the chunk: rest skipped"
            )
            break
        if op == OP_MESSAGE:
            if n < MSG_HEAD:
                scan.problems.append(f"{where}: Message record at byte {pos} too short: skipped")
                pos = nxt
                continue
            if misses < 4 and end - pos >= 64 * (9 + n):
                if arr is None:
                    arr = np.frombuffer(buf, np.uint8)
                got = _uniform_run(arr, buf, pos, end, n)
                if got is not None:
                    k, block = got
                    if ch:
                        cols.append(_lists_to_cols(ch, sq, lt, pt, off, ln))
                        ch, sq, lt, pt, off, ln = [], [], [], [], [], []
                    cols.append(block)
                    pos += k * (9 + n)
                    continue
                misses += 1
            c, s, lo, pu = MSG.unpack_from(buf, body)
            ch.append(c)
            sq.append(s)
            lt.append(lo)
            pt.append(pu)
            off.append(body + MSG_HEAD)
            ln.append(n - MSG_HEAD)
        elif op in (OP_SCHEMA, OP_CHANNEL):
            try:
                _read_schema_or_channel(op, _Body(buf, body, nxt), scan)
            except _Malformed as e:
                scan.problems.append(f"{where}: malformed {OP_NAMES[op]} record at byte {pos}: {e}")
        pos = nxt
    if ch:
        cols.append(_lists_to_cols(ch, sq, lt, pt, off, ln))
    if not cols:
        return None
    parts = [np.concatenate(x) if len(cols) > 1 else x[0] for x in zip(*cols, strict=True)]
    return MessageBlock(buf, *parts, where=where)


def _lists_to_cols(
    ch: list[int], sq: list[int], lt: list[int], pt: list[int], off: list[int], ln: list[int]
) -> tuple[np.ndarray, ...]:
    return (
        np.array(ch, np.uint16),
        np.array(sq, np.uint32),
        np.array(lt, np.uint64),
        np.array(pt, np.uint64),
        np.array(off, np.int64),
        np.array(ln, np.int64),
    )


def _uniform_run(
    arr: np.ndarray, buf: Any, pos: int, end: int, n: int
) -> tuple[int, tuple[np.ndarray, ...]] | None:
    """The longest run of Message records of body length ``n`` starting at ``pos`` (>= 64), vectorised."""
    stride = 9 + n
    k = (end - pos) // stride
    rows = arr[pos : pos + k * stride].reshape(k, stride)
    ok = (rows[:, 0] == OP_MESSAGE) & (rows[:, 1:9].copy().view("<u8")[:, 0] == n)
    if not ok.all():
        k = int(np.argmin(ok))
        if k < 64:
            return None
        rows = rows[:k]
    head = rows[:, 9 : 9 + MSG_HEAD].copy()
    offs = pos + 9 + MSG_HEAD + stride * np.arange(k, dtype=np.int64)
    return k, (
        head[:, 0:2].view("<u2")[:, 0].astype(np.uint16),
        head[:, 2:6].view("<u4")[:, 0].astype(np.uint32),
        head[:, 6:14].view("<u8")[:, 0].astype(np.uint64),
        head[:, 14:22].view("<u8")[:, 0].astype(np.uint64),
        offs,
        np.full(k, n - MSG_HEAD, np.int64),
    )


def _read_schema_or_channel(op: int, b: _Body, scan: McapScan, trust: bool = False) -> None:
    """Add a Schema or Channel record to the scan. Records from a CRC-validated summary
    (``trust``) win over differing copies elsewhere, which are damaged: those are reported."""
    start = b.pos
    rec: SchemaRec | ChannelRec
    if op == OP_SCHEMA:
        sid = b.u16()
        name = b.string()
        enc = b.string()
        rec = SchemaRec(sid, name, enc, b.raw(b.u32()))
        if sid == 0:
            return
        table: dict[int, Any] = scan.schemas
    else:
        rec = ChannelRec(b.u16(), b.u16(), b.string(), b.string(), b.str_map())
        table = scan.channels
    key = (op, rec.id)
    if trust:
        scan._trusted.add(key)
    elif key in scan._trusted:
        if table[rec.id] != rec:
            scan.problems.append(
                f"{OP_NAMES[op]} {rec.id} record at byte {start - 9} differs from the summary's "
                "CRC-validated copy (damaged): the summary's is used"
            )
        return
    table[rec.id] = rec


# ------------------------------------------------------------------------------ the scan


def _open(source: str | os.PathLike[str] | bytes | IO[bytes]) -> tuple[Any, str, Any]:
    if isinstance(source, bytes | bytearray | memoryview):
        return bytes(source), "<bytes>", None
    if hasattr(source, "read"):
        data = source.read()  # type: ignore[union-attr]
        return data, str(getattr(source, "name", "<stream>")), None
    path = Path(source)  # type: ignore[arg-type]
    try:
        f = path.open("rb")
    except OSError as e:
        raise InputFormatError(f"{path}: cannot open: {e.strerror}") from None
    with f:
        size = os.fstat(f.fileno()).st_size
        if size == 0:
            return b"", str(path), None
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    return mm, str(path), mm.close


def progress_bar(enabled: bool, total: int, desc: str) -> Any:
    """A tqdm bar advanced by bytes scanned, or None when progress is off."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="B", unit_scale=True, desc=desc, leave=False)


def scan_mcap(
    source: str | os.PathLike[str] | bytes | IO[bytes], *, validate_crcs: bool = True
) -> McapScan:
    """Scan an MCAP file's records. Raises only when nothing at all can be recovered.

    Raises :class:`InputFormatError` if the file is not MCAP, :class:`TruncatedFileError` if it
    ends inside its magic. A file cut later (even inside its Header) is scanned and reported;
    the readers above raise :class:`TruncatedFileError` when such a scan found no channel at all.
    """
    buf, name, closer = _open(source)
    total = len(buf)
    scan = McapScan(source=name, bytes_total=total, _buf=buf, _closer=closer)
    if total < len(MAGIC) or bytes(buf[:8]) != MAGIC:
        head = bytes(buf[:8])
        if MAGIC.startswith(head):  # empty, or cut inside the magic
            what = "empty file" if not total else f"truncated MCAP: only {total} bytes, no records"
            raise TruncatedFileError(f"{name}: {what}", recovered=0)
        scan.close()
        raise InputFormatError(
            f"{name}: not an MCAP file (starts with {head!r}, expected {MAGIC!r})"
        )
    chunk_index = _read_summary(buf, scan, validate_crcs)
    known_chunks = sorted(chunk_index)
    pos = scan.bytes_recovered = 8
    limit = total - (len(MAGIC) if scan.has_footer else 0)
    pending: list[int] = []  # loose message record offsets (outside chunks)
    last_chunk: ChunkRef | None = None
    mx_ids: set[int] = set()  # channel ids of the MessageIndex records after last_chunk
    saw_header = False
    prev = 7  # start of the last record walked (7: before the first)
    while pos < limit:
        if pos + 9 > limit:
            _truncate(scan, pos, f"record header cut off at byte {pos}")
            break
        op, n = REC.unpack_from(buf, pos)
        nxt = pos + 9 + n
        flipped: ChunkRef | None = None
        if op == OP_MESSAGE_INDEX and last_chunk is not None and nxt <= limit:
            m = U32.unpack_from(buf, pos + 11)[0] if n >= 6 else -1
            if 0 <= m <= n - 6 and not m % 16:  # (records may carry padding: spec)
                cid = U16.unpack_from(buf, pos + 9)[0]  # the hot record of the scan: no _Body
                mx_ids.add(cid if cid in scan.channels else -1)  # -1: the index is not trusted
                prev, pos = pos, nxt
                scan.bytes_recovered = pos
                continue
            flipped = _as_chunk(buf, pos, nxt, chunk_index.get(pos))
            if flipped is None:
                mx_ids.add(-1)
                scan.problems.append(
                    f"malformed MessageIndex record at byte {pos}: ignored (its chunk is read whole)"
                )
                prev, pos = pos, nxt
                scan.bytes_recovered = pos
                continue
        elif op != OP_CHUNK and _one_bit(op ^ OP_CHUNK) and nxt <= limit:
            flipped = _as_chunk(buf, pos, nxt, chunk_index.get(pos))
        if flipped is not None:
            scan.problems.append(
                f"record at byte {pos} has opcode {op:#04x} but is a well-formed Chunk (a damaged "
                "opcode): read as a chunk, its CRC decides"
            )
            op = OP_CHUNK
        bad_op = op == 0 or (OP_DATA_END < op < 0x80)
        if bad_op or nxt > limit:
            # the damage may be in the previous record's length: search from just after its start
            skip = {c.offset for c in scan.chunks} | {pos}
            resync = _resync(buf, prev, limit, [c for c in known_chunks if c not in skip])
            while resync is not None and resync in skip:
                resync = _resync(buf, resync, limit, [c for c in known_chunks if c not in skip])
            if nxt > limit and not bad_op and not scan.has_footer and resync is None:
                _truncate(
                    scan,
                    pos,
                    f"{OP_NAMES.get(op, f'opcode {op:#04x}')} record at byte {pos} needs {nxt - total} more bytes",
                )
                break
            scan.problems.append(
                f"corrupt record framing at byte {pos} (opcode {op:#04x}, length {n}): "
                + (
                    f"re-synchronised on the chunk at byte {resync}"
                    if resync
                    else "no later chunk found, rest of file skipped"
                )
            )
            if resync is None:
                scan.bytes_recovered = pos
                break
            pos = resync
            continue
        if op != OP_MESSAGE and pending:
            scan.items.append(_loose_block(buf, pending))
            pending = []
        if op != OP_MESSAGE_INDEX and last_chunk is not None:
            if last_chunk.channel_ids is None and mx_ids and -1 not in mx_ids:
                last_chunk.channel_ids = mx_ids  # complete: another record follows the indexes
            last_chunk, mx_ids = None, set()
        body = _Body(buf, pos + 9, nxt)
        try:
            if op == OP_MESSAGE:
                if n < MSG_HEAD:
                    raise _Malformed("shorter than its fixed fields")
                pending.append(pos)
            elif op == OP_CHUNK:
                last_chunk = flipped or _read_chunk(body, pos, nxt, chunk_index.get(pos))
                scan.items.append(last_chunk)
            elif op == OP_MESSAGE_INDEX:
                pass  # not after a chunk: nothing to index
            elif op in (OP_SCHEMA, OP_CHANNEL):
                _read_schema_or_channel(op, body, scan)
            elif op == OP_HEADER:
                scan.profile = body.string()
                scan.library = body.string()
                saw_header = True
            elif op == OP_ATTACHMENT:
                _read_attachment(body, pos, scan, validate_crcs)
            elif op == OP_METADATA:
                mname = body.string()
                scan.metadata.append((mname, body.str_map()))
            elif op == OP_DATA_END:
                if n != 4:
                    raise _Malformed(f"DataEnd body of {n} bytes, not 4 (a damaged opcode?)")
                crc = body.u32()
                scan.data_end = pos
                if validate_crcs and crc != 0:
                    got = zlib.crc32(memoryview(buf)[:pos])
                    if got != crc:
                        scan.problems.append(
                            f"data section CRC mismatch (stored {crc:#010x}, computed {got:#010x}): the file was modified or damaged"
                        )
                scan.bytes_recovered = nxt
                break
            elif op == OP_FOOTER:
                if n != FOOTER.size or nxt + len(MAGIC) != total:
                    raise _Malformed("a Footer inside the data section (a damaged opcode?)")
                scan.bytes_recovered = nxt
                break
            # other opcodes (summary-section records in the data section, private records) are skipped
        except _Malformed as e:
            scan.problems.append(
                f"malformed {OP_NAMES.get(op, f'opcode {op:#04x}')} record at byte {pos}: {e}: skipped"
            )
        prev, pos = pos, nxt
        scan.bytes_recovered = pos
    if pending:
        scan.items.append(_loose_block(buf, pending))
    found = {c.offset for c in scan.chunks}
    lost = [c for c in known_chunks if c not in found and c < scan.bytes_recovered]
    if lost:
        scan.problems.append(
            f"{len(lost)} chunk(s) listed in the summary's chunk index were not found by the record "
            f"scan (damaged framing), at byte(s) {', '.join(map(str, lost[:5]))}"
            + (" ..." if len(lost) > 5 else "")
            + ": their messages are lost"
        )
    if not saw_header:
        scan.problems.append("no Header record at the start of the file")
    if scan.data_end is not None and not scan.truncated:
        if scan.has_footer:
            scan.bytes_recovered = total  # the summary and footer are intact too
        else:
            scan.truncated = True
            scan.problems.append(
                f"truncated: the file ends inside its summary section (no footer); all data up to byte "
                f"{scan.bytes_recovered} of {total} was recovered, only the index is lost"
            )
    if scan.data_end is None and not scan.truncated:
        if not scan.has_footer:
            _truncate(scan, pos, "the file ends without a DataEnd record or footer")
        else:
            scan.problems.append("no DataEnd record before the summary")
    return scan


def _truncate(scan: McapScan, pos: int, why: str) -> None:
    scan.truncated = True
    n_chunks = len(scan.chunks)
    pct = 100.0 * scan.bytes_recovered / max(scan.bytes_total, 1)
    scan.problems.append(
        f"truncated: {why}; recovered {n_chunks} complete chunk(s), "
        f"bytes 0-{scan.bytes_recovered} of {scan.bytes_total} ({pct:.1f}%); later data is lost"
    )


def _loose_block(buf: Any, offsets: list[int]) -> MessageBlock:
    ch, sq, lt, pt, off, ln = [], [], [], [], [], []
    for p in offsets:
        n = U64.unpack_from(buf, p + 1)[0]
        c, s, lo, pu = MSG.unpack_from(buf, p + 9)
        ch.append(c)
        sq.append(s)
        lt.append(lo)
        pt.append(pu)
        off.append(p + 9 + MSG_HEAD)
        ln.append(n - MSG_HEAD)
    return MessageBlock(buf, *_lists_to_cols(ch, sq, lt, pt, off, ln), where="data section")


def _read_chunk(b: _Body, pos: int, end: int, index_channels: set[int] | None) -> ChunkRef:
    start, stop, usize, crc = CHUNK_HEAD.unpack_from(b.buf, b._take(CHUNK_HEAD.size))
    comp = b.string()
    rlen = b.u64()
    data_start = b._take(rlen)
    if comp not in COMPRESSIONS:
        raise _Malformed(f"unknown compression {comp!r}")
    return ChunkRef(
        offset=pos,
        record_end=end,
        start_time=start,
        end_time=stop,
        uncompressed_size=usize,
        crc=crc,
        compression=comp,
        data_start=data_start,
        data_len=rlen,
        channel_ids=set(index_channels) if index_channels is not None else None,
    )


def _read_attachment(b: _Body, pos: int, scan: McapScan, validate_crcs: bool) -> None:
    start = b.pos
    log_time = b.u64()
    create_time = b.u64()
    name = b.string()
    media = b.string()
    data = b.raw(b.u64())
    crc_end = b.pos
    crc = b.u32()
    if validate_crcs and crc != 0:
        got = zlib.crc32(memoryview(b.buf)[start:crc_end])
        if got != crc:
            scan.problems.append(
                f"attachment {name!r} at byte {pos}: CRC mismatch (stored {crc:#010x}, computed {got:#010x}): skipped"
            )
            return
    scan.attachments.append(AttachmentRec(name, media, log_time, create_time, data))


def _one_bit(x: int) -> bool:
    return x != 0 and not x & (x - 1)


def _as_chunk(buf: Any, pos: int, end: int, index_channels: set[int] | None) -> ChunkRef | None:
    """The record at ``pos`` read as a Chunk, if it is a self-consistent one (else None)."""
    if end - pos < 9 + 40:
        return None
    try:
        c = _read_chunk(_Body(buf, pos + 9, end), pos, end, index_channels)
    except (_Malformed, struct.error):
        return None
    ok = c.data_start + c.data_len == end and c.start_time <= c.end_time
    return c if ok else None


def _resync(buf: Any, pos: int, limit: int, known_chunks: list[int]) -> int | None:
    """Offset of the next plausible Chunk record after ``pos`` (summary offsets first)."""
    for c in known_chunks:
        if c > pos:
            return c
    find = buf.find
    p = pos + 1
    while True:
        p = find(b"\x06", p, limit)
        if p < 0 or p + 9 + 32 > limit:
            return None
        n = U64.unpack_from(buf, p + 1)[0]
        if p + 9 + n <= limit and n >= 40:
            try:
                b = _Body(buf, p + 9, p + 9 + n)
                c = _read_chunk(b, p, p + 9 + n, None)
                if c.data_start + c.data_len == p + 9 + n and c.start_time <= c.end_time:
                    return p
            except (_Malformed, struct.error):
                pass
        p += 1


def _read_summary(buf: Any, scan: McapScan, validate_crcs: bool) -> dict[int, set[int]]:
    """Footer and summary, when intact: statistics and each chunk's channel ids by chunk offset."""
    total = len(buf)
    fpos = total - len(MAGIC) - FOOTER_LEN
    if fpos < 8 or bytes(buf[total - 8 :]) != MAGIC or buf[fpos] != OP_FOOTER:
        return {}
    if U64.unpack_from(buf, fpos + 1)[0] != FOOTER.size:
        return {}
    summary_start, _offsets_start, crc = FOOTER.unpack_from(buf, fpos + 9)
    scan.has_footer = True
    if summary_start == 0:
        return {}
    if not 8 <= summary_start <= fpos:
        scan.problems.append(
            f"footer points at an impossible summary offset {summary_start}: summary ignored"
        )
        return {}
    validated = validate_crcs and crc != 0
    if validated:
        got = zlib.crc32(memoryview(buf)[summary_start : fpos + 9 + 16])
        if got != crc:
            scan.problems.append(
                f"summary CRC mismatch (stored {crc:#010x}, computed {got:#010x}): summary ignored"
            )
            return {}
    out: dict[int, set[int]] = {}
    pos = summary_start
    try:
        while pos < fpos:
            op, n = REC.unpack_from(buf, pos)
            nxt = pos + 9 + n
            if nxt > fpos:
                raise _Malformed("record overruns the footer")
            b = _Body(buf, pos + 9, nxt)
            if op in (OP_SCHEMA, OP_CHANNEL):
                _read_schema_or_channel(op, b, scan, trust=validated)
            elif op == OP_CHUNK_INDEX:
                _t0, _t1, start, _ln, mlen = CI_HEAD.unpack_from(buf, pos + 9)
                m0 = pos + 9 + CI_HEAD.size
                if m0 + mlen > nxt or mlen % 10:
                    raise _Malformed("chunk index map overruns its record")
                out[start] = {k for k, _ in struct.iter_unpack("<HQ", buf[m0 : m0 + mlen])}
            elif op == OP_STATISTICS:
                scan.statistics = {
                    "message_count": b.u64(),
                    "schema_count": b.u16(),
                    "channel_count": b.u32(),
                    "attachment_count": b.u32(),
                    "metadata_count": b.u32(),
                    "chunk_count": b.u32(),
                    "message_start_time": b.u64(),
                    "message_end_time": b.u64(),
                    "channel_message_counts": b.u16_u64_map(),
                }
            pos = nxt
    except (_Malformed, struct.error) as e:
        scan.problems.append(
            f"malformed summary record at byte {pos}: {e}: rest of summary ignored"
        )
    return out
