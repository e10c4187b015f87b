"""Prop. 6 (SLIP as the composition of vertical and fore-aft): the composed w map."""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.templates import ForeAftTemplate, numerical_jacobian
from jerboa_lab.templates.composition import slip_w_jacobian


@pytest.fixture
def fa(profile) -> ForeAftTemplate:
    return ForeAftTemplate.from_profile(profile)


@pytest.mark.parametrize("v2", [-0.45, -0.55, -0.7])
@pytest.mark.parametrize("c", [0.0, -0.4, -0.8])
def test_prop6_closed_form_equals_the_composed_maps(fa, v2, c) -> None:
    """DF_w = diag(1, s_v) + p q^T against the numerical Jacobian of
    w -> h_w(F(h_w^-1(w), kappa(w2))) at w* = h_w(v*), with a velocity gain kappa(w2) = 1 +
    c (w2 - w2*)/w2* whose radial slope is s_v = 1 + c. Agreement to 1e-5 needs the factor
    det Dh_w in p that the paper's proof drops (docs/fidelity.md)."""
    v_star = fa.fixed_point(np.array(v2))
    w_star = fa.hw(v_star)

    def composed(w: np.ndarray) -> np.ndarray:
        out = []
        for wi in np.atleast_2d(w):
            v = fa.hw_inverse(wi, v_guess=v_star)
            kappa = 1 + c * (wi[1] - w_star[1]) / w_star[1]
            out.append(fa.hw(fa.return_map(v, kappa)))
        return np.array(out).reshape(np.shape(w))

    num = numerical_jacobian(composed, w_star, h=1e-6)
    pred = slip_w_jacobian(fa, v_star, 1 + c)
    assert pred.jacobian == pytest.approx(num, abs=1e-5)
    paper = slip_w_jacobian(fa, v_star, 1 + c, paper_p=True)
    assert np.abs(paper.jacobian - num).max() > 1e-3  # the paper's p is first-order only


def test_prop6_with_a_neutral_vertical_is_isolated_mbhop(fa) -> None:
    """s_v = 1 (kappa held at 1): the eigenvalues are MBHop's {1, 1 + 2 k_p v2*} (eq.
    FbhisoEval), the w map being conjugate to the v map by h_w."""
    for v2 in (-0.4, -0.6):
        e = np.sort(np.real(slip_w_jacobian(fa, fa.fixed_point(np.array(v2)), 1.0).eigenvalues))
        assert e == pytest.approx(np.sort(fa.eigenvalues_at_fixed_point(v2)), abs=1e-9)
