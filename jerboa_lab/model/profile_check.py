"""Which of a profile's quantities a recording delivers, and at what rate.

``jerboa-lab profile --check PROFILE LOG`` prints this: for every quantity the profile maps
(``boom.yaw``, ``motors.hip.position``, ``controller.mode``, ...) the message that carries it, how
many of its frames the log holds, their mean rate against the DBC's nominal one, and whether the
analysis needs it. A bring-up check: the first thing to run on a new robot's first log.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import LAB_ROLES, Profile


@dataclass(frozen=True)
class QuantityCoverage:
    """One mapped quantity (or lab message) and what the log holds of it."""

    key: str  # boom.yaw, motors.hip.current, lab.gain_ack, ...
    message: str
    signal: str
    frame_id: int
    required: bool
    frames: int
    rate_hz: float  # frames per second over the log's span (0 when fewer than 2 frames)
    nominal_hz: float | None  # from the DBC's GenMsgCycleTime

    @property
    def delivered(self) -> bool:
        return self.frames > 0


@dataclass
class Coverage:
    """Every quantity's :class:`QuantityCoverage`, and the log's frames that fit no message."""

    quantities: list[QuantityCoverage]
    frames: int
    duration_s: float
    unknown_ids: dict[int, int] = field(default_factory=dict)
    wrong_dlc: dict[int, int] = field(default_factory=dict)

    @property
    def missing_required(self) -> list[QuantityCoverage]:
        return [q for q in self.quantities if q.required and not q.delivered]

    @property
    def missing(self) -> list[QuantityCoverage]:
        return [q for q in self.quantities if not q.delivered]


def coverage(profile: Profile, frames: FrameBatch) -> Coverage:
    """What ``frames`` deliver of each quantity of ``profile`` (see the module docstring)."""
    split = profile.codec.split(frames)
    t = frames.t[np.isfinite(frames.t)] if len(frames) else frames.t
    span = float(t.max() - t.min()) if len(t) > 1 else 0.0
    required = set(profile.required_quantities())
    rows: list[tuple[str, str, str]] = [
        (k, s.message, s.signal) for k, s in profile.quantities().items()
    ]
    for role in LAB_ROLES:
        name = getattr(profile.lab, role)
        if name:
            rows.append((f"lab.{role}", name, ""))
    out = []
    for key, msg, sig in rows:
        lay = profile.codec.messages.get(msg)
        tf = split.by_name.get(msg, (np.empty(0), None))[0]
        n = int(len(tf))
        rate = (n - 1) / float(tf[-1] - tf[0]) if n > 1 and tf[-1] > tf[0] else 0.0
        out.append(
            QuantityCoverage(
                key=key,
                message=msg,
                signal=sig,
                frame_id=lay.frame_id if lay else -1,
                required=key in required,
                frames=n,
                rate_hz=rate,
                nominal_hz=(1.0 / lay.cycle_time_s) if lay and lay.cycle_time_s else None,
            )
        )
    return Coverage(out, len(frames), span, dict(split.unknown_ids), dict(split.wrong_dlc))


def format_coverage(cov: Coverage, profile: Profile, source: str) -> str:
    """The table ``profile --check`` prints."""
    lines = [
        f"profile {profile.name}: what {source} delivers ({cov.frames} frames, {cov.duration_s:.1f} s)",
        f"  {'quantity':<26} {'need':<8} {'message.signal':<44} {'ID':>5} {'frames':>8} "
        f"{'rate Hz':>8} {'nominal':>8}",
    ]
    for q in cov.quantities:
        ref = f"{q.message}.{q.signal}" if q.signal else q.message
        nom = f"{q.nominal_hz:8.1f}" if q.nominal_hz else f"{'-':>8}"
        flag = "" if q.delivered else "   MISSING" if q.required else "   absent"
        if q.delivered and q.nominal_hz and q.rate_hz < 0.9 * q.nominal_hz:
            flag = f"   slow ({q.rate_hz / q.nominal_hz:.0%} of nominal)"
        lines.append(
            f"  {q.key:<26} {'required' if q.required else 'optional':<8} {ref:<44} "
            f"0x{q.frame_id:03X} {q.frames:>8} {q.rate_hz:8.1f} {nom}{flag}"
        )
    if cov.missing_required:
        lines.append("lacks (required): " + ", ".join(q.key for q in cov.missing_required))
    opt = [q.key for q in cov.missing if not q.required]
    if opt:
        lines.append("lacks (optional): " + ", ".join(opt))
    if cov.unknown_ids:
        top = sorted(cov.unknown_ids.items(), key=lambda kv: -kv[1])[:10]
        lines.append(
            f"frames of IDs the profile does not know: {sum(cov.unknown_ids.values())}, the most "
            "frequent: " + ", ".join(f"0x{i:03X} {c}" for i, c in top)
        )
    if cov.wrong_dlc:
        lines.append(
            "frames of known IDs with the wrong length: "
            + ", ".join(f"0x{i:03X} {c}" for i, c in sorted(cov.wrong_dlc.items()))
        )
    return "\n".join(lines)
