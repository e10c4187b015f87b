"""Issue 14: a profile describes any boom-mounted hopper, and validation lists every problem.

The ODrive hopper (odrive-hopper-v1: float32 turns, a 2:1 belt, current in another frame at
half the rate, no counters, big-endian modular boom counts) is decoded against frames encoded by
cantools, an implementation independent of the vectorised codec; bad profiles give all their
errors in one ProfileError.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.errors import ProfileError
from jerboa_lab.model.convert import frames_to_telemetry
from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import DATA_DIR, load_profile

JERBOA_TOML = (DATA_DIR / "jerboa-boom-v1.toml").read_text()
JERBOA_DBC = (DATA_DIR / "jerboa-boom-v1.dbc").read_text()
ODRIVE_TOML = (DATA_DIR / "odrive-hopper-v1.toml").read_text()
ODRIVE_DBC = (DATA_DIR / "odrive-hopper-v1.dbc").read_text()
COUNT = 2 * math.pi / 16384  # one count of the boom board's 14-bit encoders (rad)


def _write(folder: Path, toml: str, dbcs: dict[str, str]) -> Path:
    for name, text in dbcs.items():
        (folder / name).write_text(text)
    p = folder / "robot.toml"
    p.write_text(toml)
    return p


def _drop_table(toml: str, table: str) -> str:
    """The TOML without ``[table]`` and its keys."""
    return re.sub(rf"^\[{re.escape(table)}\]\n(?:(?!\[).*\n)*", "", toml, flags=re.M)


def _errors(p: Path) -> tuple[str, list[ProfileError]]:
    with pytest.raises(ProfileError) as ei:
        load_profile(p)
    return str(ei.value), list(getattr(ei.value, "errors", [ei.value]))


# ----------------------------------------------------------------------------- validation


def test_every_problem_is_reported_in_one_run(tmp_path):
    """Missing constants, a missing table, bad scales, an overlapping ID and an unknown signal:
    one load, one ProfileError, every problem on its own line with file, key and a fix."""
    toml = _drop_table(JERBOA_TOML, "leg").replace("radius_m = 1.2", "")
    toml = toml.replace(
        'pitch = { signal = "Boom.pitch", unit = "rad" }',
        'pitch = { signal = "Boom.pich", unit = "rad" }',
    )
    toml = toml.replace(
        'velocity = { signal = "MotorStatusHipLeft.velocity", unit = "rad/s" }',
        'velocity = { signal = "MotorStatusHipLeft.velocity", unit = "rad/s", scale = nan }',
    )
    toml = toml.replace(
        'current = { signal = "MotorStatusTailA.current", unit = "A" }',
        'current = { signal = "MotorStatusTailA.current", unit = "A", scale = -2.0 }',
    )
    dbc = JERBOA_DBC.replace(
        "SG_ battery : 0|16@1+ (0.01,0)", "SG_ battery : 0|16@1+ (0,0)"
    ).replace("BO_ 17 Arm", "BO_ 16 Arm")
    p = _write(tmp_path, toml, {"jerboa-boom-v1.dbc": dbc})
    msg, errors = _errors(p)
    expected = [  # (file, key, words)
        ("robot.toml", "boom.radius_m", "missing"),
        ("robot.toml", "leg.omega_radps", "missing"),
        ("robot.toml", "leg.damping_ratio", "missing"),
        ("robot.toml", "motors.hip_left.velocity.scale", "finite"),
        ("robot.toml", "motors.tail_a.current.scale", "direction = -1"),
        ("jerboa-boom-v1.dbc", "Health.battery", "scale 0"),
        ("jerboa-boom-v1.dbc", "Arm", "0x010 is used by EStop"),
        ("jerboa-boom-v1.dbc", "Boom.pich", "did you mean Boom.pitch?"),
    ]
    assert len(errors) == len(expected), msg
    assert msg.startswith(f"{p}: {len(expected)} problems:"), msg
    for file, key, words in expected:
        hit = [e for e in errors if e.key == key]
        assert hit, (key, msg)
        e = hit[0]
        assert Path(e.path).name == file and words in str(e) and e.fix, str(e)
        assert f"{e.path}: {key}: " in msg
    assert len(msg.splitlines()) == 1 + len(expected)


def test_a_profile_without_its_physical_constants_is_refused_whole(tmp_path):
    """No built-in defaults: without [robot], [leg] and [torque] each missing constant is named."""
    toml = _drop_table(_drop_table(_drop_table(ODRIVE_TOML, "robot"), "leg"), "torque")
    p = _write(tmp_path, toml, {"odrive-hopper-v1.dbc": ODRIVE_DBC})
    msg, errors = _errors(p)
    keys = {e.key for e in errors}
    want = {"robot.body_mass_kg", "robot.tail_mass_kg", "robot.leg_length_m", "robot.tail_length_m",
            "robot.inertia_ratio", "robot.com_offset_m", "robot.gravity_mps2", "leg.omega_radps",
            "leg.damping_ratio", "torque.kt_nm_per_a", "torque.motor_stall_nm"}  # fmt: skip
    assert keys == want, msg


def test_mapping_mistakes_name_what_to_write(tmp_path):
    toml = ODRIVE_TOML.replace('unit = "rev" }', 'unit = "rad" }', 1)  # DBC says rev
    toml = toml.replace('motors = ["tail"]', 'motors = ["tial"]')
    toml = toml.replace(", counts_per_rev = 16384 }", " }", 1)  # elevation: counts, no resolution
    p = _write(tmp_path, toml, {"odrive-hopper-v1.dbc": ODRIVE_DBC})
    msg, errors = _errors(p)
    by_key = {e.key: str(e) for e in errors}
    assert "did you mean tail?" in by_key["joints.tail_angle.motors"]
    assert (
        "'rad'" in by_key["motors.hip.position.unit"]
        and "'rev'" in by_key["motors.hip.position.unit"]
    )
    assert "counts_per_rev" in by_key["boom.elevation.counts_per_rev"]
    assert len(errors) == 3, msg


def test_ids_overlapping_across_dbc_files_are_refused(tmp_path):
    boom = "\n".join(
        line for line in ODRIVE_DBC.splitlines() if "16" in line.split(" ")[:3] or
        line.startswith(("VERSION", "NS_", "\t", "BS_", "BU_", " SG_ yaw", " SG_ elev", " SG_ pitch"))
    )  # fmt: skip
    clash = boom.replace("BO_ 16 BoomEncoders", "BO_ 41 BoomEncoders")
    toml = ODRIVE_TOML.replace(
        'dbc = "odrive-hopper-v1.dbc"', 'dbc = ["odrive-hopper-v1.dbc", "boom.dbc"]'
    )
    motors_only = ODRIVE_DBC.replace("BO_ 16 BoomEncoders", "BO_ 17 OldBoom")
    p = _write(tmp_path, toml, {"odrive-hopper-v1.dbc": motors_only, "boom.dbc": clash})
    msg, errors = _errors(p)
    assert any(e.key == "BoomEncoders" and "0x029 is used by Hip_Get_Encoder_Estimates in "
               "odrive-hopper-v1.dbc" in str(e) for e in errors), msg  # fmt: skip


def test_overrides_are_validated_applied_and_hashed():
    base = load_profile("odrive-hopper-v1")
    p = load_profile("odrive-hopper-v1", overrides={"robot.com_offset_m": [-0.01, 0.0]})
    assert p.robot.com_offset_m == (-0.01, 0.0) and p.overrides == {
        "robot.com_offset_m": [-0.01, 0.0]
    }
    assert p.hash != base.hash and base.robot.com_offset_m == (0.0, 0.0)
    with pytest.raises(ProfileError, match="robot.tail_mass_kg: .*below the minimum"):
        load_profile(None, overrides={"robot.tail_mass_kg": -1.0})


def test_what_the_lab_may_do_follows_from_the_messages():
    jerboa, odrive = load_profile(), load_profile("odrive-hopper-v1")
    assert jerboa.can_command and jerboa.can_tune and not jerboa.read_only
    assert odrive.read_only and not odrive.can_tune and odrive.lab.gain_set is None
    assert jerboa.is_jerboa_bus and not odrive.is_jerboa_bus
    assert odrive.required_quantities() == [
        "boom.yaw", "boom.elevation", "boom.pitch", "motors.hip.position", "motors.tail.position"
    ]  # fmt: skip


def test_a_profile_without_bus_mappings_is_the_jerboas_bus(tmp_path):
    """Files written before issue 14 (no profile.format) keep loading, as the Jerboa's bus."""
    old = re.sub(r"^(format|command_enable|gear_ratio) = .*\n", "", JERBOA_TOML, flags=re.M)
    old = re.sub(r"^(yaw|elevation|pitch|position|velocity|current|temperature|command) = \{.*\n",
                 "", old, flags=re.M)  # fmt: skip
    for t in ("joints", "controller", "lab"):
        old = _drop_table(old, t)
    assert "signal =" not in old
    p = _write(tmp_path, old, {"jerboa-boom-v1.dbc": JERBOA_DBC})
    assert load_profile(p).quantities() == load_profile().quantities()


