"""Is a gain set inside the region where the simulated robot hops? A data check, no simulation.

The stability envelope (``jerboa-lab envelope``, :mod:`jerboa_lab.sim2d.envelope`) runs the
simulated robot from rest over grids of gains, per body. Its ``--safe-json`` output is a small
file beside the profile (``jerboa-boom-v1.envelope.json`` for ``jerboa-boom-v1.toml``) holding,
per body and quantity, the values tried, which of them fell, and the interval around the default
where none fell. :func:`check_gains` reads it and says, in words, which gains of a set lie
outside that interval (or outside the profile's bounds): the web tuning panel shows them before
it sends a gain. The intervals are one quantity at a time (the others at their defaults, or
over the other axes of the grid that measured them): a box, not the envelope's true shape.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from jerboa_lab.errors import ProfileError
from jerboa_lab.model.profile import Profile

FORMAT = "jerboa-lab envelope v1"


def envelope_path(profile: Profile) -> Path:
    """The envelope file beside a profile's TOML: ``NAME.envelope.json``."""
    return profile.path.with_name(profile.path.stem + ".envelope.json")


def load_envelope(profile: Profile) -> dict[str, Any]:
    """The profile's envelope data (``{}`` when it has none); ProfileError if it is damaged."""
    path = envelope_path(profile)
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ProfileError(path, f"cannot read the envelope file: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ProfileError(path, f"not an envelope file (format must be {FORMAT!r})", "format")
    if not isinstance(doc.get("bodies"), dict):
        raise ProfileError(path, "must hold a table of bodies", "bodies")
    return doc


def safe_interval(envelope: Mapping[str, Any], body: str, name: str) -> tuple[float, float] | None:
    """The interval of ``name`` where the envelope found the robot on ``body`` hopping, if any."""
    entry = envelope.get("bodies", {}).get(body, {}).get(name)
    if not entry or entry.get("safe") is None:
        return None
    lo, hi = entry["safe"]
    return float(lo), float(hi)


def check_gains(profile: Profile, body: str, gains: Mapping[str, float]) -> list[str]:
    """Human-readable warnings for the gains of ``gains`` outside the safe region on ``body``.

    An empty list: every gain is inside the profile's bounds and inside the interval where the
    simulated robot on that body hopped 60 s from rest without a fall. Unknown gain names and
    non-finite values are warned about too; a body the envelope has not measured gets one
    warning saying so.
    """
    env = load_envelope(profile)
    measured = env.get("bodies", {}).get(body)
    out: list[str] = []
    if measured is None:
        out.append(
            f"no stability envelope measured for the {body} body: the gains are not checked "
            "against it (docs/sim2d.md, 'Stability envelope')"
        )
    duration = env.get("duration_s", 60)
    for name, value in gains.items():
        spec = profile.gains.get(name)
        if spec is None:
            out.append(f"{name}: not a gain of {profile.name}")
            continue
        v = float(value)
        if not math.isfinite(v):
            out.append(f"{name} = {v}: not a finite number")
            continue
        if not spec.min <= v <= spec.max:
            clamped = spec.clamp(v)[0]
            out.append(
                f"{name} = {v:g} {spec.unit} is outside the profile's bounds "
                f"[{spec.min:g}, {spec.max:g}]: the robot clamps it to {clamped:g}"
            )
            continue
        if measured is None:
            continue
        interval = safe_interval(env, body, name)
        if interval is None:
            continue
        lo, hi = interval
        if not lo - 1e-12 <= v <= hi + 1e-12:
            out.append(
                f"{name} = {v:g} {spec.unit} is outside the region where the simulated {body} "
                f"robot hopped {duration:g} s from rest without a fall ({lo:g} to {hi:g})"
            )
    return out
