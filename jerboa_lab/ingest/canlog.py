"""CAN log files through python-can's readers and writers, chosen by file suffix.

=========  =====================================  ===============
suffix     format                                 python-can
=========  =====================================  ===============
``.log``   candump ``-L`` / ``-l`` (timestamped)  CanutilsLogReader / Writer
``.asc``   Vector ASCII                           ASCReader / ASCWriter
``.blf``   Vector binary logging format           BLFReader / BLFWriter
``.trc``   PEAK PCAN-View trace                   TRCReader
``.csv``   python-can CSV frames                  CSVReader
``.gz``    any text format above, gzip'd          (decompressed on the fly)
=========  =====================================  ===============

Frames come back as one :class:`FrameBatch` plus a :class:`LogInfo` (format, channels and the
channel of each frame, and the damage found).

Damaged lines of the text logs a lab meets after a crash or a bad disk (candump ``.log``,
Vector ``.asc`` and python-can ``.csv``: a line cut short, non-hex data, a data length that disagrees with the DLC, a
garbage line) are **skipped, counted and named with their line numbers** in
:attr:`LogInfo.damaged` / :attr:`LogInfo.problems`, never decoded with a guessed DLC: one bad line
does not cost the good frames around it. A last line without its end-of-line (what a killed
``candump -L can0 > run.log`` leaves, e.g. ``(1700000``) is **truncation**: it is not decoded
(its data may be cut at any byte) and :attr:`LogInfo.truncated` is set. ``strict=True`` restores
all-or-nothing: the first damaged or cut line is an :class:`InputFormatError` naming it.
TRC and BLF are read by python-can as a whole: anything that does not parse there is an
:class:`InputFormatError` naming the file and the line, never a traceback. A file that yields no
frame at all is an error too: notably candump's default *screen* format (``can0  123   [8]  11 22
...``), which has no timestamps and cannot be analysed.
"""

from __future__ import annotations

import binascii
import gzip
import io
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from jerboa_lab.errors import InputFormatError, TruncatedFileError
from jerboa_lab.ingest.sources import Source
from jerboa_lab.model.frames import FrameBatch, FrameFlags

READ_FORMATS: dict[str, str] = {
    ".log": "candump",
    ".asc": "asc",
    ".blf": "blf",
    ".trc": "trc",
    ".csv": "csv",
}
WRITE_FORMATS: dict[str, str] = {".log": "candump", ".asc": "asc", ".blf": "blf"}
BINARY_FORMATS = {"blf"}
CHUNK_FRAMES = 1 << 16

_SCREEN_RE = re.compile(r"^\s*\S+\s+[0-9A-Fa-f]{1,8}\s+\[\d{1,2}\](\s+[0-9A-Fa-f]{2})*\s*$")
_CANDUMP_RE = re.compile(r"^\(\d+(\.\d*)?\)\s+\S+\s+[0-9A-Fa-f]{1,8}#")
EXPECTED = {
    "candump": "'(TIMESTAMP) CHANNEL ID#DATA' lines as written by 'candump -L'",
    "asc": "Vector ASC lines",
    "trc": "PCAN-View TRC lines",
    "csv": "python-can CSV rows 'timestamp,arbitration_id,extended,remote,error,dlc,data'",
    "blf": "Vector BLF objects",
}


@dataclass
class LogInfo:
    """What a CAN log held besides its frames."""

    path: str
    format: str
    frames: int = 0
    channels: list[str] = field(default_factory=list)  # channel names, in order of appearance
    channel_index: np.ndarray = field(default_factory=lambda: np.empty(0, np.int16))  # per frame
    fd_frames: int = 0  # CAN FD frames (payload cut to 8 bytes)
    problems: list[str] = field(default_factory=list)
    lines: int = 0  # text lines read (text formats)
    damaged_lines: int = 0  # lines skipped as damaged (the cut last line not included)
    damaged: list[DamagedLine] = field(default_factory=list)  # the first MAX_NAMED of them
    truncated: bool = False  # the last line was cut off (no end-of-line): not decoded
    truncated_line: DamagedLine | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "format": self.format,
            "frames": self.frames,
            "channels": list(self.channels),
            "fd_frames": self.fd_frames,
            "problems": list(self.problems),
            "lines": self.lines,
            "damaged_lines": self.damaged_lines,
            "damaged": [d.to_dict() for d in self.damaged],
            "truncated": self.truncated,
            "truncated_line": self.truncated_line.to_dict() if self.truncated_line else None,
        }