# ----------------------------------------------------------------------------- decoding


def _cantools_frames(profile, rows: dict[str, list[tuple[float, dict]]]) -> FrameBatch:
    """Frames encoded by cantools (not our codec): message -> [(t, physical signals)]."""
    t, ids, data = [], [], []
    for name, items in rows.items():
        m = profile.db.get_message_by_name(name)
        for ti, sig in items:
            full = {s.name: 0 for s in m.signals} | sig
            b = m.encode(full, scaling=True, strict=False)
            t.append(ti)
            ids.append(m.frame_id)
            data.append(np.frombuffer(bytes(b).ljust(8, b"\0"), np.uint8))
    order = np.argsort(t, kind="stable")
    dlc = np.array([profile.db.get_message_by_frame_id(i).length for i in ids], np.uint8)
    return FrameBatch.from_arrays(
        np.asarray(t)[order], np.asarray(ids, np.uint32)[order], np.asarray(data)[order],
        dlc[order],
    )  # fmt: skip


def test_odrive_hopper_decodes_turns_belt_direction_and_wrapping_counts():
    prof = load_profile("odrive-hopper-v1")
    dt, n = 0.002, 1000
    t = np.arange(n) * dt
    hip_rev = 0.3 * np.sin(2 * np.pi * 1.5 * t) + 2.0  # motor turns; leg angle = 2 pi rev / 2
    tail_rev = 0.1 * np.cos(2 * np.pi * 2.0 * t)
    yaw_counts = 60000 + 40 * np.arange(n)  # passes 65535: the 16-bit count wraps
    elev_counts = np.round(300 * np.sin(2 * np.pi * 1.5 * t)).astype(int)
    iq = 4.0 * np.sin(2 * np.pi * 1.5 * t)
    rows = {
        "BoomEncoders": [(ti, {"yaw": int(y) % 65536, "elevation": int(e), "pitch": -123})
                         for ti, y, e in zip(t, yaw_counts, elev_counts, strict=True)],
        "Hip_Get_Encoder_Estimates": [(ti, {"Pos_Estimate": p, "Vel_Estimate": 0.0})
                                      for ti, p in zip(t, hip_rev, strict=True)],
        "Tail_Get_Encoder_Estimates": [(ti, {"Pos_Estimate": p, "Vel_Estimate": 0.0})
                                       for ti, p in zip(t, tail_rev, strict=True)],
        "Hip_Get_Iq": [(ti, {"Iq_Measured": i}) for ti, i in zip(t[::2], iq[::2], strict=True)],
    }  # fmt: skip
    tel = frames_to_telemetry(_cantools_frames(prof, rows), prof)
    c = tel.columns
    k = slice(10, n - 10)
    f32 = np.float32
    np.testing.assert_allclose(
        c["theta1_rad"][k], (2 * np.pi * hip_rev.astype(f32) / 2.0)[k], atol=1e-6
    )
    np.testing.assert_allclose(c["phi2_rad"][k], (-2 * np.pi * tail_rev.astype(f32))[k], atol=1e-6)
    yaw = yaw_counts * COUNT
    np.testing.assert_allclose(c["yaw_rad"][k], yaw[k], atol=1e-9)  # unwrapped across 65535
    elev = elev_counts * COUNT
    np.testing.assert_allclose(c["x_m"][k], (1.2 * np.cos(elev) * yaw)[k], atol=1e-9)
    np.testing.assert_allclose(c["phi1_rad"][k], -123 * COUNT, atol=1e-12)  # big-endian signed
    # current every other tick, interpolated; the joint torque passes the 2:1 belt
    np.testing.assert_allclose(c["tau_hip_nm"][k], 2.0 * 0.055 * iq[k], atol=2e-3)
    assert c["valid"][k].all()
    assert np.isnan(c["tau_tail_nm"]).all()  # no tail current sent: unknown, not zero


