"""Closed-loop behaviour of the simulated robot, scored on the simulator's own ground truth.

These are the issue's "done means" experiments; each runs tens of simulated seconds (slow).
"""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.model.profile import load_profile
from jerboa_lab.model.strides import STRIDE_COLUMNS
from jerboa_lab.sim2d.headless import predict_stride, simulate
from jerboa_lab.sim2d.model import TrueState

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def profile():
    return load_profile()


SEEDS = range(5)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("target", [None, 0.2, 0.25])
def test_point_mass_holds_speed(profile, seed, target):
    """At the default gains, for the default xdot* (0.3 m/s, the bound), 0.2 and 0.25 m/s, seeds 0-4:
    every stride after the first 5 within 10 % of the target, and the toe never slips."""
    if target is None:
        target = profile.gains["xdot_star"].default
    run = simulate(profile, "point-mass", n_strides=32, seed=seed, gains={"xdot_star": target})
    st = run.strides
    assert run.fell_at is None and len(st) >= 30
    assert list(st.columns[: len(STRIDE_COLUMNS)]) == list(STRIDE_COLUMNS)
    speed = st.speed_mean.to_numpy()[5:]
    assert np.all(np.abs(speed / target - 1) < 0.10), speed
    assert not [t for k, t in run.events if k == "slip"]


def test_point_mass_retargeting(profile):
    """Changing xdot* on the fly (GainSet) changes the speed accordingly."""
    run2 = simulate(profile, "point-mass", duration_s=14.0, gain_schedule=[(5.0, "xdot_star", 0.2)])
    st2 = run2.strides
    before = st2.speed_mean[(st2.t_td > 2.0) & (st2.t_td < 5.0)].mean()
    after = st2.speed_mean[st2.t_td > 9.0].mean()
    assert run2.fell_at is None
    assert before == pytest.approx(0.3, rel=0.10) and after == pytest.approx(0.2, rel=0.10)


def test_vertical_limit_cycle_and_apex_rises_with_k_t(profile):
    apexes = []
    for k_t in (6.0, 7.0, 8.0, 10.0, 12.0):
        # k_t beyond the profile's bounds too (unclamped): the pump's law, not the envelope
        run = simulate(profile, "vertical", n_strides=16, gains={"k_t": k_t}, clamp_gains=False)
        st = run.strides
        assert run.fell_at is None and len(st) >= 15
        tail = st.apex_z.to_numpy()[-6:]
        assert np.ptp(tail) < 0.1 * (tail.mean() - 0.105) + 5e-4  # converged: a limit cycle
        apexes.append(tail.mean())
    assert np.all(np.diff(apexes) > 0), apexes


@pytest.fixture(scope="module")
def tail_runs(profile):
    """Vertical body at the default gains with a 100 g and a 150 g tail: (swing, apex) each."""
    out = {}
    for m_t in (0.100, 0.150):
        run = simulate(profile, "vertical", n_strides=14, tail_mass_kg=m_t)
        assert run.fell_at is None
        st = run.strides.iloc[6:]
        out[m_t] = (st.tail_swing.mean(), st.apex_z.mean())
    return out


def test_lighter_tail_swings_further_hop_height_unchanged(tail_runs):
    (swing_l, apex_l), (swing_h, apex_h) = tail_runs[0.100], tail_runs[0.150]
    assert swing_l > 1.3 * swing_h
    assert abs(apex_l - apex_h) < 0.10 * apex_h  # apex height of the hip above the ground


def test_lighter_tail_flight_height_within_10_percent(tail_runs):
    """The flight height above touchdown too: with the paper's feed-forward pump the force on
    the leg spring follows the commanded torque whatever the tail's mass (docs/sim2d.md)."""
    rest = 0.105
    (_, apex_l), (_, apex_h) = tail_runs[0.100], tail_runs[0.150]
    assert abs((apex_l - rest) - (apex_h - rest)) < 0.10 * (apex_h - rest)


