"""A live CAN bus as a source: lossless receive, incremental telemetry, recording, and sending.

Threads (none of them ever waits on another's work):

- **receive**: ``bus.recv()`` in a loop; each frame is packed into a fixed 24-byte record of a
  preallocated ring buffer (one ``struct.pack_into``). Nothing else happens on this thread, so a
  slow consumer can never make it miss frames from the interface. If the ring is full the frame is
  counted as ``overflow`` (reported in :meth:`LiveBusSource.stats`), never waited for.
- **pump**: as soon as the receive thread has drained a burst of frames (at most every
  ``batch_min_interval_s``, 4 ms; at least every ``batch_interval_s``, 10 ms, for the
  time-driven work) it takes everything in the ring as one numpy :class:`FrameBatch` (a view of
  the records, no per-frame Python work), merges the frames this host sent, then feeds
  accounting, the incremental :class:`LiveTelemetry`, the recorder's queue, the control-frame
  listeners and any batch taps.
- **recorder** (optional, :mod:`jerboa_lab.ingest.recorder`): writes the batches to MCAP.

The ring holds ``ring_frames`` frames (default 2**20 = 24 MiB, 58 s at 18k frames/s), so even a
pump stalled for seconds (a garbage-collection pause, a listener doing I/O) loses nothing.

:meth:`LiveBusSource.send` is the one place Jerboa Lab puts frames on a bus; it only sends
messages whose DBC sender is the lab application or that the profile's ``[lab]`` table names for
a role the lab sends (the Jerboa's EStop, Arm, LabHeartbeat, GainSet), never a motor command.

Spec syntax (docs/can-interfaces.md): ``INTERFACE:CHANNEL[,key=value...]`` for any python-can
interface, and ``socketcand:HOST:PORT[:CHANNEL]`` for a socketcand server (the simulator's
``--serve``); e.g. ``socketcan:can0``, ``pcan:PCAN_USBBUS1,bitrate=500000``, ``virtual:jerboa``,
``socketcand:127.0.0.1:29536``.
"""

from __future__ import annotations

import collections
import logging
import struct
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.errors import ConfigError, SafetyError, SourceError
from jerboa_lab.ingest.accounting import BusStats, FrameAccounting
from jerboa_lab.ingest.sources import Source
from jerboa_lab.model.frames import FrameBatch, FrameFlags

log = logging.getLogger(__name__)

LAB_SENDER = "LabApp"
DEFAULT_SOCKETCAND_CHANNEL = "can0"
# interfaces whose bitrate is set outside python-can (ip link, the server) or that have none
NO_BITRATE = {"socketcan", "virtual", "socketcand", "udp_multicast"}

Listener = Callable[[str, float, dict[str, float]], None]
BatchTap = Callable[[FrameBatch], None]


# ------------------------------------------------------------------------------------- spec


@dataclass(frozen=True)
class BusSpec:
    """A parsed ``INTERFACE:CHANNEL[,key=value...]`` spec."""

    text: str
    interface: str
    channel: str | int | None
    options: Mapping[str, Any] = field(default_factory=dict)

    @property
    def bitrate(self) -> int | None:
        b = self.options.get("bitrate")
        return int(b) if b is not None else None

    def bus_kwargs(self) -> dict[str, Any]:
        kw = dict(self.options)
        kw["interface"] = self.interface
        if self.channel is not None:
            kw["channel"] = self.channel
        return kw


