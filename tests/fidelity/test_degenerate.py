"""Locked DOFs: the full model and the verdicts read n/a; one event source for CLI and UI."""

from __future__ import annotations

import numpy as np
import pytest

from tests.fidelity.conftest import full_model


@pytest.mark.slow
def test_full_model_maps_of_locked_dofs_are_na() -> None:
    v = full_model("vertical")
    assert v["speed"].degenerate and v["w"].degenerate and v["pitch"].degenerate
    assert v["kappa"].ok and v["shape"].ok
    assert np.isnan(v["speed"].spectral_radius)
    pm = full_model("point-mass")
    assert pm["pitch"].degenerate and pm["w"].ok and pm["speed"].ok
    assert all(m.degenerate is None for m in full_model("planar").values())


def test_compare_uses_the_clis_kinematic_events_and_says_so(profile) -> None:
    """Issue item 8: the dashboard's Compare cuts strides with the kinematic events by default,
    as ``jerboa-lab strides`` does, so both give the same kappa, and its summary names them."""
    from jerboa_lab.analysis.strides import analyze
    from jerboa_lab.cli.simbridge import run_simulation
    from jerboa_lab.webui.compare import SimRequest, entry_from_telemetry, summary_markdown

    tel = run_simulation(SimRequest(body="point-mass", n_strides=12), profile)
    e = entry_from_telemetry(tel, profile, "a")
    cli = analyze(tel, profile).table  # the CLI's default
    assert e.events == "kinematic"
    assert e.table["kappa"].to_numpy() == pytest.approx(cli["kappa"].to_numpy(), nan_ok=True)
    robot = entry_from_telemetry(tel, profile, "b", events="robot")
    assert robot.events == "robot"
    assert not np.allclose(robot.table["kappa"].to_numpy()[:5], e.table["kappa"].to_numpy()[:5])
    assert "| kinematic |" in summary_markdown({"pm": [e]})
