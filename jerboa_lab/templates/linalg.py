"""Planar rotations and Jacobians shared by the template maps (the paper's R(t), J)."""

from __future__ import annotations

import numpy as np

ArrayLike = float | np.ndarray


def rotation(angle: ArrayLike) -> np.ndarray:
    """Counter-clockwise rotation matrices R(angle), shape (..., 2, 2)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def rotate(angle: ArrayLike, v: np.ndarray) -> np.ndarray:
    """R(angle) @ v for vectors v of shape (..., 2), broadcasting angle over the leading axes."""
    v = np.asarray(v, dtype=float)
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


J = np.array([[0.0, -1.0], [1.0, 0.0]])
"""The planar skew-symmetric matrix of the paper (rotation by +pi/2)."""


def numerical_jacobian(f, v: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian of a map R^2 -> R^2 acting on (..., 2) arrays: (..., 2, 2)."""
    v = np.asarray(v, dtype=float)
    cols = []
    for j in range(2):
        dv = np.zeros(2)
        dv[j] = h
        cols.append((f(v + dv) - f(v - dv)) / (2 * h))
    return np.stack(cols, -1)
