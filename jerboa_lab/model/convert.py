"""Decoded CAN signals -> the canonical telemetry table. Pure and vectorised.

Method (documented in docs/telemetry.md):

1. Frames are grouped by message (``Codec.split``), sorted by receive time, decoded to raw counts.
2. Modular signals are unwrapped in counts: boom yaw (int24, wraps after 512 turns) and motor
   positions (int16 of 1e-4 rad, wrap at +-3.2768 rad); ControllerState.stride (uint16).
3. Calibration (profile): zero offsets and direction signs per encoder/motor; boom geometry
   z = h_pivot + R sin(elev), x = R cos(elev) yaw; torque from current with K_T or a table.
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
7. Drops per message from rolling uint8 counters, disambiguated with timestamps (counters alias
   after 256 periods): n = dc + 256 * round((dt / period - dc) / 256) frames elapsed. n = 0 is a
   duplicate when the timestamps are within half a period, else a stuck counter
   (``meta.extra["counter_stuck"]``). When timestamps went backwards (frames re-sorted,
   ``meta.extra["timestamps_out_of_order"]``), drops are the fewer of time and receive order.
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
from jerboa_lab.model.profile import GAIN_NAMES, MOTORS, Profile, motor_message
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


def count_at_or_before(tf: np.ndarray, tg: np.ndarray, eps: float = 0.0) -> np.ndarray:
    """``np.searchsorted(tf, tg + eps, side="right")`` for sorted ``tf`` and an ascending grid
    ``tg``, in O(len(tf) + len(tg)) instead of O(len(tg) log len(tf)).

    Each frame's first grid index (the number of keys ``tg + eps`` below it) is guessed from
    the grid's mean step and checked against its two neighbouring keys, the same float sums the
    search compares; the few frames the guess misses are searched. A histogram of those
    indices, cumulated, is the count at every grid time: identical to the search.
    """
    m, n = len(tg), len(tf)
    if m < 2 or n == 0 or not (np.isfinite(tf[0]) and np.isfinite(tf[-1])):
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
) -> Telemetry:
    """Convert CAN frames of the profile's bus to the canonical :class:`Telemetry` table.

    ``t0_unix`` fixes the grid origin (default: the first frame); ``t_end_unix`` its end
    (default: the last frame); ``grid_start`` skips the first grid indices (live appends).
    ``unwrap_hints`` ("Boom.yaw", "<Message>.position", "ControllerState.stride" -> previous
    unwrapped raw count, or ``(t_unix, count)`` of one frame) keeps modular signals continuous
    across incremental calls; each last frame's ``(t_unix, count)`` is returned in
    ``meta.extra["unwrap_last"]``.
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

    def period(name: str) -> float | None:
        return lay[name].cycle_time_s if name in lay else None

    def thr(name: str) -> float:
        p = period(name)
        return max(profile.bus.gap_threshold_s, 2.5 * p) if p else profile.bus.gap_threshold_s

    def account(
        name: str, group: str, tf: np.ndarray, raw: dict[str, np.ndarray], hold: bool = False
    ) -> _Bracket:
        meta.frame_counts[name] = len(tf)
        p = period(name)
        dtf = np.diff(tf)  # one difference of the frame times, shared by every check below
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
        br = _bracket(tf, tg, thr(name), p, hold, dtf)
        meta.interpolated_samples[group] = br.bridged
        meta.gaps.extend(_gap_list(group, tf, thr(name), 0.0, dtf))
        cols[f"valid_{group}"] = br.valid
        return br

    # ---- boom
    boom_name = "Boom"
    if boom_name in msgs:
        tf, raw = msgs[boom_name]
        br = account(boom_name, "boom", tf, raw)
        sig = lay[boom_name].signals
        cal = profile.boom
        yaw_c = unwrap_at(raw["yaw"], YAW_MODULUS, tf + t0, hints.get("Boom.yaw"))
        if len(yaw_c):
            unwrap_last["Boom.yaw"] = (float(tf[-1] + t0), float(yaw_c[-1]))
        yaw = yaw_c * sig["yaw"].scale - cal.yaw_zero_rad
        elev = raw["elevation"] * sig["elevation"].scale - cal.elevation_zero_rad
        pitch = raw["pitch"] * sig["pitch"].scale - cal.pitch_zero_rad
        x_f = cal.radius_m * np.cos(elev) * yaw
        z_f = cal.pivot_height_m + cal.radius_m * np.sin(elev)
        cols["yaw_rad"] = _interp(tf, yaw, tg, br)
        cols["elevation_rad"] = _interp(tf, elev, tg, br)
        cols["x_m"] = _interp(tf, x_f, tg, br)
        cols["z_m"] = _interp(tf, z_f, tg, br)
        cols["phi1_rad"] = _interp(tf, pitch, tg, br)
        cols["xdot_mps"] = savgol_runs(cols["x_m"], br.valid, dt)
        cols["zdot_mps"] = savgol_runs(cols["z_m"], br.valid, dt)
        cols["phi1dot_radps"] = savgol_runs(cols["phi1_rad"], br.valid, dt)

    # ---- motors
    joint: dict[str, dict[str, np.ndarray]] = {}
    for m in MOTORS:
        name = motor_message("MotorStatus", m)
        if name not in msgs:
            continue
        tf, raw = msgs[name]
        br = account(name, m, tf, raw)
        sig = lay[name].signals
        mc = profile.motors[m]
        key = f"{name}.position"
        pos_c = unwrap_at(raw["position"], POS_MODULUS, tf + t0, hints.get(key))
        if len(pos_c):
            unwrap_last[key] = (float(tf[-1] + t0), float(pos_c[-1]))
        pos = mc.direction * (pos_c * sig["position"].scale - mc.zero_rad)
        # raw counts may be narrow ints: the sign goes on the float scale (exact either way)
        vel = raw["velocity"] * (mc.direction * sig["velocity"].scale)
        cur = raw["current"] * (mc.direction * sig["current"].scale)
        temp = raw["temperature"] * sig["temperature"].scale + sig["temperature"].offset
        d = {
            "pos": _interp(tf, pos, tg, br),
            "vel": _interp(tf, vel, tg, br),
            "cur": _interp(tf, cur, tg, br),
        }
        joint[m] = d
        cols[f"pos_{m}_rad"] = d["pos"]
        cols[f"vel_{m}_radps"] = d["vel"]
        cols[f"current_{m}_a"] = d["cur"]
        tmp = _hold(tf, temp, tg, br=br)
        tmp[br.invalid] = np.nan
        cols[f"temp_{m}_c"] = tmp

    def pair(a: str, b: str, q: str, op: str) -> np.ndarray:
        if a not in joint or b not in joint:
            return np.full(n, np.nan)
        if op == "mean":
            return 0.5 * (joint[a][q] + joint[b][q])
        if op == "halfdiff":
            return 0.5 * (joint[a][q] - joint[b][q])
        return profile.torque.torque(joint[a][q]) + profile.torque.torque(joint[b][q])

    cols["theta1_rad"] = pair("hip_left", "hip_right", "pos", "mean")
    cols["theta1dot_radps"] = pair("hip_left", "hip_right", "vel", "mean")
    cols["phi2_rad"] = pair("tail_a", "tail_b", "pos", "mean")
    cols["phi2dot_radps"] = pair("tail_a", "tail_b", "vel", "mean")
    cols["tail_yaw_rad"] = pair("tail_a", "tail_b", "pos", "halfdiff")
    cols["tau_hip_nm"] = pair("hip_left", "hip_right", "cur", "torque")
    cols["tau_tail_nm"] = pair("tail_a", "tail_b", "cur", "torque")

    # ---- motor commands (torque in the joint's convention: direction applied)
    cmd: dict[str, np.ndarray] = {}
    for m in MOTORS:
        name = motor_message("MotorCommand", m)
        if name not in msgs:
            continue
        tf, raw = msgs[name]
        br = account(name, f"cmd_{m}", tf, raw, hold=True)
        s = lay[name].signals["torque"]
        tau = profile.motors[m].direction * (raw["torque"] * s.scale + s.offset)
        tau = np.where(raw["mode"] == 0, 0.0, tau)  # mode off: no torque whatever the field says
        v = _hold(tf, tau, tg, br=br)
        v[br.invalid] = np.nan
        cmd[m] = v
        cols[f"tau_cmd_{m}_nm"] = v
    if "hip_left" in cmd and "hip_right" in cmd:
        cols["tau_hip_cmd_nm"] = cmd["hip_left"] + cmd["hip_right"]
    if "tail_a" in cmd and "tail_b" in cmd:
        cols["tau_tail_cmd_nm"] = cmd["tail_a"] + cmd["tail_b"]

    # ---- controller state (held)
    if "ControllerState" in msgs:
        tf, raw = msgs["ControllerState"]
        br = account("ControllerState", "state", tf, raw, hold=True)
        for col, sig_name in (("mode", "mode"), ("body", "body"), ("armed", "armed")):
            e = np.asarray(raw[sig_name], np.int64)
            s_lay = lay["ControllerState"].signals[sig_name]
            lo = 0 if s_lay.minimum is None else s_lay.minimum
            hi = 127 if s_lay.maximum is None else min(s_lay.maximum, 127)
            bad = (e < lo) | (e > hi)
            if bad.any():  # not a value of the enumeration (and may not fit int8): unknown
                meta.extra.setdefault("out_of_range", {})[f"ControllerState.{sig_name}"] = int(
                    np.count_nonzero(bad)
                )
                e = np.where(bad, -1, e)
            v = _hold(tf, e, tg, -1, br=br)
            v[br.invalid] = -1
            cols[col] = v.astype(np.int8)
        st = unwrap_at(raw["stride"], STRIDE_MODULUS, tf + t0, hints.get("ControllerState.stride"))
        if len(st):
            unwrap_last["ControllerState.stride"] = (float(tf[-1] + t0), float(st[-1]))
        v = _hold(tf, st, tg, -1, br=br)
        v[br.invalid] = -1
        cols["stride_counter"] = v.astype(np.int64)
    if "ControllerTargets" in msgs:
        tf, raw = msgs["ControllerTargets"]
        br = account("ControllerTargets", "targets", tf, raw, hold=True)
        sig = lay["ControllerTargets"].signals
        for col, s in (
            ("td_angle_cmd_rad", "td_angle"),
            ("pump_accel_cmd_mps2", "pump_accel"),
            ("target_speed_cmd_mps", "target_speed"),
        ):
            v = _hold(tf, raw[s] * sig[s].scale + sig[s].offset, tg, br=br)
            v[br.invalid] = np.nan
            cols[col] = v
    if "Health" in msgs:
        tf, raw = msgs["Health"]
        br = account("Health", "health", tf, raw, hold=True)
        sig = lay["Health"].signals
        v = _hold(tf, raw["battery"] * sig["battery"].scale, tg, br=br)
        v[br.invalid] = np.nan
        cols["battery_v"] = v
        f = _hold(tf, raw["faults"], tg, -1, br=br)
        f[br.invalid] = -1
        cols["faults"] = f.astype(np.int32)

    # ---- gains in force: GainReport, and GainAck of applied/clamped changes
    gt: list[np.ndarray] = []
    gp: list[np.ndarray] = []
    gv: list[np.ndarray] = []
    for name in ("GainReport", "GainAck"):
        if name not in msgs:
            continue
        tf, raw = msgs[name]
        meta.frame_counts[name] = len(tf)
        keep = np.ones(len(tf), bool) if name == "GainReport" else raw["status"] <= 1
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
    for name in ("GainSet", "EStop", "Arm", "LabHeartbeat"):
        if name in msgs:
            meta.frame_counts[name] = len(frames_by[name][0])

    # ---- fill anything absent, combine validity
    for c in COLUMNS:
        if c.name not in cols:
            cols[c.name] = empty_column(c.name, n)
    cols["valid"] = cols["valid_boom"] & np.logical_and.reduce([cols[f"valid_{m}"] for m in MOTORS])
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
            [codec.messages[m].frame_id for m in ("GainReport", "GainAck") if m in codec.messages],
            np.uint32,
        )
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
            self.t_latest = max(self.t_latest, float(frames.t.max()))
            if self.t0 is None:
                self.t0 = float(frames.t.min())

    def _data_of_known(self, frames: FrameBatch) -> np.ndarray:
        fl = frames.flags
        special = (fl & (FrameFlags.ERROR | FrameFlags.REMOTE | FrameFlags.EXTENDED)) != 0
        return np.isin(frames.arb_id, self._known_ids) & ~special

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
        gain = np.isin(frames.arb_id, self._gain_ids)
        sub = frames.data[:, 0].astype(np.int64) * 2 + (frames.data[:, 2] <= 1)
        key = frames.arb_id.astype(np.int64) * 1024 + np.where(gain, sub, 0)
        _, first_rev = np.unique(key[::-1], return_index=True)
        return frames.take(np.sort(len(frames) - 1 - first_rev))

    def update(self) -> int:
        """Convert complete frames; return the number of rows appended."""
        if self._pending:
            self._frames = FrameBatch.concat([self._frames, *self._pending]).sorted_by_time()
            self._pending = []
        if self.t0 is None or not len(self._frames):
            return 0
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
