"""The full model's return maps against the same maps *measured by the app* on the sim.

The full model fits each map on the ground-truth strides of kick experiments (seed 0). The
measurement is an independent kick experiment (seed 1) put through the path a real recording
takes: the robot's bus frames -> telemetry -> ``analysis.strides.analyze`` -> the same fit over
the strides no kick touches. Kicks make the maps identifiable (a robot hopping at its fixed point
barely excites them); 20 kicks per coordinate give eigenvalue intervals of about +-0.03 for w,
+-0.05 for shape. Tolerances from the issue: docs/fidelity.md, "Tolerances".
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from jerboa_lab.analysis.returnmaps import template_predictions
from jerboa_lab.analysis.strides import analyze
from jerboa_lab.model.convert import frames_to_telemetry
from jerboa_lab.sim2d.canbus import FrameGenerator, TickBlock
from jerboa_lab.sim2d.returnmap import fit_kicked_map, kick_runs

STEPS = (1.0, 2.0) * 10  # kick sizes h (x the coordinate's unit), each +-: 40 kicks a coordinate
BODY = "point-mass"


def _telemetry(run, profile):
    """A kicked run as a recording would hold it: its own bus frames, decoded by the app."""
    gen = FrameGenerator(profile, run.params.body, t0_unix=0.0)
    return frames_to_telemetry(gen.frames(TickBlock.from_simrun(run), gains=run.gains), profile)


@pytest.fixture(scope="module")
def experiments(profile):
    with ProcessPoolExecutor(2) as ex:
        model = kick_runs(profile, BODY, seed=0, steps=STEPS, mapper=ex.map)
        robot = kick_runs(profile, BODY, seed=1, steps=STEPS, mapper=ex.map)
    measured = [analyze(_telemetry(r.run, profile), profile).table for r in robot]
    return model, robot, measured


@pytest.mark.slow
def test_measured_strides_line_up_with_the_truth(experiments) -> None:
    """The pairing of measured strides uses the kick times: their touchdowns must be the sim's."""
    _, robot, measured = experiments
    for kr, tab in zip(robot, measured, strict=True):
        t_true = kr.table["t_td"].to_numpy()
        t_meas = tab["t_td"].to_numpy()
        i = np.searchsorted(t_true, t_meas).clip(1, len(t_true) - 1)
        nearest = np.minimum(abs(t_true[i] - t_meas), abs(t_true[i - 1] - t_meas))
        assert np.median(nearest) < 0.004  # s: two control ticks
        assert len(t_meas) >= 0.95 * len(t_true)


@pytest.mark.slow
@pytest.mark.parametrize(("name", "cols"), [("w", ("w_tan", "w_rad")), ("shape", ("a2_td",))])
def test_full_model_within_005_of_the_map_measured_from_bus_frames(experiments, name, cols) -> None:
    model, robot, measured = experiments
    full = fit_kicked_map(name, cols, BODY, model)
    meas = fit_kicked_map(name, cols, BODY, robot, tables=measured)
    assert full.degenerate is None and meas.degenerate is None
    assert meas.n_pairs > 250  # the measurement really covered the kicked strides
    # eigenvalues sorted by magnitude, compared one by one (complex pairs included)
    assert np.abs(full.eigenvalues - meas.eigenvalues).max() < 0.05, (
        full.eigenvalues,
        meas.eigenvalues,
    )


@pytest.mark.slow
def test_prop6_template_within_its_band_of_the_full_model(experiments, profile) -> None:
    """Prop. 6 (corrected, at the measured operating point) predicts the w map's dominant
    eigenvalue within 0.1 of the full model; its second eigenvalue it does not predict (the
    pendular stance has no gravity and a constant T_s): docs/fidelity.md, "Fore-aft"."""
    model, _, measured = experiments
    full = fit_kicked_map("w", ("w_tan", "w_rad"), BODY, model)
    steady = measured[0][measured[0]["t_td"] < 3.0]  # before the first kick: the operating point
    template = template_predictions(steady, profile)["w"]
    assert abs(np.abs(template).max() - np.abs(full.eigenvalues).max()) < 0.1