MAX_NAMED = 50  # damaged lines named one by one; the rest are counted


@dataclass(frozen=True)
class DamagedLine:
    """One line of a text log that was not decoded, and why."""

    lineno: int
    reason: str
    text: str  # the line, shortened to 80 characters

    def to_dict(self) -> dict[str, Any]:
        return {"line": self.lineno, "reason": self.reason, "text": self.text}

    def __str__(self) -> str:
        return f"line {self.lineno} ({self.reason}): {self.text!r}"


@dataclass
class LineDamage:
    """What :func:`iter_log` found wrong in a text log, filled in as it reads."""

    lines: int = 0
    count: int = 0
    named: list[DamagedLine] = field(default_factory=list)
    truncated: DamagedLine | None = None

    def add(self, d: DamagedLine) -> None:
        self.count += 1
        if len(self.named) < MAX_NAMED:
            self.named.append(d)


def log_format(path: str | Path, table: dict[str, str] = READ_FORMATS) -> tuple[str, bool]:
    """(format, gzipped) of a CAN log from its suffix; InputFormatError for any other suffix."""
    suffixes = [s.lower() for s in Path(path).suffixes]
    gz = bool(suffixes) and suffixes[-1] == ".gz"
    if gz:
        suffixes = suffixes[:-1]
    fmt = table.get(suffixes[-1]) if suffixes else None
    if fmt is None:
        known = ", ".join(sorted(table)) + " (and .gz of the text formats)"
        raise InputFormatError(f"{path}: not a CAN log suffix I can handle; known: {known}")
    if gz and fmt in BINARY_FORMATS:
        raise InputFormatError(f"{path}: gzip'd {fmt.upper()} is not supported; gunzip it first")
    return fmt, gz


def is_can_log(path: str | Path) -> bool:
    try:
        log_format(path)
    except InputFormatError:
        return False
    return True


# ------------------------------------------------------------------------------------- reading


class _LineCounter:
    """A text stream that remembers how many lines were read and the last one (for errors)."""

    def __init__(self, stream: IO[str]):
        self._s = stream
        self.lineno = 0
        self.line = ""

    def __iter__(self) -> _LineCounter:
        return self

    def __next__(self) -> str:
        line = self._s.readline()
        if not line:
            raise StopIteration
        self.lineno += 1
        self.line = line
        return line

    def readline(self, *a: Any) -> str:
        line = self._s.readline(*a)
        if line:
            self.lineno += 1
            self.line = line
        return line

    def __getattr__(self, name: str) -> Any:
        return getattr(self._s, name)


def _reader(fmt: str, stream: Any) -> Any:
    from can.io import asc, blf, canutils, trc
    from can.io import csv as can_csv

    if fmt == "candump":
        return canutils.CanutilsLogReader(stream)
    if fmt == "asc":
        return asc.ASCReader(stream, relative_timestamp=False)
    if fmt == "blf":
        return blf.BLFReader(stream)
    if fmt == "trc":
        return trc.TRCReader(stream)
    return can_csv.CSVReader(stream)


def _shown(text: str) -> str:
    text = text.rstrip("\r\n")
    return text if len(text) <= 80 else text[:77] + "..."


