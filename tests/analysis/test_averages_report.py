"""Stride averages (phase / time alignment) and the report writers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.analysis.averages import group_averages, resample_strides, stride_samples
from jerboa_lab.analysis.report import composition_figure, summary_table, write_report
from jerboa_lab.analysis.returnmaps import template_return_maps
from jerboa_lab.analysis.strides import analyze
from tests.analysis.synth import SynthSpec, generate


def test_phase_alignment_maps_events_to_0_1_2() -> None:
    t = np.linspace(0, 10, 10001)
    v = {"lin": t.copy(), "gap": np.where((t > 5) & (t < 5.5), np.nan, t)}
    td, lo, nx = np.array([1.0, 4.0]), np.array([1.5, 4.4]), np.array([2.5, 5.6])
    grid, d = resample_strides(t, v, td, lo, nx, align="phase", n=50)
    assert grid.size == 100 and grid[0] == 0 and grid[50] == 1.0
    np.testing.assert_allclose(d["lin"][:, 0], td, atol=1e-9)
    np.testing.assert_allclose(d["lin"][:, 50], lo, atol=1e-9)
    # stance sampled uniformly between TD and LO
    np.testing.assert_allclose(d["lin"][0, 25], 1.25, atol=1e-9)
    # NaNs are not bridged by the interpolation
    assert np.isnan(d["gap"][1, 60:]).any() and np.isfinite(d["gap"][0]).all()


def test_time_alignment_stops_at_next_td() -> None:
    t = np.linspace(0, 10, 10001)
    grid, d = resample_strides(
        t,
        {"x": t},
        np.array([1.0]),
        np.array([1.2]),
        np.array([1.5]),
        align="time",
        n=101,
        t_max=1.0,
    )
    assert np.isfinite(d["x"][0, grid <= 0.5]).all() and np.isnan(d["x"][0, grid > 0.5]).all()
    np.testing.assert_allclose(d["x"][0, grid <= 0.5], 1.0 + grid[grid <= 0.5], atol=1e-9)


@pytest.fixture(scope="module")
def two_runs():
    a = analyze(generate(SynthSpec(n_strides=8, seed=1)).tel, file="a")
    b = analyze(generate(SynthSpec(n_strides=8, seed=2, tail_amp=0.3, pump=7.0)).tel, file="b")
    return a, b


def test_group_mean_and_std(two_runs) -> None:
    a, b = two_runs
    sa = stride_samples(a, align="phase", n=40)
    sb = stride_samples(b, align="phase", n=40)
    avg = group_averages([sa, sb], "file")
    assert set(avg) == {"a", "b"}
    ga = avg["a"]
    assert ga.n_strides == len(sa.table)
    direct = np.nanmean(sa.data["a2"], axis=0)
    np.testing.assert_allclose(ga.mean["a2"], direct)
    # the leg is compressed through stance and chi is undefined in flight
    assert np.all(ga.mean["chi_m"][1:40] > 0) and np.isnan(ga.mean["chi_m"][41:]).all()
    # the tail swings 0.5 rad in "a" and 0.3 rad in "b": the shape excursion follows
    assert np.nanmax(np.abs(avg["a"].mean["a2"])) > 1.3 * np.nanmax(np.abs(avg["b"].mean["a2"]))
    last = group_averages([sa, sb], "file", max_strides=3)
    assert last["a"].n_strides == 3


def test_summary_and_report_files(two_runs, tmp_path: Path) -> None:
    a, b = two_runs
    import pandas as pd

    table = pd.concat([a.table, b.table], ignore_index=True)
    summ = summary_table(table, "file")
    assert list(summ["group"]) == ["a", "b"]
    np.testing.assert_allclose(summ["kappa mean"].iloc[0], a.table["kappa"].mean())
    avg = group_averages(
        [stride_samples(s, align="time", n=150, t_max=0.3) for s in (a, b)], "file"
    )
    maps = template_return_maps(table, group_by="file", n_boot=100)
    fig = composition_figure(avg)
    assert len(fig.axes) == 8
    for suffix in (".html", ".pdf", ".png"):
        out = write_report(tmp_path / f"r{suffix}", avg, table, maps, group_by="file")
        data = out.read_bytes()
        assert len(data) > 10_000
        if suffix == ".html":
            text = data.decode()
            assert "data:image/png;base64," in text and "kappa" in text and "Stride summary" in text
        if suffix == ".pdf":
            assert data[:4] == b"%PDF"
        if suffix == ".png":
            assert data[:8] == b"\x89PNG\r\n\x1a\n"
