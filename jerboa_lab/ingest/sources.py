"""One small interface for everything that produces CAN frames, and a lazy name table.

Like python-can's ``BACKENDS``, :data:`SOURCES` maps a source name to ``(module, class)`` so that
opening a candump log never imports the live-bus machinery and vice versa. :func:`source_kind`
picks the name from a spec: a path with a known suffix is a file, ``INTERFACE:CHANNEL`` is a live
bus (see docs/can-interfaces.md).
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

from jerboa_lab.errors import ConfigError, InputFormatError
from jerboa_lab.model.frames import FrameBatch

SOURCES: dict[str, tuple[str, str]] = {
    "canlog": ("jerboa_lab.ingest.canlog", "CanLogSource"),
    "mcap": ("jerboa_lab.ingest.sources", "McapSource"),
    "live": ("jerboa_lab.ingest.livebus", "LiveBusSource"),
}


class Source(ABC):
    """Something that yields :class:`FrameBatch` es: a file (until its end) or a bus (until stopped)."""

    kind: ClassVar[str] = ""

    @abstractmethod
    def batches(self) -> Iterator[FrameBatch]:
        """Frames in receive order, in batches."""

    def close(self) -> None:  # noqa: B027 (optional hook)
        """Release the file or bus."""

    def __enter__(self) -> Source:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def source_class(kind: str) -> type[Source]:
    """The class registered under ``kind`` (imported on first use)."""
    try:
        mod_name, cls_name = SOURCES[kind]
    except KeyError:
        raise ConfigError(f"unknown source {kind!r}; known: {', '.join(SOURCES)}") from None
    return getattr(importlib.import_module(mod_name), cls_name)


def source_kind(spec: str | Path) -> str:
    """'mcap', 'canlog' or 'live' for a path or an ``INTERFACE:CHANNEL`` spec."""
    from jerboa_lab.ingest.canlog import is_can_log

    p = Path(spec)
    if p.suffix.lower() == ".mcap":
        return "mcap"
    if is_can_log(p):
        return "canlog"
    text = str(spec)
    if ":" in text and not p.exists():
        return "live"
    if p.exists():
        raise InputFormatError(
            f"{spec}: unknown file type {p.suffix or '(no suffix)'}; "
            "known: .mcap .log .asc .blf .trc .csv (and .gz of the text formats)"
        )
    raise ConfigError(
        f"{spec!r} is neither an existing file nor a CAN interface written INTERFACE:CHANNEL "
        "(e.g. socketcan:can0, virtual:jerboa, socketcand:127.0.0.1:29536)"
    )


def open_source(spec: str | Path, **kwargs: Any) -> Source:
    """Open a file or a live bus by spec; keyword arguments go to the source class."""
    return source_class(source_kind(spec))(spec, **kwargs)


class McapSource(Source):
    """Raw CAN frames of an MCAP file (ours or third-party), read by ``ingest.mcap``."""

    kind = "mcap"

    def __init__(self, path: str | Path, profile: Any = None, **kwargs: Any):
        self.path = Path(path)
        self.profile = profile
        self.kwargs = kwargs
        self.result: Any = None

    def batches(self) -> Iterator[FrameBatch]:
        from jerboa_lab.ingest.mcap import read_mcap

        self.result = read_mcap(self.path, profile=self.profile, **self.kwargs)
        frames = getattr(self.result, "frames", None)
        if frames is not None and len(frames):
            yield frames
