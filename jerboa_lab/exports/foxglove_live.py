"""The Foxglove-native channels of a live session: served over the Foxglove WebSocket protocol
(foxglove-sdk's server) and written into the session's recording.

:class:`FoxgloveLive` runs on its own thread. Every ``poll_s`` it takes the newest telemetry rows
from the live source (what the dashboard reads: ``telemetry_window``) and publishes the
telemetry, transforms and 3D scene messages of the rows it has not sent yet; every
``analysis_s`` (2 s) it runs the stride analysis on the last ``analysis_window_s`` and publishes the
template coordinates and the strides that have settled (older than ``settle_s``, so a stride is
sent once, complete, with its next touchdown). Control frames (gain set/ack, arm, e-stop) come
from a batch tap on the source and go out at once as log entries. Nothing here ever blocks the
receive path, the dashboard or the recorder: a failed poll is logged and the next one goes on.

:class:`FoxgloveServer` is read-only: it advertises no capability (no client publishing, no
services, no parameters) and binds 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import copy
import logging
import math
import threading
from collections import Counter
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from jerboa_lab.exports.foxglove import (
    DEFAULT_SCENE_RATE_HZ,
    ChannelSpec,
    FoxgloveChannels,
    LogEntry,
    Message,
    StateTracker,
    control_entries,
)

log = logging.getLogger(__name__)

Sink = Callable[[list[Message]], None]
MAX_SPAN_S = 60.0  # the furthest a late poll reaches back for rows it has not sent


class FoxgloveServer:
    """A read-only Foxglove WebSocket server carrying the given channels."""

    def __init__(
        self,
        specs: Iterable[ChannelSpec],
        *,
        host: str = "127.0.0.1",
        port: int = 8765,
        name: str = "Jerboa Lab",
    ):
        import foxglove

        self._ctx = foxglove.Context()
        self._channels = {}
        for s in specs:
            schema = foxglove.Schema(
                name=s.schema_name, encoding=s.schema_encoding, data=s.schema_data
            )
            self._channels[s.topic] = foxglove.Channel(
                s.topic, schema=schema, message_encoding=s.message_encoding, context=self._ctx
            )
        self._server = foxglove.start_server(
            name=name,
            host=host,
            port=port,
            capabilities=[],  # read-only: no ClientPublish, Services, Parameters
            services=None,
            context=self._ctx,
        )
        self.host = host
        self.port = int(self._server.port)  # the bound port (a free one for port 0)

    def publish(self, messages: list[Message]) -> None:
        for m in messages:
            ch = self._channels.get(m.channel.topic)
            if ch is not None:
                ch.log(m.data, log_time=m.log_time_ns)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def stop(self) -> None:
        for ch in self._channels.values():
            ch.close()
        self._server.stop()


class FoxgloveLive:
    """Publish the Foxglove channels of a live source (``telemetry_window``) to sinks."""

    def __init__(
        self,
        profile: Any,
        source: Any,
        *,
        rate_hz: float | None = None,
        scene_rate_hz: float = DEFAULT_SCENE_RATE_HZ,
        poll_s: float = 0.25,
        analysis_s: float = 2.0,
        analysis_window_s: float = 4.0,
        settle_s: float = 0.5,
    ):
        self.profile = profile
        self.source = source
        self.build = FoxgloveChannels(profile, rate_hz=rate_hz, scene_rate_hz=scene_rate_hz)
        self.poll_s = float(poll_s)
        self.analysis_s = float(analysis_s)
        self.analysis_window_s = float(analysis_window_s)
        self.settle_s = float(settle_s)
        self.sinks: list[Sink] = []
        self.counts: dict[str, int] = {}
        self.errors = 0
        self.cpu_s = 0.0  # CPU time of the polls (this thread's share of the feed's cost)
        self._state = StateTracker()
        self._sent_abs = -math.inf  # newest telemetry row sent (Unix s)
        self._tmpl_abs = -math.inf  # newest template row sent
        self._stride_td_abs = -math.inf  # touchdown of the newest stride sent
        self._n_strides = 0
        self._t0: float | None = None  # time origin of the first window read
        self._analysed_abs = -math.inf  # newest row at the last stride analysis
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def specs(self) -> dict[str, ChannelSpec]:
        return self.build.specs

    def add_sink(self, sink: Sink) -> None:
        self.sinks.append(sink)

    def _publish(self, msgs: list[Message]) -> None:
        if not msgs:
            return
        msgs.sort(key=lambda m: m.log_time_ns)
        for topic, n in Counter(m.channel.topic for m in msgs).items():
            self.counts[topic] = self.counts.get(topic, 0) + n
        for sink in self.sinks:
            try:
                sink(msgs)
            except Exception:
                self.errors += 1
                log.exception("Foxglove sink failed")

    # ---------------------------------------------------------------- inputs
    def on_frames(self, batch: Any) -> None:
        """Batch tap: control frames (gain set/ack, arm, e-stop) as log entries, at once."""
        from jerboa_lab.ingest.recorder import control_events

        ev = control_events(batch, self.profile)
        if ev:
            with self._lock:
                self._publish(self.build.log(control_entries(ev)))

    def note(self, entries: Iterable[LogEntry]) -> None:
        """Publish log entries of the caller's (trial markers, notes)."""
        with self._lock:
            self._publish(self.build.log(entries))

    def poll(self, *, final: bool = False) -> None:
        """Publish what is new since the last poll (called by the thread; callable directly).

        ``final``: the session is ending: analyse now and send every template row and stride
        that is complete, without waiting for them to settle.
        """
        with self._lock:
            # the first read takes what the source kept from the start (up to MAX_SPAN_S)
            span = self.analysis_window_s if math.isfinite(self._sent_abs) else MAX_SPAN_S
            tel = self._pinned(self.source.telemetry_window(span))
            if not len(tel):
                return
            # a late poll (a stall, a fast replay): reach back to what is not sent or analysed
            marks = [
                x for x in (self._sent_abs, self._tmpl_abs - self.settle_s) if math.isfinite(x)
            ]
            need = min(marks) if marks else math.inf
            while tel.meta.t0_unix + tel.t[0] > need + 1.5 / tel.meta.rate_hz and span < MAX_SPAN_S:
                span = min(4 * span, MAX_SPAN_S)
                tel = self._pinned(self.source.telemetry_window(span))
            t_abs = tel.meta.t0_unix + tel.t
            a = int(np.searchsorted(t_abs, self._sent_abs, side="right"))
            msgs: list[Message] = []
            if a < len(tel):
                b = self.build
                msgs += b.telemetry(tel, b.rows(tel, a))
                msgs += b.robot(tel, a)
                msgs += b.log(self._state.update(tel, a))
                self._sent_abs = float(t_abs[-1])
            if final or t_abs[-1] - self._analysed_abs >= self.analysis_s:  # in data time
                self._analysed_abs = float(t_abs[-1])
                msgs += self._analysed(tel, t_abs, 0.0 if final else self.settle_s)
            self._publish(msgs)

    def _pinned(self, tel: Any) -> Any:
        """The window on the session's first time origin: a replay re-anchors its ``t0_unix``
        to the wall clock at every read (at speeds other than 1 it drifts), and the channels'
        times must stay those of the first read plus each row's own ``t_s``."""
        if not len(tel):
            return tel
        if self._t0 is None:
            self._t0 = float(tel.meta.t0_unix)
        if tel.meta.t0_unix != self._t0:
            meta = copy.copy(tel.meta)
            meta.t0_unix = self._t0
            tel = tel.slice(0)
            tel.meta = meta
        return tel

    def _analysed(self, tel: Any, t_abs: np.ndarray, settle_s: float) -> list[Message]:
        """Template rows and strides of the window that have settled."""
        from jerboa_lab.analysis.strides import analyze

        if tel.duration_s < 2 * self.settle_s:
            return []
        an = analyze(tel, self.profile)
        b = self.build
        b.m2 = an.m2 if an.m2 is not None else b.m2
        settled = float(t_abs[-1]) - settle_s
        first_ok = float(t_abs[0]) + self.settle_s
        lo = int(np.searchsorted(t_abs, max(self._tmpl_abs, first_ok), side="right"))
        hi = int(np.searchsorted(t_abs, settled, side="right"))
        out: list[Message] = []
        if hi > lo:
            cols = b.template_columns(tel, an.series)
            out += b.template(tel, b.rows(tel, lo, hi), cols)
            self._tmpl_abs = float(t_abs[hi - 1])
        arr = an.arrays
        if len(arr["stride"]):
            t0 = tel.meta.t0_unix
            td_abs = t0 + arr["t_td"]
            nx_abs = t0 + arr["t_next_td"]
            keep = np.flatnonzero(
                np.isfinite(nx_abs)
                & (nx_abs <= settled)
                & (td_abs >= first_ok)
                & (td_abs > self._stride_td_abs + 1e-3)
            )
            if keep.size:
                out += b.strides(
                    arr, t0, file=an.file, rows=keep.tolist(), renumber_from=self._n_strides
                )
                self._n_strides += keep.size
                self._stride_td_abs = float(td_abs[keep].max())
        return out

    # ---------------------------------------------------------------- thread
    def start(self) -> FoxgloveLive:
        self._thread = threading.Thread(target=self._loop, name="jerboa-foxglove", daemon=True)
        self._thread.start()
        return self

    def _loop(self) -> None:
        import time

        while not self._stop.wait(self.poll_s):
            c = time.thread_time()
            try:
                self.poll()
            except Exception:  # never take the session down: log, count, go on
                self.errors += 1
                log.exception("Foxglove live poll failed")
            self.cpu_s += time.thread_time() - c

    def stop(self) -> None:
        """Stop polling after one last poll (so a recording gets the final rows)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        try:
            self.poll(final=True)
        except Exception:
            log.exception("last Foxglove live poll failed")


def start_live(
    profile: Any,
    source: Any,
    *,
    serve: bool = True,
    host: str = "127.0.0.1",
    port: int = 8765,
    record: bool = True,
    rate_hz: float | None = None,
    scene_rate_hz: float = DEFAULT_SCENE_RATE_HZ,
) -> tuple[FoxgloveLive, FoxgloveServer | None]:
    """Compose the live channels into a session: the WebSocket server (``serve``), the source's
    recording (``record``, when it has one: ``source.recorder.submit_messages``) and the
    control-frame tap (``source.add_batch_tap``, when it has one)."""
    live = FoxgloveLive(profile, source, rate_hz=rate_hz, scene_rate_hz=scene_rate_hz)
    server = None
    if serve:
        server = FoxgloveServer(live.specs.values(), host=host, port=port)
        live.add_sink(server.publish)
    recorder = getattr(source, "recorder", None) if record else None
    if recorder is not None:
        live.add_sink(recorder.submit_messages)
    tap = getattr(source, "add_batch_tap", None)
    if tap is not None:
        tap(live.on_frames)
    return live.start(), server
