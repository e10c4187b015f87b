"""check_gains: warnings from the stability envelope's data file, without running the sim."""

from __future__ import annotations

import json
import shutil

import pytest

from jerboa_lab.errors import ProfileError
from jerboa_lab.model.envelope import (
    FORMAT,
    check_gains,
    envelope_path,
    load_envelope,
    safe_interval,
)
from jerboa_lab.model.profile import DATA_DIR, load_profile


@pytest.fixture
def tmp_profile(tmp_path):
    """A copy of the default profile in a folder of its own, with an envelope file we write."""
    for name in ("jerboa-boom-v1.toml", "jerboa-boom-v1.dbc"):
        shutil.copy(DATA_DIR / name, tmp_path / name)
    prof = load_profile(tmp_path / "jerboa-boom-v1.toml")
    doc = {
        "format": FORMAT,
        "profile": prof.name,
        "duration_s": 60,
        "bodies": {
            "planar": {
                "k_t": {"safe": [9.5, 10.0], "values": [9.0, 9.5, 10.0], "fell": [True, 0, 0]},
                "k_p": {"safe": None, "values": [0.25], "fell": [True]},
            }
        },
    }
    envelope_path(prof).write_text(json.dumps(doc))
    return prof


def test_the_shipped_profile_has_an_envelope_for_every_body(profile):
    env = load_envelope(profile)
    assert set(env["bodies"]) == {"vertical", "point-mass", "planar"}
    for body in env["bodies"]:
        assert check_gains(profile, body, profile.default_gains()) == []  # defaults are safe


def test_inside_is_quiet_outside_is_named(tmp_profile):
    assert check_gains(tmp_profile, "planar", {"k_t": 9.7}) == []
    (w,) = check_gains(tmp_profile, "planar", {"k_t": 9.2})
    assert "k_t = 9.2" in w and "9.5 to 10" in w and "planar" in w and "60 s" in w


def test_outside_the_profile_bounds_says_it_is_clamped(tmp_profile):
    spec = tmp_profile.gains["k_t"]
    (w,) = check_gains(tmp_profile, "planar", {"k_t": spec.max + 5})
    assert "outside the profile's bounds" in w and f"clamps it to {spec.max:g}" in w


def test_unknown_gain_nan_and_unmeasured_body(tmp_profile):
    warnings = check_gains(tmp_profile, "point-mass", {"k_x": 1.0, "k_p": float("nan")})
    assert len(warnings) == 3
    assert "no stability envelope measured for the point-mass body" in warnings[0]
    assert "k_x" in warnings[1] and "not a finite number" in warnings[2]


def test_no_safe_value_means_no_interval(tmp_profile):
    assert safe_interval(load_envelope(tmp_profile), "planar", "k_p") is None
    assert safe_interval(load_envelope(tmp_profile), "planar", "k_t") == (9.5, 10.0)


def test_a_damaged_envelope_file_is_a_profile_error(tmp_profile):
    envelope_path(tmp_profile).write_text('{"format": "something else", "bodies": {}}')
    with pytest.raises(ProfileError, match="not an envelope file"):
        check_gains(tmp_profile, "planar", {"k_t": 9.7})
