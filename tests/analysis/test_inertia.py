"""i_b / i_t from the hanging test: angular momentum about the CoM pivot is conserved."""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.analysis.inertia import estimate_inertia_ratio

I_T = 0.0135


def _hanging(ratio: float, seed: int = 0, noise: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Body + tail hung at the CoM under a sinusoidal tail torque (no gravity torque there).

    M2 qddot = (0, A sin(w t)) from rest integrates exactly to
    q = M2^-1 (0, A) (t / w - sin(w t) / w^2); encoder noise and quantisation on top.
    """
    m2 = np.array([[ratio * I_T + I_T, I_T], [I_T, I_T]])
    amp, w = 0.3, 2 * np.pi * 1.5
    t = np.arange(0, 6, 0.002)
    q = np.outer(np.linalg.solve(m2, [0.0, amp]), t / w - np.sin(w * t) / w**2)
    rng = np.random.default_rng(seed)
    q = np.round((q + rng.normal(0, noise, q.shape)) / 1e-4) * 1e-4
    return q[0], q[1]


@pytest.mark.parametrize("ratio", [0.758, 2.0, 0.3])
def test_ratio_recovered(ratio: float) -> None:
    phi1, phi2 = _hanging(ratio)
    assert np.ptp(phi2) > 0.1  # the tail really swings ...
    r, props = estimate_inertia_ratio(phi1, phi2)
    assert r == pytest.approx(ratio, rel=0.03)
    assert props["stillness"] < 0.02  # ... and a1 barely moves at the estimate
    # any other ratio leaves a1 moving more
    s_wrong = (1.5 * ratio + 1) * (phi1 - phi1.mean()) + (phi2 - phi2.mean())
    assert np.sqrt(np.mean(s_wrong**2)) / props["phi2_rms_rad"] > 5 * props["stillness"]


def test_drift_and_too_little_data() -> None:
    phi1, phi2 = _hanging(1.0)
    drift = np.linspace(0, 0.2, phi1.size)  # the hanging robot slowly turns
    r, _ = estimate_inertia_ratio(phi1 + drift, phi2 + drift)
    assert r == pytest.approx(1.0, rel=0.05)
    r, props = estimate_inertia_ratio(np.zeros(5), np.zeros(5))
    assert np.isnan(r) and props["n"] == 5
