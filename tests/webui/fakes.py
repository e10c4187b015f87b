"""Test doubles: a bus whose 'firmware' answers GainSet like the robot's controller."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from jerboa_lab.model.frames import AckStatus
from jerboa_lab.model.profile import Profile


class FakeRobotBus:
    """Records every frame sent; answers GainSet with GainAck per a few configurable rules."""

    def __init__(
        self,
        profile: Profile,
        *,
        answer: bool = True,
        delay_s: float = 0.0,
        require_armed: bool = False,
        clamp: Mapping[str, float] | None = None,
        wrong_seq: bool = False,
    ) -> None:
        self.profile = profile
        self.sent: list[tuple[float, str, dict[str, float]]] = []
        self.listeners: list[tuple[set[str], Callable[[str, Any, Mapping[str, Any]], None]]] = []
        self.answer = answer
        self.delay_s = delay_s
        self.require_armed = require_armed
        self.clamp = dict(clamp or {})
        self.wrong_seq = wrong_seq
        self.armed = False
        self.gains = profile.default_gains()
        self._lock = threading.Lock()

    # the LiveBusSource surface the control path uses
    def add_listener(self, names: Iterable[str], callback: Callable[..., None]) -> None:
        self.listeners.append((set(names), callback))

    def send(self, name: str, signals: Mapping[str, float]) -> None:
        with self._lock:
            self.sent.append((time.monotonic(), name, dict(signals)))
        lab = self.profile.lab  # the profile's [lab] names, as a robot of that profile has
        if name == lab.arm:
            self.armed = bool(signals["arm"])
        elif name == lab.estop:
            self.armed = False
        elif name == lab.gain_set and self.answer:
            if self.delay_s:
                threading.Timer(self.delay_s, self._ack, args=(dict(signals),)).start()
            else:
                self._ack(dict(signals))

    def names(self) -> list[str]:
        with self._lock:
            return [n for _, n, _ in self.sent]

    def count(self, name: str) -> int:
        return self.names().count(name)

    def _emit(self, name: str, signals: Mapping[str, Any]) -> None:
        for names, cb in self.listeners:
            if name in names:
                cb(name, time.time(), signals)

    def _ack(self, s: dict[str, float]) -> None:
        spec = self.profile.gain_by_id(int(s["param"]))
        seq = (int(s["seq"]) + 1) % 256 if self.wrong_seq else int(s["seq"])
        if spec is None:
            status, value = AckStatus.UNKNOWN_PARAM, float("nan")
        elif self.require_armed and not self.armed:
            status, value = AckStatus.REJECTED_NOT_ARMED, self.gains[spec.name]
        elif spec.name in self.clamp and s["value"] > self.clamp[spec.name]:
            status, value = AckStatus.CLAMPED, self.clamp[spec.name]
            self.gains[spec.name] = value
        else:
            status, value = AckStatus.APPLIED, float(s["value"])
            self.gains[spec.name] = value
        self._emit(
            self.profile.lab.gain_ack or "GainAck",
            {"param": s["param"], "seq": seq, "status": int(status), "value": value},
        )


class FirmwareBus:
    """A CAN bus with the simulator's real controller firmware on the far end.

    With ``hold=True`` sent frames wait in a transmit queue until :meth:`deliver`, which hands
    them to the firmware the way CAN arbitration would: of the frames waiting at once, the lowest
    arbitration ID goes first. The firmware's answers (GainAck, GainReport) go to the listeners.
    ``lose`` names messages the bus drops (a frame lost on the wire).
    """

    def __init__(
        self, profile: Profile, firmware: Any, *, hold: bool = False, lose: Iterable[str] = ()
    ):
        self.profile = profile
        self.firmware = firmware
        self.hold = hold
        self.lose = set(lose)
        self.sent: list[tuple[float, str, dict[str, float]]] = []
        self.queue: list[tuple[str, dict[str, float]]] = []
        self.listeners: list[tuple[set[str], Callable[[str, Any, Mapping[str, Any]], None]]] = []
        self._lock = threading.Lock()
        self.t = 0.0  # firmware time (s)

    def add_listener(self, names: Iterable[str], callback: Callable[..., None]) -> None:
        self.listeners.append((set(names), callback))

    def send(self, name: str, signals: Mapping[str, float]) -> None:
        with self._lock:
            self.sent.append((time.monotonic(), name, dict(signals)))
            if name not in self.lose:
                self.queue.append((name, dict(signals)))
        if not self.hold:
            self.deliver()

    def names(self) -> list[str]:
        with self._lock:
            return [n for _, n, _ in self.sent]

    def count(self, name: str) -> int:
        return self.names().count(name)

    def deliver(self) -> None:
        """Hand every waiting frame to the firmware, lowest arbitration ID first."""
        codec = self.profile.codec
        with self._lock:
            waiting = sorted(self.queue, key=lambda f: codec.messages[f[0]].frame_id)
            self.queue = []
        for name, signals in waiting:
            self.t += 0.001
            for rname, rsig in self.firmware.on_frame(name, signals, self.t):
                for names, cb in self.listeners:
                    if rname in names:
                        cb(rname, time.time(), rsig)