def _value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def parse_bus_spec(spec: str, *, bitrate: int | None = None, **options: Any) -> BusSpec:
    """Parse a CAN interface spec; keyword options (e.g. ``bitrate``) override the spec's own."""
    text = str(spec).strip()
    head, *opts = text.split(",")
    if ":" not in head:
        iface, rest = head, ""
    else:
        iface, rest = head.split(":", 1)
    iface = iface.strip().lower()
    import can

    if iface not in can.interfaces.BACKENDS:
        raise ConfigError(
            f"{spec!r}: unknown CAN interface {iface!r}; write INTERFACE:CHANNEL with one of "
            f"{', '.join(sorted(can.interfaces.BACKENDS))} (see docs/can-interfaces.md)"
        )
    kw: dict[str, Any] = {}
    for o in opts:
        if not o.strip():
            continue
        if "=" not in o:
            raise ConfigError(f"{spec!r}: option {o!r} must be written key=value")
        k, v = o.split("=", 1)
        kw[k.strip()] = _value(v.strip())
    channel: str | int | None
    if iface == "socketcand":
        host, port, channel = _socketcand_address(spec, rest)
        kw.setdefault("host", host)
        kw.setdefault("port", port)
    else:
        channel = rest or None
        if channel is None and iface != "virtual":
            raise ConfigError(
                f"{spec!r}: missing channel; write {iface}:CHANNEL (e.g. socketcan:can0, "
                "pcan:PCAN_USBBUS1)"
            )
        if channel is None:
            channel = "jerboa"
        if isinstance(channel, str) and channel.isdigit():
            channel = int(channel)
    if bitrate is not None:
        kw["bitrate"] = int(bitrate)
    kw.update({k: v for k, v in options.items() if v is not None})
    if "bitrate" in kw and (not isinstance(kw["bitrate"], int) or kw["bitrate"] <= 0):
        raise ConfigError(f"{spec!r}: bitrate must be a positive whole number of bit/s")
    return BusSpec(text=text, interface=iface, channel=channel, options=kw)


def _socketcand_address(spec: str, rest: str) -> tuple[str, int, str]:
    usage = f"{spec!r}: write socketcand:HOST:PORT[:CHANNEL], e.g. socketcand:127.0.0.1:29536"
    if rest.startswith("["):  # [IPv6]:port[:channel]
        host, _, tail = rest[1:].partition("]")
        parts = tail.lstrip(":").split(":") if tail else []
    else:
        host, *parts = rest.split(":")
    if not host or not parts or not parts[0]:
        raise ConfigError(usage)
    try:
        port = int(parts[0])
    except ValueError:
        raise ConfigError(usage + f" (port {parts[0]!r} is not a number)") from None
    if not 0 < port < 65536:
        raise ConfigError(usage + f" (port {port} out of range)")
    channel = parts[1] if len(parts) > 1 and parts[1] else DEFAULT_SOCKETCAND_CHANNEL
    if len(parts) > 2:
        raise ConfigError(usage)
    return host, port, channel


def open_bus(spec: BusSpec) -> Any:
    """A python-can bus for a spec; SourceError (with a hint) when it cannot be opened."""
    import can

    try:
        return can.Bus(ignore_config=True, **spec.bus_kwargs())
    except Exception as e:
        hint = ""
        if spec.interface == "socketcand":
            o = spec.options
            hint = (
                f" (is a socketcand server listening on {o.get('host')}:{o.get('port')}? "
                "the simulator serves one with 'jerboa-lab sim --serve 127.0.0.1:29536')"
            )
        elif spec.interface == "socketcan":
            hint = f" (does 'ip link show {spec.channel}' list it, and is it up?)"
        raise SourceError(f"cannot open CAN bus {spec.text!r}: {e}{hint}") from None


# ------------------------------------------------------------------------------------- ring

_REC = struct.Struct("<dIBBxx8s")
REC_DTYPE = np.dtype(
    [("t", "<f8"), ("id", "<u4"), ("dlc", "u1"), ("flags", "u1"), ("pad", "<u2"), ("data", "u1", 8)]
)
assert REC_DTYPE.itemsize == _REC.size == 24