def _parse_error(path: str, fmt: str, lines: _LineCounter | None, exc: BaseException) -> str:
    if lines is None:
        return f"{path}: not a valid {fmt.upper()} file ({type(exc).__name__}: {exc})"
    text = lines.line.rstrip("\r\n")
    shown = _shown(text)
    where = f"{path}: line {lines.lineno}"
    if fmt == "candump" and _SCREEN_RE.match(text):
        return (
            f"{where}: this is candump's default screen format ({shown!r}), which has no "
            "timestamps; record logs with 'candump -L can0 > run.log' (or 'candump -l can0')"
        )
    return f"{where}: cannot parse {shown!r}: expected {EXPECTED[fmt]}"


def _damage_error(path: str, fmt: str, d: DamagedLine) -> str:
    """The one-line error for a damaged line (strict mode, or a file with no good line)."""
    where = f"{path}: line {d.lineno}"
    if d.reason == SCREEN_REASON:
        return (
            f"{where}: this is candump's default screen format ({d.text!r}), which has no "
            "timestamps; record logs with 'candump -L can0 > run.log' (or 'candump -l can0')"
        )
    if d.reason == CUT_REASON:
        return (
            f"{where}: the file ends inside this line ({d.text!r}): it was cut off (a logger "
            "killed while writing?); read it without strict mode to keep the lines before it"
        )
    return f"{where}: cannot parse {d.text!r} ({d.reason}): expected {EXPECTED[fmt]}"


SCREEN_REASON = "candump screen format, no timestamp"
CUT_REASON = "cut off: no end-of-line"
# ------------------------------------------------------------------------ candump -L / -l lines

_CANDUMP_LINE = re.compile(
    r"\((?P<t>[0-9]+(?:\.[0-9]*)?)\)\s+(?P<ch>\S+)\s+(?P<id>[0-9A-Fa-f]+)#(?P<data>\S*)"
    r"(?:\s+(?P<dir>[RTrt]))?"
)
_HEX_RE = re.compile(r"[0-9A-Fa-f]*")
# the common case, a well-formed classic data frame, checked by one match (fast path)
_CANDUMP_PLAIN = re.compile(
    r"\(([0-9]+(?:\.[0-9]*)?)\)\s+(\S+)\s+([0-7][0-9A-Fa-f]{2}|[0-9A-Fa-f]{8})#"
    r"((?:[0-9A-Fa-f]{2}){0,8})(?:\s+([RTrt]))?"
)
_EXT, _TX = int(FrameFlags.EXTENDED), int(FrameFlags.TX)
CAN_ERR_FLAG = 0x20000000
CAN_ERR_BUSERROR = 0x80
FD_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))
_Row = tuple[float, int, int, int, bytes, Any]  # t, id, dlc, flags, data, channel


class _Damaged(Exception):
    """A line that is not a well-formed frame (message = the reason)."""


def _hex_bytes(h: str, what: str) -> bytes:
    if len(h) % 2:
        raise _Damaged(f"odd number of hex digits in the {what}")
    if not _HEX_RE.fullmatch(h):
        raise _Damaged(f"non-hex {what}")
    return bytes.fromhex(h)


