"""Vectorised CAN codec generated from a DBC.

The DBC (loaded with cantools) is the single description of frames. This module turns each of its
messages into bit-field layouts once, then decodes or encodes whole arrays of payloads with numpy:
an 8-byte payload is one 64-bit word, and each signal is a shift, a mask and a sign extension.
Intel (little-endian) and Motorola (big-endian) signals, signed and unsigned integers and IEEE
floats are supported; multiplexed messages are refused (the Jerboa bus has none).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.errors import ProfileError
from jerboa_lab.model.frames import FrameBatch, FrameFlags


@dataclass(frozen=True)
class SignalLayout:
    """Where one signal sits in the 64-bit payload word and how it scales to physical units."""

    name: str
    shift: int  # LSB position in the word (little-endian word for Intel, big-endian for Motorola)
    length: int
    signed: bool
    is_float: bool
    scale: float
    offset: float
    big_endian: bool
    minimum: float | None
    maximum: float | None
    unit: str

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1

    @property
    def raw_min(self) -> int:
        return -(1 << (self.length - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        return (1 << (self.length - 1)) - 1 if self.signed else (1 << self.length) - 1


@dataclass(frozen=True)
class MessageLayout:
    name: str
    frame_id: int
    length: int
    cycle_time_s: float | None
    signals: Mapping[str, SignalLayout]
    has_big_endian: bool = False


@dataclass
class SplitFrames:
    """A FrameBatch grouped by known message, with the frames that fit no message counted."""

    by_name: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (t, data (N, 8))
    unknown_ids: dict[int, int] = field(default_factory=dict)
    wrong_dlc: dict[int, int] = field(default_factory=dict)
    error_frames: int = 0
    remote_frames: int = 0


class Codec:
    """Decode/encode arrays of payloads for every message of one DBC."""

    def __init__(self, messages: Mapping[str, MessageLayout]):
        self.messages = dict(messages)
        self.by_id = {m.frame_id: m for m in self.messages.values()}

    # --------------------------------------------------------------------------------- building
    @classmethod
    def from_db(cls, db: Any, source: Path | str = "<dbc>") -> Codec:
        msgs: dict[str, MessageLayout] = {}
        for m in db.messages:
            if m.is_multiplexed():
                raise ProfileError(source, "multiplexed messages are not supported", m.name)
            if m.length > 8:
                raise ProfileError(source, "CAN FD payloads (> 8 bytes) are not supported", m.name)
            sigs: dict[str, SignalLayout] = {}
            big = False
            for s in m.signals:
                if s.byte_order == "little_endian":
                    shift = s.start
                    top = s.start + s.length
                else:
                    big = True
                    msb = (7 - s.start // 8) * 8 + (s.start % 8)
                    shift = msb - s.length + 1
                    top = msb + 1
                if shift < 0 or top > 64:
                    raise ProfileError(
                        source, "signal does not fit in 8 bytes", f"{m.name}.{s.name}"
                    )
                if s.is_float and s.length not in (32, 64):
                    raise ProfileError(
                        source, "float signals must be 32 or 64 bits", f"{m.name}.{s.name}"
                    )
                sigs[s.name] = SignalLayout(
                    name=s.name,
                    shift=shift,
                    length=s.length,
                    signed=bool(s.is_signed),
                    is_float=bool(s.is_float),
                    scale=float(s.scale),
                    offset=float(s.offset),
                    big_endian=s.byte_order != "little_endian",
                    minimum=None if s.minimum is None else float(s.minimum),
                    maximum=None if s.maximum is None else float(s.maximum),
                    unit=s.unit or "",
                )
            ct = m.cycle_time
            msgs[m.name] = MessageLayout(
                name=m.name,
                frame_id=int(m.frame_id),
                length=int(m.length),
                cycle_time_s=(ct / 1000.0) if ct else None,
                signals=sigs,
                has_big_endian=big,
            )
        return cls(msgs)

    # --------------------------------------------------------------------------------- decoding
    @staticmethod
    def _words(data: np.ndarray, big_endian: bool) -> np.ndarray:
        d = np.ascontiguousarray(data, dtype=np.uint8)
        if d.ndim != 2 or d.shape[1] != 8:
            raise ValueError("payload array must have shape (N, 8)")
        return d.view(">u8" if big_endian else "<u8").reshape(-1).astype(np.uint64, copy=False)

    def decode_raw(
        self, name: str, data: np.ndarray, *, narrow: bool = False
    ) -> dict[str, np.ndarray]:
        """Raw integer counts (int64) per signal, or float values for float signals.

        ``narrow``: byte-aligned Intel integer fields come back in their own width (e.g. int16),
        as read-only strided views of ``data``: half the memory traffic for callers that scale
        them to float at once (the values are the same)."""
        lay = self.messages[name]
        le = self._words(data, False)
        be = self._words(data, True) if lay.has_big_endian else None
        out: dict[str, np.ndarray] = {}
        d = np.ascontiguousarray(data, dtype=np.uint8)
        for s in lay.signals.values():
            if not s.big_endian and not s.is_float and s.shift % 8 == 0 and s.length in (8, 16, 32):
                # byte-aligned Intel field: read it as a little-endian integer of its own width,
                # through a strided view of the payload bytes (no copy of the byte columns)
                b = s.shift // 8
                kind = ("<i" if s.signed else "<u") + str(s.length // 8)
                col = d[:, b : b + s.length // 8].view(kind)[:, 0]
                if narrow:
                    col.flags.writeable = False
                    out[s.name] = col
                else:
                    out[s.name] = col.astype(np.int64)
                continue
            w = be if s.big_endian else le
            assert w is not None
            v = (w >> np.uint64(s.shift)) & np.uint64(s.mask)
            if s.is_float:
                with np.errstate(invalid="ignore"):  # NaN payloads are legal values
                    out[s.name] = (
                        v.astype(np.uint32).view(np.float32).astype(np.float64)
                        if s.length == 32
                        else v.view(np.float64)
                    )
            elif s.signed:
                iv = v.astype(np.int64)
                half = np.int64(1 << (s.length - 1))
                out[s.name] = np.where(iv >= half, iv - (half << 1), iv) if s.length < 64 else iv
            else:
                out[s.name] = v.astype(np.int64)
        return out

    def decode(self, name: str, data: np.ndarray) -> dict[str, np.ndarray]:
        """Physical values (float64, DBC scale and offset applied) per signal."""
        lay = self.messages[name]
        raw = self.decode_raw(name, data)
        out = {}
        for k, v in raw.items():
            s = lay.signals[k]
            # a float signal's DBC factor and offset apply too (as in cantools)
            out[k] = (
                v if s.is_float and s.scale == 1.0 and s.offset == 0.0 else v * s.scale + s.offset
            )
        return out

    # --------------------------------------------------------------------------------- encoding
    def encode_raw(self, name: str, n: int | None = None, **raw: Any) -> np.ndarray:
        """Payloads (N, 8) uint8 from raw counts per signal; integers wrap to their bit width."""
        lay = self.messages[name]
        if n is None:
            n = max((np.size(v) for v in raw.values()), default=1)
        word = np.zeros(n, np.uint64)
        word_be = np.zeros(n, np.uint64) if lay.has_big_endian else None
        for k, v in raw.items():
            s = lay.signals.get(k)
            if s is None:
                raise KeyError(f"{name} has no signal {k!r}")
            a = np.broadcast_to(np.asarray(v), (n,))
            if s.is_float:
                bits = (
                    a.astype(np.float32).view(np.uint32).astype(np.uint64)
                    if s.length == 32
                    else a.astype(np.float64).view(np.uint64)
                )
            else:
                bits = a.astype(np.int64).astype(np.uint64) & np.uint64(s.mask)
            target = word_be if s.big_endian else word
            assert target is not None
            target |= bits << np.uint64(s.shift)
        out = word.astype("<u8").view(np.uint8).reshape(n, 8)
        if word_be is not None:
            out = out | word_be.astype(">u8").view(np.uint8).reshape(n, 8)
        return np.ascontiguousarray(out)

    def to_raw(self, name: str, signal: str, value: Any) -> np.ndarray:
        """Physical value -> raw counts, rounded to nearest and saturated at the field's range."""
        s = self.messages[name].signals[signal]
        v = np.asarray(value, dtype=np.float64)
        if s.is_float:
            return v if s.scale == 1.0 and s.offset == 0.0 else (v - s.offset) / s.scale
        r = np.rint((np.nan_to_num(v) - s.offset) / s.scale)
        return np.clip(r, s.raw_min, s.raw_max).astype(np.int64)

    def encode(self, name: str, n: int | None = None, **phys: Any) -> np.ndarray:
        """Payloads from physical values (rounded, saturated); unnamed signals are zero."""
        raw = {k: self.to_raw(name, k, v) for k, v in phys.items()}
        return self.encode_raw(name, n, **raw)

    def batch(self, name: str, t: Any, data: np.ndarray, flags: int = 0) -> FrameBatch:
        """A FrameBatch of one message type from payloads made by :meth:`encode`."""
        lay = self.messages[name]
        return FrameBatch.from_arrays(t, lay.frame_id, data, lay.length, flags)

    # --------------------------------------------------------------------------------- grouping
    SPLIT_CHUNK = 1 << 17  # frames per pass: 1 MB of times and of payloads, in cache

    def split(self, frames: FrameBatch) -> SplitFrames:
        """Group frames by known message; count unknown IDs, wrong DLCs, error/remote frames.

        Only 11-bit data frames are decoded. A frame whose DLC differs from the DBC's length is
        malformed: it is counted, never decoded. Each frame gets a small message code from a
        dense 11-bit ID table (one gather); the groups' sizes are then known, so their arrays are
        allocated once and filled ``SPLIT_CHUNK`` frames at a time (a stable sort of the
        chunk's codes, then gathers that stay in cache). Payloads move as one 64-bit word per
        frame: gathering (N, 8) byte rows is ten times slower.
        """
        lays = [lay for lay in self.by_id.values() if lay.frame_id < 2048]
        code, wrong, unknown, err, rem = self._codes(frames, lays)
        counts = np.bincount(code + 1, minlength=len(lays) + 2)[1:]  # [k]: message k
        t_out = {k: np.empty(int(counts[k]), np.float64) for k in range(len(lays)) if counts[k]}
        d_out = {k: np.empty(int(counts[k]), np.uint64) for k in t_out}
        filled = dict.fromkeys(t_out, 0)
        words = _payload_words(frames.data)
        n = len(frames)
        step = max(int(self.SPLIT_CHUNK), 1)
        for i in range(0, n if t_out else 0, step):
            c = code[i : i + step]
            order = np.argsort(c, kind="stable")
            bounds = np.cumsum(np.bincount(c + 1, minlength=len(lays) + 2))  # group k ends at [k+1]
            t_c, w_c = frames.t[i : i + step], words[i : i + step]
            for k, t_k in t_out.items():
                a, b = int(bounds[k]), int(bounds[k + 1])
                if b > a:
                    idx = order[a:b]
                    f = filled[k]
                    t_k[f : f + b - a] = t_c[idx]
                    d_out[k][f : f + b - a] = w_c[idx]
                    filled[k] = f + b - a
        by_name = {
            lays[k].name: (t_k, d_out[k].view(np.uint8).reshape(-1, 8)) for k, t_k in t_out.items()
        }
        return SplitFrames(by_name, unknown, wrong, err, rem)

    def _codes(
        self, frames: FrameBatch, lays: list[MessageLayout]
    ) -> tuple[np.ndarray, dict[int, int], dict[int, int], int, int]:
        """Per-frame message index into ``lays`` (-1: not decodable, ``len(lays)``: wrong DLC),
        with the wrong-DLC counts by ID, unknown-ID counts, error and remote frame counts.

        Computed ``SPLIT_CHUNK`` frames at a time: the masks stay small and in cache instead of
        a dozen fresh arrays as long as the batch (page faults dominate them on a busy host)."""
        lut = np.full(2048, -1, np.int8 if len(lays) < 127 else np.int16)
        for k, lay in enumerate(lays):
            lut[lay.frame_id] = k
        lengths = np.array([lay.length for lay in lays] + [0], np.uint8)
        n = len(frames)
        code = np.empty(n, lut.dtype)
        wrong_c = np.zeros(len(lays), np.int64)
        unknown: dict[int, int] = {}
        err = rem = 0
        step = max(int(self.SPLIT_CHUNK), 1)
        for i in range(0, n, step):
            fl, ids = frames.flags[i : i + step], frames.arb_id[i : i + step]
            err += int(np.count_nonzero(fl & FrameFlags.ERROR))
            rem += int(np.count_nonzero(fl & FrameFlags.REMOTE))
            c = code[i : i + step]
            np.take(lut, np.minimum(ids, 2047), out=c, mode="clip")  # ids already <= 2047
            special = (fl & (FrameFlags.ERROR | FrameFlags.REMOTE | FrameFlags.EXTENDED)) != 0
            special |= ids >= 2048
            if special.any():
                c[special] = -1
            bad = frames.dlc[i : i + step] != lengths[c]  # code -1 reads the trailing 0 ...
            bad &= c >= 0  # ... and is masked here
            if bad.any():
                wrong_c += np.bincount(c[bad], minlength=len(lays))
                c[bad] = len(lays)  # known but malformed: a group of its own, dropped
            unk = c < 0
            unk &= (fl & (FrameFlags.ERROR | FrameFlags.REMOTE)) == 0
            if unk.any():
                u, cnt = np.unique(ids[unk], return_counts=True)
                for a, b in zip(u.tolist(), cnt.tolist(), strict=True):
                    unknown[a] = unknown.get(a, 0) + b
        wrong = {lays[k].frame_id: int(v) for k, v in enumerate(wrong_c) if v}
        return code, wrong, dict(sorted(unknown.items())), err, rem


def _payload_words(data: np.ndarray) -> np.ndarray:
    """(N, 8) payload bytes as N uint64 words (a view when possible): one element per frame."""
    d = np.ascontiguousarray(data, dtype=np.uint8)
    return d.view(np.uint64).reshape(-1)
