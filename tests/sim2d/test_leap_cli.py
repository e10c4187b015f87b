"""``jerboa-lab sim --leap-at T [--leap RAD]``: the paper's one-shot leap, scheduled.

At T the robot gets GainSet leap; the firmware adds it to the next touchdown angle and spends
it there. The stride after T lands steeper and flies higher than the strides before, and the
leap is gone one stride later. Checked on the ground truth and on the robot's own frames run
through the analysis pipeline a real log goes through.
"""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.analysis.strides import analyze
from jerboa_lab.cli import main
from jerboa_lab.errors import ConfigError
from jerboa_lab.ingest.mcap import read_recording
from jerboa_lab.model.convert import frames_to_telemetry
from jerboa_lab.model.profile import load_profile
from jerboa_lab.sim2d.tofile import load_ground_truth

T0 = 1_765_000_000.0
ARGS = ["sim", "--body", "point-mass", "--duration", "6", "--seed", "3", "--noise", "0",
        "--start-time", str(T0), "--no-progress"]  # fmt: skip


@pytest.fixture(scope="module")
def profile():
    return load_profile()


@pytest.fixture(scope="module")
def leap_run(tmp_path_factory):
    """A plain run (to find a mid-stance time T after the start-up transient), then the same
    run with the leap sent at T: identical up to T, so the strides before T are the baseline."""
    d = tmp_path_factory.mktemp("leap")
    assert main([*ARGS, "-o", str(d / "plain.mcap")]) == 0
    plain = load_ground_truth(d / "plain.mcap")["strides"]
    s0 = plain[plain.t_td > 3.5].iloc[0]
    t_leap = float(0.5 * (s0.t_td + s0.t_lo))
    out = d / "leap.mcap"
    assert main([*ARGS, "--leap-at", f"{t_leap:.4f}", "--leap", "0.05", "-o", str(out)]) == 0
    return out, t_leap


def test_the_stride_after_t_flies_higher_then_the_leap_is_spent(leap_run, profile) -> None:
    out, t_leap = leap_run
    st = load_ground_truth(out)["strides"].reset_index(drop=True)
    k = int(np.argmax(st.t_td.to_numpy() > t_leap))  # the first TD after the leap is sent
    before, leap, after = st.iloc[k - 3 : k], st.iloc[k], st.iloc[k + 1]
    rest = profile.robot.leg_length_m
    hop_before = before.apex_z.mean() - rest
    assert (before.gain_leap == 0).all() and leap.gain_leap == pytest.approx(0.05)
    assert after.gain_leap == 0.0  # one stride only: the firmware reset it at that touchdown
    assert leap.beta_td > before.beta_td.mean() + 0.03  # the extra 0.05 rad TD angle
    assert leap.apex_z - rest > 1.15 * hop_before  # higher apex on the stride after T
    assert leap.speed_mean < 0.8 * before.speed_mean.mean()  # forward speed traded for height
    assert before.apex_z.std() < 0.25 * (leap.apex_z - before.apex_z.mean())  # not noise


def test_the_analysis_of_the_frames_sees_the_same_leap(leap_run, profile) -> None:
    out, t_leap = leap_run
    tel = frames_to_telemetry(read_recording(out).frames, profile)
    st = analyze(tel, profile).table
    st = st[st.valid].reset_index(drop=True)
    k = int(np.argmax(st.t_td.to_numpy() > t_leap))
    rest = profile.robot.leg_length_m
    hop_before = st.apex_z.iloc[k - 3 : k].mean() - rest
    assert st.apex_z.iloc[k] - rest > 1.15 * hop_before
    assert st.gain_leap.iloc[k] == pytest.approx(0.05) and st.gain_leap.iloc[k + 1] == 0.0


def test_leap_options_are_checked(tmp_path, capsys) -> None:
    from jerboa_lab.cli import main as cli

    bad = [
        ["--leap-at", "7", "-o", str(tmp_path / "a.mcap")],  # after the end of the 6 s run
        ["--leap-at", "-1", "-o", str(tmp_path / "b.mcap")],
        ["--leap", "0.05", "-o", str(tmp_path / "c.mcap")],  # an angle without a time
        ["--leap-at", "2", "--leap", "0", "-o", str(tmp_path / "d.mcap")],
        ["--leap-at", "2"],  # live: the panel's button does it
    ]
    for extra in bad:
        assert cli([*ARGS, *extra]) != 0, extra
        assert not any(tmp_path.iterdir())
    err = capsys.readouterr().err
    assert "--leap-at" in err and "--leap" in err
    from argparse import Namespace

    from jerboa_lab.cli.sim import parse_leap

    with pytest.raises(ConfigError):
        parse_leap(Namespace(leap_at=[1.0], leap=float("nan"), duration=None), load_profile())
    # above the bound: clamped as the controller would, with a warning
    times, rad = parse_leap(Namespace(leap_at=[2.0, 1.0], leap=0.2, duration=None), load_profile())
    assert times == (1.0, 2.0) and rad == load_profile().gains["leap"].max
    assert "clamped" in capsys.readouterr().err
