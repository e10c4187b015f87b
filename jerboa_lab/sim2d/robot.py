"""The simulated robot on a live CAN bus, in real time.

:class:`SimulatedRobot` runs the physics and the emulated firmware at 500 Hz on its own thread,
puts every frame of the profile on a python-can bus at its rate (made in arrays by
:mod:`jerboa_lab.sim2d.canbus`) and hands the lab's frames it hears (GainSet, Arm, EStop,
LabHeartbeat) to the firmware. Optionally it also serves the bus over TCP with the socketcand
protocol (:mod:`jerboa_lab.sim2d.socketcand`) so that other processes can connect.

Bus specs are ``INTERFACE:CHANNEL`` (``virtual:jerboa``, ``socketcan:can0``, ``pcan:PCAN_USBBUS1``,
``socketcand:HOST:PORT[:CHANNEL]``). A simulated robot on a real interface would send
MotorCommand frames that real motor drivers obey, so any interface other than ``virtual`` needs
``allow_hardware=True``.

Frames go out in blocks of ``block_ticks`` control ticks (default 5 = 10 ms, like a USB-CAN
adapter's buffering); lab frames are handled every tick.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import queue
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jerboa_lab.errors import ConfigError, SafetyError, SourceError
from jerboa_lab.model.frames import Body, FrameBatch, FrameFlags
from jerboa_lab.model.profile import Profile, load_profile
from jerboa_lab.sim2d.canbus import (
    LAB_MESSAGES,
    BusOptions,
    FrameGenerator,
    SensorNoise,
    TickBlock,
)

log = logging.getLogger(__name__)

SIMULATION_ONLY_INTERFACES = ("virtual",)


@dataclass(frozen=True)
class BusSpec:
    """A parsed ``INTERFACE:CHANNEL`` spec and the python-can keyword arguments it means."""

    interface: str
    channel: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    @property
    def is_simulation_only(self) -> bool:
        return self.interface in SIMULATION_ONLY_INTERFACES

    def open(self, bitrate: int | None = None) -> Any:
        """``can.Bus(interface=..., channel=..., ...)``; failures become SourceError."""
        import can

        kw: dict[str, Any] = dict(self.kwargs)
        if self.interface == "virtual":
            kw.setdefault("preserve_timestamps", True)  # keep the simulated bus times
        elif bitrate is not None and self.interface != "socketcand":
            kw["bitrate"] = int(bitrate)
        try:
            return can.Bus(interface=self.interface, channel=self.channel, **kw)
        except Exception as e:  # python-can raises many types for a bus that will not open
            raise SourceError(f"cannot open CAN bus {self}: {e}") from None

    def __str__(self) -> str:
        return f"{self.interface}:{self.channel}"


def parse_bus_spec(spec: str) -> BusSpec:
    """``virtual:jerboa`` -> BusSpec('virtual', 'jerboa'); ``socketcand:HOST:PORT[:CHANNEL]``."""
    text = spec.strip()
    iface, sep, rest = text.partition(":")
    if not sep or not iface or not rest:
        raise ConfigError(
            f"CAN bus {spec!r} must be written INTERFACE:CHANNEL, "
            "e.g. virtual:jerboa, socketcan:can0, socketcand:127.0.0.1:29536"
        )
    iface = iface.lower()
    if iface == "socketcand":
        parts = rest.split(":")
        if len(parts) not in (2, 3) or not parts[1].isdigit():
            raise ConfigError(f"socketcand bus {spec!r} must be socketcand:HOST:PORT[:CHANNEL]")
        channel = parts[2] if len(parts) == 3 else "can0"
        return BusSpec(iface, channel, {"host": parts[0], "port": int(parts[1])})
    return BusSpec(iface, rest)


def parse_host_port(text: str, default_port: int) -> tuple[str, int]:
    """``127.0.0.1:29536`` / ``:29536`` / ``localhost`` -> (host, port)."""
    host, sep, port = text.rpartition(":")
    if not sep:
        return text or "127.0.0.1", default_port
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConfigError(f"{text!r}: the port must be a number 0..65535")
    return host or "127.0.0.1", int(port)


MAX_LAG_S = 0.5
"""How far behind real time the simulated robot may fall before it skips ahead (s): below the
dashboard's 1 s staleness limit, above the stalls a busy machine has every so often (which the
loop catches up on, lab frames reaching the firmware spread as they arrived)."""


@dataclass
class RobotStats:
    """Counters of a running simulated robot."""

    ticks: int = 0
    frames_sent: int = 0
    send_errors: int = 0
    lab_frames: int = 0
    max_lag_s: float = 0.0
    late_ticks: int = 0
    skips: int = 0  # times the loop, too far behind real time, skipped ahead (max_lag_s)
    skipped_s: float = 0.0  # real time skipped in all (a gap in the robot's frames)


class SimulatedRobot:
    """The simulated Jerboa on a CAN bus, in real time, on its own thread.

    ``bus_spec`` None runs with no python-can bus at all (``serve`` only); ``bus`` passes an
    already open python-can bus instead (not shut down on stop). ``serve`` is ``(host, port)``
    for a socketcand server (loopback only unless ``allow_remote_serve``). ``options`` sets the
    bus's sensor noise, drops and timing (default: the default sensor noise, no drops).
    """

    def __init__(
        self,
        profile: Profile | str | None,
        body: str | Body,
        bus_spec: str | None = "virtual:jerboa",
        *,
        gains: Mapping[str, float] | None = None,
        seed: int = 0,
        options: BusOptions | None = None,
        bitrate: int | None = None,
        armed: bool = False,
        require_heartbeat: bool = True,
        serve: tuple[str, int] | None = None,
        allow_remote_serve: bool = False,
        allow_hardware: bool = False,
        block_ticks: int = 5,
        sim_overrides: Mapping[str, Any] | None = None,
        bus: Any = None,
        max_lag_s: float = MAX_LAG_S,
        await_client: bool = False,
    ) -> None:
        from jerboa_lab.sim2d.headless import SimLoop

        self.profile = load_profile(profile)
        self.body = Body.parse(body)
        self.spec = parse_bus_spec(bus_spec) if bus_spec else None
        if self.spec is not None and not self.spec.is_simulation_only and not allow_hardware:
            raise SafetyError(
                f"refusing to put the simulated robot on {self.spec}: it sends MotorCommand frames "
                "that real motor drivers on that bus would obey. Use virtual:CHANNEL (or --serve), "
                "or allow a real interface explicitly"
            )
        if block_ticks < 1:
            raise ConfigError("block_ticks must be >= 1")
        self.options = options or BusOptions(noise=SensorNoise(), seed=seed)
        from jerboa_lab.sim2d.canbus import simulated_body

        self.loop = SimLoop(
            simulated_body(self.profile),  # any profile; FrameGenerator encodes through it
            self.body,
            gains=gains,
            seed=seed,
            armed=armed,
            require_heartbeat=require_heartbeat,
            noise=self.options.noise,  # the firmware reads the samples the bus carries
            **dict(sim_overrides or {}),
        )
        self.params = self.loop.params
        self.sim = self.loop.sim
        self.firmware = self.loop.firmware
        self.dt = 1.0 / self.params.control_hz
        self.bitrate = bitrate
        self.block_ticks = block_ticks
        if not max_lag_s > 0:
            raise ConfigError("max_lag_s must be positive")
        self.max_lag_s = float(max_lag_s)
        self._serve = serve
        self._allow_remote_serve = allow_remote_serve
        if await_client and serve is None:
            raise ConfigError("await_client needs serve=(host, port)")
        self._await_client = await_client
        self._bus = bus
        self._own_bus = bus is None
        self.server: Any = None
        self.stats = RobotStats()
        # (time.monotonic() at arrival, frames): handed to the firmware at the tick whose
        # simulated time reaches their arrival, so a stalled-then-catching-up loop sees lab
        # frames (heartbeats) spread as they came, not all at once
        self._rx: queue.SimpleQueue[tuple[float, FrameBatch]] = queue.SimpleQueue()
        self._held: collections.deque[tuple[float, FrameBatch]] = collections.deque()
        self._wall0 = 0.0
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._error: BaseException | None = None
        self.t0_unix = 0.0
        self._gen: FrameGenerator | None = None
        self._sent_listeners: list[Any] = []

    # ------------------------------------------------------------------------- lifecycle
    def start(self) -> SimulatedRobot:
        """Open the bus (and server) and start the real-time loop."""
        if self._threads:
            return self
        try:
            if self._bus is None and self.spec is not None:
                self._bus = self.spec.open(self.bitrate)
            if self._serve is not None:
                from jerboa_lab.sim2d.socketcand import SocketcandServer

                host, port = self._serve
                self.server = SocketcandServer(
                    host, port, on_frames=self._from_server, allow_remote=self._allow_remote_serve
                ).start()
        except BaseException:
            self.stop()  # do not leave the bus open when the server cannot start
            raise
        self.t0_unix = time.time() - self.loop.t
        self._gen = FrameGenerator(
            self.profile,
            self.body,
            options=self.options,
            t0_unix=self.t0_unix,
            control_rate_hz=self.params.control_hz,
            firmware_status=True,
        )
        self._stop.clear()
        # wall clock of simulated time 0 (also after a restart): paces the loop and places lab
        # frames at their arrival; frames are stamped t0_unix + simulated time
        self._wall0 = time.monotonic() - self.loop.t
        loop = threading.Thread(target=self._run_guarded, name="sim-robot", daemon=True)
        self._threads = [loop]
        if self._bus is not None:
            self._threads.append(
                threading.Thread(target=self._receive_loop, name="sim-robot-rx", daemon=True)
            )
        for th in self._threads:
            th.start()
        return self

    def stop(self) -> None:
        """Stop the loop, close the server and (if opened here) the bus."""
        self._stop.set()
        for th in self._threads:
            th.join(timeout=3.0)
        self._threads = []
        if self.server is not None:
            self.server.stop()
            self.server = None
        if self._bus is not None and self._own_bus:
            with contextlib.suppress(Exception):
                self._bus.shutdown()
            self._bus = None

    def stop_soon(self) -> None:
        """Ask the loop to stop, without waiting (safe from any thread; :meth:`stop` cleans up)."""
        self._stop.set()

    def __enter__(self) -> SimulatedRobot:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return any(th.is_alive() for th in self._threads)

    def wait(self, duration_s: float | None = None) -> None:
        """Block until ``duration_s`` of wall time passed (None: until stopped); re-raise loop errors."""
        end = None if duration_s is None else time.monotonic() + duration_s
        while self.running and (end is None or time.monotonic() < end):
            time.sleep(0.05 if end is None else max(0.0, min(0.05, end - time.monotonic())))
        if self._error is not None:
            raise self._error

    def add_listener(self, fn: Any) -> None:
        """``fn(FrameBatch)`` is called (on the robot thread) with every block of sent frames."""
        self._sent_listeners.append(fn)

    # ------------------------------------------------------------------------- lab frames in
    def _receive_loop(self) -> None:
        bus = self._bus
        while not self._stop.is_set():
            try:
                msg = bus.recv(timeout=0.05)
            except Exception as e:  # the interface went away
                log.error("CAN receive failed: %s", e)
                self._error = SourceError(f"CAN receive failed on {self.spec}: {e}")
                self._stop.set()
                return
            if msg is None:
                continue
            msgs = [msg]
            while len(msgs) < 256:
                m = bus.recv(timeout=0.0)
                if m is None:
                    break
                msgs.append(m)
            fb = FrameBatch.from_messages(msgs)
            self._rx.put((time.monotonic(), fb))
            if self.server is not None:
                self.server.publish(fb)  # socketcand clients see the other lab apps' frames too

    def _from_server(self, fb: FrameBatch) -> None:
        """Frames a socketcand client sent: to the firmware and onto the python-can bus."""
        self._rx.put((time.monotonic(), fb))
        if self._bus is not None:
            for m in fb.to_messages():
                try:
                    self._bus.send(m)
                except Exception as e:
                    self.stats.send_errors += 1
                    log.warning("could not forward a lab frame to %s: %s", self.spec, e)

    def _handle_lab_frames(self, t_sim: float) -> list[tuple[float, str, dict[str, float]]]:
        replies: list[tuple[float, str, dict[str, float]]] = []
        codec = self.profile.codec
        while True:
            try:
                self._held.append(self._rx.get_nowait())
            except queue.Empty:
                break
        while self._held and self._held[0][0] - self._wall0 <= t_sim + 1e-9:
            _, fb = self._held.popleft()
            ok = (fb.flags & (FrameFlags.ERROR | FrameFlags.REMOTE | FrameFlags.EXTENDED)) == 0
            for i in np.flatnonzero(ok):
                lay = codec.by_id.get(int(fb.arb_id[i]))
                if lay is None or lay.name not in LAB_MESSAGES or fb.dlc[i] != lay.length:
                    continue
                sig = codec.decode(lay.name, fb.data[i : i + 1])
                signals = {k: float(v[0]) for k, v in sig.items()}
                self.stats.lab_frames += 1
                for name, out in self.firmware.on_frame(lay.name, signals, t_sim):
                    replies.append((t_sim, name, out))
        return replies

    # ------------------------------------------------------------------------- the loop
    def _run_guarded(self) -> None:
        try:
            self._run()
        except BaseException as e:  # surfaced by wait(); the thread must not die silently
            log.exception("simulated robot stopped")
            self._error = e
            self._stop.set()

    def _await_first_client(self) -> None:
        """Hold simulated time at its start until a socketcand client streams (``await_client``):
        the robot of a demo in another process is not left hopping (nor falling) unheard, and
        every frame it sends reaches that client. Time is then anchored on the wall clock anew."""
        while not self._stop.is_set() and self.server.streaming_clients() == 0:
            self._stop.wait(0.01)
        self._wall0 = time.monotonic() - self.loop.t
        self.t0_unix = time.time() - self.loop.t
        assert self._gen is not None
        self._gen.t0_unix = self.t0_unix

    def _run(self) -> None:
        assert self._gen is not None
        if self._await_client:
            self._await_first_client()
        rows: list[dict[str, Any]] = []
        replies: list[tuple[float, str, dict[str, float]]] = []
        loop, fw = self.loop, self.firmware
        while not self._stop.is_set():
            t = loop.t
            replies.extend(self._handle_lab_frames(t))
            _, s, tau = loop.tick()
            replies.extend((t, name, sig) for name, sig in fw.periodic(t))
            rows.append(
                {
                    "t": t,
                    "boom_yaw_rad": s.boom_yaw_rad,
                    "boom_elevation_rad": s.boom_elevation_rad,
                    "body_pitch_rad": s.body_pitch_rad,
                    "motor_pos_rad": s.motor_pos_rad,
                    "motor_vel_radps": s.motor_vel_radps,
                    "motor_current_a": s.motor_current_a,
                    "command_nm": np.asarray(tau, np.float64),
                    "mode": int(fw.mode),
                    "stride": int(fw.stride),
                    "armed": int(fw.armed),
                    "td_angle_rad": fw.targets["td_angle_rad"],
                    "pump_accel_mps2": fw.targets["pump_accel_mps2"],
                    "target_speed_mps": fw.targets["target_speed_mps"],
                    "faults": int(fw.faults),
                }
            )
            self.stats.ticks += 1
            if len(rows) >= self.block_ticks:
                block = TickBlock.from_rows(rows, noise_applied=loop.noise is not None)
                self._emit(self._gen.frames(block, fw.gains, replies))
                rows, replies = [], []
            lag = time.monotonic() - self._wall0 - loop.t
            if lag < 0:
                self._stop.wait(-lag)
            else:
                self.stats.max_lag_s = max(self.stats.max_lag_s, lag)
                if lag > self.dt:
                    self.stats.late_ticks += 1
                if lag > self.max_lag_s and not rows:
                    self._skip_ahead(lag)

    def _skip_ahead(self, lag: float) -> None:
        """Re-anchor simulated time on the wall clock ``lag`` seconds later (between blocks).

        A machine too busy for real time would otherwise leave the robot further behind with
        every second: its frames stamped ever older (the dashboard then shows data a minute
        old, or none) and the lab's frames, handed to the firmware at their arrival in
        simulated time, obeyed ever later (an E-STOP a minute late). A real robot never waits:
        the simulated one keeps its state and resumes at the wall clock, and the skipped time
        is a gap in its frames, as a stalled robot's would be.
        """
        assert self._gen is not None
        self._wall0 += lag
        self.t0_unix += lag
        self._gen.t0_unix += lag
        self.stats.skips += 1
        self.stats.skipped_s += lag

    def _emit(self, fb: FrameBatch) -> None:
        if not len(fb):
            return
        if self._bus is not None:
            for m in _messages(fb, self.spec.channel if self.spec else None):
                try:
                    self._bus.send(m)
                    self.stats.frames_sent += 1
                except Exception as e:  # a full TX queue must not stop the robot
                    self.stats.send_errors += 1
                    if self.stats.send_errors == 1:
                        log.warning("CAN send failed on %s: %s", self.spec, e)
        if self.server is not None:
            self.server.publish(fb)
            if self._bus is None:
                self.stats.frames_sent += len(fb)
        for fn in self._sent_listeners:
            fn(fb)


def _messages(fb: FrameBatch, channel: Any) -> list[Any]:
    """python-can Messages of the robot's own frames (standard IDs, data frames only).

    A lean version of ``FrameBatch.to_messages`` for the 5,100 frames/s the live robot sends.
    """
    import can

    payload = fb.data.tobytes()
    ts, ids, dlcs = fb.t.tolist(), fb.arb_id.tolist(), fb.dlc.tolist()
    return [
        can.Message(
            timestamp=ts[i],
            arbitration_id=ids[i],
            is_extended_id=False,
            dlc=dlcs[i],
            data=payload[8 * i : 8 * i + dlcs[i]],
            channel=channel,
        )
        for i in range(len(ts))
    ]
