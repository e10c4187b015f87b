"""Encoder zero offsets from a still pose in a fixture of known joint angles.

The encoders are the profile's mapped angles (:meth:`Profile.quantities`): the boom's yaw,
elevation and pitch and each motor's position, wherever on the bus they live and in whatever unit
(``encoder`` below is the signal in radians, before the zero: the DBC's scale and offset and the
profile's unit conversion applied). For each motor the calibrated angle is
``direction * (encoder - zero_rad) / gear_ratio``, so
``zero_rad = mean(encoder) - direction * gear_ratio * known``; for the boom encoders
``angle = encoder - zero``, so ``zero = mean(encoder) - known``. The estimate holds only if the robot was still for
long enough: :func:`check_still` refuses a pose that moved more than a limit, or a window too
short or too sparse, naming the encoder and the figure that failed.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from jerboa_lab.errors import InputFormatError, PreconditionError

__all__ = [
    "BOOM_KEYS",
    "MIN_FRAMES",
    "MIN_DURATION_S",
    "Encoder",
    "encoders",
    "encoder_means",
    "check_still",
    "zero_offsets",
    "calibration_values",
    "edit_toml",
]

BOOM_KEYS = {"yaw": "yaw_zero_rad", "elevation": "elevation_zero_rad", "pitch": "pitch_zero_rad"}
MIN_FRAMES = 20
MIN_DURATION_S = 0.5  # below this a mean says little about a still pose (and hides slow drift)


@dataclass
class Encoder:
    """One encoder over the window: raw mean and peak-to-peak angle, frames and time span."""

    name: str  # motor name or boom axis
    mean: float  # rad, raw encoder
    ptp: float  # rad, peak to peak
    frames: int
    span_s: float = 0.0  # time from its first to its last frame


def encoders(profile: Any) -> dict[str, Any]:
    """The encoders calibrate zeroes: boom axis or motor name -> its :class:`SignalMap`
    (the boom's three angles, then every motor whose position the profile maps)."""
    q = profile.quantities()
    out = {axis: q[f"boom.{axis}"] for axis in BOOM_KEYS if f"boom.{axis}" in q}
    for m in profile.motors:
        if f"motors.{m}.position" in q:
            out[m] = q[f"motors.{m}.position"]
    return out


def encoder_means(frames: Any, profile: Any) -> dict[str, Encoder]:
    """Uncalibrated mean angle (rad, before the zero) of every encoder of the profile in the
    frames: integer fields unwrapped at their bit width, modular floats at their modulus."""
    from jerboa_lab.model.convert import unwrap_counts

    codec = profile.codec
    split = codec.split(frames)
    out: dict[str, Encoder] = {}
    for name, sm in encoders(profile).items():
        msg = sm.message
        tf, data = split.by_name.get(msg, (np.empty(0), np.empty((0, 8), np.uint8)))
        if len(tf) < MIN_FRAMES:
            raise InputFormatError(
                f"only {len(tf)} {msg} frames in the window (need {MIN_FRAMES}) for {name} "
                f"({sm.ref}): is the robot powered and on this bus?"
            )
        lay = codec.messages[msg].signals[sm.signal]
        order = np.argsort(tf, kind="stable")
        raw = codec.decode_raw(msg, data[order])[sm.signal]
        if not lay.is_float:
            x = unwrap_counts(raw, 1 << lay.length)
        elif sm.wrap and sm.modulus:
            x = np.unwrap(np.asarray(raw, np.float64), period=float(sm.modulus))
        else:
            x = np.asarray(raw, np.float64)
        rad = (x * lay.scale + lay.offset) * sm.factor + sm.offset
        if not np.isfinite(rad).all():
            raise InputFormatError(f"{sm.ref}: non-finite values in the window ({name})")
        span = float(tf[order[-1]] - tf[order[0]])
        out[name] = Encoder(name, float(rad.mean()), float(np.ptp(rad)), len(rad), span)
    return out


def check_still(
    enc: Mapping[str, Encoder], max_motion_rad: float, min_duration_s: float = MIN_DURATION_S
) -> None:
    """Refuse a window in which the pose cannot be trusted: shorter than ``min_duration_s`` or
    an encoder moving more than ``max_motion_rad`` peak to peak (PreconditionError)."""
    short = min(enc.values(), key=lambda e: e.span_s)
    if short.span_s < min_duration_s:
        raise PreconditionError(
            f"the window is too short to average a still pose: {short.name} spans "
            f"{short.span_s:.3f} s, needs >= {min_duration_s:g} s; record the robot still for longer",
            f"{short.name} span_s",
            short.span_s,
            f">= {min_duration_s:g} s",
        )
    moving = [e for e in enc.values() if e.ptp > max_motion_rad]
    if moving:
        worst = max(moving, key=lambda e: e.ptp)
        desc = ", ".join(f"{e.name} moved {e.ptp:.4f} rad" for e in moving)
        raise PreconditionError(
            f"the robot is not still: {desc} peak to peak (limit {max_motion_rad:g} rad); "
            "hold it still in the fixture and try again",
            f"{worst.name} peak-to-peak rad",
            worst.ptp,
            f"<= {max_motion_rad:g} rad",
        )


def zero_offsets(
    enc: Mapping[str, Encoder], profile: Any, angles: Mapping[str, float]
) -> dict[str, float]:
    """New zero offsets: motors zero = enc - direction * gear_ratio * known (the known joint
    angle seen at the motor); boom zero = enc - known."""
    out: dict[str, float] = {}
    for name, e in enc.items():
        known = angles.get(name, 0.0)
        if name in BOOM_KEYS:
            out[name] = e.mean - known
        else:
            mc = profile.motors[name]
            out[name] = e.mean - mc.direction * mc.gear_ratio * known
    return out


def calibration_values(zeros: Mapping[str, float]) -> dict[tuple[str, str], str]:
    """The zero offsets as ``(section, key) -> TOML value`` for :func:`edit_toml`."""
    values: dict[tuple[str, str], str] = {}
    for name, z in zeros.items():
        if name in BOOM_KEYS:
            values[("boom", BOOM_KEYS[name])] = f"{z:.6f}"
        else:
            values[(f"motors.{name}", "zero_rad")] = f"{z:.6f}"
    return values


def edit_toml(text: str, values: Mapping[tuple[str, str], str]) -> str:
    """Set ``key = value`` in ``[section]`` of TOML text, keeping comments and layout."""
    lines = text.splitlines()
    todo = dict(values)
    section = ""
    header_line: dict[str, int] = {}
    for i, line in enumerate(lines):
        m = re.match(r"^\s*\[([^\[\]]+)\]\s*(#.*)?$", line)
        if m:
            section = m.group(1).strip()
            header_line[section] = i
            continue
        m = re.match(r"^(\s*)([A-Za-z0-9_]+)(\s*=\s*)([^#]*?)(\s*#.*)?$", line)
        if m and (section, m.group(2)) in todo:
            new = todo.pop((section, m.group(2)))
            comment = m.group(5) or ""
            lines[i] = f"{m.group(1)}{m.group(2)}{m.group(3)}{new}{comment}"
    for (sec, key), val in todo.items():  # keys not present: add under their section
        if sec in header_line:
            lines.insert(header_line[sec] + 1, f"{key} = {val}")
            header_line = {
                s: (j + 1 if j > header_line[sec] else j) for s, j in header_line.items()
            }
        else:
            lines += ["", f"[{sec}]", f"{key} = {val}"]
            header_line[sec] = len(lines) - 2
    return "\n".join(lines) + "\n"
