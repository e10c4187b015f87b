"""Decoded CAN signals -> the canonical telemetry table. Pure and vectorised.

Method (documented in docs/telemetry.md):

1. Frames are grouped by message (``Codec.split``), sorted by receive time, decoded to raw counts.
   Which message carries which quantity is the profile's bus mapping (``Profile.quantities()``:
   boom yaw/elevation/pitch, each motor's position/velocity/current/torque/temperature/command,
   the controller's mode/body/stride/armed/targets/battery/faults); each message is decoded once.
2. Signals mapped with ``wrap`` are unwrapped: integers in counts at their bit width (the
   Jerboa's boom yaw int24, motor positions int16, ControllerState.stride uint16), floats at their
   ``modulus``.
3. Calibration (profile): unit conversion (rev, deg, counts -> rad...), zero offsets, direction
   signs and gear ratios per encoder/motor; boom geometry z = h_pivot + R sin(elev),
   x = R cos(elev) yaw (per frame when yaw and elevation share a message); leg and tail angles
   composed from their motors (``[joints]``: mean, or half difference for the tail's yaw), joint
   velocities the motors' own (or, without a velocity signal, the Savitzky-Golay derivative of the
   angle); joint torque = sum of gear ratio x motor torque, from current with K_T or a table.
4. Alignment: each group's frames carry their own timestamps. Continuous signals are linearly
   interpolated onto the uniform grid t_k = k / rate (from the first frame) between the two frames of
   that group bracketing t_k; discrete signals (mode, body, stride, armed, faults, targets, gains,
   battery) hold the previous frame's value.
5. Validity: a grid sample is valid for a group when its bracketing frames are at most
   ``max(gap_threshold_s, 2.5 * nominal period)`` apart, or a frame is at the sample (held
   groups also up to that threshold after their last frame). Samples in a gap are invalid and
   NaN; an isolated dropped frame (one missing 2 ms frame) leaves a 4 ms span: interpolated and
   counted.
6. Velocities of boom-derived signals (x, z, phi1) are Savitzky-Golay derivatives (window 11
   samples = 22 ms at 500 Hz, cubic) computed separately on each contiguous valid run: never across
   a gap. Joint velocities are the motors' own measured velocities.
7. Drops per message from rolling uint8 counters (a signal named ``counter``), disambiguated with
   timestamps (counters alias after 256 periods): n = dc + 256 * round((dt / period - dc) / 256)
   frames elapsed. n = 0 is a duplicate when the timestamps are within half a period, else a stuck
   counter (``meta.extra["counter_stuck"]``). When timestamps went backwards (frames re-sorted,
   ``meta.extra["timestamps_out_of_order"]``), drops are the fewer of time and receive order.
   A message without a counter loses round(dt / period) - 1 frames per interval. The period is the
   DBC's cycle time, or the median interval of the message's frames when it has none.
9. ``valid`` needs the boom's three angles and the positions (and velocities) of the motors the
   leg and tail angles are composed from.
8. Frames with NaN/inf timestamps are dropped (``meta.extra["nonfinite_timestamps"]``); NaN/inf
   gain values are never "in force" (``meta.extra["nonfinite_gain_values"]``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from jerboa_lab.model.codec import SplitFrames
from jerboa_lab.model.frames import FrameBatch, FrameFlags
from jerboa_lab.model.profile import (
    GAIN_NAMES,
    MOTOR_SIGNALS,
    MOTORS,
    REQUIRED_JOINTS,
    Profile,
    SignalMap,
)
from jerboa_lab.model.rowbuffer import RowBuffer
from jerboa_lab.model.telemetry import COLUMNS, Telemetry, TelemetryMeta, empty_column

SG_WINDOW = 11
SG_POLYORDER = 3
YAW_MODULUS = 1 << 24
POS_MODULUS = 1 << 16
STRIDE_MODULUS = 1 << 16


# ----------------------------------------------------------------------------------- helpers


def unwrap_counts(raw: np.ndarray, modulus: int, hint: float | None = None) -> np.ndarray:
    """Unwrap modular integer counts; ``hint`` (a previous unwrapped value) picks the first turn."""
    raw = np.asarray(raw, dtype=np.int64)
    if raw.size == 0:
        return raw.astype(np.float64)
    half = modulus // 2
    d = np.diff(raw)
    d = (d + half) % modulus - half
    out = np.empty(raw.size, np.int64)
    out[0] = raw[0]
    if hint is not None:
        out[0] = raw[0] + modulus * int(np.round((hint - raw[0]) / modulus))
    np.cumsum(d, out=out[1:])
    out[1:] += out[0]
    return out.astype(np.float64)


def unwrap_at(
    raw: np.ndarray, modulus: int, t: np.ndarray, hint: float | tuple[float, float] | None
) -> np.ndarray:
    """Unwrap counts; a ``(t, value)`` hint pins the turn at the frame of time ``t`` (an earlier
    call's last frame, re-read now), so the turn is right however far back this call starts.
    A bare float hint applies to the first frame (see :func:`unwrap_counts`)."""
    if not isinstance(hint, tuple):
        return unwrap_counts(raw, modulus, hint)
    t_h, v_h = hint
    out = unwrap_counts(raw, modulus)
    if len(out):
        i = int(np.argmin(np.abs(t - t_h)))
        if abs(t[i] - t_h) > 1e-6:  # that frame is not in this call: fall back to the first
            return unwrap_counts(raw, modulus, v_h)
        out += modulus * np.round((v_h - out[i]) / modulus)
    return out


def elapsed_from_steps(dt_s: np.ndarray, dcounter: np.ndarray, period_s: float) -> np.ndarray:
    """Frames elapsed per interval from uint8 counter steps and interval lengths.

    The counter step fixes the count modulo 256; the interval in periods picks the turn:
    ``n = dc + 256 * round((dt / period - dc) / 256)`` (1 = none lost, 0 = duplicate).
    """
    dc = np.asarray(dcounter, np.int64) & 255  # = % 256 on two's complement, 5x cheaper
    est = np.asarray(dt_s, np.float64) / period_s
    return dc + 256 * np.round((est - dc) / 256.0).astype(np.int64)


def frames_elapsed(t: np.ndarray, counter: np.ndarray, period_s: float) -> np.ndarray:
    """Frames elapsed between consecutive frames of one ID (see :func:`elapsed_from_steps`)."""
    if len(t) < 2:
        return np.empty(0, np.int64)
    return elapsed_from_steps(np.diff(t), np.diff(np.asarray(counter, np.int64)), period_s)


SEARCH_BELOW = 512
"""Grids shorter than this are searched (count_at_or_before): the histogram's fixed cost is
larger than ``m log n`` there (measured: 69 against 3 us for a 40-sample live append)."""


def count_at_or_before(tf: np.ndarray, tg: np.ndarray, eps: float = 0.0) -> np.ndarray:
    """``np.searchsorted(tf, tg + eps, side="right")`` for sorted ``tf`` and an ascending grid
    ``tg``, in O(len(tf) + len(tg)) instead of O(len(tg) log len(tf)).

    Each frame's first grid index (the number of keys ``tg + eps`` below it) is guessed from
    the grid's mean step and checked against its two neighbouring keys, the same float sums the
    search compares; the few frames the guess misses are searched. A histogram of those
    indices, cumulated, is the count at every grid time: identical to the search.
    """
    m, n = len(tg), len(tf)
    # short grids (live appends: tens of samples) are cheaper searched than histogrammed
    if m < SEARCH_BELOW or n == 0 or not (np.isfinite(tf[0]) and np.isfinite(tf[-1])):
        return np.searchsorted(tf, tg + eps, side="right")
    g0 = float(tg[0])
    step = (float(tg[-1]) - g0) / (m - 1)
    if not (step > 0 and np.isfinite(step)):
        return np.searchsorted(tf, tg + eps, side="right")
    keys = np.empty(m + 2)  # -inf, tg + eps, +inf: keys[k] and keys[k + 1] bracket index k
    keys[0], keys[-1] = -np.inf, np.inf
    np.add(tg, eps, out=keys[1:-1])
    guess = tf - (g0 + eps)
    guess /= step
    np.ceil(guess, out=guess)
    np.clip(guess, 0, m, out=guess)
    k = guess.astype(np.intp)
    ok = keys[k] < tf  # the key before index k is below the frame ...
    ok &= keys[1:][k] >= tf  # ... and the key at k is not
    if not ok.all():
        miss = np.flatnonzero(~ok)
        k[miss] = np.searchsorted(keys[1:-1], tf[miss], side="left")
    return np.cumsum(np.bincount(k, minlength=m + 1)[:m])


@dataclass
class _Bracket:
    """Where each grid time falls among one group's frame times."""

    j: np.ndarray  # index of the frame at or before t_k (clipped)
    valid: np.ndarray  # bracketing frames within the gap threshold (bool per sample)
    bridged: int  # valid samples interpolated across at least one missing frame
    snap: np.ndarray  # sample indices valid only because a frame is at t_k (a gap follows)
    invalid: np.ndarray  # sample indices not valid: masked by the callers (few, usually)


def _bracket(
    tf: np.ndarray,
    tg: np.ndarray,
    thr: float,
    period: float | None,
    hold: bool = False,
    dtf: np.ndarray | None = None,
) -> _Bracket:
    """Bracketing frames of each grid time. After a group's last frame nothing can be
    interpolated, but a ``hold`` signal stays valid for ``thr``: it is not in a gap (yet).

    The frame count at or before each sample is non-decreasing along the grid, so "before the
    first frame" and "at or after the last" are a prefix and a suffix of the grid; the samples
    outside every short bracket (gaps, ends) are few and are examined one by one by index,
    without full-length masks. ``dtf`` is ``np.diff(tf)`` if the caller has it."""
    n, m = len(tf), len(tg)
    if n == 0:
        return _Bracket(
            np.zeros(m, np.int64), np.zeros(m, bool), 0, np.empty(0, np.intp), np.arange(m)
        )
    eps = 1e-6  # a frame within 1 us of a grid time counts as at that time
    right = count_at_or_before(tf, tg, eps)
    k0 = int(np.searchsorted(right, 1))  # first sample at or after the first frame
    k1 = int(np.searchsorted(right, n))  # first sample at or after the last frame
    prev = right - 1
    prev[:k0] = 0
    # the span of the bracket [prev, prev + 1] is the frame interval after prev (from k1 on
    # there is no next frame: span 0, and those samples are never inside)
    span = np.zeros(m)
    if n > 1:
        span[:k1] = (np.diff(tf) if dtf is None else dtf)[prev[:k1]]
    inside = span <= thr
    inside[:k0] = False
    inside[k1:] = False
    bridged = 0
    if period:
        across = span > 1.5 * period
        across &= inside
        bridged = int(np.count_nonzero(across))
    out = np.flatnonzero(~inside)
    i0 = int(np.searchsorted(out, k0))
    cand = out[i0:]  # after the first frame but in no short bracket: a gap or the end
    at_frame = np.abs(tg[cand] - tf[prev[cand]]) <= eps  # a frame is here: valid even so
    ok = at_frame.copy()
    snap = at_frame
    if hold:
        tail = (cand >= k1) & (tg[cand] - tf[n - 1] <= thr)
        ok |= tail
        snap = at_frame & ~tail
    valid = inside
    valid[cand[ok]] = True
    return _Bracket(prev, valid, bridged, cand[snap], np.concatenate((out[:i0], cand[~ok])))


def _interp(tf: np.ndarray, vf: np.ndarray, tg: np.ndarray, br: _Bracket) -> np.ndarray:
    if len(tf) == 0:
        return np.full(len(tg), np.nan)
    out = np.interp(tg, tf, vf)
    if len(br.snap):
        out[br.snap] = vf[br.j[br.snap]]  # not a fraction of whatever follows the gap
    out[br.invalid] = np.nan
    return out


def _hold(
    tf: np.ndarray,
    vf: np.ndarray,
    tg: np.ndarray,
    fill: float = np.nan,
    br: _Bracket | None = None,
) -> np.ndarray:
    """Previous value (sample-and-hold); ``fill`` before the first frame.

    With the group's bracket ``br`` (same frames, same grid) the search is reused: samples
    before the first frame are then invalid in ``br`` and the caller masks them."""
    if len(tf) == 0:
        return np.full(len(tg), fill)
    if br is not None:
        return np.asarray(vf, np.float64)[br.j]
    j = count_at_or_before(tf, tg, 1e-6) - 1  # a frame within 1 us counts as at t
    out = np.asarray(vf, np.float64)[np.clip(j, 0, None)]
    out[j < 0] = fill
    return out


def savgol_runs(y: np.ndarray, valid: np.ndarray, dt: float) -> np.ndarray:
    """d/dt of ``y`` by Savitzky-Golay on each contiguous valid run; NaN outside runs."""
    from jerboa_lab.model.savgol import savgol_deriv

    out = np.full(len(y), np.nan)
    if not valid.any():
        return out
    v = valid.astype(np.int8)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], v, [0]))))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        seg = y[a:b]
        if b - a >= SG_WINDOW:
            out[a:b] = savgol_deriv(seg, SG_WINDOW, SG_POLYORDER, dt)
        elif b - a >= 2:
            out[a:b] = np.gradient(seg, dt)
    return out


