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
channel of each frame). Anything that does not parse is an :class:`InputFormatError` naming the
file, the line and what was expected, never a traceback: notably candump's default *screen* format
(``can0  123   [8]  11 22 ...``), which has no timestamps and cannot be analysed.
"""

from __future__ import annotations

import gzip
import io
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from jerboa_lab.errors import InputFormatError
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

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "format": self.format,
            "frames": self.frames,
            "channels": list(self.channels),
            "fd_frames": self.fd_frames,
            "problems": list(self.problems),
        }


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


def _parse_error(path: str, fmt: str, lines: _LineCounter | None, exc: BaseException) -> str:
    if lines is None:
        return f"{path}: not a valid {fmt.upper()} file ({type(exc).__name__}: {exc})"
    text = lines.line.rstrip("\r\n")
    shown = text if len(text) <= 80 else text[:77] + "..."
    where = f"{path}: line {lines.lineno}"
    if fmt == "candump" and _SCREEN_RE.match(text):
        return (
            f"{where}: this is candump's default screen format ({shown!r}), which has no "
            "timestamps; record logs with 'candump -L can0 > run.log' (or 'candump -l can0')"
        )
    return f"{where}: cannot parse {shown!r}: expected {EXPECTED[fmt]}"


def iter_log(
    path: str | Path, *, chunk: int = CHUNK_FRAMES, progress: Any = None
) -> Iterator[tuple[FrameBatch, list[int | str | None], np.ndarray]]:
    """Yield (frames, channel names so far, channel index per frame) in chunks of ``chunk`` frames.

    ``progress``: an object with ``update(n_bytes)`` (e.g. tqdm over the file size).
    """
    path = Path(path)
    fmt, gz = log_format(path)
    try:
        raw: IO[bytes] = open(path, "rb")  # noqa: SIM115 (closed in finally)
    except OSError as e:
        raise InputFormatError(f"{path}: cannot open: {e.strerror}") from None
    lines: _LineCounter | None = None
    size = path.stat().st_size
    try:
        body: IO[bytes] = gzip.GzipFile(fileobj=raw, mode="rb") if gz else raw
        if fmt in BINARY_FORMATS:
            stream: Any = body
        else:
            text = io.TextIOWrapper(body, encoding="utf-8", errors="replace", newline=None)
            lines = stream = _LineCounter(text)
        chans: dict[Any, int] = {}
        names: list[int | str | None] = []
        last_pos = 0
        try:
            it = iter(_reader(fmt, stream))
            while True:
                cols: tuple[list[Any], ...] = ([], [], [], [], [], [])
                t_, id_, dlc_, fl_, data_, ch_ = cols
                for m in it:
                    t_.append(m.timestamp)
                    id_.append(m.arbitration_id)
                    f = (
                        int(m.is_extended_id)
                        | (int(m.is_error_frame) << 1)
                        | (int(m.is_remote_frame) << 2)
                        | (int(m.is_fd) << 3)
                        | ((not m.is_rx) << 4)
                    )
                    fl_.append(f)
                    dlc_.append(min(m.dlc, 15) if m.is_fd else min(m.dlc, 8))
                    data_.append(bytes(m.data[:8]) if m.data else b"")
                    c = m.channel
                    ci = chans.get(c)
                    if ci is None:
                        ci = chans[c] = len(names)
                        names.append(c)
                    ch_.append(ci)
                    if len(t_) >= chunk:
                        break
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


def read_log(path: str | Path, *, progress: bool = False) -> tuple[FrameBatch, LogInfo]:
    """Every frame of a CAN log, in file order, and what else the log said."""
    path = Path(path)
    fmt, _ = log_format(path)
    bar = _progress(path, progress)
    parts: list[FrameBatch] = []
    chidx: list[np.ndarray] = []
    names: list[Any] = []
    try:
        for b, ch_names, ci in iter_log(path, progress=bar):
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
    )
    if not len(frames):
        size = path.stat().st_size
        what = "is empty" if size == 0 else f"holds no CAN frames ({size} bytes)"
        raise InputFormatError(f"{path}: {what}; expected {EXPECTED[fmt]}")
    if info.fd_frames:
        info.problems.append(f"{info.fd_frames} CAN FD frames: payloads beyond 8 bytes not kept")
    return frames, info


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
