"""Live frames -> our MCAP recording, on its own thread so that disk never slows the receive path.

:class:`Recorder` takes batches from the live source's pump (:meth:`submit` only appends to a
queue) and writes them with :class:`jerboa_lab.ingest.mcap.RecordingWriter`. Control frames
that matter when reading an experiment later — the profile's gain set/ack, arm and e-stop
messages (``[lab]``; the Jerboa's GainSet, GainAck, Arm and EStop), whether sent by this host or
received — are also written as events with their decoded values, so a tuning session reads as a
list of changes without decoding the raw frames. A read-only profile has none: its frames are
recorded all the same.

Crash safety: the writer thread wakes every ``flush_interval_s`` and closes a chunk that has
been open for ``chunk_s`` of wall-clock time even when no frame arrives, so a bus that goes
silent still has its last frames on disk within ``chunk_s``, whenever the process dies later.

A recorder that cannot write (disk full, I/O error) stops loudly: :attr:`Recorder.error` becomes
a one-line message (``recording stopped: No space left on device writing run.mcap``), the error is
logged, nothing more is queued, and the file is cut back to its last complete chunk so it stays
readable (``truncated=True``). The dashboard shows the message on every page; the commands
exit non-zero.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.errors import SourceError
from jerboa_lab.model.frames import AckStatus, FrameBatch, FrameFlags

log = logging.getLogger(__name__)

EVENT_ROLES: dict[str, str] = {
    "gain_set": "GainSet",
    "gain_ack": "GainAck",
    "arm": "Arm",
    "estop": "EStop",
}
"""``[lab]`` role -> the event kind its frames are recorded as. The kinds are the recording
format's (docs/recording-format.md), whatever the profile names the messages."""
EVENT_MESSAGES: tuple[str, ...] = tuple(EVENT_ROLES.values())
"""The control event kinds."""


def control_events(frames: FrameBatch, profile: Any) -> list[tuple[float, str, dict[str, Any]]]:
    """(t, kind, data) for every gain set/ack, arm and e-stop frame, decoded, in time order.

    The messages are the profile's ``[lab]`` roles (a profile without them has no control
    events); ``kind`` is the role's event kind (:data:`EVENT_ROLES`)."""
    codec = profile.codec
    out: list[tuple[float, str, dict[str, Any]]] = []
    plain = (frames.flags & (FrameFlags.ERROR | FrameFlags.REMOTE | FrameFlags.EXTENDED)) == 0
    lab = profile.lab
    for role, kind in EVENT_ROLES.items():
        name = getattr(lab, role)
        lay = codec.messages.get(name) if name else None
        if lay is None:
            continue
        sel = np.flatnonzero((frames.arb_id == lay.frame_id) & plain & (frames.dlc == lay.length))
        if not len(sel):
            continue
        dec = codec.decode(name, frames.data[sel])
        for j, i in enumerate(sel):
            data: dict[str, Any] = {k: float(v[j]) for k, v in dec.items()}
            data["sent_by_host"] = bool(frames.flags[i] & FrameFlags.TX)
            if "param" in data:
                g = profile.gain_by_id(int(data["param"]))
                data["gain"] = g.name if g else None
            if role == "gain_ack":
                try:
                    data["status_name"] = AckStatus(int(data["status"])).name.lower()
                except ValueError:
                    data["status_name"] = "unknown"
            out.append((float(frames.t[i]), kind, data))
    out.sort(key=lambda e: e[0])
    return out


class _Messages(list):  # type: ignore[type-arg]
    """A queued list of view-channel messages (:meth:`Recorder.submit_messages`)."""


