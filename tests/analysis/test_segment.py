"""Segmentation and stride table against synthetic strides with exactly known events."""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.analysis.coords import from_leg_frame, leg_frame
from jerboa_lab.analysis.segment import SegmentParams, contact_hysteresis, find_contacts
from jerboa_lab.analysis.strides import analyze
from tests.analysis.synth import SynthSpec, generate


def _match(table, truth_td: np.ndarray, tol: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Indices (table row, truth stride) of strides whose TD times agree within ``tol``."""
    t = table["t_td"].to_numpy()
    j = np.clip(np.searchsorted(truth_td, t), 1, truth_td.size - 1)
    j = np.where(np.abs(truth_td[j - 1] - t) < np.abs(truth_td[j] - t), j - 1, j)
    ok = np.abs(truth_td[j] - t) < tol
    return np.flatnonzero(ok), j[ok]


@pytest.fixture(scope="module")
def noisy_run():
    return generate(SynthSpec(n_strides=14, drop_frac=0.01, noise_m=0.0003, seed=3))


def test_hysteresis_ignores_chatter() -> None:
    h = np.array([5, 1, -1, -2, 0.5, -3, -1, 2, 4, 5, 2.9, -1.6, -3], float) * 1e-3
    st = contact_hysteresis(h, on=0.0015, off=0.003)
    # enters at the first h < -1.5 mm, stays through the 0.5 mm blip, leaves only above 3 mm
    assert st.tolist() == [0, 0, 0, 1, 1, 1, 1, 1, 0, 0, 0, 1, 1]


def test_short_flight_merges_contacts() -> None:
    dt = 0.002
    h = np.full(200, 0.02)
    h[50:100] = -0.01
    h[103:150] = -0.01  # a 6 ms 'flight' (chatter), below min_flight_s
    s, e = find_contacts(h, dt, SegmentParams())
    assert s.tolist() == [50] and e.tolist() == [150]


def test_events_and_coordinates_match_truth(noisy_run) -> None:
    tr = noisy_run.truth
    tab = analyze(noisy_run.tel).table
    n_true = tr["t_lo"].size  # strides fully inside the log: TD, LO and next TD sampled
    rows, j = _match(tab, tr["t_td"])
    assert len(tab) == len(rows)  # no spurious strides
    assert len(tab) >= n_true - 1  # the last TD sits at the log's end
    assert tab["valid"].all(), tab["reason"].tolist()
    r = tab.iloc[rows]
    assert np.median(np.abs(r["t_td"].to_numpy() - tr["t_td"][j])) <= 1e-3
    assert np.median(np.abs(r["t_lo"].to_numpy() - tr["t_lo"][j])) <= 2e-3
    assert np.max(np.abs(r["t_td"].to_numpy() - tr["t_td"][j])) <= 1e-3
    assert np.median(np.abs(r["kappa"].to_numpy() - tr["kappa"][j])) <= 0.01
    np.testing.assert_allclose(r["w_rad"], tr["w_rad"][j], rtol=0.02)
    np.testing.assert_allclose(r["w_tan"], tr["w_tan"][j], atol=0.01)
    np.testing.assert_allclose(r["beta_td"], tr["beta_td"][j], atol=0.01)
    np.testing.assert_allclose(r["beta_lo"], tr["beta_lo"][j], atol=0.01)
    np.testing.assert_allclose(r["apex_z"], tr["apex_z"][j], atol=0.002)
    np.testing.assert_allclose(r["chi_lo"], tr["chi_lo"][j], atol=0.001)
    # the damped leg lifts off still compressed (about 9 mm here)
    assert (r["chi_lo"] > 0.005).all()
    # table internal consistency
    np.testing.assert_allclose(r["gamma"], r["beta_td"] - r["beta_lo"])
    np.testing.assert_allclose(r["stance_s"] + r["flight_s"], r["t_next_td"] - r["t_td"])


def test_hip_only_model_is_worse_with_a_swinging_tail(noisy_run) -> None:
    """The CoM model matters: treating the hip itself as ballistic misses the tail's reaction."""
    tr = noisy_run.truth
    hip = analyze(noisy_run.tel, params=SegmentParams(com_model=False)).table
    rows, j = _match(hip, tr["t_td"])
    err = np.median(np.abs(hip["apex_z"].to_numpy()[rows] - tr["apex_z"][j]))
    assert err > 0.002


def test_pure_rotation_when_stance_is_conservative() -> None:
    """No gravity and no damping in stance, fixed tail: kappa = 1, w_tan conserved and the
    reflected LO velocity is R(gamma - 2 beta) v (the MBHop map with kappa = 1)."""
    spec = SynthSpec(
        n_strides=6, damping=0.0, pump=0.0, stance_g=0.0, tail_amp=0.0, pitch_amp=0.0,
        noise_m=0.0001, z0=0.14,
    )  # fmt: skip
    run = generate(spec)
    tab = analyze(run.tel, params=SegmentParams(damping_ratio=0.0)).table
    assert len(tab) >= 5
    np.testing.assert_allclose(run.truth["kappa"], 1.0, atol=1e-6)  # the generator itself
    np.testing.assert_allclose(tab["kappa"], 1.0, atol=0.01)
    wt_lo, _ = leg_frame(run.truth["xdot_lo"], run.truth["zdot_lo"], run.truth["beta_lo"])
    np.testing.assert_allclose(wt_lo, run.truth["w_tan"], atol=1e-6)  # angular momentum
    # stance without gravity makes the hip's acceleration jump at LO, so LO is less sharp here
    np.testing.assert_allclose(tab["w_tan_lo"], tab["w_tan"], atol=0.015)
    v = np.stack([tab["xdot_td"], tab["zdot_td"]])
    rot = (tab["gamma"] - 2 * tab["beta_td"]).to_numpy()
    pred = np.stack(
        [np.cos(rot) * v[0] - np.sin(rot) * v[1], np.sin(rot) * v[0] + np.cos(rot) * v[1]]
    )
    meas = np.stack([tab["xdot_lo"], -tab["zdot_lo"]])
    np.testing.assert_allclose(meas, pred, atol=0.01)


def test_leg_frame_round_trip_and_signs() -> None:
    rng = np.random.default_rng(1)
    vx, vz, b = rng.normal(size=(3, 50))
    wt, wr = leg_frame(vx, vz, b)
    x2, z2 = from_leg_frame(wt, wr, b)
    np.testing.assert_allclose([x2, z2], [vx, vz], atol=1e-12)
    # falling straight down onto a vertical leg: purely radial, shortening
    wt, wr = leg_frame(np.array([0.0]), np.array([-1.0]), np.array([0.0]))
    assert wt[0] == pytest.approx(0.0) and wr[0] == pytest.approx(-1.0)
    # moving forward with the toe ahead (beta > 0) also shortens the leg
    _, wr = leg_frame(np.array([1.0]), np.array([0.0]), np.array([0.2]))
    assert wr[0] < 0


def test_invalid_strides_are_kept_and_labelled() -> None:
    run = generate(SynthSpec(n_strides=9, seed=5))
    base = analyze(run.tel).table
    tel = run.tel
    c = tel.columns
    t = c["t_s"]
    n_base = len(base)
    # a 30 ms gap in the flight of stride 2
    g0 = base["t_lo"][2] + 0.05
    gap = (t > g0) & (t < g0 + 0.03)
    for k in ("x_m", "z_m", "xdot_mps", "zdot_mps", "theta1_rad", "phi1_rad", "phi2_rad"):
        c[k] = np.where(gap, np.nan, c[k])
    c["valid"] = ~gap
    # an e-stop during stride 4, a gain change in the middle of stride 6
    c["mode"] = np.where((t > base["t_lo"][4]) & (t < base["t_lo"][4] + 0.01), 4, 2).astype(np.int8)
    c["gain_k_t"] = np.where(t < base["t_lo"][6], 8.0, 9.0)
    tab = analyze(tel).table
    assert len(tab) == n_base
    reasons = tab["reason"].tolist()
    assert "gap" in reasons[2] and "estop" in reasons[4] and "gain_change" in reasons[6]
    others = [i for i in range(n_base) if i not in (2, 4, 6)]
    assert tab["valid"].iloc[others].all(), reasons
    assert not tab["valid"].iloc[[2, 4, 6]].any()
    assert tab["gain_k_t"].iloc[5] == 8.0 and tab["gain_k_t"].iloc[-1] == 9.0
    # the other strides' numbers did not move
    np.testing.assert_allclose(tab["t_td"].iloc[others], base["t_td"].iloc[others], atol=1e-5)


@pytest.mark.parametrize("latency", [0.004])
def test_robot_mode_check_and_robot_events(latency: float) -> None:
    run = generate(SynthSpec(n_strides=8, seed=7))
    tr = run.truth
    c = run.tel.columns
    t = c["t_s"]
    mode = np.full(t.size, 2, np.int8)
    for a, b in zip(tr["t_td"][:-1], tr["t_lo"], strict=True):
        mode[(t >= a + latency) & (t < b + latency)] = 1
    c["mode"] = mode
    kin = analyze(run.tel).table
    # the robot reports TD `latency` late, quantised to the 2 ms grid
    dt = kin["td_robot_dt"].to_numpy()
    assert np.all(np.abs(dt - latency) <= 0.0021)
    rob = analyze(run.tel, events="robot").table
    assert len(rob) == len(kin)
    np.testing.assert_allclose(rob["t_td"], kin["t_td_robot"], atol=1e-9)
    # velocities at the robot's (late) TD still come from the flight fit: slightly faster falling
    assert (rob["zdot_td"] < kin["zdot_td"]).all()


def test_leg_fit_recovers_leg_model() -> None:
    from jerboa_lab.analysis.legfit import fit_leg

    run = generate(SynthSpec(n_strides=3, seed=2, noise_m=0.0001, pump=0.0, z0=0.25))
    wrong = SegmentParams(omega=26.0, damping_ratio=0.2)
    a = analyze(run.tel, params=wrong)
    leg = fit_leg(run.tel.columns, a.events)
    assert leg["omega_radps"] == pytest.approx(30.0, rel=0.03)
    assert leg["damping_ratio"] == pytest.approx(0.12, abs=0.03)


def test_trial_markers_label_strides() -> None:
    run = generate(SynthSpec(n_strides=8, seed=6))
    base = analyze(run.tel).table
    t0 = 1000.0
    run.tel.meta.t0_unix = t0
    t_td = base["t_td"].to_numpy()
    run.tel.meta.extra["events"] = [
        ("trial_start", {"t_unix": t0 + t_td[1] - 0.01, "label": "k_t 8"}),
        ("trial_stop", {"t_unix": t0 + t_td[3] + 0.01}),
        ("trial_start", {"t_unix": t0 + t_td[5] - 0.01, "label": ""}),
        ("note", {"t_unix": t0 + t_td[6], "text": "not a marker"}),
    ]
    tab = analyze(run.tel).table
    assert tab["trial_index"].tolist()[:7] == [-1, 0, 0, 0, -1, 1, 1]
    assert tab["trial"].tolist()[:7] == ["", "k_t 8", "k_t 8", "k_t 8", "", "trial 1", "trial 1"]


def test_heavy_noise_does_not_split_or_invent_strides() -> None:
    run = generate(SynthSpec(n_strides=10, noise_m=0.001, drop_frac=0.03, seed=8))
    tab = analyze(run.tel).table
    rows, j = _match(tab, run.truth["t_td"])
    assert len(rows) == len(tab) >= 9
    assert len(set(j)) == len(j)
    assert np.median(np.abs(tab["t_td"].to_numpy()[rows] - run.truth["t_td"][j])) <= 1e-3


def test_no_hopping_no_strides() -> None:
    from jerboa_lab.model.telemetry import COLUMNS, Telemetry, empty_column

    n = 1000
    for z in (0.09, 0.3):  # sitting on the leg; held in the air
        cols = {c.name: empty_column(c.name, n) for c in COLUMNS}
        cols["t_s"] = np.arange(n) * 0.002
        for k in ("x_m", "phi1_rad", "theta1_rad", "phi2_rad", "phi1dot_radps", "phi2dot_radps"):
            cols[k] = np.zeros(n)
        cols["z_m"] = np.full(n, z)
        tab = analyze(Telemetry(cols)).table
        assert len(tab) == 0 and "kappa" in tab
    assert len(analyze(Telemetry.empty()).table) == 0


def test_session_metadata_declares_tail_and_com() -> None:
    run = generate(SynthSpec(n_strides=4, seed=9))
    run.tel.meta.extra["recording_metadata"] = {
        "jerboa.session.tail_mass_kg": "0.1",
        "jerboa.session.com_offset_m": "[0.02, 0.0]",
        "jerboa.session.body": "planar",
    }
    a = analyze(run.tel)
    assert a.events.params.m_tail == 0.1 and a.events.params.com_body == (0.02, 0.0)
    np.testing.assert_allclose(a.m2[1, 1], 0.1 * 0.3**2)  # i_t = m_t rho_t^2
    np.testing.assert_allclose(a.m2[0, 0] - a.m2[0, 1], 0.758 * 0.15 * 0.3**2)  # i_b unchanged
    assert (a.table["body"] == "planar").all()
