"""Prop. 7 (HIR): the exact stride map at finite k_g and its high-gain limit."""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.templates.composition import hir_contraction

HIR_TOL = 0.05


@pytest.mark.parametrize("k, ts, tf", [(15.0, 0.125, 0.10), (10.0, 0.12, 0.12)])
def test_exact_map_tends_to_the_papers_zeta(k, ts, tf) -> None:
    """k_g -> infinity: one eigenvalue of each block -> zeta (e^(-k T_s)(1 - k T_f) for pitch,
    e^(-k T_f)(1 - k T_s) for shape), the other -> 0; at the profile's k_g = 11 they are far
    apart (why the app uses the exact map)."""
    hi = hir_contraction(k, 5000.0, ts, tf)
    zp = np.exp(-k * ts) * (1 - k * tf)
    zs = np.exp(-k * tf) * (1 - k * ts)
    for name, z in (("pitch", zp), ("shape", zs)):
        e = hi[name].eigenvalues
        assert np.real(e[0]) == pytest.approx(z, abs=HIR_TOL / 5)
        assert abs(e[1]) < HIR_TOL / 5
        assert hi[name].zeta_high_gain == pytest.approx(z)
    lo = hir_contraction(k, 11.0, ts, tf)
    assert abs(lo["shape"].spectral_radius - abs(zs)) > HIR_TOL


def test_exact_map_contracts_a_simulated_hir_run() -> None:
    """The hybrid system integrated stance by stance (simulate_hir, eq. HIR) shrinks the
    attitude at the exact map's spectral radius over many strides."""
    from jerboa_lab.templates import simulate_hir

    k, kg, ts, tf = 15.0, 11.0, 0.125, 0.10
    run = simulate_hir(np.array([0.01, 0.01]), np.array([0.0, 0.0]), k=k, k_g=kg,
                       t_stance_s=ts, t_flight_s=tf, n_strides=40, delta=0.0)  # fmt: skip
    pred = hir_contraction(k, kg, ts, tf)
    for i, name in ((0, "pitch"), (1, "shape")):
        x = np.hypot(run.td_state[:, i], run.td_state[:, 2 + i])
        rate = (x[-1] / x[20]) ** (1 / (len(x) - 21))
        assert rate == pytest.approx(pred[name].spectral_radius, abs=0.02)