def test_frames_lost_without_counters_are_counted_from_timestamps():
    prof = load_profile("odrive-hopper-v1")
    t = np.arange(500) * 0.002
    keep = np.ones(500, bool)
    keep[[50, 51, 52, 300]] = False  # 4 frames lost, one run of 3
    rows = {"Hip_Get_Encoder_Estimates": [(ti, {"Pos_Estimate": 0.0, "Vel_Estimate": 0.0})
                                          for ti in t[keep]]}  # fmt: skip
    tel = frames_to_telemetry(_cantools_frames(prof, rows), prof)
    assert tel.meta.dropped_frames["Hip_Get_Encoder_Estimates"] == 4
    # the run of 3 leaves an 8 ms interval, inside the gap threshold max(10 ms, 2.5 * 2 ms):
    # bridged, not a gap; 8 more lost frames (18 ms) make one
    assert not [g for g in tel.meta.gaps if g[0] == "hip"]
    keep[[400 + i for i in range(8)]] = False
    rows = {"Hip_Get_Encoder_Estimates": [(ti, {"Pos_Estimate": 0.0}) for ti in t[keep]]}
    tel = frames_to_telemetry(_cantools_frames(prof, rows), prof)
    assert tel.meta.dropped_frames["Hip_Get_Encoder_Estimates"] == 12
    (gap,) = [g for g in tel.meta.gaps if g[0] == "hip"]
    assert gap[1:] == pytest.approx((399 * 0.002, 408 * 0.002), abs=1e-9)