def parse_candump_line(text: str) -> _Row:
    """One ``candump -L`` line as (t, id, dlc, flags, data, channel); _Damaged if malformed.

    Strict about everything that would otherwise need a guess: the ID has 3 (standard, at most
    0x7FF) or 8 (extended) hex digits as candump writes them, the data an even number of hex
    digits, at most 8 bytes (CAN FD: one of its lengths), so a corrupted line is never decoded
    with a DLC made up from whatever digits are left.
    """
    m = _CANDUMP_LINE.fullmatch(text)
    if m is None:
        if _SCREEN_RE.match(text):
            raise _Damaged(SCREEN_REASON)
        raise _Damaged("not '(TIME) CHANNEL ID#DATA'")
    t = float(m["t"])
    id_txt, data = m["id"], m["data"]
    arb = int(id_txt, 16)
    if len(id_txt) == 3:
        if arb > 0x7FF:
            raise _Damaged(f"standard ID {id_txt} above 7FF")
        flags = 0
    elif len(id_txt) == 8:
        flags = int(FrameFlags.EXTENDED)
    else:
        raise _Damaged(f"ID of {len(id_txt)} hex digits (candump writes 3 or 8)")
    d = m["dir"]
    if d is not None and d in "Tt":
        flags |= int(FrameFlags.TX)
    ch_txt = m["ch"]
    ch: Any = int(ch_txt) if ch_txt.isdigit() else ch_txt
    if flags & FrameFlags.EXTENDED and arb & CAN_ERR_FLAG and arb & CAN_ERR_BUSERROR:
        if data:
            _hex_bytes(data, "error-frame data")
        return t, 0, 0, int(FrameFlags.ERROR) | (flags & int(FrameFlags.TX)), b"", ch
    arb &= 0x1FFFFFFF
    if data[:1] == "#":  # CAN FD: '##' + flags digit + data
        if len(data) < 2 or not _HEX_RE.fullmatch(data[1]):
            raise _Damaged("CAN FD frame without its flags digit")
        payload = _hex_bytes(data[2:], "data")
        if len(payload) not in FD_LENGTHS:
            raise _Damaged(f"{len(payload)} data bytes is not a CAN FD length")
        return t, arb, min(len(payload), 15), flags | int(FrameFlags.FD), payload[:8], ch
    if data[:1] in ("R", "r"):
        rest = data[1:]
        if rest and not (len(rest) == 1 and rest in "012345678"):
            raise _Damaged(f"remote frame with DLC {rest!r}")
        return t, arb, int(rest or 0), flags | int(FrameFlags.REMOTE), b"", ch
    if "_" in data:  # 8 bytes with a DLC 9-15 hint (candump -8)
        data, _, hint = data.partition("_")
        if len(data) != 16 or len(hint) != 1 or hint not in "9ABCDEFabcdef":
            raise _Damaged("bad '_DLC' suffix")
    payload = _hex_bytes(data, "data")
    if len(payload) > 8:
        raise _Damaged(f"{len(payload)} data bytes: classic CAN carries at most 8")
    return t, arb, len(payload), flags, payload, ch


# ------------------------------------------------------------------------ Vector ASC lines

_ASC_OK = re.compile(
    r"(date\s|base\s|(no\s+)?internal\s+events|//|begin\s+triggerblock|end\s+triggerblock)", re.I
)
_ASC_TS = re.compile(r"[0-9]+\.[0-9]+(\s|$)")
_ASC_FRAME = re.compile(r"[0-9]+\.[0-9]+\s+[0-9]+\s+(?P<rest>.*)")
_ASC_MSG = re.compile(r"[0-9]+\.[0-9]+\s+([0-9]+\s+(\w+\s+(Tx|Rx)|ErrorFrame)|CANFD)")
_ASC_HEX_ID = re.compile(r"[0-9A-Fa-f]{1,8}x?")
_NOT_TEXT = re.compile(r"[\x00-\x08\x0b-\x1f\x7f\ufffd]")
_ASC_PLAIN = re.compile(  # the common case: a classic data frame, hex base (fast path)
    r"[0-9]+\.[0-9]+\s+[0-9]+\s+[0-9A-Fa-f]{1,8}x?\s+(?:Rx|Tx)\s+d\s+([0-9A-Fa-f])"
    r"((?:\s+[0-9A-Fa-f]{2})*)(?:\s+\S.*)?"
)


