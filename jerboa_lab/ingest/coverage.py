"""Did a log deliver what the analysis needs? Loud errors instead of silently empty tables.

A candump log of another robot's bus, or a recording that lacks one message, used to give an
empty stride table (or a telemetry table of NaN) and exit 0. :func:`check_telemetry` raises
:class:`~jerboa_lab.errors.NoMatchingFramesError` when no frame of the log matches the profile,
and :class:`~jerboa_lab.errors.MissingQuantityError` when frames arrived but a quantity the
analysis needs (:data:`ANALYSIS_QUANTITIES`) never did. Both messages name what the log held
(its most frequent IDs with counts) and what the profile expected.

Why a table that loaded gives no stride is :func:`jerboa_lab.analysis.batch.no_strides_reason`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from jerboa_lab.errors import MissingQuantityError, NoMatchingFramesError
from jerboa_lab.model.telemetry import STRIDE_QUANTITIES

ANALYSIS_QUANTITIES = STRIDE_QUANTITIES
"""The telemetry columns every stride needs (one home: ``model.telemetry.STRIDE_QUANTITIES``)."""

TOP_IDS = 10
"""How many of the most frequent IDs an error or ``info`` lists before "and N more"."""


def id_census(
    profile: Any,
    frame_counts: Mapping[str, int],
    unknown_ids: Mapping[int, int],
    malformed: Mapping[int, int],
) -> list[tuple[int, int, str]]:
    """Every arbitration ID a log held as ``(id, frames, note)``, most frequent first.

    ``note`` names the profile's message for a known ID ("Boom"), or says that the frames had
    the wrong length for it; unknown IDs have an empty note.
    """
    by_id: dict[int, list[Any]] = {}
    msgs = profile.codec.messages
    for name, n in frame_counts.items():
        if n and name in msgs:
            by_id.setdefault(int(msgs[name].frame_id), [0, name])[0] += int(n)
    for arb, n in unknown_ids.items():
        by_id.setdefault(int(arb), [0, ""])[0] += int(n)
    known = profile.codec.by_id
    for arb, n in malformed.items():
        lay = known.get(int(arb))
        note = f"wrong length for {lay.name}: {lay.length} bytes" if lay is not None else ""
        entry = by_id.setdefault(int(arb), [0, note])
        entry[0] += int(n)
        if not entry[1]:
            entry[1] = note
    return sorted(((a, c, note) for a, (c, note) in by_id.items()), key=lambda e: (-e[1], e[0]))


def format_ids(census: Iterable[tuple[int, int, str]], top: int = TOP_IDS) -> str:
    """``0x064 795, 0x011 265 (wrong length for Arm: 2 bytes), ... and 3 more``."""
    rows = list(census)
    if not rows:
        return "none"
    parts = [f"0x{a:03X} {n}" + (f" ({note})" if note else "") for a, n, note in rows[:top]]
    more = len(rows) - top
    return ", ".join(parts) + (f" and {more} more" if more > 0 else "")


def _lab_sent(profile: Any) -> set[str]:
    """Messages the lab itself sends (e-stop, arm, heartbeat, gain set): not the robot's
    telemetry. The profile's own list when it has one, else the DBC messages whose sender
    node is named like the lab's (``LabApp``)."""
    own = getattr(profile, "lab_messages", None)
    if own is not None:
        return {str(m) for m in own}
    try:
        msgs = profile.db.messages
    except Exception:  # noqa: BLE001 (no database: list every message)
        return set()
    return {m.name for m in msgs if any("lab" in str(s).lower() for s in (m.senders or ()))}


def expected_messages(profile: Any) -> list[tuple[str, int]]:
    """The robot's messages in the profile as ``(name, id)`` by ID: what its log should carry
    (the messages the lab sends are left out)."""
    lab = _lab_sent(profile)
    lays = sorted(profile.codec.messages.values(), key=lambda m: m.frame_id)
    return [(m.name, int(m.frame_id)) for m in lays if m.name not in lab]


def _format_expected(items: list[tuple[str, int]], top: int = TOP_IDS) -> str:
    parts = [f"{name} 0x{arb:03X}" for name, arb in items[:top]]
    more = len(items) - top
    return ", ".join(parts) + (f" and {more} more" if more > 0 else "")


def missing_quantities(tel: Any, need: Iterable[str] = ANALYSIS_QUANTITIES) -> list[str]:
    """The columns of ``need`` that are absent or hold no finite value."""
    out = []
    for name in need:
        col = tel.columns.get(name)
        if col is None or not len(col) or not np.isfinite(np.asarray(col, np.float64)).any():
            out.append(name)
    return out


def check_telemetry(
    tel: Any, profile: Any, source: str, need: Iterable[str] = ANALYSIS_QUANTITIES
) -> None:
    """Raise when ``tel`` (loaded from ``source`` through ``profile``) cannot be analysed.

    :class:`NoMatchingFramesError` when no frame matched a message of the profile (nothing
    decoded); :class:`MissingQuantityError` when some quantity of ``need`` never arrived. A
    table from a mapping file (``meta.extra["mapping"]``) names the unmapped columns instead.
    """
    meta = tel.meta
    extra = meta.extra or {}
    mapping = extra.get("mapping") if not extra.get("mixed_with_frames") else None
    census = id_census(profile, meta.frame_counts if not mapping else {}, meta.unknown_ids,
                       meta.malformed_frames)  # fmt: skip
    seen = tuple((a, n) for a, n, _ in census[:TOP_IDS])
    expected = expected_messages(profile)
    total = sum(n for _, n, _ in census)
    if not len(tel) and not mapping:
        what = (
            f"{total} frame(s) of {len(census)} ID(s), the most frequent: {format_ids(census)}"
            if census
            else "no CAN frame at all"
        )
        raise NoMatchingFramesError(
            f"{source}: no frame of the robot profile's messages ({profile.name}): the log holds {what}; the "
            f"profile expects {_format_expected(expected)} (is this the robot's bus and profile?)",
            seen,
            tuple(expected),
        )
    need = list(need)
    missing = missing_quantities(tel, need) if len(tel) else need
    if not missing:
        return
    quantities = ", ".join(f"{c} ({ANALYSIS_QUANTITIES.get(c, c)})" for c in missing)
    if mapping:
        mapped = sorted(k for k, n in meta.frame_counts.items() if n)
        raise MissingQuantityError(
            f"{source}: the analysis needs {quantities}, which no signal of the mapping {mapping} "
            f"delivered (it delivered: {', '.join(mapped) or 'nothing'}); map a field to each",
            tuple(missing),
            seen,
            tuple(expected),
        )
    got = {name for name, n in meta.frame_counts.items() if n}
    absent = [(name, arb) for name, arb in expected if name not in got]
    raise MissingQuantityError(
        f"{source}: {quantities} never arrived: of the profile {profile.name}'s messages the log "
        f"lacks {_format_expected(absent) if absent else 'none (their signals are never valid)'}; "
        f"it holds {format_ids(census)}",
        tuple(missing),
        seen,
        tuple(absent),
    )
