"""The analysis against sim2d ground truth, through the robot's CAN frames and the lead's
frames_to_telemetry: sensor noise, DBC quantisation and 1% dropped frames, with and without the
robot's ControllerState frames."""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.analysis.segment import SegmentParams
from jerboa_lab.analysis.strides import analyze
from jerboa_lab.model.profile import load_profile
from tests.analysis.simdata import match, sim_log

pytestmark = pytest.mark.slow

BODIES = ["vertical", "point-mass", "planar"]


# (profile, ControllerState frames kept): the Jerboa with and without its controller's reports,
# and the tutorial's ODrive hopper (docs/describe-your-robot.md), whose controller reports none:
# float32 turns through a 2:1 belt, current in another frame, no counters, big-endian boom counts.
PROFILES = [
    pytest.param("jerboa-boom-v1", True, id="with-state"),
    pytest.param("jerboa-boom-v1", False, id="no-state"),
    pytest.param("odrive-hopper-v1", False, id="odrive-hopper"),
]


@pytest.mark.parametrize("profile,state_frames", PROFILES)
@pytest.mark.parametrize("body", BODIES)
def test_strides_match_ground_truth(body: str, profile: str, state_frames: bool) -> None:
    """Every profile passes the same stride-by-stride comparison with the same thresholds."""
    log = sim_log(body, state_frames=state_frames, profile=profile)
    gt = log.truth
    assert len(gt) >= 3, f"the simulator produced only {len(gt)} strides for {body}"
    # The simulator counterweights the chassis so the whole robot's CoM sits at the hip with the
    # tail level: the body CoM is ~20 mm ahead of the hip, which the default profile does not say.
    params = SegmentParams.from_profile(
        load_profile(profile), com_body=tuple(log.run.params.com_offset_m)
    )
    tab = analyze(log.tel, params=params).table
    i, j = match(tab, gt)
    assert len(i) == len(tab), "spurious strides"
    assert len(j) == len(gt) and len(set(j)) == len(j), "missed strides"
    m, g = tab.iloc[i].reset_index(drop=True), gt.iloc[j].reset_index(drop=True)

    def med(a, b) -> float:
        return float(np.nanmedian(np.abs(m[a].to_numpy() - g[b].to_numpy())))

    assert med("t_td", "t_td") <= 1e-3
    assert med("t_lo", "t_lo") <= 2e-3
    assert med("t_lo", "t_lo_force") <= 1e-3  # the leg force's own zero crossing
    # kappa against the hip's radial velocity at LO (see simdata: the simulator's w_rad_lo
    # interpolates theta2dot across the toe's post-LO jump)
    assert med("kappa", "kappa_hip") <= 0.01
    assert med("kappa", "kappa") <= 0.015  # the simulator's own: its LO is a physics step early
    assert float(np.nanmedian(np.abs(m["w_rad"] / g["w_rad"] - 1))) <= 0.02
    assert med("w_tan", "w_tan") <= 0.01
    assert med("beta_td", "beta_td") <= 0.01
    assert med("apex_z", "apex_z") <= 0.002
    assert med("speed_mean", "speed_mean") <= 0.01
    assert med("a1_td", "a1_td") <= 1e-3 and med("a2_td", "a2_td") <= 1e-3
    assert m["body"].eq(body).all() if state_frames else True
    # the robot's own events are compared when it reports them, and only then
    assert m["td_robot_dt"].notna().all() == state_frames
    clean = g["reason"].isin(["", "slip"])  # sim 'slip': the toe slides once the force is ~0
    assert m.loc[clean, "valid"].all(), m.loc[clean & ~m["valid"], "reason"].tolist()


def test_point_mass_leg_rate_constant_in_stance() -> None:
    """Paper: on the point-mass body theta1 barely accelerates in stance (the hip servo is off)."""
    log = sim_log("point-mass")
    a = analyze(log.tel)
    c = log.tel.columns
    ts = c["theta1_rad"] + c["phi1_rad"]
    ev = a.events
    rel = []
    for k0, k1 in zip(ev.td["k"][:-1] + 3, ev.lo["k"][:-1] - 2, strict=True):
        t = c["t_s"][k0:k1]
        p = np.polyfit(t - t[0], ts[k0:k1], 2)
        mean_rate = (ts[k1] - ts[k0]) / (c["t_s"][k1] - c["t_s"][k0])
        rel.append(abs(2 * p[0] * (t[-1] - t[0])) / abs(mean_rate))
    # the change of angular rate over stance is small against the rate itself
    assert np.median(rel) < 0.5


