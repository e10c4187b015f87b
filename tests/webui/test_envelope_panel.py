"""The tuning panel's envelope warnings: the robot's body, the profile's envelope, before sending."""

from __future__ import annotations

from jerboa_lab.model.envelope import load_envelope, safe_interval
from jerboa_lab.model.profile import load_profile
from jerboa_lab.webui.session import envelope_warnings


def test_defaults_are_inside_and_a_gain_past_the_envelope_is_named() -> None:
    p = load_profile()
    env = load_envelope(p)
    for body in ("vertical", "point-mass", "planar"):
        assert envelope_warnings(p, body, p.default_gains()) == [], body
        lo, hi = safe_interval(env, body, "k_t")
        past = {**p.default_gains(), "k_t": hi + 1.0}
        warnings = envelope_warnings(p, body, past)
        assert warnings and any("k_t" in w for w in warnings), warnings


def test_an_unknown_body_is_said_not_guessed() -> None:
    p = load_profile()
    (w,) = envelope_warnings(p, None, p.default_gains())
    assert "not reported its body" in w
