"""Estimates that refuse when they cannot hold; a still simulated robot to calibrate from; gains
at start from the recording's metadata; the library code the commands call."""

from __future__ import annotations

import json

import numpy as np
import pytest

import jerboa_lab
from jerboa_lab.errors import PreconditionError
from jerboa_lab.ingest.canlog import write_log
from jerboa_lab.model.profile import GAIN_NAMES, MOTORS, load_profile
from tests.cli.conftest import T0, run_cli
from tests.ingest.test_cli_ingest import robot_frames


def test_calibrate_refuses_a_window_too_short(profile, tmp_path, capsys) -> None:
    """0.2 s of a still robot: too little to average; today a calibration is written."""
    write_log(tmp_path / "fixture.log", robot_frames(profile, 2.0))
    out = tmp_path / "c.toml"
    code, _, err = run_cli(capsys, "calibrate", "--from", tmp_path / "fixture.log", "--stop", "0.2",
                           "-o", out, "--no-progress")  # fmt: skip
    assert code == 1 and "too short" in err and "span_s" not in err
    assert "needs >= 0.5 s" in err and not out.exists()


def test_check_still_names_the_figure_that_failed(profile) -> None:
    from jerboa_lab.analysis.calibration import Encoder, check_still

    enc = {m: Encoder(m, 0.1, 1e-4, 1000, 2.0) for m in MOTORS}
    check_still(enc, 0.005)  # still and long enough: accepted
    enc["tail_b"] = Encoder("tail_b", 0.1, 0.02, 1000, 2.0)
    with pytest.raises(PreconditionError) as e:
        check_still(enc, 0.005)
    assert e.value.figure == "tail_b peak-to-peak rad" and e.value.value == pytest.approx(0.02)
    assert "--" not in str(e.value)  # a library message names no CLI flag


def test_the_calibration_math_is_library_code(profile) -> None:
    """zero = mean(encoder) - direction * known: the fixture then reads its known angles."""
    from jerboa_lab.analysis.calibration import encoder_means, zero_offsets

    raw = {"hip_left": 0.31, "hip_right": -0.22, "tail_a": 1.05, "tail_b": -2.9}
    enc = encoder_means(robot_frames(profile, 1.0, positions=raw), profile)
    zeros = zero_offsets(enc, profile, {"tail_a": -0.5})
    for m in MOTORS:
        known = -0.5 if m == "tail_a" else 0.0
        d = profile.motors[m].direction
        assert d * (raw[m] - zeros[m]) == pytest.approx(known, abs=1e-3)


@pytest.mark.slow
def test_sim_still_is_a_log_calibrate_accepts(tmp_path, capsys) -> None:
    """A disarmed robot left to come to rest on its boom: the encoders hold still, so calibrate
    accepts it; with the true pose as the known angles the zeros are the profile's own."""
    still = tmp_path / "still.mcap"
    code, _, err = run_cli(capsys, "sim", "--still", "--duration", "2", "--noise", "0",
                           "--start-time", T0, "-o", still, "--no-progress")  # fmt: skip
    assert code == 0, err
    from jerboa_lab.sim2d.tofile import load_ground_truth

    state = load_ground_truth(still)["state"]
    assert len(state) == pytest.approx(1000, abs=2)  # the 2 s after settling
    for col in ("phi1", "theta1", "phi2"):
        assert np.ptp(state[col]) < 0.005, col  # truly lying still
    code, _, err = run_cli(capsys, "calibrate", "--from", still, "-o", tmp_path / "s.toml",
                           "--no-progress")  # fmt: skip
    assert code == 0, err


def test_gains_at_start_come_from_the_metadata(tmp_path, capsys) -> None:
    """The robot reports its gains one at a time; before each first report the column held NaN
    (3.6 s at the start of every recording) although the metadata names the gains at start."""
    prof = load_profile()
    gains = {"k_t": prof.gains["k_t"].max, "k": prof.gains["k"].min}
    out = tmp_path / "g.mcap"
    code, _, err = run_cli(capsys, "sim", "--duration", "2", "--start-time", T0, "-o", out,
                           "--no-progress", *[a for g, v in gains.items()
                                              for a in ("--gain", f"{g}={v}")])  # fmt: skip
    assert code == 0, err
    tel = jerboa_lab.load(out)
    declared = json.loads(tel.meta.extra["recording_metadata"]["jerboa.session.gains"])
    for g in GAIN_NAMES:
        col = np.asarray(tel.columns[f"gain_{g}"])
        assert np.isfinite(col).all(), g
        assert col[0] == pytest.approx(declared[g], rel=1e-6)
        assert np.unique(col).size == 1  # no false change at the first report
    assert tel.columns["gain_k_t"][0] == pytest.approx(gains["k_t"], rel=1e-6)


def test_sim_to_file_is_library_code(tmp_path) -> None:
    """simulate_to_file and load_ground_truth are called without any command line."""
    from jerboa_lab.sim2d.canbus import BusOptions
    from jerboa_lab.sim2d.tofile import load_ground_truth, simulate_to_file

    out = tmp_path / "lib.log"
    s = simulate_to_file(out, load_profile(), "vertical", duration_s=1.0, gains={}, seed=3,
                         options=BusOptions(), overrides={}, t0_unix=T0)  # fmt: skip
    truth = load_ground_truth(out)
    assert s["frames"] > 4000 and truth["metadata"]["seed"] == 3
    assert len(truth["state"]) == 500  # 1 s of 500 Hz ticks
