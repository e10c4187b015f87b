"""``jerboa-lab calibrate`` on a profile other than the Jerboa's: the ODrive hopper (float32 turns,
a 2:1 belt on the hip, a mirrored tail motor, boom angles as 14-bit counts).

Ground truth: with the zeros calibrate writes for known fixture angles, the same still log must
read exactly those angles, through the belt and the direction.
"""

from __future__ import annotations

import numpy as np
import pytest

import jerboa_lab
from jerboa_lab.model.profile import load_profile
from tests.cli.conftest import T0, run_cli

KNOWN = {"hip": 0.3, "tail": -0.2, "yaw": 0.5, "elevation": 0.05, "pitch": -0.1}
COLUMNS = {
    "hip": "theta1_rad",
    "tail": "phi2_rad",
    "yaw": "yaw_rad",
    "elevation": "elevation_rad",
    "pitch": "phi1_rad",
}


@pytest.fixture(scope="module")
def still_log(tmp_path_factory):
    from jerboa_lab.cli import main

    log = tmp_path_factory.mktemp("od-still") / "still.log"
    rc = main(["sim", "--profile", "odrive-hopper-v1", "--still", "--duration", "2",
               "--noise", "0", "--start-time", str(T0), "-o", str(log), "--no-progress"])  # fmt: skip
    assert rc == 0
    return log


def test_calibrate_zeros_the_odrive_hoppers_mapped_encoders(still_log, tmp_path, capsys):
    base = load_profile("odrive-hopper-v1")
    assert base.motors["hip"].gear_ratio == 2.0 and base.motors["tail"].direction == -1
    out = tmp_path / "cal" / "hopper.toml"
    args = ["calibrate", "--profile", "odrive-hopper-v1", "--from", still_log, "-o", out,
            "--no-progress", *[a for k, v in KNOWN.items() for a in ("--angle", f"{k}={v}")]]  # fmt: skip
    code, text, err = run_cli(capsys, *args)
    assert code == 0, err
    assert (out.parent / "odrive-hopper-v1.dbc").exists()  # the DBC travels with it
    cal = load_profile(out)
    assert cal.robot == base.robot and cal.gains == base.gains and cal.lab == base.lab
    before = jerboa_lab.load(still_log, profile=base)
    after = jerboa_lab.load(still_log, profile=cal)
    for name, col in COLUMNS.items():
        assert np.nanmean(after[col]) == pytest.approx(KNOWN[name], abs=1e-5), name
    # the zeros are what the math says: encoder (rad, before the zero) - direction * gear * known
    hip, tail = base.motors["hip"], base.motors["tail"]
    enc_hip = np.nanmean(before["theta1_rad"]) * hip.gear_ratio / hip.direction
    assert cal.motors["hip"].zero_rad == pytest.approx(enc_hip - 2.0 * KNOWN["hip"], abs=1e-5)
    enc_tail = np.nanmean(before["phi2_rad"]) * tail.gear_ratio / tail.direction
    assert cal.motors["tail"].zero_rad == pytest.approx(enc_tail + KNOWN["tail"], abs=1e-5)
    for name in KNOWN:
        assert name in text  # the table lists every encoder of this profile


def test_calibrate_names_the_profiles_encoders_for_an_unknown_angle(still_log, tmp_path, capsys):
    code, _, err = run_cli(capsys, "calibrate", "--profile", "odrive-hopper-v1", "--from",
                           still_log, "-o", tmp_path / "x.toml", "--angle", "hip_left=0.1")  # fmt: skip
    assert code != 0 and "elevation, hip, pitch, tail, yaw" in err
    assert not (tmp_path / "x.toml").exists()