def _gap_list(
    group: str, tf: np.ndarray, thr: float, t0: float, dtf: np.ndarray | None = None
) -> list[tuple[str, float, float]]:
    if len(tf) < 2:
        return []
    d = np.diff(tf) if dtf is None else dtf
    idx = np.flatnonzero(d > thr)
    return [(group, float(tf[i] - t0), float(tf[i + 1] - t0)) for i in idx]


# ----------------------------------------------------------------------------------- plan

_CONTINUOUS = ("position", "velocity", "current", "torque")
_VALID_COLUMNS = frozenset(
    c.name.removeprefix("valid_") for c in COLUMNS if c.name.startswith("valid_")
)
_GROUP_OF_CONTROLLER = {
    "mode": "state",
    "body": "state",
    "stride": "state",
    "armed": "state",
    "td_angle": "targets",
    "pump_accel": "targets",
    "target_speed": "targets",
    "battery": "health",
    "faults": "health",
}


@dataclass
class _Plan:
    """What one message carries: its quantities, validity groups, and whether all are held."""

    group: str
    groups: list[str]
    hold: bool
    keys: list[tuple[str, SignalMap]]
    boom_xz: bool = False  # yaw and elevation both here: x and z are computed per frame


def _group_of(key: str) -> str:
    parts = key.split(".")
    if parts[0] == "boom":
        return "boom"
    if parts[0] == "motors":
        return f"cmd_{parts[1]}" if parts[2] == "command" else parts[1]
    return _GROUP_OF_CONTROLLER.get(parts[1], "state")


