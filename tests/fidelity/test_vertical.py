"""Props. 1-2 (vertical template) against the sim: cycle size and kappa*, docs/fidelity.md."""

from __future__ import annotations

import numpy as np
import pytest

from tests.fidelity.conftest import full_model, mean_ci, steady

RADIUS_REL_TOL = 0.05  # docs/fidelity.md, "Tolerances"
KAPPA_TOL = 0.02


@pytest.mark.parametrize("point", [(), (("k_t", 9.0),)], ids=["default", "k_t=9"])
def test_loaded_template_cycle_size_within_5_percent(profile, point) -> None:
    """|x|_TD = chidot_TD / omega: the corrected (loaded) vertical template against the sim's
    vertical body; the paper's template (no gravity, liftoff at chi = 0, light tail) misses it."""
    from jerboa_lab.templates import VerticalTemplate
    from jerboa_lab.templates.composition import LoadedVertical

    gains = profile.default_gains() | dict(point)
    tab = steady("vertical", point)
    measured, _ = mean_ci(-tab["w_rad"].to_numpy() / profile.leg.omega_radps)
    loaded = LoadedVertical.from_profile(profile, gains).radius_m
    assert loaded == pytest.approx(measured, rel=RADIUS_REL_TOL)
    paper = VerticalTemplate.from_profile(profile, gains).radius_m
    assert abs(paper - measured) > RADIUS_REL_TOL * measured  # why the correction exists


@pytest.mark.slow
@pytest.mark.parametrize("body", ["vertical", "point-mass", "planar"])
def test_full_model_fixed_points_match_the_hopping(body, profile) -> None:
    """The full model's kappa map and radial-rate map, fitted from kick experiments, have
    their fixed points where the undisturbed robot hops: kappa* within 0.02, |x|_TD within 5 %
    (two different experiments on the sim: kicked transients vs a steady run)."""
    fm = full_model(body)
    tab = steady(body)
    k_meas, _ = mean_ci(tab["kappa"].to_numpy())
    assert fm["kappa"].ok
    assert float(fm["kappa"].fixed_point[0]) == pytest.approx(k_meas, abs=KAPPA_TOL)
    r_meas, _ = mean_ci(-tab["w_rad"].to_numpy())
    assert -float(fm["w_rad"].fixed_point[0]) == pytest.approx(r_meas, rel=RADIUS_REL_TOL)


def test_loaded_template_is_the_paper_template_without_the_corrections(profile) -> None:
    """With no gravity, r = 1 and liftoff at chi = 0 the loaded template is eq. fVH: its
    numerically found cycle is the closed-form radius k_t/(2 beta omega^2) - eps, kappa* = 1,
    and its stride-map slope is the paper's -DF1 (Prop. 2), from another integration."""
    from jerboa_lab.templates import VerticalTemplate
    from jerboa_lab.templates.composition import LoadedVertical

    paper = LoadedVertical.from_profile(profile, paper=True)
    vt = VerticalTemplate.from_profile(profile)
    assert paper.radius_m == pytest.approx(vt.radius_m, rel=1e-6)
    assert paper.kappa_star == pytest.approx(1.0, abs=1e-6)
    assert paper.stride_map_slope() == pytest.approx(-vt.stance_map_slope(), abs=1e-4)


def test_loaded_template_kappa_star_from_the_event_definitions(profile) -> None:
    """With gravity and a damper, kappa* > 1 follows from the events alone: liftoff at force
    zero leaves chi_LO = 2 beta |chidot_LO| / omega, and the ballistic flight back to rest length
    loses 2 r g chi_LO of chidot^2, so kappa*^2 = 1 + 2 r g chi_LO / chidot*^2."""
    from jerboa_lab.templates.composition import LoadedVertical

    lv = LoadedVertical.from_profile(profile)
    s = lv.cycle_stance
    w, b = lv.omega_radps, lv.damping_ratio
    assert s.chi_lo_m == pytest.approx(2 * b * abs(s.chidot_lo_mps) / w, rel=1e-6)
    c = lv.fixed_point()
    assert lv.kappa_star**2 == pytest.approx(1 + 2 * lv.g_eff_mps2 * s.chi_lo_m / c**2, rel=1e-6)
    assert lv.kappa_star > 1.0
    assert np.isfinite(lv.stride_map_slope()) and abs(lv.stride_map_slope()) < 1
