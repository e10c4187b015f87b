"""Return maps: known linear maps are recovered with honest intervals and the right verdicts."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from jerboa_lab.analysis.returnmaps import (
    bootstrap_map,
    consecutive_pairs,
    format_verdicts,
    template_predictions,
    template_return_maps,
)


def _iterate(a: np.ndarray, x_star: np.ndarray, n: int, noise: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = x_star.size
    x = np.empty((n, d))
    x[0] = x_star + 0.05
    for i in range(1, n):
        x[i] = x_star + a @ (x[i - 1] - x_star) + rng.normal(0, noise, d)
    return x


@pytest.mark.parametrize("lam", [0.3, 0.7, -0.5])
def test_stable_1d_map_recovered(lam: float) -> None:
    x = _iterate(np.array([[lam]]), np.array([0.9]), 600, 0.01, seed=1)
    rm = bootstrap_map(x[:-1], x[1:], name="k")
    assert rm.verdict == "stable"
    assert rm.jacobian[0, 0] == pytest.approx(lam, abs=0.1)
    assert rm.fixed_point[0] == pytest.approx(0.9, abs=0.01)


def test_bootstrap_interval_coverage() -> None:
    """The 95% interval of the slope holds the true slope in most of 40 independent logs."""
    hits = 0
    for seed in range(40):
        x = _iterate(np.array([[0.6]]), np.array([0.0]), 150, 0.01, seed=100 + seed)
        rm = bootstrap_map(x[:-1], x[1:], n_boot=300, seed=seed)
        hits += rm.jacobian_ci[0, 0, 0] <= 0.6 <= rm.jacobian_ci[1, 0, 0]
    assert hits >= 32  # nominal 38; OLS on an AR(1) is biased low by about (1 + 3 lam) / n


def test_unstable_map_flagged() -> None:
    x = _iterate(np.array([[1.25]]), np.array([0.0]), 30, 0.01, seed=2)
    rm = bootstrap_map(x[:-1], x[1:])
    assert rm.verdict == "unstable"
    assert rm.spectral_radius == pytest.approx(1.25, abs=0.05)


def test_2d_jacobian_and_eigenvalues() -> None:
    a = np.array([[0.5, 0.2], [-0.1, 0.8]])
    x = _iterate(a, np.array([0.3, -1.2]), 400, 0.01, seed=3)
    rm = bootstrap_map(x[:-1], x[1:])
    np.testing.assert_allclose(rm.jacobian, a, atol=0.08)
    np.testing.assert_allclose(
        np.sort(np.abs(rm.eigenvalues)), np.sort(np.abs(np.linalg.eigvals(a))), atol=0.08
    )
    np.testing.assert_allclose(rm.fixed_point, [0.3, -1.2], atol=0.01)
    assert rm.verdict == "stable"


def test_a_random_walk_is_not_called_stable() -> None:
    x = _iterate(np.array([[1.0]]), np.array([0.0]), 60, 0.01, seed=4)
    rm = bootstrap_map(x[:-1], x[1:])
    assert rm.verdict in ("inconclusive", "unstable")
    assert rm.radius_ci[1] >= 0.95


def test_not_enough_strides() -> None:
    x = np.arange(5.0)[:, None]
    assert bootstrap_map(x[:-1], x[1:]).verdict == "not enough strides"


def test_pairs_skip_invalid_other_files_and_gain_changes() -> None:
    df = pd.DataFrame(
        {
            "file": ["a"] * 5 + ["b"] * 3,
            "stride": [0, 1, 2, 3, 4, 0, 1, 2],
            "valid": [True, True, False, True, True, True, True, True],
            "kappa": np.linspace(0.9, 1.0, 8),
            "gain_k_t": [8, 8, 8, 8, 8, 8, 8, 9.0],
        }
    )
    i0, i1 = consecutive_pairs(df, ["kappa"])
    assert list(zip(i0, i1, strict=True)) == [(0, 1), (3, 4), (5, 6)]


def test_template_predictions_follow_the_gains() -> None:
    rows = 30
    base = {
        "file": ["f"] * rows, "stride": np.arange(rows), "valid": [True] * rows,
        "zdot_td": np.full(rows, -1.2), "stance_s": np.full(rows, 0.1), "flight_s": np.full(rows, 0.2),
        "gain_k_p": np.full(rows, 0.1), "gain_k": np.full(rows, 10.0),
    }  # fmt: skip
    p = template_predictions(pd.DataFrame(base))
    assert p["speed"][0] == pytest.approx(1 + 2 * 0.1 * -1.2)
    # pitch: the exact HIR stride map at the gains' finite k_g; at a high k_g its dominant
    # eigenvalue is the paper's zeta_pitch = e^(-k T_s) (1 - k T_f), the other tends to 0
    zp = np.exp(-10 * 0.1) * (1 - 10 * 0.2)
    assert np.max(np.abs(p["pitch"])) != pytest.approx(abs(zp), abs=0.05)  # k_g = 11: far off
    base["gain_k_g"] = np.full(rows, 1e4)
    e = template_predictions(pd.DataFrame(base))["pitch"]
    assert e[0] == pytest.approx(zp, abs=2e-3) and abs(e[1]) < 2e-3
    base["gain_k_p"] = np.full(rows, 0.3)
    base["gain_k_g"] = np.full(rows, 11.0)
    assert template_predictions(pd.DataFrame(base))["speed"][0] == pytest.approx(1 - 0.72)


def test_table_maps_and_text() -> None:
    x = _iterate(np.array([[0.5]]), np.array([0.95]), 80, 0.01, seed=5)[:, 0]
    n = x.size
    df = pd.DataFrame(
        {"file": "f", "stride": np.arange(n), "valid": True, "body": "vertical", "kappa": x}
    )
    maps = template_return_maps(df, maps={"kappa": ("kappa",)}, n_boot=200)
    assert maps["vertical"]["kappa"].verdict == "stable"
    text = format_verdicts(maps)
    assert "kappa" in text and "stable" in text


def _explicit_bootstrap(x_n: np.ndarray, x_n1: np.ndarray, n_boot: int, seed: int):
    """The textbook bootstrap: gather every resample of the pairs and fit it in x itself."""
    from jerboa_lab.analysis.returnmaps import fit_affine_map

    m = len(x_n)
    idx = np.random.default_rng(seed).integers(0, m, size=(n_boot, m))
    a, b = fit_affine_map(x_n[idx], x_n1[idx])
    return a, np.max(np.abs(np.linalg.eigvals(a)), axis=-1)


@pytest.mark.parametrize("d", [1, 2])
def test_bootstrap_equals_explicit_resampling(d: int) -> None:
    """Summing the resamples through their counts gives the gathered resamples' fits."""
    a_true = np.array([[0.6]]) if d == 1 else np.array([[0.5, 0.2], [-0.1, 0.8]])
    x = _iterate(a_true, np.full(d, 0.7), 90, 0.02, seed=7)
    rm = bootstrap_map(x[:-1], x[1:], n_boot=257, seed=11)  # 257: not a whole block
    a, rad = _explicit_bootstrap(x[:-1], x[1:], 257, 11)
    np.testing.assert_allclose(rm.radius_ci, np.percentile(rad, [2.5, 97.5]), rtol=1e-9)
    np.testing.assert_allclose(rm.jacobian_ci, np.percentile(a, [2.5, 97.5], axis=0), atol=1e-9)


