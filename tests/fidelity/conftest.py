"""Shared, cached sim experiments for the fidelity suite (each runs once per session).

Every number a test compares against is MEASURED here on the pymunk sim at test time, so the
suite follows the simulated robot as it changes; the tolerances live in the tests and are
justified in docs/fidelity.md.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

SETTLE_S = 3.0
"""Strides before this are the start from rest and are not used."""


@cache
def steady(body: str, point: tuple[tuple[str, float], ...] = ()) -> object:
    """Valid strides of a 14 s run after the settle time (the sim's measurement)."""
    from jerboa_lab.sim2d.headless import simulate

    run = simulate(None, body, duration_s=14.0, gains=dict(point), seed=3)
    assert run.fell_at is None, f"{body} fell at {run.fell_at} s"
    t = run.strides
    t = t[(t["t_td"] > SETTLE_S) & t["valid"]]
    assert len(t) >= 30
    return t


@cache
def full_model(body: str) -> dict:
    """The full model's return maps by kick experiments at the profile's gains."""
    from jerboa_lab.sim2d.returnmap import full_model_return_maps

    return full_model_return_maps(None, body)


def mean_ci(x: np.ndarray) -> tuple[float, float]:
    """Mean and the half-width of its 95 % interval."""
    x = np.asarray(x, float)
    return float(x.mean()), float(1.96 * x.std(ddof=1) / np.sqrt(len(x)))


@pytest.fixture(scope="session")
def profile():
    from jerboa_lab.model.profile import load_profile

    return load_profile(None)