class Recorder:
    """Write submitted frame batches to an MCAP recording on a background thread."""

    def __init__(
        self,
        path: str | Path,
        profile: Any,
        *,
        metadata: Mapping[str, Any] | None = None,
        chunk_s: float = 1.0,
        max_pending_frames: int = 20_000_000,
        flush_interval_s: float = 0.05,
    ):
        self.path = Path(path)
        self.profile = profile
        self.metadata = {k: v for k, v in (metadata or {}).items() if v is not None}
        self.chunk_s = chunk_s
        self.max_pending_frames = max_pending_frames
        self.flush_interval_s = flush_interval_s
        self._q: deque[FrameBatch | _Messages | tuple[float, str, dict[str, Any]]] = deque()
        self._pending = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer: Any = None
        self.frames_written = 0
        self.events_written = 0
        self.messages_written = 0  # view-channel messages (submit_messages)
        self.overflow = 0
        self.lost_after_error = 0  # frames submitted after the recorder stopped on an error
        self._error: str | None = None

    @property
    def error(self) -> str | None:
        """None while healthy; once a write failed, one line naming the failure and the file."""
        return self._error

    def _fail(self, e: BaseException) -> None:
        """Record the first failure, log it, and close what can be closed (file stays readable)."""
        if self._error is None:
            why = (e.strerror or str(e)) if isinstance(e, OSError) else f"{type(e).__name__}: {e}"
            self._error = f"recording stopped: {why} writing {self.path}"
            log.error("%s", self._error)
        self._abandon()
        self._q.clear()
        self._pending = 0

    def _abandon(self) -> None:
        if self._writer is not None:
            try:
                self._writer.abandon()
            except Exception:  # the file is already as good as it gets
                log.exception("closing %s after a failed write", self.path)

    def start(self) -> Recorder:
        from jerboa_lab.ingest.mcap import RecordingWriter

        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._writer = RecordingWriter(
                self.path, self.profile, metadata=self._str_metadata(), chunk_s=self.chunk_s
            )
        except OSError as e:
            raise SourceError(f"{self.path}: cannot create recording: {e.strerror}") from None
        self._thread = threading.Thread(target=self._loop, name="jerboa-recorder", daemon=True)
        self._thread.start()
        return self

    def _str_metadata(self) -> dict[str, str]:
        md = {"recorded_at_unix": f"{time.time():.3f}"}
        md.update({k: str(v) for k, v in self.metadata.items()})
        return md

    # ------------------------------------------------------------------------------ producer
    def submit(self, frames: FrameBatch) -> None:
        """Queue a batch (never blocks). Beyond ``max_pending_frames`` the batch is counted lost."""
        if not len(frames):
            return
        if self._error is not None:
            self.lost_after_error += len(frames)
            return
        if self._pending + len(frames) > self.max_pending_frames:
            self.overflow += len(frames)
            return
        self._pending += len(frames)
        self._q.append(frames)

    def submit_messages(self, messages: Sequence[Any]) -> None:
        """Queue messages of view channels to write into the same file (never blocks).

        The hook through which the CLI composes in e.g. the Foxglove-native channels
        (:mod:`jerboa_lab.exports.foxglove`) without this module importing analysis: each message
        has ``channel`` (``topic``, ``schema_name``, ``schema_encoding``, ``schema_data``,
        ``message_encoding``), ``log_time_ns`` and ``data`` (see ``RecordingWriter.write_message``).
        """
        if self._error is not None or not messages:
            return
        self._q.append(_Messages(messages))

    def event(self, kind: str, data: Mapping[str, Any], t: float | None = None) -> None:
        """Queue a user event (trial marker, note...)."""
        if self._error is not None:
            return
        self._q.append((time.time() if t is None else float(t), kind, dict(data)))
        self._wake.set()

    # ------------------------------------------------------------------------------ writer thread
    def _loop(self) -> None:
        while True:
            stopping = self._stop.is_set()
            try:
                self._write_pending()
                if not stopping:
                    self._writer.flush_if_due()  # the wall-clock chunk close, even when silent
            except Exception as e:  # disk full, I/O error: stop loudly, keep the source running
                self._fail(e)
                return
            if stopping:
                return
            self._wake.wait(self.flush_interval_s)
            self._wake.clear()

    def _write_pending(self) -> None:
        batches: list[FrameBatch] = []
        events: list[tuple[float, str, dict[str, Any]]] = []
        views: list[Any] = []
        while self._q:
            item = self._q.popleft()
            if isinstance(item, FrameBatch):
                batches.append(item)
                self._pending -= len(item)
            elif isinstance(item, _Messages):
                views.extend(item)
            else:
                events.append(item)
        if not batches and not events and not views:
            return
        if batches:
            frames = FrameBatch.concat(batches)
            self._writer.write_frames(frames)
            self.frames_written += len(frames)
            events.extend(control_events(frames, self.profile))
        for t, kind, data in sorted(events, key=lambda e: e[0]):
            self._writer.write_event(t, kind, data)
            self.events_written += 1
        for m in views:
            self._writer.write_view_message(m)
            self.messages_written += 1

    def close(self) -> None:
        """Write everything queued and finish the file."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._writer is not None:
            if self._error is None:
                try:
                    self._write_pending()
                    self._writer.close()
                except Exception as e:
                    self._fail(e)
            else:
                self._abandon()
            self._writer = None

    @property
    def bytes_written(self) -> int:
        w = self._writer
        n = getattr(w, "bytes_written", None) if w is not None and not self._error else None
        if isinstance(n, int):
            return n
        try:
            return os.path.getsize(self.path)
        except OSError:
            return 0