def test_resampled_sums_do_not_depend_on_the_block() -> None:
    """Drawing the resamples a block at a time is the same stream as drawing them at once."""
    from jerboa_lab.analysis.returnmaps import _resampled_sums

    rows = np.random.default_rng(3).normal(size=(40, 5))
    idx = np.random.default_rng(9).integers(0, 40, size=(33, 40))
    want = rows[idx].sum(axis=1)
    for block in (40, 7 * 40, 1 << 22):
        np.testing.assert_allclose(_resampled_sums(rows, 33, 9, block=block), want, rtol=1e-12)


def test_maps_bootstrapped_together_equal_one_at_a_time() -> None:
    from jerboa_lab.analysis.returnmaps import bootstrap_maps

    x1 = _iterate(np.array([[0.4]]), np.array([1.0]), 120, 0.01, seed=8)
    x2 = _iterate(np.array([[0.5, 0.1], [0.0, -0.3]]), np.array([0.2, 0.1]), 120, 0.01, seed=9)
    x3 = x1[:70]  # fewer pairs: other resamples
    pairs = {
        "a": (x1[:-1], x1[1:], ("a",)),
        "b": (x2[:-1], x2[1:], ("b1", "b2")),
        "c": (x3[:-1], x3[1:], ("c",)),
        "d": (x1[:3], x1[1:4], ("d",)),
    }
    together = bootstrap_maps(pairs, n_boot=150, seed=4)
    assert list(together) == ["a", "b", "c", "d"]
    assert together["d"].verdict == "not enough strides"
    for name, (xn, xn1, cols) in pairs.items():
        alone = bootstrap_map(xn, xn1, name=name, columns=cols, n_boot=150, seed=4)
        assert together[name].verdict == alone.verdict
        np.testing.assert_allclose(together[name].radius_ci, alone.radius_ci, rtol=1e-12)
        np.testing.assert_array_equal(together[name].jacobian, alone.jacobian)