def check_asc_line(text: str, base: int = 16) -> None:
    """_Damaged if an ASC line is a frame whose ID, DLC or data bytes do not hold together.

    Lines python-can's ASC reader skips on purpose (comments, status, statistics, J1939
    transport, CAN FD are read by it) pass; a line that is neither a known ASC line nor
    timestamped is garbage.
    """
    if _NOT_TEXT.search(text):
        raise _Damaged("bytes that are not text")
    if base == 16:
        m = _ASC_PLAIN.fullmatch(text)
        if m is not None and len(m[2]) // 3 >= min(8, int(m[1], 16)):
            return
    if not text or _ASC_OK.match(text):
        return
    if not _ASC_TS.match(text):
        raise _Damaged("not an ASC line")
    m = _ASC_FRAME.fullmatch(text)
    if m is None:
        return  # a timestamped event without a numbered channel (CAN 1 Status:, CANFD, ...)
    tok = m["rest"].split()
    if not tok or not _ASC_HEX_ID.fullmatch(tok[0]):
        return  # Statistic:, J1939TP, ...: not a frame line
    if tok[0].lower().startswith("errorframe"):
        return
    if not _ASC_MSG.match(text):
        raise _Damaged("no Rx/Tx after the ID")
    if base != 16 and not tok[0].rstrip("xX").isdigit():
        raise _Damaged("ID is not a decimal number (base dec)")
    if len(tok) < 3 or tok[2][:1].lower() not in ("d", "r"):
        raise _Damaged("expected 'd' (data) or 'r' (remote) after the direction")
    if tok[2][:1].lower() == "r":
        return
    if len(tok) < 4:
        raise _Damaged("data frame without its DLC")
    try:
        dlc = int(tok[3], base)
    except ValueError:
        raise _Damaged(f"DLC {tok[3]!r} is not a number") from None
    if not 0 <= dlc <= 15:
        raise _Damaged(f"DLC {dlc} out of range")
    need = min(8, dlc)
    got = tok[4 : 4 + need]
    if len(got) < need:
        raise _Damaged(f"DLC {dlc} but {len(got)} data bytes")
    for b in got:
        try:
            ok = len(b) <= (2 if base == 16 else 3) and 0 <= int(b, base) <= 255
        except ValueError:
            ok = False
        if not ok:
            raise _Damaged(f"data byte {b!r} is not a byte")


def check_csv_line(text: str, base: int = 16) -> None:
    """_Damaged unless a python-can CSV row holds together (its DLC matches its data)."""
    if _NOT_TEXT.search(text):
        raise _Damaged("bytes that are not text")
    if text.lower().startswith("timestamp,"):
        return  # the header
    parts = text.split(",")
    if len(parts) != 7:
        raise _Damaged(f"{len(parts)} fields, expected 7")
    ts, arb, ext, rtr, err, dlc_txt, data = parts
    try:
        t = float(ts)
        ident = int(arb, 16)
        dlc = int(dlc_txt)
    except ValueError:
        raise _Damaged("time, ID or DLC is not a number") from None
    if t != t or t in (float("inf"), float("-inf")):
        raise _Damaged("time is not finite")
    if any(f not in ("0", "1") for f in (ext, rtr, err)):
        raise _Damaged("extended/remote/error flags must be 0 or 1")
    if ident > (0x1FFFFFFF if ext == "1" else 0x7FF):
        raise _Damaged(f"ID {arb} too large for its kind")
    try:
        payload = binascii.a2b_base64(data.encode("ascii"), strict_mode=True)
    except (binascii.Error, ValueError, UnicodeEncodeError):
        raise _Damaged("data is not base64") from None
    if not 0 <= dlc <= 64:
        raise _Damaged(f"DLC {dlc} out of range")
    if rtr == "0" and err == "0" and len(payload) != dlc:  # remote and error frames carry none
        raise _Damaged(f"DLC {dlc} but {len(payload)} data bytes")


class _CheckedLines:
    """Text lines for a python-can reader, with damaged lines left out and recorded."""

    def __init__(self, lines: _LineCounter, check: Any, on_damage: Any, drop_blank: bool = False):
        self._lines = lines
        self._check = check
        self._on_damage = on_damage
        self._drop_blank = drop_blank  # readers that cannot take an empty line (CSV)
        self.base = 16

    def __iter__(self) -> _CheckedLines:
        return self

    def __next__(self) -> str:
        line = self.readline()
        if not line:
            raise StopIteration
        return line

    def readline(self, *a: Any) -> str:
        while True:
            line = self._lines.readline(*a)
            if not line:
                return line
            text = line.strip()
            if not text and self._drop_blank:
                continue
            if text[:4].lower() == "base":
                self.base = 10 if "dec" in text.lower() else 16
            try:
                if not line.endswith("\n") and text:
                    raise _Damaged(CUT_REASON)
                self._check(text, self.base)
            except _Damaged as e:
                self._on_damage(DamagedLine(self._lines.lineno, str(e), _shown(text)))
                continue
            return line

    def __getattr__(self, name: str) -> Any:
        return getattr(self._lines, name)