def test_velocity_absent_is_differentiated_from_the_angle(tmp_path):
    toml = re.sub(r"^velocity = .*\n", "", ODRIVE_TOML, flags=re.M)
    p = _write(tmp_path, toml, {"odrive-hopper-v1.dbc": ODRIVE_DBC})
    prof = load_profile(p)
    t = np.arange(1000) * 0.002
    w = 2 * np.pi * 1.5
    rev = 0.3 * np.sin(w * t)
    rows = {
        "Hip_Get_Encoder_Estimates": [
            (ti, {"Pos_Estimate": r}) for ti, r in zip(t, rev, strict=True)
        ]
    }
    c = frames_to_telemetry(_cantools_frames(prof, rows), prof).columns
    truth = 2 * np.pi * 0.3 * w * np.cos(w * t) / 2.0  # d/dt of the leg angle (2:1 belt)
    np.testing.assert_allclose(c["theta1dot_radps"][20:-20], truth[20:-20], atol=2e-3)


def two_dbc_profile(folder: Path) -> Path:
    """The ODrive hopper with the boom board's DBC kept apart from the ODrives' (two files)."""
    lines = ODRIVE_DBC.splitlines()
    i0 = next(i for i, s in enumerate(lines) if s.startswith("BO_ 16 "))
    head = "\n".join(lines[: next(i for i, s in enumerate(lines) if s.startswith("BO_ "))])
    boom = head + "\n\n" + "\n".join(lines[i0 : i0 + 4]) + "\n"
    motors = "\n".join(lines[:i0] + [s for s in lines[i0 + 4 :] if "BO_ 16 " not in s]) + "\n"
    toml = ODRIVE_TOML.replace('dbc = "odrive-hopper-v1.dbc"', 'dbc = ["motors.dbc", "boom.dbc"]')
    return _write(folder, toml, {"motors.dbc": motors, "boom.dbc": boom})


def test_several_dbc_files_decode_as_one(tmp_path):
    """The boom board's DBC kept apart from the ODrives': the same telemetry as one file."""
    p = two_dbc_profile(tmp_path)
    two, one = load_profile(p), load_profile("odrive-hopper-v1")
    assert [d.name for d in two.dbc_paths] == ["motors.dbc", "boom.dbc"]
    t = np.arange(50) * 0.002
    rows = {"BoomEncoders": [(ti, {"yaw": 5, "elevation": 7, "pitch": 9}) for ti in t]}
    a = frames_to_telemetry(_cantools_frames(one, rows), one).columns
    b = frames_to_telemetry(_cantools_frames(two, rows), two).columns
    assert np.array_equal(a["x_m"], b["x_m"]) and np.array_equal(a["phi1_rad"], b["phi1_rad"])