def test_robot_events_mode() -> None:
    log = sim_log("point-mass")
    kin = analyze(log.tel).table
    rob = analyze(log.tel, events="robot").table
    assert abs(len(rob) - len(kin)) <= 1
    i, j = match(rob, kin, tol=0.02)
    assert len(i) >= len(kin) - 1
    np.testing.assert_allclose(
        rob["t_td"].to_numpy()[i], kin["t_td_robot"].to_numpy()[j], atol=1e-9
    )


def test_planar_recording_declares_its_counterweight(tmp_path) -> None:
    """A simulated planar MCAP says where its body CoM is; with that, the flights are ballistic."""
    import jerboa_lab
    from jerboa_lab.cli import main

    p = tmp_path / "planar.mcap"
    assert main(["sim", "--body", "planar", "--duration", "1.5", "-o", str(p)]) == 0
    tel = jerboa_lab.load(p)
    a = analyze(tel)
    assert a.events.params.com_body[0] > 0.01  # from jerboa.session.com_offset_m
    assert len(a.table) >= 2
    assert (a.table["flight_rms"] < 0.0005).all()
    wrong = analyze(tel, params=SegmentParams.from_profile(load_profile()))
    assert wrong.table["flight_rms"].mean() > 1.3 * a.table["flight_rms"].mean()


@pytest.mark.parametrize("body", ["point-mass", "planar"])
def test_shape_grows_in_stance_and_decays_in_flight(body: str) -> None:
    """Paper: the pump destabilises shape in stance; shape control restores it in flight."""
    log = sim_log(body)
    params = SegmentParams.from_profile(load_profile(), com_body=tuple(log.run.params.com_offset_m))
    tab = analyze(log.tel, params=params).table
    # deviations from where flight control settles shape (the controller's set point need not
    # be a2 = 0: the tail's rest angle)
    a_td, a_lo = tab["a2_td"].to_numpy(), tab["a2_lo"].to_numpy()
    a_star = np.median(a_td)
    a_td, a_lo = a_td - a_star, a_lo - a_star
    grow = np.abs(a_lo) > np.abs(a_td)
    decay = np.abs(a_td[1:]) < np.abs(a_lo[:-1])
    assert grow.mean() >= 0.75 and decay.mean() >= 0.75


def test_gain_and_speed_changes() -> None:
    """Strides straddling a gain change are flagged like the simulator's; the transient strides
    after the change keep their accuracy and carry the new gains."""
    sched = ((3.0, "k_t", 10.0), (6.0, "xdot_star", 0.0))  # both inside the profile's bounds
    log = sim_log("point-mass", seed=4, duration_s=10.0, schedule=sched)
    tab = analyze(log.tel).table
    gt = log.truth
    i, j = match(tab, gt)
    assert len(i) == len(tab) == len(gt)
    m, g = tab.iloc[i].reset_index(drop=True), gt.iloc[j].reset_index(drop=True)
    mine = m["reason"].str.contains("gain_change")
    theirs = g["reason"].str.contains("gain_change")
    assert mine.sum() == 2 and (mine == theirs).all()
    after = (m["t_td"] > 3.0).to_numpy()
    err = np.abs(m["kappa"] - g["kappa_hip"]).to_numpy()
    assert np.median(err[after]) <= 0.01
    assert (m.loc[m["t_td"] > 3.2, "gain_k_t"] == 10.0).all()
    assert (m.loc[m["t_td"] > 6.2, "gain_xdot_star"].round(3) == 0.0).all()
    # the robot slows down towards the new target speed (0.3 -> 0 m/s)
    assert (
        m.loc[m["t_td"] > 8.0, "speed_mean"].mean()
        < m.loc[m["t_td"] < 6.0, "speed_mean"].mean() - 0.1
    )