# ------------------------------------------------------------------------ reading


def _message_rows(reader: Any) -> Iterator[_Row]:
    """python-can messages as rows."""
    for m in reader:
        f = (
            int(m.is_extended_id)
            | (int(m.is_error_frame) << 1)
            | (int(m.is_remote_frame) << 2)
            | (int(m.is_fd) << 3)
            | ((not m.is_rx) << 4)
        )
        dlc = min(m.dlc, 15) if m.is_fd else min(m.dlc, 8)
        yield m.timestamp, m.arbitration_id, dlc, f, bytes(m.data[:8]) if m.data else b"", m.channel


def _candump_rows(lines: _LineCounter, on_damage: Any) -> Iterator[_Row]:
    plain = _CANDUMP_PLAIN.fullmatch
    chans: dict[str, Any] = {}
    for line in lines:
        text = line.strip()
        if not text:
            continue
        try:
            if not line.endswith("\n"):
                raise _Damaged(CUT_REASON)
            m = plain(text)
            if m is None:
                yield parse_candump_line(text)
                continue
            t, ch_txt, id_txt, data, d = m.groups()
            ch = chans.get(ch_txt)
            if ch is None:
                ch = chans[ch_txt] = int(ch_txt) if ch_txt.isdigit() else ch_txt
            arb = int(id_txt, 16)
            flags = 0 if len(id_txt) == 3 else _EXT
            if flags and arb & CAN_ERR_FLAG and arb & CAN_ERR_BUSERROR:
                yield parse_candump_line(text)  # an error frame: the general path
                continue
            if d is not None and d in "Tt":
                flags |= _TX
            payload = bytes.fromhex(data)
            yield float(t), arb & 0x1FFFFFFF, len(payload), flags, payload, ch
        except _Damaged as e:
            on_damage(DamagedLine(lines.lineno, str(e), _shown(text)))
        except (ValueError, OverflowError) as e:
            on_damage(DamagedLine(lines.lineno, f"{type(e).__name__}: {e}", _shown(text)))