def test_profile_check_shows_rates_and_what_is_missing(tmp_path):
    prof = load_profile("odrive-hopper-v1")
    t = np.arange(200) * 0.002
    rows = {
        "BoomEncoders": [(ti, {"yaw": 0, "elevation": 0, "pitch": 0}) for ti in t],
        "Hip_Get_Encoder_Estimates": [(ti, {"Pos_Estimate": 0.0}) for ti in t],
        "Hip_Get_Iq": [(ti, {"Iq_Measured": 0.0}) for ti in t[::2]],
    }
    fb = _cantools_frames(prof, rows)
    log = tmp_path / "run.log"
    with log.open("w") as f:
        for ti, i, d, n in zip(fb.t, fb.arb_id, fb.data, fb.dlc, strict=True):
            f.write(f"({1e9 + ti:.6f}) can0 {int(i):03X}#{bytes(d[:n]).hex().upper()}\n")
    r = subprocess.run(
        [sys.executable, "-m", "jerboa_lab", "profile", "--check", "odrive-hopper-v1", str(log)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 1, r.stderr
    assert "motors.tail.position (Tail_Get_Encoder_Estimates 0x049)" in r.stderr
    rate = {ln.split()[0]: float(ln.split()[5]) for ln in r.stdout.splitlines()[2:]
            if ln.startswith("  motors.hip.")}  # fmt: skip
    assert rate["motors.hip.position"] == pytest.approx(500.0, rel=1e-3)
    assert rate["motors.hip.current"] == pytest.approx(250.0, rel=1e-3)
    assert "lacks (required): motors.tail.position" in r.stdout


def test_the_tutorial_profile_files_are_the_packaged_ones():
    """docs/describe-your-robot.md quotes the profile it builds: it must be the shipped one."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "describe-your-robot.md").read_text()
    for line in ODRIVE_TOML.splitlines():
        if re.match(r"^(position|velocity|current|gear_ratio|direction|yaw|leg_angle) ", line):
            assert line.split("#")[0].strip() in doc, line


def test_sim_emits_any_profiles_frames(tmp_path):
    """``jerboa-lab sim --profile odrive-hopper-v1.toml``: the simulated hopper's candump holds
    the ODrive hopper's frames, and the strides come out of it."""
    import jerboa_lab
    from jerboa_lab.analysis.strides import analyze
    from jerboa_lab.cli import main

    log = tmp_path / "hop.log"
    toml = str(DATA_DIR / "odrive-hopper-v1.toml")
    args = ["sim", "--profile", toml, "--body", "point-mass", "--duration", "2", "-o", str(log)]
    assert main([*args, "--no-progress"]) == 0
    ids = {int(line.split()[2].split("#")[0], 16) for line in log.read_text().splitlines()}
    prof = load_profile(toml)
    assert ids == {lay.frame_id for lay in prof.codec.messages.values() if lay.cycle_time_s}
    tel = jerboa_lab.load(log, profile=prof)
    assert tel["valid"].mean() > 0.99
    assert len(analyze(tel).table) >= 4


def test_a_modular_float_encoder_is_unwrapped(tmp_path):
    """An encoder reporting turns modulo 1 (float32): ``wrap = true, modulus = 1.0``."""
    toml = ODRIVE_TOML.replace(
        'position = { signal = "Hip_Get_Encoder_Estimates.Pos_Estimate", unit = "rev" }',
        'position = { signal = "Hip_Get_Encoder_Estimates.Pos_Estimate", unit = "rev", '
        "wrap = true, modulus = 1.0 }",
    )
    p = _write(tmp_path, toml, {"odrive-hopper-v1.dbc": ODRIVE_DBC})
    prof = load_profile(p)
    t = np.arange(800) * 0.002
    rev = 0.8 * t + 0.9  # 1.5 turns of the motor, passing 1.0 and 2.0
    rows = {
        "Hip_Get_Encoder_Estimates": [
            (ti, {"Pos_Estimate": r % 1.0}) for ti, r in zip(t, rev, strict=True)
        ]
    }
    c = frames_to_telemetry(_cantools_frames(prof, rows), prof).columns
    # the first frame (0.9 turns) fixes the turn; then 2 pi rev / 2 through the belt
    np.testing.assert_allclose(c["theta1_rad"], np.pi * rev[: len(c["t_s"])], atol=1e-5)
    bad = toml.replace(", modulus = 1.0 }", " }")
    with pytest.raises(ProfileError, match="motors.hip.position.modulus: a float signal wraps"):
        load_profile(_write(tmp_path, bad, {"odrive-hopper-v1.dbc": ODRIVE_DBC}))
