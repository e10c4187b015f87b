"""Savitzky-Golay first derivative in plain numpy.

The same estimate as ``scipy.signal.savgol_filter(y, window, polyorder, deriv=1, delta=dt)``
with its default ``mode="interp"`` (interior samples: the derivative of the local least-squares
polynomial at the window's centre; the first and last ``window // 2`` samples: the derivative of
the polynomial fitted to the first / last ``window`` samples). Written here because importing
``scipy.signal`` costs 0.6-1 s, paid by every CLI run that loads a log, for one small convolution.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=8)
def _weights(window: int, polyorder: int) -> tuple[np.ndarray, np.ndarray]:
    """(centre weights, edge matrix): d/dx of the least-squares fit, unit sample spacing.

    ``centre[k]`` weighs sample ``i + k - window // 2`` for the derivative at ``i``; row ``x0`` of
    ``edge`` weighs samples ``0 .. window - 1`` for the derivative at ``x0`` of the polynomial
    fitted to them.
    """
    if window % 2 != 1 or window <= polyorder or polyorder < 1:
        raise ValueError(f"need an odd window > polyorder >= 1, got {window}, {polyorder}")
    powers = np.arange(polyorder + 1)
    x = np.arange(window, dtype=np.float64)
    fit = np.linalg.pinv(x[:, None] ** powers)  # (polyorder+1, window): coefficients from samples
    # derivative of sum_j c_j x^j at x0: sum_j j c_j x0^(j-1)
    dpow = (powers[1:] * x[:, None] ** (powers[1:] - 1)).astype(np.float64)  # (window, p)
    edge = dpow @ fit[1:]
    centre = edge[window // 2]
    return centre, edge


def savgol_deriv(y: np.ndarray, window: int, polyorder: int, dt: float) -> np.ndarray:
    """dy/dt of the samples ``y`` (spacing ``dt``); ``len(y) >= window``."""
    y = np.asarray(y, np.float64)
    n = len(y)
    if n < window:
        raise ValueError(f"need at least {window} samples, got {n}")
    centre, edge = _weights(window, polyorder)
    h = window // 2
    out = np.empty(n)
    out[h : n - h] = np.convolve(y, centre[::-1], mode="valid")
    out[:h] = edge[:h] @ y[:window]
    out[n - h :] = edge[window - h :] @ y[n - window :]
    out /= dt
    return out