def iter_log(
    path: str | Path,
    *,
    chunk: int = CHUNK_FRAMES,
    progress: Any = None,
    strict: bool = False,
    damage: LineDamage | None = None,
) -> Iterator[tuple[FrameBatch, list[int | str | None], np.ndarray]]:
    """Yield (frames, channel names so far, channel index per frame) in chunks of ``chunk`` frames.

    ``progress``: an object with ``update(n_bytes)`` (e.g. tqdm over the file size).
    ``damage``: filled with the damaged and cut lines skipped (candump and ASC); with
    ``strict`` the first of them raises :class:`InputFormatError` instead.
    """
    path = Path(path)
    fmt, gz = log_format(path)
    dmg = damage if damage is not None else LineDamage()
    try:
        raw: IO[bytes] = open(path, "rb")  # noqa: SIM115 (closed in finally)
    except OSError as e:
        raise InputFormatError(f"{path}: cannot open: {e.strerror}") from None
    lines: _LineCounter | None = None
    size = path.stat().st_size

    def on_damage(d: DamagedLine) -> None:
        if strict:
            if d.reason == CUT_REASON:
                raise TruncatedFileError(_damage_error(str(path), fmt, d), recovered=None)
            raise InputFormatError(_damage_error(str(path), fmt, d))
        if d.reason == CUT_REASON:
            dmg.truncated = d
        else:
            dmg.add(d)

    try:
        body: IO[bytes] = gzip.GzipFile(fileobj=raw, mode="rb") if gz else raw
        chans: dict[Any, int] = {}
        names: list[int | str | None] = []
        last_pos = 0
        try:
            rows: Iterator[_Row]
            if fmt in BINARY_FORMATS:
                rows = _message_rows(_reader(fmt, body))
            else:
                text = io.TextIOWrapper(body, encoding="utf-8", errors="replace", newline=None)
                lines = _LineCounter(text)
                if fmt == "candump":
                    rows = _candump_rows(lines, on_damage)
                elif fmt == "asc":
                    checked = _CheckedLines(lines, check_asc_line, on_damage)
                    rows = _message_rows(_reader(fmt, checked))
                elif fmt == "csv":
                    checked = _CheckedLines(lines, check_csv_line, on_damage, drop_blank=True)
                    rows = _message_rows(_reader(fmt, checked))
                else:
                    rows = _message_rows(_reader(fmt, lines))
            while True:
                cols: tuple[list[Any], ...] = ([], [], [], [], [], [])
                t_, id_, dlc_, fl_, data_, ch_ = cols
                for t, arb, dlc, f, data, c in rows:
                    t_.append(t)
                    id_.append(arb)
                    dlc_.append(dlc)
                    fl_.append(f)
                    data_.append(data)
                    ci = chans.get(c)
                    if ci is None:
                        ci = chans[c] = len(names)
                        names.append(c)
                    ch_.append(ci)
                    if len(t_) >= chunk:
                        break
                if lines is not None:
                    dmg.lines = lines.lineno
                if not t_:
                    return
                if progress is not None:
                    # python-can's readers close the file at its end
                    pos = size if raw.closed else raw.tell()
                    progress.update(pos - last_pos)
                    last_pos = pos
                yield _to_batch(t_, id_, dlc_, fl_, data_), names, np.asarray(ch_, np.int16)
        except InputFormatError:
            raise
        except (ValueError, IndexError, KeyError, struct.error, OverflowError, EOFError) as e:
            raise InputFormatError(_parse_error(str(path), fmt, lines, e)) from None
        except Exception as e:  # python-can readers raise their own types (BLFParseError, ...)
            if type(e).__module__.startswith(("can", "gzip", "zlib")) or isinstance(
                e, OSError | gzip.BadGzipFile
            ):
                raise InputFormatError(_parse_error(str(path), fmt, lines, e)) from None
            raise
    finally:
        raw.close()


def _to_batch(
    t: list[float], ids: list[int], dlc: list[int], flags: list[int], data: list[bytes]
) -> FrameBatch:
    n = len(t)
    buf = b"".join(d.ljust(8, b"\0") for d in data)
    arr = np.frombuffer(buf, np.uint8).reshape(n, 8).copy()
    return FrameBatch(
        np.asarray(t, np.float64),
        np.asarray(ids, np.uint32),
        np.asarray(dlc, np.uint8),
        arr,
        np.asarray(flags, np.uint8),
    )


def read_log(
    path: str | Path, *, progress: bool = False, strict: bool = False
) -> tuple[FrameBatch, LogInfo]:
    """Every good frame of a CAN log, in file order, and what else the log said.

    Damaged lines are skipped and named in ``info.damaged`` / ``info.problems``, a cut last line
    sets ``info.truncated`` (module docstring); ``strict=True`` raises on the first of them. A
    log with no good frame at all raises :class:`InputFormatError`.
    """
    path = Path(path)
    fmt, _ = log_format(path)
    bar = _progress(path, progress)
    parts: list[FrameBatch] = []
    chidx: list[np.ndarray] = []
    names: list[Any] = []
    dmg = LineDamage()
    try:
        for b, ch_names, ci in iter_log(path, progress=bar, strict=strict, damage=dmg):
            names = ch_names
            parts.append(b)
            chidx.append(ci)
    finally:
        if bar is not None:
            bar.close()
    frames = FrameBatch.concat(parts)
    info = LogInfo(
        path=str(path),
        format=fmt,
        frames=len(frames),
        channels=[_channel_name(c) for c in names],
        channel_index=np.concatenate(chidx) if chidx else np.empty(0, np.int16),
        fd_frames=int(np.count_nonzero(frames.flags & FrameFlags.FD)),
        lines=dmg.lines,
        damaged_lines=dmg.count,
        damaged=list(dmg.named),
        truncated=dmg.truncated is not None,
        truncated_line=dmg.truncated,
    )
    if not len(frames):
        first = dmg.named[0] if dmg.named else dmg.truncated
        if first is not None:
            raise InputFormatError(_damage_error(str(path), fmt, first))
        size = path.stat().st_size
        what = "is empty" if size == 0 else f"holds no CAN frames ({size} bytes)"
        raise InputFormatError(f"{path}: {what}; expected {EXPECTED[fmt]}")
    info.problems.extend(damage_problems(info))
    if info.fd_frames:
        info.problems.append(f"{info.fd_frames} CAN FD frames: payloads beyond 8 bytes not kept")
    return frames, info


