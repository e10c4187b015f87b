"""The tuning panel's envelope warnings: the robot's body, the profile's envelope, before sending."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from jerboa_lab.model.envelope import envelope_path, load_envelope
from jerboa_lab.model.profile import DATA_DIR, DEFAULT_PROFILE, load_profile
from jerboa_lab.webui.session import envelope_warnings


def _profile_with_envelope(tmp_path: Path, body: str, gain: str, safe: tuple[float, float]):
    """The built-in profile beside an envelope file whose ``gain`` interval on ``body`` is
    ``safe`` (narrower than the profile's bounds), as the envelope command would write it."""
    for suffix in (".toml", ".dbc"):
        shutil.copy(DATA_DIR / f"{DEFAULT_PROFILE}{suffix}", tmp_path)
    p = load_profile(tmp_path / f"{DEFAULT_PROFILE}.toml")
    env = load_envelope(load_profile())
    env["bodies"][body][gain]["safe"] = list(safe)
    envelope_path(p).write_text(json.dumps(env))
    return p


def test_defaults_are_inside_for_every_body() -> None:
    p = load_profile()
    for body in ("vertical", "point-mass", "planar"):
        assert envelope_warnings(p, body, p.default_gains()) == [], body


def test_a_gain_inside_the_bounds_but_past_the_envelope_is_named(tmp_path) -> None:
    p = _profile_with_envelope(tmp_path, "planar", "k_t", (9.0, 9.5))
    spec = p.gains["k_t"]
    gains = {**p.default_gains(), "k_t": 9.8}
    assert spec.min <= 9.8 <= spec.max  # the bounds let it through: only the envelope warns
    (w,) = envelope_warnings(p, "planar", gains)
    assert "k_t = 9.8" in w and "without a fall" in w and "9.5" in w
    assert envelope_warnings(p, "point-mass", gains) == []  # that body's envelope is unchanged


def test_an_unknown_body_is_said_not_guessed() -> None:
    p = load_profile()
    (w,) = envelope_warnings(p, None, p.default_gains())
    assert "not reported its body" in w
