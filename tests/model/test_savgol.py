"""The numpy Savitzky-Golay derivative against scipy's and against exact derivatives."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import savgol_filter

from jerboa_lab.model.savgol import savgol_deriv


@pytest.mark.parametrize("window, order", [(11, 3), (9, 2), (5, 1), (21, 4)])
@pytest.mark.parametrize("n", [None, 0, 7])  # exactly one window, and a few more samples
def test_equals_scipy_interp_mode(window, order, n):
    rng = np.random.default_rng(window * 10 + order)
    y = np.cumsum(rng.normal(size=window + (n if n is not None else 500)))
    ours = savgol_deriv(y, window, order, 0.002)
    ref = savgol_filter(y, window, order, deriv=1, delta=0.002)
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_exact_on_polynomials_of_its_order_edges_included():
    dt = 0.002
    t = np.arange(40) * dt
    y = 3.0 - 2.0 * t + 50.0 * t**2 - 400.0 * t**3
    np.testing.assert_allclose(
        savgol_deriv(y, 11, 3, dt), -2.0 + 100.0 * t - 1200.0 * t**2, rtol=1e-8, atol=1e-8
    )


def test_refuses_short_input_and_bad_window():
    with pytest.raises(ValueError):
        savgol_deriv(np.zeros(5), 11, 3, 0.002)
    with pytest.raises(ValueError):
        savgol_deriv(np.zeros(50), 10, 3, 0.002)
