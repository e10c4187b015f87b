"""Profiles load, validate, and refuse bad files with messages naming file, key and problem."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from jerboa_lab.errors import ProfileError
from jerboa_lab.model.profile import DATA_DIR, GAIN_NAMES, load_profile

DEFAULT_TOML = (DATA_DIR / "jerboa-boom-v1.toml").read_text()


def test_default_profile_values(profile):
    assert profile.name == "jerboa-boom-v1"
    assert list(profile.gains) == list(GAIN_NAMES)
    assert [g.id for g in profile.gains.values()] == list(range(8))
    assert profile.robot.total_mass_kg == pytest.approx(2.419)
    assert profile.robot.tail_inertia_kgm2 == pytest.approx(0.0135)
    assert profile.leg.stiffness(profile.robot.total_mass_kg) == pytest.approx(2177.1)
    assert profile.leg.static_sag_m(profile.robot.gravity_mps2) == pytest.approx(0.0109, abs=1e-4)
    assert profile.frame_id("Boom") == 0x100 and profile.frame_id("GainAck") == 0x141
    m2 = profile.robot.m2
    assert m2[0, 1] == m2[1, 0] == m2[1, 1] == pytest.approx(0.0135)
    assert profile.motors["hip_right"].direction == -1


def test_gain_clamp(profile):
    g = profile.gains["k_t"]
    assert g.clamp(100.0) == (g.max, True)
    assert g.clamp(g.default) == (g.default, False)


def test_bus_load_matches_the_issue(profile):
    """~5,100 frames/s, ~50% of 1 Mbit/s without stuffing, ~61% with worst-case stuffing."""
    rate = 0.0
    bits = bits_stuffed = 0.0
    for m in profile.db.messages:
        if not m.cycle_time:
            continue
        hz = 1000.0 / m.cycle_time
        rate += hz
        n = 8 * m.length
        core = 34 + n  # SOF..CRC (stuffable) for 11-bit IDs
        bits += hz * (core + 13)  # + CRC delim, ACK, EOF, IFS
        bits_stuffed += hz * (core + (core - 1) // 4 + 13)
    assert 5000 <= rate <= 5200
    assert bits / 1e6 == pytest.approx(0.50, abs=0.03)
    assert bits_stuffed / 1e6 == pytest.approx(0.61, abs=0.03)


def _write(tmp_path: Path, toml: str, dbc: str | None = None) -> Path:
    p = tmp_path / "robot.toml"
    p.write_text(toml)
    shutil.copy(DATA_DIR / "jerboa-boom-v1.dbc", tmp_path / "jerboa-boom-v1.dbc")
    if dbc is not None:
        (tmp_path / "jerboa-boom-v1.dbc").write_text(dbc)
    return p


BAD_CASES = [
    # (replace this, with this, expected key, expected words)
    (
        "direction = -1\n[motors.tail_a]",
        "direction = 0\n[motors.tail_a]",
        "motors.hip_right.direction",
        "1 or -1",
    ),
    ("body_mass_kg = 2.269", 'body_mass_kg = "heavy"', "robot.body_mass_kg", "must be a number"),
    ("radius_m = 1.2", "radius_m = -1.2", "boom.radius_m", "below the minimum"),
    ("default = 9.0", "default = 80.0", "gains.k_t.default", "outside"),
    ("id = 7", "id = 6", "gains.leap.id", "used by t_s"),
    ('dbc = "jerboa-boom-v1.dbc"', 'dbc = "missing.dbc"', "profile.dbc", "not found"),
    ("[gains.leap]", "[gains.leapx]", "gains.leapx", "did you mean leap?"),
    ("omega_radps = 30.0", "omega_radps = nan", "leg.omega_radps", "finite"),
    (
        "kt_nm_per_a = 0.095",
        "kt_nm_per_a = 0.095\ncurrent_a = [0.0, 10.0]",
        "torque.current_a",
        "together",
    ),
]


@pytest.mark.parametrize("old,new,key,words", BAD_CASES)
def test_bad_calibration_names_file_and_key(tmp_path, old, new, key, words):
    assert old in DEFAULT_TOML
    p = _write(tmp_path, DEFAULT_TOML.replace(old, new, 1))
    with pytest.raises(ProfileError) as ei:
        load_profile(p)
    msg = str(ei.value)
    assert str(p.name) in msg or "missing.dbc" in msg
    assert key in msg and words in msg
    assert "\n" not in msg


def test_invalid_toml_syntax(tmp_path):
    p = _write(tmp_path, DEFAULT_TOML + "\n[[[broken\n")
    with pytest.raises(ProfileError, match="invalid TOML"):
        load_profile(p)


def test_dbc_missing_a_message_is_refused(tmp_path):
    dbc = (DATA_DIR / "jerboa-boom-v1.dbc").read_text().replace("BO_ 336 Health", "BO_ 336 Hlth")
    p = _write(tmp_path, DEFAULT_TOML, dbc)
    with pytest.raises(ProfileError, match="Health: message missing"):
        load_profile(p)


@pytest.mark.parametrize(
    "name", ["bad_message_length.dbc", "cp1252.dbc", "big_numbers.dbc", "multiplex.dbc"]
)
def test_third_party_dbcs_are_refused_clearly(tmp_path, testdata, name):
    """Malformed or foreign DBCs give a one-line ProfileError, never a traceback."""
    shutil.copy(testdata / "can_samples/cantools" / name, tmp_path / name)
    p = tmp_path / "robot.toml"
    p.write_text(DEFAULT_TOML.replace('dbc = "jerboa-boom-v1.dbc"', f'dbc = "{name}"'))
    with pytest.raises(ProfileError) as ei:
        load_profile(p)
    assert name in str(ei.value) and "\n" not in str(ei.value)


def test_cli_reports_bad_profile_in_one_line(tmp_path):
    p = _write(tmp_path, DEFAULT_TOML.replace("radius_m = 1.2", "radius_m = -3"))
    r = subprocess.run(
        [sys.executable, "-m", "jerboa_lab", "profile", "--profile", str(p)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1
    assert r.stderr.count("\n") == 1 and "boom.radius_m" in r.stderr
    assert "Traceback" not in r.stderr


def test_cli_shows_default_profile():
    r = subprocess.run(
        [sys.executable, "-m", "jerboa_lab", "profile"], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert "jerboa-boom-v1" in r.stdout and "k_t" in r.stdout and "0x100" in r.stdout


def test_help_lists_subcommands_without_heavy_imports():
    code = (
        "import sys, io, contextlib\n"
        "from jerboa_lab.cli import main\n"
        "buf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf):\n"
        "    try: main(['--help'])\n"
        "    except SystemExit: pass\n"
        "heavy = [m for m in ('viser','rerun','pymunk','mcap','can','cantools','scipy','pandas','numpy') if m in sys.modules]\n"
        "print(heavy); print(buf.getvalue())\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0] == "[]"
    for cmd in ("demo", "sim", "record", "info", "convert", "strides", "report", "dashboard"):
        assert cmd in r.stdout


def test_telemetry_doc_lists_every_column():
    from jerboa_lab.model.telemetry import COLUMNS

    doc = (Path(__file__).resolve().parents[2] / "docs" / "telemetry.md").read_text()
    missing = [c.name for c in COLUMNS if f"`{c.name}`" not in doc]
    assert not missing


PHYSICAL_KEYS = [
    ("robot", "body_mass_kg"), ("robot", "tail_mass_kg"), ("robot", "leg_length_m"),
    ("robot", "tail_length_m"), ("robot", "inertia_ratio"), ("robot", "com_offset_m"),
    ("robot", "gravity_mps2"), ("leg", "omega_radps"), ("leg", "damping_ratio"),
    ("boom", "radius_m"), ("boom", "pivot_height_m"), ("torque", "kt_nm_per_a"),
    ("torque", "motor_stall_nm"),
]  # fmt: skip


@pytest.mark.parametrize("section,key", PHYSICAL_KEYS)
def test_missing_physical_constant_is_an_error_not_a_default(tmp_path, section, key):
    """The profile is the one home of the robot's constants: no code default fills a gap."""
    lines = DEFAULT_TOML.splitlines(keepends=True)
    kept, current = [], ""
    for line in lines:
        if line.startswith("["):
            current = line.strip().strip("[]")
        if current == section and line.split("=")[0].strip() == key:
            continue
        kept.append(line)
    assert len(kept) == len(lines) - 1
    p = _write(tmp_path, "".join(kept))
    with pytest.raises(ProfileError) as ei:
        load_profile(p)
    msg = str(ei.value)
    assert p.name in msg and f"{section}.{key}" in msg and "missing" in msg


def test_a_bound_sent_as_float32_is_the_bound_not_clamped(profile):
    import numpy as np

    g = profile.gains["xdot_star"]
    assert g.clamp(float(np.float32(g.max))) == (g.max, False)
    assert g.clamp(float(np.float32(g.min))) == (g.min, False)
    assert g.clamp(g.max + 0.01) == (g.max, True)