def test_leap_raises_the_next_apex_and_slows(profile):
    # the leap goes in mid-stance (the run is deterministic up to it), so that the hip servo has
    # the whole next flight to reach the larger angle: a leap sent just before a touchdown is
    # spent at once, with the leg still on its way. At k_t = 8, the lower hop of the paper-like
    # operating point (below the profile's bounds now, run unclamped): at the default k_t = 9 the
    # hop is twice as high and the same 0.05 rad adds the same ~5 mm, +26 % (docs/sim2d.md)
    low = {"k_t": 8.0}
    plain = simulate(profile, "point-mass", duration_s=6.0, gains=low, clamp_gains=False).strides
    s0 = plain[plain.t_td > 5.0].iloc[0]
    t_leap = 0.5 * (s0.t_td + s0.t_lo)
    run = simulate(
        profile, "point-mass", duration_s=8.0, leap_at=[t_leap], leap_rad=0.05, gains=low,
        clamp_gains=False,
    )  # fmt: skip
    st = run.strides
    assert run.fell_at is None
    k = int(np.argmax(st.t_td.to_numpy() > t_leap))  # the first TD after the leap command
    before = st.iloc[k - 3 : k]
    leap = st.iloc[k]
    assert leap.gain_leap == pytest.approx(0.05)
    assert leap.beta_td > before.beta_td.mean() + 0.03
    hop_before = before.apex_z.mean() - 0.105
    assert leap.apex_z - 0.105 >= 1.3 * hop_before
    assert leap.speed_mean < before.speed_mean.mean()
    assert st.iloc[k + 1].gain_leap == 0.0  # one shot


def test_planar_hops_100_strides(profile):
    """At the profile's default gains, the same ones as on the other bodies."""
    run = simulate(profile, "planar", n_strides=100, max_duration_s=40)
    st = run.strides
    assert run.fell_at is None and len(st) >= 100
    target = profile.gains["xdot_star"].default
    assert st.speed_mean[5:].mean() == pytest.approx(target, rel=0.1)
    assert np.abs(run.truth["phi1"]).max() < 0.6  # pitch stays bounded
    assert sum(k == "slip" for k, _ in run.events) <= 5  # and the toe holds


AFT_COM_M = -0.011
"""The named aft CoM (docs/sim2d.md, 'CoM aft of the hip'): the whole robot's CoM 11 mm aft of
the hip, tail level, with the pitch graph gain at its lower bound."""


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_planar_with_com_aft_fails_after_about_10_strides(profile, seed):
    """Like the paper's planar robot (about 10 strides before failing, CoM aft of the hip): the
    robot's CoM 11 mm aft and k_g at its lower bound fails after 5 to 20 strides on every seed
    (measured: 7 on each of seeds 0-3; 8-13 with the earlier t_s = 0.097, so the band allows the
    paper's "about 10" and that spread either way), and what ends it is
    the pitch: the touchdown pitch swings grow until the body pitches nose-down past 0.35 rad
    (the counterbalanced robot at the same gains hops on: test_envelope)."""
    from jerboa_lab.sim2d.envelope import _overrides

    gains = {"k_g": profile.gains["k_g"].min}
    _, over = _overrides(profile, {"com_x_m": AFT_COM_M})
    run = simulate(profile, "planar", duration_s=20.0, seed=seed, gains=gains, **over)
    assert run.params.robot_com_offset_m[0] == pytest.approx(AFT_COM_M, abs=1e-9)
    assert run.fell_at is not None and 5 <= len(run.strides) <= 20
    td_pitch = np.interp(run.strides.t_td, run.t, run.truth["phi1"])
    early, late = np.abs(td_pitch[:3]).max(), np.abs(td_pitch[3:]).max()
    assert late > early + 0.05  # the pitch error grows from stride to stride
    assert run.truth["phi1"][-1] < -0.35  # and the body falls nose-down


def test_planar_with_the_com_over_the_hip_hops_at_the_same_gains(profile):
    run = simulate(profile, "planar", duration_s=20.0, gains={"k_g": profile.gains["k_g"].min})
    assert run.fell_at is None and len(run.strides) > 70


def test_predict_stride_from_a_touchdown_state(profile):
    run = simulate(profile, "point-mass", n_strides=8)
    st = run.strides
    row = st.iloc[6]
    i = int(np.searchsorted(run.t, row.t_td))
    state = TrueState(**{f: run.truth[f][i] for f in run.truth})
    pred = predict_stride(profile, state, run.gains, "point-mass")
    assert len(pred.strides) == 1
    p = pred.strides.iloc[0]
    assert p.stance_s == pytest.approx(row.stance_s, rel=0.1)
    assert p.apex_z == pytest.approx(row.apex_z, abs=0.004)