class FrameRing:
    """Single-producer single-consumer ring of fixed 24-byte frame records.

    The producer (receive thread) never blocks: when full it counts the frame as overflow.
    Indices only grow, so ``written - read`` is the fill level without any lock (the GIL makes
    each integer store atomic).
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.buf = bytearray(self.capacity * _REC.size)
        self.records = np.frombuffer(self.buf, REC_DTYPE)
        self.written = 0
        self.read = 0
        self.overflow = 0
        self.high_water = 0

    def put(self, t: float, arb_id: int, dlc: int, flags: int, data: bytes) -> bool:
        w = self.written
        if w - self.read >= self.capacity:
            self.overflow += 1
            return False
        _REC.pack_into(self.buf, (w % self.capacity) * _REC.size, t, arb_id, dlc, flags, data)
        self.written = w + 1
        return True

    def drain(self) -> np.ndarray:
        """Everything written since the last drain, as a copied structured array."""
        r, w = self.read, self.written
        n = w - r
        if n <= 0:
            return self.records[:0].copy()
        self.high_water = max(self.high_water, n)
        i0, i1 = r % self.capacity, w % self.capacity
        if i0 < i1 or i1 == 0:
            out = self.records[i0 : i0 + n].copy()
        else:
            out = np.concatenate([self.records[i0:], self.records[:i1]])
        self.read = w
        return out


def records_to_batch(rec: np.ndarray) -> FrameBatch:
    return FrameBatch(
        np.ascontiguousarray(rec["t"]),
        np.ascontiguousarray(rec["id"]),
        np.ascontiguousarray(rec["dlc"]),
        np.ascontiguousarray(rec["data"]),
        np.ascontiguousarray(rec["flags"]),
    )


# ------------------------------------------------------------------------------------- source


@dataclass
class _ListenerEntry:
    ids: dict[int, str]
    callback: Listener
    changes_only: set[str]  # messages delivered only when a non-counter signal changes
    last: dict[str, tuple[float, ...]] = field(default_factory=dict)


class LiveBusSource(Source):
    """A live CAN bus (any python-can interface) with telemetry, accounting and recording.

    >>> with LiveBusSource("virtual:jerboa", profile) as src:   # doctest: +SKIP
    ...     tel = src.telemetry_window(5.0)
    ...     src.send("EStop", {"magic": 0xA5, "reason": 1})
    """

    kind = "live"

    def __init__(
        self,
        spec: str,
        profile: Any = None,
        *,
        bitrate: int | None = None,
        record_path: str | Path | None = None,
        metadata: Mapping[str, Any] | None = None,
        ring_frames: int = 1 << 20,
        batch_interval_s: float = 0.01,
        batch_min_interval_s: float = 0.004,
        telemetry: bool = True,
        telemetry_update_s: float = 0.25,
        rx_poll_s: float = 0.001,
        telemetry_keep_s: float = 120.0,
        bus: Any = None,
        **bus_options: Any,
    ):
        """Open nothing yet; :meth:`start` opens the bus (and the recording).

        Received frames are handed on (recorder, telemetry, listeners, batch taps) when they
        arrive, at most every ``batch_min_interval_s`` (this bounds the pump's cost on a busy bus)
        and at least every ``batch_interval_s``. Handing them on at fixed intervals instead added
        up to an interval to every frame's latency (docs/webui.md, the path from a frame to the
        page). ``telemetry_update_s``: how often pending frames are converted to telemetry
        when nobody asks (keeps memory bounded; :meth:`telemetry_window` converts on demand).
        ``bus``: an already-open python-can bus to use instead of opening ``spec`` (tests).
        """
        from jerboa_lab.model.profile import load_profile

        self.profile = load_profile(profile)
        self.spec = parse_bus_spec(spec, bitrate=bitrate, **bus_options) if bus is None else None
        self.spec_text = str(spec)
        self._bus = bus
        self._own_bus = bus is None
        self.bitrate_bps = (
            self.spec.bitrate if self.spec else None
        ) or self.profile.bus.bitrate_bps
        if (
            self.spec is not None
            and self.spec.bitrate is None
            and self.spec.interface not in NO_BITRATE
        ):
            self.spec = parse_bus_spec(spec, bitrate=self.bitrate_bps, **bus_options)
        self.record_path = Path(record_path) if record_path else None
        self.metadata = dict(metadata or {})
        self.batch_interval_s = float(batch_interval_s)
        self.batch_min_interval_s = min(float(batch_min_interval_s), self.batch_interval_s)
        self._arrived = threading.Event()  # set by the receive thread after each burst
        self.telemetry_update_s = float(telemetry_update_s)
        self.rx_poll_s = float(rx_poll_s)
        self._ring = FrameRing(ring_frames)
        self._tx: collections.deque[tuple[float, int, int, bytes]] = collections.deque()
        self._acc = FrameAccounting(self.profile, bitrate_bps=self.bitrate_bps, load_window_s=1.0)
        self._acc_pending: list[FrameBatch] = []
        self._last_account = 0.0
        self._want_telemetry = telemetry
        self._telemetry_keep_s = telemetry_keep_s
        self._live: Any = None
        self._tel_lock = threading.Lock()
        self._listeners: list[_ListenerEntry] = []
        self._taps: list[BatchTap] = []
        self._lock = threading.Lock()  # listeners, taps, stats snapshot
        self._recorder: Any = None
        self._stop = threading.Event()
        self._rx_thread: threading.Thread | None = None
        self._pump_thread: threading.Thread | None = None
        self._t_offset: float | None = None
        self._started = False
        self._last_update = 0.0
        self.error: str | None = None
        self.sent = 0

    # ------------------------------------------------------------------------------ lifecycle
    def start(self) -> LiveBusSource:
        """Open the bus (and the recording) and start the receive and pump threads."""
        if self._started:
            return self
        if self._bus is None:
            assert self.spec is not None
            self._bus = open_bus(self.spec)
        if self.record_path is not None:
            from jerboa_lab.ingest.recorder import Recorder

            meta = {"source": self.spec_text, **self.metadata}
            try:
                self._recorder = Recorder(self.record_path, self.profile, metadata=meta)
                self._recorder.start()
            except Exception:
                self._close_bus()
                raise
        self._stop.clear()
        self._started = True
        self._rx_thread = threading.Thread(target=self._rx_loop, name="jerboa-can-rx", daemon=True)
        self._pump_thread = threading.Thread(
            target=self._pump_loop, name="jerboa-pump", daemon=True
        )
        self._rx_thread.start()
        self._pump_thread.start()
        return self

    def stop(self) -> None:
        """Stop receiving, deliver what was received, close the recording and the bus."""
        if not self._started:
            self._close_bus()
            return
        self._stop.set()
        self._arrived.set()  # wakes the pump
        if self._rx_thread is not None:
            self._rx_thread.join(timeout=5.0)
        if self._pump_thread is not None:
            self._pump_thread.join(timeout=30.0)
        self._pump_once()  # anything that arrived after the pump's last pass
        if self._recorder is not None:
            self._recorder.close()
        self._close_bus()
        self._started = False

    close = stop

    def _close_bus(self) -> None:
        if self._bus is not None and self._own_bus:
            try:
                self._bus.shutdown()
            except Exception as e:  # a dying bus must not hide the data already received
                log.warning("error closing CAN bus: %s", e)
            self._bus = None

    def __enter__(self) -> LiveBusSource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._started and self._rx_thread is not None and self._rx_thread.is_alive()

    # ------------------------------------------------------------------------------ threads
    def _rx_loop(self) -> None:
        """Receive until stopped: wait for a frame, drain what is queued, pause ``rx_poll_s``.

        The short pause lets frames gather in the interface's own queue (kernel socket buffer,
        driver FIFO, TCP buffer) so the thread wakes about 1000 times a second instead of once
        per frame: that is most of the receive cost at thousands of frames per second.
        """
        bus, put, stop = self._bus, self._ring.put, self._stop
        recv, sleep, poll = bus.recv, time.sleep, self.rx_poll_s
        arrived = self._arrived.set
        while not stop.is_set():
            try:
                m = recv(0.05)
                burst = m is not None
                while m is not None:
                    ts = m.timestamp
                    if self._t_offset is None:
                        # interfaces without Unix timestamps (e.g. since boot) go onto host time
                        t_host = time.time()
                        self._t_offset = t_host - ts if abs(ts - t_host) > 3600.0 else 0.0
                    put(
                        ts + self._t_offset,
                        m.arbitration_id,
                        m.dlc if m.dlc < 16 else 15,
                        m.is_extended_id
                        | m.is_error_frame << 1
                        | m.is_remote_frame << 2
                        | m.is_fd << 3,
                        bytes(m.data[:8]) if m.data else b"",
                    )
                    m = recv(0.0)
                if burst:
                    arrived()  # the pump hands the burst on (at most every batch_min_interval_s)
            except Exception as e:  # interface died (unplugged adapter, server gone)
                self.error = f"receive failed: {type(e).__name__}: {e}"
                log.error("CAN receive stopped: %s", e)
                return
            if poll > 0:
                sleep(poll)

    def _pump_loop(self) -> None:
        """Pump when frames have arrived (or every ``batch_interval_s``), at most every
        ``batch_min_interval_s``."""
        stop, arrived, mono = self._stop, self._arrived, time.monotonic
        last = mono()
        while not stop.is_set():
            arrived.wait(self.batch_interval_s)
            if stop.wait(max(0.0, self.batch_min_interval_s - (mono() - last))):
                break
            arrived.clear()  # before the drain: a frame put after it sets it again
            last = mono()
            try:
                self._pump_once()
            except Exception as e:  # keep pumping: losing the pump would lose everything after
                log.exception("live pump error")
                self.error = f"pump error: {type(e).__name__}: {e}"

    def _pump_once(self) -> None:
        with self._lock:
            rec = self._ring.drain()
            tx = []
            while self._tx:
                tx.append(self._tx.popleft())
            if not len(rec) and not tx:
                self._maybe_update(force=False)
                return
            batch = records_to_batch(rec)
            if tx:
                txb = FrameBatch.from_arrays(
                    [x[0] for x in tx],
                    [x[1] for x in tx],
                    np.frombuffer(b"".join(x[3].ljust(8, b"\0") for x in tx), np.uint8).reshape(
                        -1, 8
                    ),
                    dlc=[x[2] for x in tx],
                    flags=int(FrameFlags.TX),
                )
                batch = FrameBatch.concat([batch, txb]).sorted_by_time()
            self._acc_pending.append(batch)
            self._maybe_account(force=False)
            if self._recorder is not None:
                self._recorder.submit(batch)
            taps = list(self._taps)
            listeners = list(self._listeners)
        if self._want_telemetry:
            with self._tel_lock:
                if self._live is None:
                    from jerboa_lab.model.convert import LiveTelemetry

                    self._live = LiveTelemetry(
                        self.profile,
                        float(batch.t.min()),
                        keep_s=self._telemetry_keep_s,
                        source=self.spec_text,
                    )
                self._live.feed(batch)
            self._maybe_update(force=False)
        for ent in listeners:
            self._deliver(ent, batch)
        for tap in taps:
            try:
                tap(batch)
            except Exception:
                log.exception("batch tap failed")

    def _maybe_account(self, force: bool) -> None:
        """Account pending batches every ``telemetry_update_s`` (per-ID work is per call, so
        fewer, larger calls cost less); caller holds ``self._lock``."""
        t = time.monotonic()
        if self._acc_pending and (force or t - self._last_account >= self.telemetry_update_s):
            self._last_account = t
            batch = FrameBatch.concat(self._acc_pending)
            self._acc_pending = []
            self._acc.update(batch)

    def _maybe_update(self, force: bool) -> None:
        """Convert pending frames to telemetry now and then, so memory stays bounded."""
        if self._live is None:
            return
        t = time.monotonic()
        if force or t - self._last_update >= self.telemetry_update_s:
            self._last_update = t
            with self._tel_lock:
                self._live.update()

    def _deliver(self, ent: _ListenerEntry, batch: FrameBatch) -> None:
        codec = self.profile.codec
        data_frames = (
            batch.flags & (FrameFlags.ERROR | FrameFlags.REMOTE | FrameFlags.EXTENDED)
        ) == 0
        sel = np.isin(batch.arb_id, np.fromiter(ent.ids, np.uint32)) & data_frames
        if not sel.any():
            return
        for i in np.flatnonzero(sel):
            name = ent.ids[int(batch.arb_id[i])]
            if int(batch.dlc[i]) != codec.messages[name].length:
                continue
            sig = {k: float(v[0]) for k, v in codec.decode(name, batch.data[i : i + 1]).items()}
            if name in ent.changes_only:
                key = tuple(v for k, v in sig.items() if k != "counter")
                if ent.last.get(name) == key:
                    continue
                ent.last[name] = key
            try:
                ent.callback(name, float(batch.t[i]), sig)
            except Exception:
                log.exception("listener for %s failed", name)

    # ------------------------------------------------------------------------------ consumers
    def add_listener(
        self, names: Iterable[str], callback: Listener, *, changes_only: bool | None = None
    ) -> None:
        """Call ``callback(name, t_unix, signals)`` for each frame of the named messages.

        Meant for low-rate control frames (GainAck, GainReport, Health) and state changes: for a
        fast message (DBC cycle time under 50 ms, e.g. ControllerState at 500 Hz) the callback
        only fires when a signal other than ``counter`` changed, unless ``changes_only=False``.
        Callbacks run on the pump thread: keep them short.
        """
        codec = self.profile.codec
        ids: dict[int, str] = {}
        changes: set[str] = set()
        for n in names:
            lay = codec.messages.get(n)
            if lay is None:
                raise ConfigError(
                    f"no message {n!r} in the profile's DBC ({self.profile.dbc_path})"
                )
            ids[lay.frame_id] = n
            fast = lay.cycle_time_s is not None and lay.cycle_time_s < 0.05
            if changes_only or (changes_only is None and fast):
                changes.add(n)
        with self._lock:
            self._listeners.append(_ListenerEntry(ids, callback, changes))

    def add_batch_tap(self, callback: BatchTap) -> None:
        """Call ``callback(FrameBatch)`` with every batch (pump thread; never blocks receive)."""
        with self._lock:
            self._taps.append(callback)

    def remove_batch_tap(self, callback: BatchTap) -> None:
        with self._lock:
            if callback in self._taps:
                self._taps.remove(callback)

    def batches(self, *, max_pending: int = 1000) -> Iterator[FrameBatch]:
        """Yield received batches until the source stops (starts it if needed)."""
        import queue

        q: queue.Queue[FrameBatch] = queue.Queue(max_pending)
        lost = [0]

        def tap(b: FrameBatch) -> None:
            try:
                q.put_nowait(b)
            except queue.Full:
                lost[0] += len(b)

        self.add_batch_tap(tap)
        self.start()
        try:
            while self._started or not q.empty():
                try:
                    yield q.get(timeout=0.1)
                except queue.Empty:
                    if not self.running and q.empty():
                        break
        finally:
            self.remove_batch_tap(tap)
            if lost[0]:
                log.warning("batches() consumer fell behind: %d frames not yielded", lost[0])

    def telemetry_window(self, seconds: float | None = None) -> Any:
        """The newest ``seconds`` of the telemetry table (all kept rows if None)."""
        from jerboa_lab.model.telemetry import Telemetry, TelemetryMeta

        with self._tel_lock:
            if self._live is None:
                return Telemetry.empty(
                    TelemetryMeta(
                        source=self.spec_text,
                        profile_name=self.profile.name,
                        profile_hash=self.profile.hash,
                    )
                )
            return self._live.window(seconds)

    def converted_window(self, seconds: float | None = None) -> Any:
        """:meth:`telemetry_window` without converting the frames that arrived since the last
        conversion (a page update converts 32 times a second, the pump every
        ``telemetry_update_s``): what a frequent check reads."""
        with self._tel_lock:
            if self._live is not None:
                return self._live.converted_window(seconds)
        return self.telemetry_window(seconds)

    def provisional_window(self, seconds: float | None = None) -> tuple[Any, int]:
        """:meth:`telemetry_window` plus the provisional newest rows, and how many end it.

        For live drawing: the provisional rows come from the frames received so far, without
        the converter's hold-back, and are replaced by final rows at later updates (see
        :meth:`jerboa_lab.model.convert.LiveTelemetry.provisional_window`).
        """
        with self._tel_lock:
            if self._live is not None:
                return self._live.provisional_window(seconds)
        return self.telemetry_window(seconds), 0

    # ------------------------------------------------------------------------------ sending
    def send(self, name: str, signals: Mapping[str, float]) -> None:
        """Encode one message of the profile's DBC from physical values and put it on the bus.

        Only messages the DBC says the lab application sends, or that the profile's ``[lab]``
        table names for a role the lab sends (e-stop, arm, heartbeat, gain set), are allowed
        (SafetyError otherwise).
        The frame is also recorded (flagged as sent by this host).
        """
        import can

        codec = self.profile.codec
        lay = codec.messages.get(name)
        if lay is None:
            raise ConfigError(f"no message {name!r} in the profile's DBC ({self.profile.dbc_path})")
        senders = list(self.profile.db.get_message_by_name(name).senders or [])
        lab = getattr(self.profile, "lab", None)
        if LAB_SENDER not in senders and name not in (lab.sent() if lab else ()):
            raise SafetyError(
                f"refusing to send {name}: the DBC says it is sent by {', '.join(senders) or 'nobody'}"
                f", not by {LAB_SENDER}"
            )
        unknown = set(signals) - set(lay.signals)
        if unknown:
            raise ConfigError(
                f"{name} has no signal(s) {sorted(unknown)}; it has {sorted(lay.signals)}"
            )
        for k, v in signals.items():
            if not np.isfinite(float(v)):
                raise ConfigError(f"{name}.{k}: value must be finite, got {v}")
        data = bytes(codec.encode(name, 1, **{k: float(v) for k, v in signals.items()})[0])
        payload = data[: lay.length]
        if self._bus is None:
            raise SourceError(f"{self.spec_text}: the bus is not open (call start() first)")
        msg = can.Message(arbitration_id=lay.frame_id, data=payload, is_extended_id=False)
        try:
            self._bus.send(msg, timeout=0.1)
        except Exception as e:
            raise SourceError(f"{self.spec_text}: cannot send {name}: {e}") from None
        self.sent += 1
        self._tx.append((time.time(), lay.frame_id, lay.length, payload))

    # ------------------------------------------------------------------------------ status
    def write_event(self, kind: str, data: Mapping[str, Any], t: float | None = None) -> None:
        """Record an event (trial marker, note) in the recording; no-op when not recording."""
        if self._recorder is not None:
            self._recorder.event(kind, dict(data), time.time() if t is None else t)

    @property
    def recorder(self) -> Any:
        """The :class:`~jerboa_lab.ingest.recorder.Recorder` (None when not recording)."""
        return self._recorder

    @property
    def recorder_error(self) -> str | None:
        """None while the recording is healthy (or off); else why it stopped (Recorder.error)."""
        return self._recorder.error if self._recorder is not None else None

    @property
    def recording_path(self) -> Path | None:
        return self.record_path if self._recorder is not None else None

    @property
    def recording_bytes(self) -> int:
        return self._recorder.bytes_written if self._recorder is not None else 0

    def stats(self) -> BusStats:
        """Accounting snapshot plus receive-buffer and recording figures."""
        with self._lock:
            self._maybe_account(force=True)
            s = self._acc.snapshot()
        s.received = self._ring.written
        s.overflow = self._ring.overflow
        s.source_error = self.error
        if self._recorder is not None:
            s.recorded_frames = self._recorder.frames_written
            s.recording_path = str(self.record_path)
            s.recording_bytes = self._recorder.bytes_written
            s.recorder_error = self._recorder.error
        return s