def damage_problems(info: LogInfo) -> list[str]:
    """The damage of a read log as problem lines (what ``info`` prints and reports keep)."""
    out: list[str] = []
    if info.damaged_lines:
        named = ", ".join(str(d) for d in info.damaged[:5])
        more = info.damaged_lines - min(5, len(info.damaged))
        tail = f", and {more} more" if more else ""
        out.append(
            f"{info.damaged_lines} of {info.lines} lines damaged and skipped, not decoded: "
            f"{named}{tail}"
        )
    if info.truncated_line is not None:
        d = info.truncated_line
        out.append(
            f"truncated: the file ends inside line {d.lineno} ({d.text!r}), which was not "
            f"decoded; the {info.frames} frames before it were read"
        )
    return out


def _channel_name(c: Any) -> str:
    return "default" if c is None else str(c)


def _progress(path: Path, enabled: bool) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(
        delay=1.0,
        total=path.stat().st_size,
        unit="B",
        unit_scale=True,
        desc=f"reading {path.name}",
        leave=False,
        mininterval=0.5,
    )


# ------------------------------------------------------------------------------------- writing


def write_log(
    path: str | Path,
    frames: FrameBatch,
    *,
    channel: int | str | None = None,
    progress: bool = False,
    chunk: int = CHUNK_FRAMES,
) -> int:
    """Write frames to a candump ``.log``, ``.asc`` or ``.blf`` (or ``.log.gz``/``.asc.gz``).

    ``channel`` defaults to ``can0`` for candump and 1 for ASC/BLF. Returns frames written.
    """
    import can

    path = Path(path)
    fmt, _ = log_format(path, WRITE_FORMATS)
    if channel is None:
        channel = "can0" if fmt == "candump" else 0  # python-can numbers ASC/BLF channels from 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            delay=1.0, total=len(frames), unit="frame", unit_scale=True, desc=f"writing {path.name}"
        )
    try:
        writer = can.Logger(str(path))
    except (OSError, ValueError) as e:
        raise InputFormatError(f"{path}: cannot write: {e}") from None
    n = 0
    try:
        for i in range(0, len(frames), chunk):
            part = frames.take(slice(i, i + chunk))
            for m in part.to_messages(channel=channel):
                writer.on_message_received(m)
            n += len(part)
            if bar is not None:
                bar.update(len(part))
    finally:
        writer.stop()
        if bar is not None:
            bar.close()
    return n


class CanLogSource(Source):
    """A CAN log file as a :class:`~jerboa_lab.ingest.sources.Source` (chunks of frames)."""

    kind = "canlog"

    def __init__(
        self, path: str | Path, profile: Any = None, *, chunk: int = CHUNK_FRAMES, **_: Any
    ):
        self.path = Path(path)
        self.profile = profile
        self.chunk = chunk
        self.format, _gz = log_format(self.path)

    def batches(self) -> Iterator[FrameBatch]:
        for b, _names, _ci in iter_log(self.path, chunk=self.chunk):
            yield b