def _is_continuous(key: str) -> bool:
    parts = key.split(".")
    return parts[0] == "boom" or (parts[0] == "motors" and parts[2] in _CONTINUOUS)


def _message_plan(profile: Profile) -> dict[str, _Plan]:
    """Message name -> :class:`_Plan`, in the order the profile lists its quantities."""
    cached = profile.__dict__.get("_convert_plan")
    if cached is not None:
        return cached
    out: dict[str, _Plan] = {}
    for key, sm in profile.quantities().items():
        g = _group_of(key)
        p = out.get(sm.message)
        if p is None:
            p = out[sm.message] = _Plan(g, [], True, [])
        if g not in p.groups:
            p.groups.append(g)
        p.hold = p.hold and not _is_continuous(key)
        p.keys.append((key, sm))
    b = profile.boom
    if b.yaw is not None and b.elevation is not None and b.yaw.message == b.elevation.message:
        out[b.yaw.message].boom_xz = True
    profile.__dict__["_convert_plan"] = out  # a frozen dataclass: cache beside its fields
    return out


def _unwrap_float(v: np.ndarray, period: float, t: np.ndarray, hint: Any) -> np.ndarray:
    """Unwrap a modular float signal of the given period; a hint as in :func:`unwrap_at`."""
    out = np.unwrap(np.asarray(v, np.float64), period=period) if len(v) else np.asarray(v, float)
    if len(out) and hint is not None:
        t_h, v_h = hint if isinstance(hint, tuple) else (t[0], hint)
        i = int(np.argmin(np.abs(t - t_h)))
        if abs(t[i] - t_h) > 1e-6:
            i = 0
        out += period * np.round((v_h - out[i]) / period)
    return out


def _quantity(
    key: str,
    sm: SignalMap,
    sl: Any,
    raw: np.ndarray,
    tf: np.ndarray,
    tg: np.ndarray,
    br: _Bracket,
    t0: float,
    hints: Mapping[str, Any],
    unwrap_last: dict[str, Any],
    profile: Profile,
    all_raw: Mapping[str, np.ndarray],
    meta: TelemetryMeta,
) -> tuple[np.ndarray, np.ndarray]:
    """One quantity: (SI values per frame, values on the grid). Continuous quantities are
    interpolated, the others held; samples in a gap are NaN (or -1 for integers)."""
    parts = key.split(".")
    leaf = parts[-1]
    ref = sm.ref
    x: Any = raw
    if sm.wrap:
        if sl.is_float:
            x = _unwrap_float(raw, float(sm.modulus or 0.0), tf + t0, hints.get(ref))
        else:
            x = unwrap_at(raw, 1 << sl.length, tf + t0, hints.get(ref))
        if len(x):
            unwrap_last[ref] = (float(tf[-1] + t0), float(x[-1]))
    if parts[0] == "controller" and not sm.unit:  # enumerations and counters: integers
        e = np.asarray(x, np.int64)
        if leaf in ("mode", "body", "armed"):
            lo = 0 if sl.minimum is None else sl.minimum
            hi = 127 if sl.maximum is None else min(sl.maximum, 127)
            bad = (e < lo) | (e > hi)
            if bad.any():  # not a value of the enumeration (and may not fit int8): unknown
                meta.extra.setdefault("out_of_range", {})[ref] = int(np.count_nonzero(bad))
                e = np.where(bad, -1, e)
        elif leaf == "faults":
            e = e & 0xFFFFFFFF if sl.length > 31 else e
        v = _hold(tf, e, tg, -1, br=br)
        v[br.invalid] = -1
        return e, v
    a = sl.scale * sm.factor
    b = sl.offset * sm.factor + sm.offset
    if parts[0] == "boom":
        zero = getattr(profile.boom, f"{leaf}_zero_rad")
        f = x * a + b - zero if b else x * a - zero
        return f, _interp(tf, f, tg, br)
    if parts[0] == "motors":
        mc = profile.motors[parts[1]]
        if leaf == "position":
            f = (x * a + b - mc.zero_rad if b else x * a - mc.zero_rad) * (
                mc.direction / mc.gear_ratio
            )
            return f, _interp(tf, f, tg, br)
        if leaf in ("velocity", "current", "torque"):
            # raw counts may be narrow ints: the sign goes on the float scale (exact either way)
            k = a * mc.direction / (mc.gear_ratio if leaf == "velocity" else 1.0)
            f = x * k + b * mc.direction if b else x * k
            return f, _interp(tf, f, tg, br)
        if leaf == "command":
            f = mc.direction * (x * a + b)
            if mc.command_enable:
                f = np.where(all_raw[mc.command_enable] == 0, 0.0, f)  # off: no torque
        else:  # temperature
            f = x * a + b
        v = _hold(tf, f, tg, br=br)
        v[br.invalid] = np.nan
        return f, v
    f = x * a + b  # controller targets, battery
    v = _hold(tf, f, tg, br=br)
    v[br.invalid] = np.nan
    return f, v