def test_predictions_on_an_executor_match_serial() -> None:
    """The verdicts' template predictions give the same numbers on a pool as in-process."""
    from concurrent.futures import ThreadPoolExecutor

    rows = 40
    x = _iterate(np.array([[0.5]]), np.array([0.95]), rows, 0.01, seed=6)[:, 0]
    df = pd.DataFrame(
        {
            "file": "f", "stride": np.arange(rows), "valid": True, "body": "point-mass",
            "kappa": x, "speed_mean": x, "zdot_td": -1.1 + 0.01 * x, "stance_s": 0.1,
            "flight_s": 0.2,
            "gain_k_p": 0.1, "gain_k": 10.0,
        }
    )  # fmt: skip
    serial = template_return_maps(df, n_boot=100)
    from jerboa_lab.analysis.returnmaps import submit_predictions

    with ThreadPoolExecutor(1) as ex:
        pooled = template_return_maps(df, n_boot=100, executor=ex)
        early = template_return_maps(df, n_boot=100, predictions=submit_predictions(df, ex))
    for name, rm in serial["point-mass"].items():
        for other in (pooled["point-mass"][name], early["point-mass"][name]):
            np.testing.assert_array_equal(rm.predicted_eigenvalues, other.predicted_eigenvalues)
            assert rm.radius_ci == other.radius_ci
    assert serial["point-mass"]["speed"].predicted_eigenvalues[0] == pytest.approx(
        1 + 2 * 0.1 * np.median(df["zdot_td"])
    )


def test_degenerate_maps_read_na_and_the_three_way_columns() -> None:
    """Speed and w on the vertical body (x locked) and pitch where phi1 is locked read n/a,
    even when the fitted column is not exactly constant; a full-model prediction passed in as
    data is shown beside the template's, each checked against the measured interval."""
    x = _iterate(np.array([[0.5]]), np.array([0.95]), 80, 0.01, seed=5)[:, 0]
    n = x.size
    rng = np.random.default_rng(1)
    df = pd.DataFrame({
        "file": "f", "stride": np.arange(n), "valid": True, "body": "vertical", "kappa": x,
        "speed_mean": 1e-15 * rng.standard_normal(n), "a1_td": x, "events": "kinematic",
    })  # fmt: skip
    maps = {"kappa": ("kappa",), "speed": ("speed_mean",), "pitch": ("a1_td",)}
    full = {"vertical": {"kappa": {"eigenvalues": [0.5], "radius_ci": [0.45, 0.55]},
                         "speed": {"eigenvalues": None, "degenerate": "x locked"}}}  # fmt: skip
    res = template_return_maps(df, maps=maps, n_boot=200, full_model=full)["vertical"]
    assert res["speed"].verdict == "n/a" and res["speed"].degenerate
    assert res["pitch"].verdict == "n/a" and res["pitch"].degenerate == "phi1 locked"
    k = res["kappa"]
    assert k.verdict == "stable" and k.full_model_eigenvalues[0] == 0.5
    lo, hi = k.radius_ci
    assert lo < 0.5 < hi and k.agrees(np.array([0.5])) is True
    assert k.agrees(np.array([hi + 0.1])) is False
    text = format_verdicts({"vertical": res})
    assert text.splitlines()[0].startswith("events: kinematic")
    speed_line = next(ln for ln in text.splitlines() if " speed " in ln)
    assert "n/a" in speed_line and "stable" not in speed_line
    kappa_line = next(ln for ln in text.splitlines() if " kappa " in ln)
    assert "0.500" in kappa_line


def test_return_map_figure_draws_each_predictions_slope() -> None:
    """Beside the fitted line: the template's slope dashed, the full model's dotted, through
    the fitted fixed point; an n/a map draws no line."""
    from jerboa_lab.analysis.report import return_map_figure

    x = _iterate(np.array([[0.5]]), np.array([0.95]), 80, 0.01, seed=5)[:, 0]
    n = x.size
    df = pd.DataFrame({"file": "f", "stride": np.arange(n), "valid": True, "body": "vertical",
                       "kappa": x, "speed_mean": np.zeros(n)})  # fmt: skip
    full = {"vertical": {"kappa": {"eigenvalues": [0.3], "radius_ci": [0.2, 0.4]}}}
    maps = template_return_maps(df, maps={"kappa": ("kappa",), "speed": ("speed_mean",)},
                                n_boot=100, full_model=full)  # fmt: skip
    fig = return_map_figure(maps)
    ax_k, ax_s = fig.axes[0], fig.axes[1]

    def slopes(ax, style):  # the identity line is the grey dashed one
        out = []
        for ln in ax.lines:
            if ln.get_linestyle() == style and ln.get_color() != "0.5":
                (x0, x1), (y0, y1) = ln.get_xdata(), ln.get_ydata()
                out.append((y1 - y0) / (x1 - x0))
        return out

    tmpl = float(np.real(maps["vertical"]["kappa"].predicted_eigenvalues[0]))
    assert slopes(ax_k, "--") == [pytest.approx(tmpl)]
    assert slopes(ax_k, ":") == [pytest.approx(0.3)]
    assert slopes(ax_s, "--") == [] and slopes(ax_s, ":") == []
    import matplotlib.pyplot as plt

    plt.close(fig)
