"""One short run per experiment, checking the numbers its figure draws (not only the files)."""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.analysis.experiments import analyze
from tests.experiments.conftest import run_conditions


def _close(fig) -> None:
    import matplotlib.pyplot as plt

    plt.close(fig)


@pytest.mark.slow  # ~25 s: report's figure solves the loaded vertical cycle once per body
def test_composition_is_reports_figure_and_the_cycle_keeps_its_size(runs_dir, monkeypatch):
    from jerboa_lab.analysis import report

    recs = run_conditions("composition", runs_dir / "composition", duration_s=4.0, seeds=1)
    drawn = []
    real = report.composition_figure

    def spy(averages, profile=None, **kw):
        drawn.append(sorted(averages))
        return real(averages, profile, **kw)

    monkeypatch.setattr(report, "composition_figure", spy)
    res = analyze("composition", recs)
    _close(res.figure)
    assert drawn == [["planar", "point-mass", "vertical"]]  # report's own function drew it
    per = res.data["bodies"]
    assert all(v["n_strides"] == 5 for v in per.values())
    stance = np.array([v["stance_ms"] for v in per.values()])
    assert np.ptp(stance) < 0.15 * stance.mean()  # T_s roughly constant across bodies
    assert res.data["peak_chi_spread"] < 0.25  # the cycle keeps its size
    assert per["planar"]["a1_range"] < per["planar"]["a2_range"]  # pitch deflections small
    for v in per.values():  # shape: pushed away in stance, brought back in flight
        assert v["a2_flight_residual"] < 0.3 * v["a2_stance_push"]


def test_mbhop_zero_crossing_where_the_template_puts_it(runs_dir):
    recs = run_conditions("mbhop-contour", runs_dir / "mbhop", duration_s=6.0, seeds=2)
    res = analyze("mbhop-contour", recs)
    _close(res.figure)
    d = res.data
    assert d["n_pairs"] >= 20
    assert abs(d["beta0_data_rad"] - d["beta0_template_rad"]) < 0.03
    assert d["plane"][2] < 0  # a larger TD angle slows the robot down
    assert 0.3 * d["slope_template"] < d["slope_data"] < 1.7 * d["slope_template"]


def test_vertical_field_runs_from_inside_and_outside_reach_one_cycle(runs_dir):
    recs = run_conditions("vertical-field", runs_dir / "vertical", duration_s=5.0, seeds=2)
    res = analyze("vertical-field", recs)
    _close(res.figure)
    d = res.data
    lo, hi = sorted(d["start_rate_mps"])
    assert lo < d["template_rate_mps"] < hi  # one start below the cycle, one above
    rates = np.array(d["converged_rate_mps"])
    assert np.ptp(rates) < 0.05 * rates.mean()
    assert abs(rates.mean() - d["template_rate_mps"]) < 0.1 * d["template_rate_mps"]


def test_lighter_tail_swings_further_and_hops_as_high(runs_dir):
    recs = run_conditions("tail-mass", runs_dir / "tail", duration_s=4.0, seeds=1)
    res = analyze("tail-mass", recs)
    _close(res.figure)
    assert set(res.data["groups"]) == {"0.150", "0.100"}  # grouped by the files' metadata
    assert res.data["swing_ratio"] > 1.3
    assert abs(res.data["apex_above_td_change"]) < 0.1


def test_leap_raises_the_apex_at_a_larger_touchdown_angle(runs_dir):
    recs = run_conditions(
        "leap", runs_dir / "leap", duration_s=6.0, seeds=1, keep=lambda c: "default" in c.stem
    )
    res = analyze("leap", recs)
    _close(res.figure)
    d = res.data
    assert d["n_leaps"] == 1
    assert d["apex_above_td_gain"][0] > 0.1
    assert d["beta_increase_rad"][0] > 0.03  # close to the 0.05 rad leap
    assert d["speed_change_mps"][0] < 0  # at the cost of speed


def test_point_mass_hops_20_strides_at_the_commanded_speed(runs_dir):
    recs = run_conditions(
        "speed-control", runs_dir / "speed", duration_s=7.0, seeds=1,
        keep=lambda c: "+0.15" in c.stem,
    )  # fmt: skip
    res = analyze("speed-control", recs)
    _close(res.figure)
    (run,) = res.data["runs"]
    assert run["target_mps"] == pytest.approx(0.15)  # read back from the gain reports
    assert run["strides"] >= 20 and not run["fell"]
    assert abs(run["converged_mps"] - 0.15) < 0.05


def test_planar_body_fails_within_strides_point_mass_does_not(runs_dir):
    recs = run_conditions("planar-failure", runs_dir / "planar", duration_s=4.0, seeds=3)
    res = analyze("planar-failure", recs)
    _close(res.figure)
    planar, pm = res.data["bodies"]["planar"], res.data["bodies"]["point-mass"]
    assert all(planar["fell"]) and len(planar["fell"]) == 3
    assert all(4 <= n <= 20 for n in planar["strides"])
    assert not any(pm["fell"]) and min(pm["strides"]) > max(planar["strides"])


def test_hanging_recovers_the_sims_true_inertia_ratio(runs_dir):
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.sim2d.params import SimParams

    recs = run_conditions("hanging", runs_dir / "hang", duration_s=3.0, seeds=1)
    res = analyze("hanging", recs)
    _close(res.figure)
    prof = load_profile()
    p = SimParams.from_profile(prof, "planar")  # i_b about the hip, the counterbalanced CoM
    truth = p.body_inertia_hip_kgm2 / (
        p.tail_mass_kg * p.tail_length_m**2 + p.tail_own_inertia_kgm2
    )
    assert res.data["truth"] == [pytest.approx(truth)]
    assert abs(res.data["ratio"][0] - truth) < 0.02 * truth
    assert res.data["stillness"][0] < 0.05