# ----------------------------------------------------------------------------------- main


class _LazyDecoded:
    """name -> (t relative to t0, raw signals), decoded on each access and not kept."""

    def __init__(self, codec: Any, frames_by: dict[str, tuple[np.ndarray, np.ndarray]]):
        self.codec = codec
        self.frames_by = frames_by
        self.t0 = 0.0

    def __contains__(self, name: object) -> bool:
        return name in self.frames_by

    def __getitem__(self, name: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        tf, data = self.frames_by[name]
        return tf - self.t0, self.codec.decode_raw(name, data, narrow=True)


def frames_to_telemetry(
    frames: FrameBatch | SplitFrames,
    profile: Profile,
    *,
    source: str = "",
    t0_unix: float | None = None,
    rate_hz: float | None = None,
    t_end_unix: float | None = None,
    unwrap_hints: Mapping[str, float] | None = None,
    grid_start: int = 0,
    accounting: bool = True,
) -> Telemetry:
    """Convert CAN frames of the profile's bus to the canonical :class:`Telemetry` table.

    ``t0_unix`` fixes the grid origin (default: the first frame); ``t_end_unix`` its end
    (default: the last frame); ``grid_start`` skips the first grid indices (live appends).
    ``unwrap_hints`` ("Boom.yaw", "<Message>.position", "ControllerState.stride" -> previous
    unwrapped raw count, or ``(t_unix, count)`` of one frame) keeps modular signals continuous
    across incremental calls; each last frame's ``(t_unix, count)`` is returned in
    ``meta.extra["unwrap_last"]``. ``accounting=False`` leaves the meta's per-message drop,
    duplicate and gap counts out (the live converter keeps its own, from the whole session).
    """
    codec = profile.codec
    split = codec.split(frames) if isinstance(frames, FrameBatch) else frames
    rate = float(rate_hz or profile.bus.telemetry_rate_hz)
    dt = 1.0 / rate
    # Frames stay as (t, payload) per message and are decoded one group at a time, when that
    # group is converted: holding every decoded signal of an hour at once would double the
    # peak memory of the conversion.
    frames_by: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    received: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # (t, counter) in receive order
    times_backwards = 0
    bad_time: dict[str, int] = {}
    for name, (tf, data) in split.by_name.items():
        finite = np.isfinite(tf)
        if not finite.all():  # a NaN/inf timestamp places a frame nowhere: count, never decode
            bad_time[name] = int(np.count_nonzero(~finite))
            tf, data = tf[finite], data[finite]
        if len(tf) > 1 and np.any(np.diff(tf) < 0):
            times_backwards += int(np.count_nonzero(np.diff(tf) < 0))
            if "counter" in codec.messages[name].signals:
                received[name] = (tf, codec.decode_raw(name, data)["counter"])
            order = np.argsort(tf, kind="stable")
            tf, data = tf[order], data[order]
        frames_by[name] = (tf, data)
    msgs = _LazyDecoded(codec, frames_by)

    all_t = [tf for tf, _ in frames_by.values() if len(tf)]
    meta = TelemetryMeta(
        source=source,
        profile_name=profile.name,
        profile_hash=profile.hash,
        rate_hz=rate,
        unknown_ids=dict(split.unknown_ids),
        malformed_frames=dict(split.wrong_dlc),
        error_frames=split.error_frames,
    )
    if times_backwards:
        meta.extra["timestamps_out_of_order"] = times_backwards
    if bad_time:
        meta.extra["nonfinite_timestamps"] = bad_time
    if split.remote_frames:
        meta.extra["remote_frames"] = split.remote_frames
    if not all_t:
        meta.t0_unix = float(t0_unix or 0.0)
        return Telemetry.empty(meta)
    t0 = float(t0_unix) if t0_unix is not None else min(float(a[0]) for a in all_t)
    t1 = float(t_end_unix) if t_end_unix is not None else max(float(a[-1]) for a in all_t)
    n = max(int(np.floor((t1 - t0) * rate + 1e-3)) + 1 - grid_start, 0)
    tg_rel = (grid_start + np.arange(n, dtype=np.float64)) * dt
    tg = tg_rel  # work in time relative to t0: absolute Unix seconds lose ~0.2 us of precision
    msgs.t0 = t0
    meta.t0_unix = t0
    cols: dict[str, np.ndarray] = {"t_s": tg_rel}
    hints = dict(unwrap_hints or {})
    unwrap_last: dict[str, float] = {}
    lay = codec.messages

    estimated: dict[str, float | None] = {}

    def period(name: str) -> float | None:
        """The DBC's cycle time, or (none given) the median interval of the frames received."""
        p = lay[name].cycle_time_s if name in lay else None
        if p or name not in frames_by:
            return p
        if name not in estimated:
            tf = frames_by[name][0]
            med = float(np.median(np.diff(tf))) if len(tf) > 2 else 0.0
            estimated[name] = med if med > 0 else None
        return estimated[name]

    def thr(name: str) -> float:
        p = period(name)
        return max(profile.bus.gap_threshold_s, 2.5 * p) if p else profile.bus.gap_threshold_s

    def account(
        name: str, group: str, tf: np.ndarray, raw: dict[str, np.ndarray], hold: bool = False
    ) -> _Bracket:
        meta.frame_counts[name] = len(tf)
        p = period(name)
        dtf = np.diff(tf)  # one difference of the frame times, shared by every check below
        if not accounting:
            br = _bracket(tf, tg, thr(name), p, hold, dtf)
            cols[f"valid_{group}"] = br.valid
            return br
        if p and "counter" in raw and len(tf) > 1:
            el = elapsed_from_steps(dtf, np.diff(np.asarray(raw["counter"], np.int64)), p)
            drops = int(np.clip(el - 1, 0, None).sum())
            if name in received:  # a timestamp glitch reorders frames the bus sent in order
                el_rx = frames_elapsed(*received[name], p)
                drops = min(drops, int(np.clip(el_rx - 1, 0, None).sum()))
            meta.dropped_frames[name] = drops
            same = el == 0
            near = dtf < 0.5 * p  # a duplicate arrives with (nearly) the same timestamp
            dup = int(np.count_nonzero(same & near))
            if dup:
                meta.duplicate_frames[name] = dup
            stuck = int(np.count_nonzero(same & ~near))
            if stuck:  # counter did not advance over a period: sender's counter is stuck
                meta.extra.setdefault("counter_stuck", {})[name] = stuck
        elif p and len(tf) > 1:  # no counter: frames lost are the periods a gap spans
            meta.dropped_frames[name] = int(np.clip(np.rint(dtf / p) - 1, 0, None).sum())
        br = _bracket(tf, tg, thr(name), p, hold, dtf)
        meta.interpolated_samples[group] = br.bridged
        meta.gaps.extend(_gap_list(group, tf, thr(name), 0.0, dtf))
        cols[f"valid_{group}"] = br.valid
        return br

    # ---- every message that carries a quantity of the profile, decoded once
    roles = _message_plan(profile)
    grid: dict[str, np.ndarray] = {}  # quantity key -> values on the grid
    valid_of: dict[str, np.ndarray] = {}  # message name -> bracket validity on the grid
    group_valid: dict[str, list[np.ndarray]] = {}
    for name, plan in roles.items():
        if name not in msgs:
            continue
        tf, raw = msgs[name]
        br = account(name, plan.group, tf, raw, hold=plan.hold)
        valid_of[name] = br.valid
        for g in plan.groups:
            group_valid.setdefault(g, []).append(br.valid)
        sig = lay[name].signals
        per_frame: dict[str, np.ndarray] = {}
        for key, sm in plan.keys:
            per_frame[key], grid[key] = _quantity(
                key,
                sm,
                sig[sm.signal],
                raw[sm.signal],
                tf,
                tg,
                br,
                t0,
                hints,
                unwrap_last,
                profile,
                raw,
                meta,
            )
        if plan.boom_xz:  # x and z of each frame, then interpolated (not products of them)
            cal = profile.boom
            yaw_f, elev_f = per_frame["boom.yaw"], per_frame["boom.elevation"]
            grid["boom.x"] = _interp(tf, cal.radius_m * np.cos(elev_f) * yaw_f, tg, br)
            grid["boom.z"] = _interp(tf, cal.pivot_height_m + cal.radius_m * np.sin(elev_f), tg, br)
    for g, vs in group_valid.items():
        if g in _VALID_COLUMNS:
            cols[f"valid_{g}"] = vs[0] if len(vs) == 1 else np.logical_and.reduce(vs)

    # ---- boom: x = R cos(elev) yaw and z = h + R sin(elev), from the angles
    cal = profile.boom
    if "boom.yaw" in grid and "boom.elevation" in grid:
        yaw, elev = grid["boom.yaw"], grid["boom.elevation"]
        frame_xz = grid.pop("boom.x", None), grid.pop("boom.z", None)
        if frame_xz[0] is not None:  # yaw and elevation in one message: x, z per frame
            cols["x_m"], cols["z_m"] = frame_xz
        else:
            cols["x_m"] = cal.radius_m * np.cos(elev) * yaw
            cols["z_m"] = cal.pivot_height_m + cal.radius_m * np.sin(elev)
        cols["yaw_rad"], cols["elevation_rad"] = yaw, elev
    if "boom.pitch" in grid:
        cols["phi1_rad"] = grid["boom.pitch"]
    boom_msgs = [profile.boom.yaw, profile.boom.elevation, profile.boom.pitch]
    bv = [valid_of[s.message] for s in boom_msgs if s is not None and s.message in valid_of]
    boom_valid = np.logical_and.reduce(bv) if len(bv) == 3 else np.zeros(n, bool)
    if "x_m" in cols:
        cols["xdot_mps"] = savgol_runs(cols["x_m"], boom_valid, dt)
        cols["zdot_mps"] = savgol_runs(cols["z_m"], boom_valid, dt)
    if "phi1_rad" in cols:
        cols["phi1dot_radps"] = savgol_runs(cols["phi1_rad"], boom_valid, dt)

    # ---- motors: joint-side angle, velocity, current, torque and command per motor
    joint: dict[str, dict[str, np.ndarray]] = {}
    mvalid: dict[str, np.ndarray] = {}
    for m, mc in profile.motors.items():
        d = {q: grid[f"motors.{m}.{q}"] for q in MOTOR_SIGNALS if f"motors.{m}.{q}" in grid}
        joint[m] = d
        vs = [
            valid_of[s.message]
            for q, s in mc.signals.items()
            if q in ("position", "velocity") and s.message in valid_of
        ]
        mvalid[m] = (
            np.logical_and.reduce(vs)
            if vs and len(vs) == len([q for q in mc.signals if q in ("position", "velocity")])
            else np.zeros(n, bool)
        )
        if m in MOTORS:
            for q, col in (
                ("position", f"pos_{m}_rad"),
                ("velocity", f"vel_{m}_radps"),
                ("current", f"current_{m}_a"),
                ("temperature", f"temp_{m}_c"),
                ("command", f"tau_cmd_{m}_nm"),
            ):
                if q in d:
                    cols[col] = d[q]

    def combine(j: str, q: str) -> np.ndarray | None:
        jm = profile.joints.get(j)
        if jm is None or any(q not in joint.get(m, {}) for m in jm.motors):
            return None
        a = [joint[m][q] for m in jm.motors]
        if jm.combine == "halfdiff":
            return 0.5 * (a[0] - a[1])
        if len(a) == 1:
            return a[0]
        if len(a) == 2:
            return 0.5 * (a[0] + a[1])
        return np.sum(a, axis=0) / len(a)

    def joint_valid(j: str) -> np.ndarray:
        jm = profile.joints.get(j)
        if jm is None:
            return np.zeros(n, bool)
        vs = [mvalid[m] for m in jm.motors]
        return vs[0] if len(vs) == 1 else np.logical_and.reduce(vs)

    def torque_sum(j: str, q: str) -> np.ndarray | None:
        jm = profile.joints.get(j)
        if jm is None:
            return None
        out = None
        for m in jm.motors:
            g = profile.motors[m].gear_ratio
            if q == "command":
                v = joint[m].get("command")
            elif "current" in joint[m]:
                v = profile.torque.torque(joint[m]["current"])
            else:
                v = joint[m].get("torque")
            if v is None:
                return None
            v = v if g == 1.0 else g * v
            out = v if out is None else out + v
        return out

    for j, ang, vel in (
        ("leg_angle", "theta1_rad", "theta1dot_radps"),
        ("tail_angle", "phi2_rad", "phi2dot_radps"),
    ):
        a = combine(j, "position")
        if a is None:
            continue
        cols[ang] = a
        v = combine(j, "velocity")
        cols[vel] = v if v is not None else savgol_runs(a, joint_valid(j), dt)
    ty = combine("tail_yaw", "position")
    if ty is not None:
        cols["tail_yaw_rad"] = ty
    for j, col in (("leg_angle", "tau_hip_nm"), ("tail_angle", "tau_tail_nm")):
        v = torque_sum(j, "torque")
        if v is not None:
            cols[col] = v
    for j, col in (("leg_angle", "tau_hip_cmd_nm"), ("tail_angle", "tau_tail_cmd_nm")):
        v = torque_sum(j, "command")
        if v is not None:
            cols[col] = v

    # ---- controller (held)
    for q, col in (("mode", "mode"), ("body", "body"), ("armed", "armed")):
        if f"controller.{q}" in grid:
            cols[col] = grid[f"controller.{q}"].astype(np.int8)
    if "controller.stride" in grid:
        cols["stride_counter"] = grid["controller.stride"].astype(np.int64)
    for q, col in (
        ("td_angle", "td_angle_cmd_rad"),
        ("pump_accel", "pump_accel_cmd_mps2"),
        ("target_speed", "target_speed_cmd_mps"),
        ("battery", "battery_v"),
    ):
        if f"controller.{q}" in grid:
            cols[col] = grid[f"controller.{q}"]
    if "controller.faults" in grid:
        cols["faults"] = grid["controller.faults"].astype(np.int32)

    # ---- gains in force: GainReport, and GainAck of applied/clamped changes
    gt: list[np.ndarray] = []
    gp: list[np.ndarray] = []
    gv: list[np.ndarray] = []
    for name in (profile.lab.gain_report, profile.lab.gain_ack):
        if not name or name not in msgs:
            continue
        tf, raw = msgs[name]
        meta.frame_counts[name] = len(tf)
        is_ack = name == profile.lab.gain_ack
        keep = raw["status"] <= 1 if is_ack else np.ones(len(tf), bool)
        finite = np.isfinite(raw["value"])
        if (keep & ~finite).any():  # a NaN/inf gain cannot be in force: keep the previous one
            nf = meta.extra.setdefault("nonfinite_gain_values", {})
            nf[name] = int(np.count_nonzero(keep & ~finite))
        keep &= finite
        gt.append(tf[keep])
        gp.append(raw["param"][keep])
        gv.append(raw["value"][keep])
    if gt:
        t_all, p_all, v_all = np.concatenate(gt), np.concatenate(gp), np.concatenate(gv)
        order = np.argsort(t_all, kind="stable")
        t_all, p_all, v_all = t_all[order], p_all[order], v_all[order]
        for g in GAIN_NAMES:
            spec = profile.gains.get(g)
            if spec is None:
                continue
            sel = p_all == spec.id
            cols[f"gain_{g}"] = _hold(t_all[sel], v_all[sel], tg)
    for name in frames_by:  # the lab's own frames, heartbeats, anything else of the DBC
        if name not in meta.frame_counts:
            meta.frame_counts[name] = len(frames_by[name][0])

    # ---- fill anything absent, combine validity
    for c in COLUMNS:
        if c.name not in cols:
            cols[c.name] = empty_column(c.name, n)
    need = [boom_valid] + [joint_valid(j) for j in REQUIRED_JOINTS]
    cols["valid"] = np.logical_and.reduce(need)
    meta.extra["unwrap_last"] = unwrap_last
    return Telemetry(cols, meta)


# ----------------------------------------------------------------------------------- signals


def signals_to_telemetry(
    series: Mapping[str, tuple[np.ndarray, np.ndarray]],
    profile: Profile,
    *,
    source: str = "",
    t0_unix: float | None = None,
    rate_hz: float | None = None,
    gap_threshold_s: float | None = None,
) -> Telemetry:
    """Already-decoded signals (column name -> (t_unix, values)) onto the uniform grid.

    For third-party logs that carry physical signals instead of frames. Continuous columns are
    interpolated, integer columns held; gaps longer than the threshold are invalid. Boom-derived
    velocities are differentiated if not given. The validity of a group is the AND over the given
    columns of that group; ``valid`` needs x, z, phi1, theta1 and phi2.
    """
    from jerboa_lab.model.telemetry import COLUMN_BY_NAME

    unknown = [k for k in series if k not in COLUMN_BY_NAME]
    if unknown:
        from jerboa_lab.errors import ConfigError

        raise ConfigError(f"unknown telemetry column(s) {unknown} (see docs/telemetry.md)")
    rate = float(rate_hz or profile.bus.telemetry_rate_hz)
    thr_s = float(gap_threshold_s or profile.bus.gap_threshold_s)
    ts = [np.asarray(t, np.float64) for t, _ in series.values() if len(t)]
    meta = TelemetryMeta(
        source=source, profile_name=profile.name, profile_hash=profile.hash, rate_hz=rate
    )
    if not ts:
        return Telemetry.empty(meta)
    t0 = float(t0_unix) if t0_unix is not None else min(float(a.min()) for a in ts)
    t1 = max(float(a.max()) for a in ts)
    n = int(np.floor((t1 - t0) * rate + 1e-3)) + 1
    tg_rel = np.arange(n) / rate
    tg = t0 + tg_rel
    meta.t0_unix = t0
    cols: dict[str, np.ndarray] = {"t_s": tg_rel}
    valid_all: dict[str, np.ndarray] = {}
    for name, (t, v) in series.items():
        t = np.asarray(t, np.float64)
        v = np.asarray(v, np.float64)
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        med = float(np.median(np.diff(t))) if len(t) > 2 else None
        thr = max(thr_s, 2.5 * med) if med else thr_s
        br = _bracket(t, tg, thr, med)
        c = COLUMN_BY_NAME[name]
        if c.dtype == "float64":
            cols[name] = _interp(t, v, tg, br)
        else:
            h = _hold(t, v, tg, -1)
            h[br.invalid] = -1
            cols[name] = h.astype(c.dtype)
        valid_all[name] = br.valid
        meta.frame_counts[name] = len(t)
        meta.gaps.extend(_gap_list(name, t, thr, t0))

    def v_of(names: tuple[str, ...]) -> np.ndarray:
        got = [valid_all[k] for k in names if k in valid_all]
        return np.logical_and.reduce(got) if got else np.zeros(n, bool)

    cols["valid_boom"] = v_of(("x_m", "z_m", "phi1_rad"))
    for src, dst in (("x_m", "xdot_mps"), ("z_m", "zdot_mps"), ("phi1_rad", "phi1dot_radps")):
        if src in cols and dst not in series:
            cols[dst] = savgol_runs(cols[src], valid_all[src], 1.0 / rate)
    kin = v_of(("x_m", "z_m", "phi1_rad", "theta1_rad", "phi2_rad"))
    for m in MOTORS:
        cols[f"valid_{m}"] = valid_all.get(f"pos_{m}_rad", kin)
    for c in COLUMNS:
        if c.name not in cols:
            cols[c.name] = empty_column(c.name, n)
    cols["valid"] = kin
    return Telemetry(cols, meta)


# ----------------------------------------------------------------------------------- live


def _id_table(ids: np.ndarray) -> np.ndarray | None:
    """A lookup table of standard (11-bit) IDs for :func:`_member`; None if any ID is longer."""
    if len(ids) and int(ids.max()) >= 2048:
        return None
    table = np.zeros(2048, bool)
    table[ids] = True
    return table


def _member(arb_id: np.ndarray, ids: np.ndarray, table: np.ndarray | None) -> np.ndarray:
    """``np.isin(arb_id, ids)``, by table lookup when every ID is a standard one (the live
    converter asks this of every batch: the sort inside isin was a tenth of its time)."""
    if table is None:
        return np.isin(arb_id, ids)
    return table[np.minimum(arb_id, 2047)] & (arb_id < 2048)


class LiveTelemetry:
    """Append-only telemetry built incrementally from live frames, keeping the last ``keep_s``.

    :meth:`feed` takes new frames (any order within a batch); :meth:`update` converts what is
    complete (frames older than ``latency_s``, so every grid sample has its bracketing frames)
    and appends new grid rows; :meth:`window` returns the newest rows, and
    :meth:`provisional_window` the same plus the *provisional* rows after them (converted from the
    frames received so far, before the ``latency_s`` hold-back: rows whose every signal is already
    known, for live drawing; they are replaced by the final rows at later updates). Rows are kept
    in a :class:`~jerboa_lab.model.rowbuffer.RowBuffer`, so a window is a view, not a copy of
    what is kept. Each update re-converts
    ``margin_s`` of already-seen frames so interpolation and velocity filters have context, plus
    the last older frame of each message (and of each gain param), so held values of slow
    messages (Health at 10 Hz, GainReport) carry over; unwrap hints keep yaw, motor angles and
    the stride counter continuous. Unknown IDs are counted once, as frames are fed.
    """

    def __init__(
        self,
        profile: Profile,
        t0_unix: float | None = None,
        *,
        keep_s: float = 120.0,
        latency_s: float = 0.008,
        margin_s: float = 0.05,
        source: str = "live",
    ):
        self.profile = profile
        self.t0 = t0_unix
        self.keep_s = keep_s
        self.latency_s = latency_s
        self.margin_s = margin_s
        self.source = source
        self.rate = profile.bus.telemetry_rate_hz
        self._pending: list[FrameBatch] = []
        self._frames = FrameBatch.empty()  # recent frames (margin context + not yet converted)
        self._held = FrameBatch.empty()  # last frame per message key before self._frames
        codec = profile.codec
        self._known_ids = np.array(sorted(codec.by_id), np.uint32)
        self._gain_ids = np.array(
            [
                codec.messages[m].frame_id
                for m in (profile.lab.gain_report, profile.lab.gain_ack)
                if m and m in codec.messages
            ],
            np.uint32,
        )
        self._known_lut = _id_table(self._known_ids)
        self._gain_lut = _id_table(self._gain_ids)
        self._next_k = 0  # next grid index to append
        self._hints: dict[str, float] = {}
        self._buf = RowBuffer(max(1, int(round(keep_s * self.rate))))
        self._tail: Telemetry | None = None  # provisional rows after the last final row
        self.t_latest = -np.inf
        self.meta = TelemetryMeta(
            source=source, profile_name=profile.name, profile_hash=profile.hash
        )

    def feed(self, frames: FrameBatch) -> None:
        ok = np.isfinite(frames.t)
        if not ok.all():  # a NaN/inf timestamp places a frame nowhere: count and drop it
            ex = self.meta.extra
            ex["nonfinite_timestamps"] = ex.get("nonfinite_timestamps", 0) + int((~ok).sum())
            frames = frames.take(ok)
        if len(frames):
            self._count_unknown(frames)
            self._pending.append(frames)
            # The grid advances with the frames received from the bus only. The frames this
            # host sent (FrameFlags.TX: heartbeat, e-stop, gains) carry the host's clock: with
            # a robot (or a simulator behind real time) stamping its frames a little earlier,
            # they would push the grid past the robot's data, and those rows would be finalised
            # invalid for good (the charts and the robot drawing empty, "no data").
            rx = (frames.flags & int(FrameFlags.TX)) == 0
            if rx.any():
                self.t_latest = max(self.t_latest, float(frames.t[rx].max()))
            if self.t0 is None:
                self.t0 = float(frames.t.min())

    def _data_of_known(self, frames: FrameBatch) -> np.ndarray:
        fl = frames.flags
        special = (fl & (FrameFlags.ERROR | FrameFlags.REMOTE | FrameFlags.EXTENDED)) != 0
        return _member(frames.arb_id, self._known_ids, self._known_lut) & ~special

    def _count_unknown(self, frames: FrameBatch) -> None:
        """Unknown IDs, as Codec.split counts them, once per fed frame (not per re-read)."""
        fl = frames.flags
        unk = ~self._data_of_known(frames) & ((fl & (FrameFlags.ERROR | FrameFlags.REMOTE)) == 0)
        if unk.any():
            u, c = np.unique(frames.arb_id[unk], return_counts=True)
            for a, b in zip(u.tolist(), c.tolist(), strict=True):
                self.meta.unknown_ids[a] = self.meta.unknown_ids.get(a, 0) + b

    def _last_per_key(self, frames: FrameBatch) -> FrameBatch:
        """The newest frame of each known message (of each param and applied-or-not for gains)."""
        frames = frames.take(self._data_of_known(frames))
        if not len(frames):
            return frames
        gain = _member(frames.arb_id, self._gain_ids, self._gain_lut)
        sub = frames.data[:, 0].astype(np.int64) * 2 + (frames.data[:, 2] <= 1)
        key = frames.arb_id.astype(np.int64) * 1024 + np.where(gain, sub, 0)
        _, first_rev = np.unique(key[::-1], return_index=True)
        return frames.take(np.sort(len(frames) - 1 - first_rev))

    def update(self) -> int:
        """Convert complete frames; return the number of rows appended."""
        if self._pending:
            self._frames = FrameBatch.concat([self._frames, *self._pending]).sorted_by_time()
            self._pending = []
        if self.t0 is None or not len(self._frames) or not np.isfinite(self.t_latest):
            return 0  # (no frame from the bus yet: only frames this host sent)
        t_end = self.t_latest - self.latency_s
        k_end = int(np.floor((t_end - self.t0) * self.rate + 1e-3))
        if k_end < self._next_k:
            return 0
        # convert SG_WINDOW grid rows of context on each side of the new rows (and up to the
        # newest frame), so the velocity filters see what the batch conversion sees
        g0 = max(self._next_k - SG_WINDOW, 0)
        k_hi = max(int(np.floor((self.t_latest - self.t0) * self.rate + 1e-3)), k_end)
        t_from = self.t0 + g0 / self.rate - self.margin_s
        i0 = int(np.searchsorted(self._frames.t, t_from))
        older = FrameBatch.concat([self._held, self._frames.take(slice(0, i0))])
        part = FrameBatch.concat([self._last_per_key(older), self._frames.take(slice(i0, None))])
        tel = frames_to_telemetry(
            part,
            self.profile,
            source=self.source,
            t0_unix=self.t0,
            t_end_unix=self.t0 + k_hi / self.rate,
            unwrap_hints=self._hints,
            grid_start=g0,
            accounting=False,  # the session's counts come from FrameAccounting (ingest)
        )
        self._accumulate(tel.meta)
        self._hints.update(tel.meta.extra.get("unwrap_last", {}))
        new = tel.slice(self._next_k - g0, k_end + 1 - g0)
        added = len(new)
        if added:
            self._buf.append(new.columns)
            self._next_k += added
        tail = tel.slice(k_end + 1 - g0)
        bad = np.flatnonzero(~tail.columns["valid"])
        self._tail = tail.slice(0, int(bad[0])) if bad.size else tail
        # drop frames no longer needed for context
        t_keep = self.t0 + max(self._next_k - SG_WINDOW, 0) / self.rate - self.margin_s
        j = int(np.searchsorted(self._frames.t, t_keep))
        if j > 0:
            old = FrameBatch.concat([self._held, self._frames.take(slice(0, j))])
            self._held = self._last_per_key(old)
            self._frames = self._frames.take(slice(j, None))
        return added

    def _accumulate(self, m: TelemetryMeta) -> None:
        self.meta.t0_unix = self.t0 or 0.0
        self.meta.rate_hz = self.rate

    def _newest(self, n: int | None, then: Telemetry | None = None) -> Telemetry:
        """The newest ``n`` final rows (all if None), then the rows of ``then``; as views."""
        if not len(self._buf):
            return (
                Telemetry.empty(self.meta) if then is None else Telemetry(then.columns, self.meta)
            )
        return Telemetry(self._buf.newest(n, None if then is None else then.columns), self.meta)

    def window(self, seconds: float | None = None) -> Telemetry:
        """The newest ``seconds`` of final telemetry (all kept rows if None)."""
        self.update()
        return self.converted_window(seconds)

    def converted_window(self, seconds: float | None = None) -> Telemetry:
        """:meth:`window` of the rows converted so far, without converting what is pending: for
        a frequent check that can wait for the next conversion (each costs milliseconds)."""
        return self._newest(None if seconds is None else int(seconds * self.rate))

    def provisional_window(self, seconds: float | None = None) -> tuple[Telemetry, int]:
        """:meth:`window` followed by the provisional rows, and how many of them end the table.

        For drawing live data without the hold-back: the provisional rows come from the frames
        received so far (edge rows of the velocity filters use a one-sided fit). They are views
        that the next update overwrites with the final values of the same sample times: read
        them before, or copy.
        """
        self.update()
        n = None if seconds is None else int(seconds * self.rate)
        tail = self._tail if self._tail is not None and len(self._tail) else None
        return self._newest(n, tail), 0 if tail is None else len(tail)
