"""The .rrd export: what it holds (as arrays) and that Rerun writes it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.analysis.rerun_export import export_rrd, rrd_plan
from jerboa_lab.analysis.strides import analyze
from tests.analysis.synth import SynthSpec, generate


@pytest.fixture(scope="module")
def analysis():
    return analyze(generate(SynthSpec(n_strides=6, seed=4)).tel, file="synth")


def test_plan_timelines_events_and_strides(analysis) -> None:
    plan = rrd_plan(analysis, draw_hz=50)
    tab = analysis.table
    n = len(analysis.tel)
    assert plan.t.size == n and all(v.size == n for v in plan.series.values())
    np.testing.assert_array_equal(plan.series["telemetry/z_m"], analysis.tel["z_m"])
    # the stride timeline: a sample after TD k (and before TD k+1) belongs to stride k
    k = np.searchsorted(plan.t, tab["t_td"].iloc[2] + 0.01)
    assert plan.stride_of_sample[k] == 2
    assert np.all(np.diff(plan.stride_of_sample) >= 0)
    # one TD and one LO event per stride, in time order, with the stride number
    assert len(plan.event_text) == 2 * len(tab)
    assert np.all(np.diff(plan.event_t) > 0)
    assert plan.event_text[0].startswith("TD stride 0") and plan.event_text[1].startswith(
        "LO stride 0"
    )
    np.testing.assert_array_equal(plan.stride_series["strides/kappa"], tab["kappa"])
    # the drawing: 50 Hz, the leg reaches the ground in stance (z = 0, drawn as -z)
    assert plan.draw_t.size == pytest.approx(analysis.tel.duration_s * 50, abs=2)
    in_stance = np.isfinite(
        np.interp(plan.draw_t, plan.t, np.nan_to_num(analysis.series["chi_m"], nan=-1.0))
    )
    toe_z = -plan.draw_strips[:, 1, 1, 1]
    chi = np.interp(plan.draw_t, plan.t, np.nan_to_num(analysis.series["chi_m"], nan=-1.0))
    st = in_stance & (chi > 0.002)
    assert st.any()
    np.testing.assert_allclose(toe_z[st], 0.0, atol=0.002)
    # the tail point sits rho_t from the hip
    tail = plan.draw_strips[:, 2]
    np.testing.assert_allclose(np.hypot(*(tail[:, 1] - tail[:, 0]).T), 0.3, atol=1e-9)


def test_rrd_written(analysis, tmp_path: Path) -> None:
    out = export_rrd(analysis, tmp_path / "run.rrd", draw_hz=25)
    data = out.read_bytes()
    assert data[:4] == b"RRF2" and len(data) > 50_000


@pytest.mark.slow
def test_export_cli(tmp_path: Path, capsys) -> None:
    from jerboa_lab.cli import main

    log = tmp_path / "v.mcap"
    assert main(["sim", "--body", "vertical", "--duration", "3", "-o", str(log)]) == 0
    out = tmp_path / "v.rrd"
    assert main(["export", str(log), "--rrd", str(out)]) == 0
    assert out.read_bytes()[:4] == b"RRF2"
    assert "strides" in capsys.readouterr().out
    assert main(["export", str(log), "--rrd", str(tmp_path / "v.txt")]) == 1
