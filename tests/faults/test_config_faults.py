"""Fault injection into profile files: every malformed calibration TOML or DBC gets a one-line
ProfileError naming the file, the key and the problem (and, where there is one, the fix).

Each case starts from the shipped jerboa-boom-v1 profile copied into a temporary folder and breaks
one thing. The CLI path is checked on a sample of the cases: one line on stderr, exit 1, no
traceback.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jerboa_lab.errors import ProfileError
from jerboa_lab.model.profile import DATA_DIR, load_profile

TOML = (DATA_DIR / "jerboa-boom-v1.toml").read_text(encoding="utf-8")
DBC = (DATA_DIR / "jerboa-boom-v1.dbc").read_text(encoding="utf-8")
DBC_NAME = "jerboa-boom-v1.dbc"


@dataclass(frozen=True)
class Case:
    id: str
    build: Callable[[Path], Path]  # writes the broken profile into a folder, returns the spec
    file: str  # the file the message must name
    key: str | None  # the key (dotted, or DBC message) the message must name
    words: tuple[str, ...]  # the problem (and fix) the message must say


def _write(folder: Path, toml: str | bytes = TOML, dbc: str | bytes = DBC) -> Path:
    p = folder / "robot.toml"
    p.write_bytes(toml if isinstance(toml, bytes) else toml.encode("utf-8"))
    d = folder / DBC_NAME
    d.write_bytes(dbc if isinstance(dbc, bytes) else dbc.encode("utf-8"))
    return p


def toml_edit(old: str, new: str) -> Callable[[Path], Path]:
    assert old in TOML, old

    def build(folder: Path) -> Path:
        return _write(folder, TOML.replace(old, new, 1))

    return build


def gain_edit(gain: str, key: str, value: str, drop: bool = False) -> Callable[[Path], Path]:
    """Set ``key = value`` inside ``[gains.<gain>]`` (or drop the key), whatever its value is."""
    pat = re.compile(rf"(\[gains\.{gain}\][^\[]*?^)({key} = [^\n]*\n)", re.M | re.S)
    assert pat.search(TOML), (gain, key)

    def build(folder: Path) -> Path:
        new = (lambda m: m.group(1)) if drop else (lambda m: f"{m.group(1)}{key} = {value}\n")
        return _write(folder, pat.sub(new, TOML, count=1))

    return build


def dbc_edit(old: str, new: str) -> Callable[[Path], Path]:
    assert old in DBC, old

    def build(folder: Path) -> Path:
        return _write(folder, dbc=DBC.replace(old, new))

    return build


def raw(toml: bytes | None = None, dbc: bytes | None = None) -> Callable[[Path], Path]:
    def build(folder: Path) -> Path:
        return _write(folder, TOML if toml is None else toml, DBC if dbc is None else dbc)

    return build


def _gain_as_number(folder: Path) -> Path:
    start = TOML.index("[gains.leap]")
    text = TOML[:start].replace("[gains.k_t]", "[gains]\nleap = 7\n[gains.k_t]", 1)
    return _write(folder, text)


def _boom_as_number(folder: Path) -> Path:
    text = "boom = 3\n" + TOML.replace("[boom]", "[boom_x]", 1)
    return _write(folder, text)


def _folder(n_tomls: int) -> Callable[[Path], Path]:
    def build(folder: Path) -> Path:
        d = folder / "profiles"
        d.mkdir()
        for i in range(n_tomls):
            (d / f"p{i}.toml").write_text(TOML)
        return d

    return build


def _dbc_is_a_folder(folder: Path) -> Path:
    (folder / "dbcs").mkdir()
    return _write(folder, TOML.replace(f'dbc = "{DBC_NAME}"', 'dbc = "dbcs"'))


def _no_dbc(folder: Path) -> Path:
    p = _write(folder)
    (folder / DBC_NAME).unlink()
    return p


_EXT_ID = 0x100 | 0x80000000  # DBC convention: bit 31 marks a 29-bit ID
GARBAGE = bytes((i * 151 + 7) % 256 for i in range(4096))  # deterministic binary noise

CASES = [
    # ---- the calibration TOML: missing keys
    Case("missing-name", toml_edit('name = "jerboa-boom-v1"\n', ""), "robot.toml", "profile.name",
         ("missing", 'add name = "..." under [profile]')),
    Case("missing-dbc-key", toml_edit(f'dbc = "{DBC_NAME}"', ""), "robot.toml", "profile.dbc",
         ("missing",)),
    Case("missing-gain-bound", gain_edit("leap", "max", "", drop=True), "robot.toml",
         "gains.leap.max", ("required number is missing", "add max = <number> under [gains.leap]")),
    Case("gain-bound-as-table", gain_edit("leap", "max", "{}"), "robot.toml", "gains.leap.max",
         ("must be a number", "dict")),
    Case("misspelt-gain-table", toml_edit("[gains.leap]", "[gains.leapx]"), "robot.toml",
         "gains.leapx", ("unknown gain", "did you mean leap?")),
    Case("missing-motor-direction", toml_edit("direction = -1\n[motors.tail_a]", "[motors.tail_a]"),
         "robot.toml", "motors.hip_right.direction", ("missing", "-1 for a mirrored motor")),
    # ---- wrong types
    Case("name-not-text", toml_edit('name = "jerboa-boom-v1"', "name = 3"), "robot.toml",
         "profile.name", ("must be text", "int")),
    Case("number-as-text", toml_edit("radius_m = 1.2", 'radius_m = "1.2"'), "robot.toml",
         "boom.radius_m", ("must be a number", "str")),
    Case("number-as-bool", toml_edit("kt_nm_per_a = 0.095", "kt_nm_per_a = true"), "robot.toml",
         "torque.kt_nm_per_a", ("must be a number", "bool")),
    Case("gain-id-text", gain_edit("k_t", "id", '"zero"'), "robot.toml", "gains.k_t.id",
         ("must be a number",)),
    Case("direction-fraction", toml_edit("direction = -1\n[motors.tail_a]",
         "direction = -0.5\n[motors.tail_a]"), "robot.toml", "motors.hip_right.direction",
         ("whole number",)),
    Case("section-not-table", _boom_as_number, "robot.toml", "boom", ("must be a table",)),
    Case("gain-not-table", _gain_as_number, "robot.toml", "gains.leap", ("must be a table",)),
    Case("list-of-text", toml_edit("com_offset_m = [0.0, 0.0]", 'com_offset_m = ["0", "0"]'),
         "robot.toml", "robot.com_offset_m", ("list of finite numbers",)),
    Case("list-too-long", toml_edit("com_offset_m = [0.0, 0.0]", "com_offset_m = [0.0, 0.0, 0.1]"),
         "robot.toml", "robot.com_offset_m", ("[forward, up]",)),
    # ---- out of range, NaN, inf
    Case("negative-radius", toml_edit("radius_m = 1.2", "radius_m = -1.2"), "robot.toml",
         "boom.radius_m", ("below the minimum",)),
    Case("zero-mass", toml_edit("body_mass_kg = 2.269", "body_mass_kg = 0.0"), "robot.toml",
         "robot.body_mass_kg", ("below the minimum",)),
    Case("bitrate-too-low", toml_edit("bitrate_bps = 1000000", "bitrate_bps = 500"), "robot.toml",
         "bus.bitrate_bps", ("below the minimum 10000",)),
    Case("gap-threshold-huge", toml_edit("gap_threshold_s = 0.010", "gap_threshold_s = 60.0"),
         "robot.toml", "bus.gap_threshold_s", ("above the maximum",)),
    Case("gain-id-300", gain_edit("leap", "id", "300"), "robot.toml", "gains.leap.id",
         ("above the maximum 255",)),
    Case("direction-zero", toml_edit("direction = 1\n[motors.hip_right]",
         "direction = 0\n[motors.hip_right]"), "robot.toml", "motors.hip_left.direction",
         ("1 or -1",)),
    Case("nan-zero-offset", toml_edit("pitch_zero_rad = 0.0", "pitch_zero_rad = nan"),
         "robot.toml", "boom.pitch_zero_rad", ("finite", "nan")),
    Case("inf-gain-max", gain_edit("k_g", "max", "inf"), "robot.toml", "gains.k_g.max",
         ("finite", "inf")),
    Case("nan-direction", toml_edit("direction = 1\n[motors.hip_right]",
         "direction = nan\n[motors.hip_right]"), "robot.toml", "motors.hip_left.direction",
         ("finite",)),
    Case("default-outside-bounds", gain_edit("k_p", "default", "9.0"), "robot.toml",
         "gains.k_p.default", ("outside",)),
    # ---- inconsistent
    Case("duplicate-gain-id", gain_edit("eps", "id", "4"), "robot.toml", "gains.eps.id",
         ("id 4 is used by k_g",)),
    Case("min-above-max", gain_edit("xdot_star", "min", "99.0"), "robot.toml",
         "gains.xdot_star.min", ("min 99.0 > max",)),
    Case("unknown-motor", toml_edit("[motors.tail_b]", "[motors.tail_c]"), "robot.toml",
         "joints.tail_angle.motors", ("names motor 'tail_b'", "did you mean tail_c?")),
    Case("typo-key", toml_edit("radius_m = 1.2", "radius = 1.2"), "robot.toml", "boom.radius",
         ("unknown key", "did you mean radius_m?")),
    Case("typo-section", toml_edit("[leg]", "[legs]"), "robot.toml", "legs.omega_radps",
         ("unknown key", "did you mean [leg]?")),
    Case("torque-table-half", toml_edit("# current_a = [0.0, 20.0, 40.0, 55.0]",
         "current_a = [0.0, 20.0, 40.0, 55.0]"), "robot.toml", "torque.current_a", ("together",)),
    Case("torque-table-descending", toml_edit(
         "# current_a = [0.0, 20.0, 40.0, 55.0]\n# torque_nm = [0.0, 1.90, 3.50, 4.40]",
         "current_a = [0.0, 40.0, 20.0]\ntorque_nm = [0.0, 1.9, 3.5]"), "robot.toml",
         "torque.current_a", ("strictly ascending",)),
    # ---- the DBC
    Case("dbc-not-found", _no_dbc, "robot.toml", "profile.dbc", ("not found", "relative")),
    Case("dbc-is-a-folder", _dbc_is_a_folder, "robot.toml", "profile.dbc", ("is a directory",)),
    Case("dbc-missing-message", dbc_edit("BO_ 305 ControllerTargets", "BO_ 305 CtrlTargets"),
         DBC_NAME, "ControllerTargets", ("message missing",)),
    Case("dbc-missing-signal", dbc_edit(' SG_ armed : 32|8@1+ (1,0) [0|1] "" LabApp\n', ""),
         DBC_NAME, "ControllerState.armed", ("signal missing",)),
    Case("dbc-extended-id", dbc_edit("BO_ 256 Boom", f"BO_ {_EXT_ID} Boom"), DBC_NAME, "Boom",
         ("extended (29-bit)", "11-bit")),
    Case("dbc-duplicate-id", dbc_edit("BO_ 17 Arm", "BO_ 16 Arm"), DBC_NAME, "Arm",
         ("0x010 is used by EStop",)),
    Case("dbc-signal-overflows", dbc_edit('SG_ reason : 8|8@1+', 'SG_ reason : 12|8@1+'),
         DBC_NAME, None, ("invalid DBC", "reason", "EStop")),
    Case("dbc-binary-garbage", raw(dbc=GARBAGE), DBC_NAME, None, ("binary data",)),
    Case("dbc-empty", raw(dbc=b""), DBC_NAME, None, ("empty",)),
    Case("dbc-text-garbage", raw(dbc=b"VERSION \"\"\nBO_ this is { not a dbc\n"), DBC_NAME, None,
         ("invalid DBC", "line 2")),
    # ---- the files themselves
    Case("toml-not-utf8", raw(toml=TOML.replace("Penn Jerboa, sagittal", "Penn Jerbøa, sagittal")
         .encode("latin-1")), "robot.toml", None, ("not UTF-8", "0xF8", "line 7", "save")),
    Case("toml-utf16", raw(toml=TOML.encode("utf-16")), "robot.toml", None, ("not UTF-8",)),
    Case("toml-empty", raw(toml=b"\n  \n"), "robot.toml", None, ("empty", "--export")),
    Case("toml-syntax", raw(toml=(TOML + "\n[[[broken\n").encode()), "robot.toml", None,
         ("invalid TOML", "line")),
    Case("folder-without-toml", _folder(0), "profiles", None, ("found 0",)),
    Case("folder-with-two-tomls", _folder(2), "profiles", None, ("found 2",)),
]  # fmt: skip


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_malformed_profile_gives_a_one_line_error(tmp_path, case):
    spec = case.build(tmp_path)
    with pytest.raises(ProfileError) as ei:
        load_profile(spec)
    msg = str(ei.value)
    # one line per problem: the only one, or a heading and every problem found (issue 14)
    errors = getattr(ei.value, "errors", [ei.value])
    assert len(msg.splitlines()) == (1 if len(errors) == 1 else 1 + len(errors)), msg
    assert "\r" not in msg, msg
    for line in msg.splitlines():
        assert line.isprintable(), msg
        assert len(line) < 400, msg
    named = Path(ei.value.path).name
    assert named == case.file, msg
    assert msg.startswith(str(tmp_path)), msg  # the full path, so the user can open it
    if case.key is not None:
        assert ei.value.key == case.key, msg
        assert f": {case.key}: " in msg, msg
    for w in case.words:
        assert w in msg, (w, msg)


def test_every_case_is_distinct_and_the_base_profile_loads(tmp_path):
    """Guards the table: the unbroken copy loads, and no two cases build the same files."""
    prof = load_profile(_write(tmp_path))
    assert prof.name == "jerboa-boom-v1" and len(prof.gains) == 8
    assert len({c.id for c in CASES}) == len(CASES)


# ----------------------------------------------------------------------------- the CLI

CLI_CASES = [
    "typo-key",
    "dbc-binary-garbage",
    "dbc-duplicate-id",
    "toml-not-utf8",
    "folder-with-two-tomls",
    "dbc-is-a-folder",
]


@pytest.mark.parametrize("case_id", CLI_CASES)
def test_cli_prints_one_line_and_exits_1(tmp_path, case_id):
    case = next(c for c in CASES if c.id == case_id)
    spec = case.build(tmp_path)
    env = {**os.environ, "PYTHONWARNINGS": "default"}
    r = subprocess.run(
        [sys.executable, "-m", "jerboa_lab", "profile", "--profile", str(spec)],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert r.returncode == 1, r.stderr
    assert r.stdout == ""
    assert "Traceback" not in r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("jerboa-lab: error: ") and case.file in lines[0]
    if case.key:
        assert case.key in lines[0]
    for w in case.words:
        assert w in lines[0]


# ----------------------------------------------------------------------------- fuzzing


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    which=st.sampled_from(["toml", "dbc"]),
    edits=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), min_size=1,
                   max_size=4),
)  # fmt: skip
def test_corrupted_bytes_load_or_fail_in_one_line(which, edits):
    """Random byte corruption of either file: the profile loads (and is then self-consistent) or
    the error is one ProfileError, each of its problems one line naming one of the two files;
    never another exception."""
    data = bytearray((TOML if which == "toml" else DBC).encode("utf-8"))
    for pos, byte in edits:
        data[int(pos * len(data))] = byte
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        p = _write(folder, bytes(data)) if which == "toml" else _write(folder, dbc=bytes(data))
        try:
            prof = load_profile(p)
        except ProfileError as e:
            msg = str(e)
            errors = getattr(e, "errors", [e])  # every problem, one line each (issue 14)
            assert len(msg.splitlines()) == (1 if len(errors) == 1 else 1 + len(errors)), msg
            for one in errors:
                assert "\n" not in str(one) and str(one).isprintable(), msg
                assert Path(one.path).name in ("robot.toml", DBC_NAME), msg
                assert str(one).startswith(d), msg
        else:
            assert len(prof.gains) >= 8
            assert all(g.min <= g.default <= g.max for g in prof.gains.values())
            assert {m.direction for m in prof.motors.values()} <= {-1, 1}
