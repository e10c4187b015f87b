"""Body parameters for logs without metadata: ``--set KEY=VALUE`` and the sidecar file.

Our MCAP recordings declare the session's body (CoM offset, tail mass, body label) in their
metadata; a candump/ASC/BLF log of the same run carries none of it, so its κ, w and a were
computed with the profile's defaults. Two ways to supply them, both by the profile's own
dotted TOML keys (docs/calibration.md) or by ``session.*`` keys:

- ``--set robot.com_offset_m=[-0.01,0]`` (repeatable; the value is a TOML value, a bare word
  is text; a CoM offset given as one number is the forward one, ``-0.01`` = ``[-0.01, 0]``);
- a sidecar file beside the log, named after the whole log name plus ``.jerboa.toml``
  (``run.log`` -> ``run.log.jerboa.toml``), holding a part of a profile::

      [robot]
      com_offset_m = [-0.01, 0.0]
      [session]
      tail_mass_kg = 0.1

``session.tail_mass_kg``, ``session.com_offset_m`` and ``session.body`` are what an MCAP's
session metadata declares (``jerboa.session.*``): the tail of this run, the body's inertia
unchanged. Any other key is a profile key, applied to the profile before validation
(``load_profile(..., overrides=...)``); ``robot.tail_mass_kg`` there changes the profile's
robot (and so i_b = ratio * i_t). ``--set`` wins over the sidecar, both over the recording's
metadata. What was used is recorded in the telemetry's ``meta.extra["body_parameters"]``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from jerboa_lab.errors import ConfigError

SIDECAR_SUFFIX = ".jerboa.toml"
SESSION_KEYS: dict[str, str] = {
    "session.tail_mass_kg": "jerboa.session.tail_mass_kg",
    "session.com_offset_m": "jerboa.session.com_offset_m",
    "session.body": "jerboa.session.body",
}
"""``session.*`` keys and the recording-metadata key each stands for."""

PROFILE_TO_SESSION: dict[str, str] = {
    "robot.com_offset_m": "jerboa.session.com_offset_m",
    "robot.tail_mass_kg": "jerboa.session.tail_mass_kg",
}
"""Profile keys that a recording's session metadata would otherwise override in the analysis."""


def sidecar_path(log: str | Path) -> Path:
    """``run.log`` -> ``run.log.jerboa.toml`` (the whole name, so run.log and run.mcap differ)."""
    p = Path(log)
    return p.with_name(p.name + SIDECAR_SUFFIX)


def parse_value(text: str) -> Any:
    """A ``--set`` value as TOML (``-0.01``, ``[0.01, 0]``, ``true``, ``"x"``); else the text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def parse_set(items: Iterable[str]) -> dict[str, Any]:
    """``["robot.com_offset_m=[-0.01,0]", ...]`` -> ``{"robot.com_offset_m": [-0.01, 0]}``."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = str(item).partition("=")
        key = key.strip()
        if not sep or not key or not all(key.split(".")) or "." not in key:
            raise ConfigError(
                f"--set {item!r}: write KEY=VALUE with a dotted profile key, "
                "e.g. robot.com_offset_m=[-0.01,0] or session.tail_mass_kg=0.1"
            )
        out[key] = parse_value(value)
    return out


def flatten_keys(doc: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables as dotted keys (``{"a": {"b": 1}}`` -> ``{"a.b": 1}``), values unchanged."""
    out: dict[str, Any] = {}
    for k, v in doc.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_keys(v, key + "."))
        else:
            out[key] = v
    return out


def read_sidecar(log: str | Path) -> tuple[dict[str, Any], Path | None]:
    """The dotted keys of the log's sidecar file and its path; ``({}, None)`` when there is none."""
    path = sidecar_path(log)
    if not path.is_file():
        return {}, None
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read the log's sidecar file: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML: {e}") from None
    flat = flatten_keys(doc)
    bad = [k for k in flat if "." not in k]
    if bad:
        raise ConfigError(
            f"{path}: {bad[0]}: keys belong in a profile table such as [robot] or [session]"
        )
    return flat, path


def _session_value(key: str, value: Any) -> str:
    """A ``session.*`` value as the recording metadata writes it (JSON text), checked."""
    import json

    if key == "session.body":
        return str(value)
    if key == "session.tail_mass_kg":
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok or not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{key}: must be a positive mass in kg, got {value!r}")
        return json.dumps(float(value))
    vals = value if isinstance(value, list) else [value, 0.0]
    ok = len(vals) == 2 and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in vals
    )
    if not ok:
        raise ConfigError(
            f"{key}: must be [forward, up] in metres (or forward alone), got {value!r}"
        )
    return json.dumps([float(v) for v in vals])


def body_parameters(
    log: str | Path, settings: Mapping[str, Any] | None = None, *, sidecar: bool = True
) -> dict[str, Any]:
    """What to apply to one log: ``{"given", "profile", "session", "from"}``.

    ``given``: every key as written (dotted key -> value); ``profile``: dotted profile keys for ``load_profile(overrides=...)``; ``session``:
    recording-metadata keys (``jerboa.session.*`` -> text) that replace the recording's;
    ``from``: per key, where it came from (``--set`` or the sidecar's path). Empty when there
    is nothing to apply.
    """
    merged: dict[str, Any] = {}
    origin: dict[str, str] = {}
    if sidecar:
        side, path = read_sidecar(log)
        merged.update(side)
        origin.update(dict.fromkeys(side, str(path)))
    for k, v in (settings or {}).items():
        merged[k] = v
        origin[k] = "--set"
    if not merged:
        return {}
    prof: dict[str, Any] = {}
    session: dict[str, str] = {}
    for k, v in merged.items():
        if k.startswith("session."):
            if k not in SESSION_KEYS:
                raise ConfigError(
                    f"{origin[k]}: {k}: unknown session key; known: {', '.join(SESSION_KEYS)}"
                )
            session[SESSION_KEYS[k]] = _session_value(k, v)
        elif k == "robot.com_offset_m" and isinstance(v, int | float) and not isinstance(v, bool):
            prof[k] = [float(v), 0.0]  # forward alone, as sim --com-offset FWD
        else:
            prof[k] = v
    return {"given": merged, "profile": prof, "session": session, "from": origin}


def apply_session(metadata: dict[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    """The recording metadata with ``params``'s session keys set, and the session keys that a
    profile override supersedes removed (so the explicit value is the one the analysis uses).
    Returns the values replaced or removed (key -> old text)."""
    replaced: dict[str, Any] = {}
    for pkey, skey in PROFILE_TO_SESSION.items():
        if pkey in params.get("profile", {}) and skey in metadata:
            replaced[skey] = metadata.pop(skey)
    for skey, v in params.get("session", {}).items():
        if skey in metadata and metadata[skey] != v:
            replaced[skey] = metadata[skey]
        metadata[skey] = v
    return replaced
