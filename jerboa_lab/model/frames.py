"""Raw CAN frames as arrays, and the enumerations of the Jerboa bus.

A :class:`FrameBatch` is the structure-of-arrays form of many CAN frames: every source (live bus,
log file, MCAP, simulator) produces them and the vectorised codec decodes them. Keeping frames in
arrays rather than one ``can.Message`` object each is what makes hour-long logs decode in seconds.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Any

import numpy as np


class FrameFlags(IntFlag):
    """Per-frame flag bits stored in :attr:`FrameBatch.flags`."""

    NONE = 0
    EXTENDED = 1
    ERROR = 2
    REMOTE = 4
    FD = 8
    TX = 16  # sent by this host (as opposed to received)


class Mode(IntEnum):
    """ControllerState.mode."""

    IDLE = 0
    STANCE = 1
    FLIGHT = 2
    FAULT = 3
    ESTOPPED = 4


class Body(IntEnum):
    """ControllerState.body: the locked-DOF configuration the experimenter declared."""

    UNKNOWN = 0
    VERTICAL = 1
    POINT_MASS = 2
    PLANAR = 3

    @property
    def label(self) -> str:
        return self.name.lower().replace("_", "-")

    @classmethod
    def parse(cls, text: str | int | Body) -> Body:
        if isinstance(text, Body):
            return text
        if isinstance(text, int):
            return cls(text)
        key = str(text).strip().lower().replace("-", "_").replace(" ", "_")
        for b in cls:
            if b.name.lower() == key:
                return b
        raise ValueError(f"unknown body {text!r}: choose vertical, point-mass or planar")


class AckStatus(IntEnum):
    """GainAck.status."""

    APPLIED = 0
    CLAMPED = 1
    UNKNOWN_PARAM = 2
    REJECTED_NOT_ARMED = 3
    REJECTED_NOT_FINITE = 4


class Fault(IntFlag):
    """Health.faults bits."""

    HIP_LEFT = 1
    HIP_RIGHT = 2
    TAIL_A = 4
    TAIL_B = 8
    BOOM_ENCODER = 16
    HEARTBEAT_LOST = 32


ESTOP_MAGIC = 0xA5


@dataclass
class FrameBatch:
    """Many CAN frames as parallel arrays.

    t: float64 seconds (receive time; absolute Unix time for recordings), arb_id: uint32,
    dlc: uint8, data: uint8 (N, 8) zero-padded, flags: uint8 :class:`FrameFlags`.
    """

    t: np.ndarray
    arb_id: np.ndarray
    dlc: np.ndarray
    data: np.ndarray
    flags: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.t)
        if not (
            len(self.arb_id) == len(self.dlc) == len(self.flags) == n and self.data.shape == (n, 8)
        ):
            raise ValueError(
                "FrameBatch arrays must have matching lengths and data of shape (N, 8)"
            )

    def __len__(self) -> int:
        return len(self.t)

    @classmethod
    def empty(cls) -> FrameBatch:
        return cls(
            np.empty(0, np.float64),
            np.empty(0, np.uint32),
            np.empty(0, np.uint8),
            np.empty((0, 8), np.uint8),
            np.empty(0, np.uint8),
        )

    @classmethod
    def from_arrays(
        cls,
        t: Any,
        arb_id: Any,
        data: Any,
        dlc: Any = None,
        flags: Any = None,
    ) -> FrameBatch:
        t = np.asarray(t, dtype=np.float64)
        n = len(t)
        data = np.asarray(data, dtype=np.uint8).reshape(n, -1)
        if data.shape[1] < 8:
            data = np.pad(data, ((0, 0), (0, 8 - data.shape[1])))
        elif data.shape[1] > 8:
            raise ValueError("classic CAN payloads are at most 8 bytes")
        ids = np.broadcast_to(np.asarray(arb_id, dtype=np.uint32), (n,)).copy()
        dlc_a = (
            np.full(n, 8, np.uint8)
            if dlc is None
            else np.broadcast_to(np.asarray(dlc, np.uint8), (n,)).copy()
        )
        fl = (
            np.zeros(n, np.uint8)
            if flags is None
            else np.broadcast_to(np.asarray(flags, np.uint8), (n,)).copy()
        )
        return cls(t, ids, dlc_a, np.ascontiguousarray(data), fl)

    @classmethod
    def concat(cls, batches: Sequence[FrameBatch]) -> FrameBatch:
        batches = [b for b in batches if len(b)]
        if not batches:
            return cls.empty()
        if len(batches) == 1:
            return batches[0]
        return cls(
            np.concatenate([b.t for b in batches]),
            np.concatenate([b.arb_id for b in batches]),
            np.concatenate([b.dlc for b in batches]),
            np.concatenate([b.data for b in batches]),
            np.concatenate([b.flags for b in batches]),
        )

    def take(self, index: Any) -> FrameBatch:
        """Subset by boolean mask or integer indices."""
        return FrameBatch(
            self.t[index], self.arb_id[index], self.dlc[index], self.data[index], self.flags[index]
        )

    def sorted_by_time(self) -> FrameBatch:
        if len(self.t) < 2 or bool(np.all(np.diff(self.t) >= 0)):
            return self
        return self.take(np.argsort(self.t, kind="stable"))

    @classmethod
    def from_messages(cls, msgs: Iterable[Any]) -> FrameBatch:
        """From python-can ``Message`` objects (slow path: log readers, live receive)."""
        msgs = list(msgs)
        n = len(msgs)
        t = np.empty(n, np.float64)
        ids = np.empty(n, np.uint32)
        dlc = np.empty(n, np.uint8)
        fl = np.zeros(n, np.uint8)
        data = np.zeros((n, 8), np.uint8)
        for i, m in enumerate(msgs):
            t[i] = m.timestamp
            ids[i] = m.arbitration_id
            payload = bytes(m.data or b"")
            k = min(len(payload), 8)
            dlc[i] = min(m.dlc, 15) if m.is_fd else min(m.dlc, 8)
            data[i, :k] = np.frombuffer(payload[:k], np.uint8)
            f = 0
            if m.is_extended_id:
                f |= FrameFlags.EXTENDED
            if m.is_error_frame:
                f |= FrameFlags.ERROR
            if m.is_remote_frame:
                f |= FrameFlags.REMOTE
            if m.is_fd:
                f |= FrameFlags.FD
            if not getattr(m, "is_rx", True):
                f |= FrameFlags.TX
            fl[i] = f
        return cls(t, ids, dlc, data, fl)

    def to_messages(self, channel: Any = None) -> list[Any]:
        """As python-can ``Message`` objects (for writers and buses)."""
        import can

        out = []
        for i in range(len(self)):
            f = int(self.flags[i])
            n = int(self.dlc[i])
            out.append(
                can.Message(
                    timestamp=float(self.t[i]),
                    arbitration_id=int(self.arb_id[i]),
                    is_extended_id=bool(f & FrameFlags.EXTENDED),
                    is_error_frame=bool(f & FrameFlags.ERROR),
                    is_remote_frame=bool(f & FrameFlags.REMOTE),
                    is_rx=not bool(f & FrameFlags.TX),
                    dlc=n,
                    data=bytes(self.data[i, : min(n, 8)]) if not f & FrameFlags.REMOTE else None,
                    channel=channel,
                )
            )
        return out
