"""The plot builder: chart data against the telemetry they come from, layouts on disk and back.

The data are checked sample for sample against the telemetry columns (an analytic hop with a
gap in it), the XY arrays also against uPlot's own rule for the span it draws (a binary search
on the x array, which assumes it sorted), and a layout built with the page's widgets is saved,
read back equal, and restored by ``--layout`` on a new dashboard.
"""

from __future__ import annotations

import copy
import json
import time

import numpy as np
import pytest

from jerboa_lab.errors import OutputExistsError
from jerboa_lab.model.telemetry import COLUMNS, Telemetry, TelemetryMeta, empty_column
from jerboa_lab.webui import layouts as lay
from jerboa_lab.webui import plotbuilder as pb
from jerboa_lab.webui.events import CATEGORIES, MARKER_BASE, Event, EventLog
from jerboa_lab.webui.views import decimate_index, minmax_decimate

RATE_HZ = 500.0
HOP_HZ = 4.0


def hop_telemetry(duration_s: float = 8.0, gap: tuple[float, float] = (6.0, 6.3)) -> Telemetry:
    """z = 0.15 + 0.03 sin(ωt), zdot its derivative, x = 0.9 t; a gap (NaN) in z and zdot."""
    t = np.arange(0.0, duration_s, 1.0 / RATE_HZ)
    w = 2 * np.pi * HOP_HZ
    z = 0.15 + 0.03 * np.sin(w * t)
    zdot = 0.03 * w * np.cos(w * t)
    in_gap = (t >= gap[0]) & (t < gap[1])
    z[in_gap] = np.nan
    zdot[in_gap] = np.nan
    cols = {c.name: empty_column(c.name, len(t)) for c in COLUMNS}
    cols.update(t_s=t, z_m=z, zdot_mps=zdot, x_m=0.9 * t, phi1_rad=0.01 * t, valid=~in_gap)
    cols.update(theta1_rad=np.full(len(t), 0.1), phi2_rad=np.zeros(len(t)))
    return Telemetry(cols, TelemetryMeta(t0_unix=1.7e9))


def closest_idx(num: float, arr: np.ndarray) -> int:
    """uPlot's closestIdx (binary search assuming ``arr`` ascending), rewritten for the test."""
    lo, hi = 0, len(arr) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if arr[mid] < num:
            lo = mid
        else:
            hi = mid
    return lo if num - arr[lo] <= arr[hi] - num else hi


def test_xy_chart_arrays_are_the_telemetry_columns_with_gaps_as_gaps():
    tel = hop_telemetry()
    spec = lay.make_chart("z_m", ["zdot_mps"], window_s=5.0)
    x, y = pb.xy_chart_data(spec, tel, max_points=800)
    t = tel.t
    i0 = int(np.searchsorted(t, t[-1] - 5.0))
    rows = i0 + decimate_index(len(t) - i0, 800)
    assert rows[-1] == len(t) - 1 and len(rows) <= 800
    z, zdot = tel["z_m"][rows], tel["zdot_mps"][rows]
    known = np.isfinite(z)
    assert (~known).sum() > 10  # the gap is inside the window
    # between the two end points: the columns, sample for sample, in time order
    np.testing.assert_array_equal(x[1:-1][known], z[known])
    np.testing.assert_array_equal(y[1:-1][known], zdot[known])
    # a gap sample keeps the previous x and has no y: the line breaks there
    assert np.all(np.isnan(y[1:-1][~known]))
    first_gap = int(np.flatnonzero(~known)[0])
    assert x[1 + first_gap] == z[first_gap - 1]
    assert np.all(np.isfinite(x))
    # the end points bracket every x and draw nothing
    assert x[0] < np.nanmin(z) and x[-1] > np.nanmax(z)
    assert np.isnan(y[0]) and np.isnan(y[-1])
    # uPlot draws indices closestIdx(min) .. closestIdx(max) of its x scale: all of them
    assert closest_idx(x.min(), x) == 0
    assert closest_idx(x.max(), x) == len(x) - 1


def test_xy_of_stride_columns_is_the_stride_table():
    pd = pytest.importorskip("pandas")
    table = pd.DataFrame(
        {
            "t_td": np.arange(6) * 0.25,
            "apex_z": [0.14, 0.15, 0.13, 0.16, np.nan, 0.15],
            "kappa": [0.9, 1.0, 0.95, 1.05, 1.0, 0.98],
        }
    )
    cols = pb.StrideColumns().of(table)
    spec = lay.make_chart("stride:kappa", ["stride:apex_z"])
    x, y = pb.xy_chart_data(spec, Telemetry.empty(), cols)
    np.testing.assert_array_equal(x[1:-1], table["kappa"].to_numpy())
    np.testing.assert_array_equal(y[1:-1], table["apex_z"].to_numpy())
    cfg = pb.chart_config(spec)
    assert cfg["series"][1]["points"]["show"]  # strides are points, not a path


def test_time_chart_series_strides_and_event_markers():
    pd = pytest.importorskip("pandas")
    tel = hop_telemetry(gap=(0.0, 0.0))
    t_new = float(tel.t[-1])
    tds = np.array([2.0, 4.5, 6.25, 7.5])  # telemetry seconds; the first is outside 5 s
    table = pd.DataFrame({"t_td": tds, "apex_z": [0.18, 0.181, 0.182, 0.183]})
    log = EventLog()
    log.add(Event(t_new - 1.0, 0.0, "gain change", "k_t: 3 → 4", "gain"))
    log.add(Event(t_new - 2.5, 0.0, "trial start", "a", "trial"))
    log.add(Event(t_new - 9.0, 0.0, "E-STOP", "", "safety"))  # outside the window
    spec = lay.make_chart("time", ["z_m", "stride:apex_z"], window_s=5.0)
    data = pb.time_chart_data(spec, tel, pb.StrideColumns().of(table), log, max_points=440)
    x, z, apex, *markers = data
    assert len(markers) == len(CATEGORIES)
    # the telemetry series: the window's column, decimated as on the Live tab
    i0 = int(np.searchsorted(tel.t, t_new - 5.0))
    ref_x, ref = minmax_decimate(tel.t[i0:] - t_new, {"z": tel["z_m"][i0:]}, 440)
    np.testing.assert_array_equal(x, ref_x)
    np.testing.assert_array_equal(z, ref["z"])
    assert x[-1] == 0.0 and x[0] >= -5.0
    # each touchdown in the window is one point, at the sample nearest it, with its value
    at = np.flatnonzero(np.isfinite(apex))
    assert len(at) == 3
    np.testing.assert_array_equal(apex[at], [0.181, 0.182, 0.183])
    for i, td in zip(at, tds[1:], strict=True):
        assert abs(x[i] - (td - t_new)) <= np.max(np.diff(x))
    # an event is a 1 (the chart's top) at the sample nearest it, off the chart elsewhere
    gain, trial, safety = markers
    (top,) = np.flatnonzero(gain == 1.0)
    assert np.argmin(np.abs(x - (-1.0))) == top
    assert np.all(np.delete(gain, top) == MARKER_BASE) and MARKER_BASE < 0.0
    (top,) = np.flatnonzero(trial == 1.0)
    assert np.argmin(np.abs(x - (-2.5))) == top
    assert np.all(safety == MARKER_BASE)  # its only event is older than the window


def test_time_chart_keeps_a_short_gap_as_a_break():
    tel = hop_telemetry(gap=(6.0, 6.01))  # 5 samples: shorter than one decimation bucket
    spec = lay.make_chart("time", ["z_m"], window_s=5.0)
    x, z, *_ = pb.time_chart_data(spec, tel, max_points=440)
    i0 = int(np.searchsorted(tel.t, tel.t[-1] - 5.0))
    _, plain = minmax_decimate(tel.t[i0:] - tel.t[-1], {"z": tel["z_m"][i0:]}, 440)
    assert not np.isnan(plain["z"]).any()  # plain decimation would draw straight across
    gap = np.flatnonzero(np.isnan(z))
    assert gap.size == 1 and -2.0 <= x[gap[0]] <= -1.98  # the gap, at its time (6.0 s - 8 s)
    assert np.all(np.diff(x) >= 0)  # still in time order (uPlot needs x ascending)


def test_chart_rules_refuse_what_cannot_be_drawn_with_the_reason():
    with pytest.raises(lay.LayoutError, match=r"unknown telemetry column 'zz_m'.*did you mean z_m"):
        lay.make_chart("time", ["zz_m"])
    with pytest.raises(lay.LayoutError, match=r"the stride table has stride:kappa"):
        lay.make_chart("time", ["kappa"])
    with pytest.raises(lay.LayoutError, match="text column of the stride table"):
        lay.make_chart("time", ["stride:reason"])
    with pytest.raises(lay.LayoutError, match="XY chart pairs samples of one table"):
        lay.make_chart("z_m", ["stride:kappa"])
    with pytest.raises(lay.LayoutError, match="time base"):
        lay.make_chart("t_s", ["z_m"])
    with pytest.raises(lay.LayoutError, match="at most 8 series"):
        lay.make_chart("time", lay.TELEMETRY_PLOTTABLE[:9])
    with pytest.raises(lay.LayoutError, match="outside"):
        lay.make_chart("time", ["z_m"], window_s=0.0)


def test_layout_file_round_trip_and_overwrite_rule(tmp_path):
    layout = lay.Layout(
        "phase planes",
        (
            lay.make_chart("z_m", ["zdot_mps"], "vertical"),
            lay.make_chart("time", ["theta1_rad", "stride:beta_td"], window_s=10.0),
            lay.make_chart("stride:kappa", ["stride:apex_z", "stride:speed_mean"]),
        ),
    )
    p = lay.save_layout(layout, tmp_path)
    assert p == tmp_path / "phase planes.json"
    assert lay.load_layout(p) == layout
    assert lay.list_layouts(tmp_path) == ["phase planes"]
    doc = json.loads(p.read_text())
    assert doc["format"] == lay.FORMAT and doc["charts"][1]["y"] == ["theta1_rad", "stride:beta_td"]
    with pytest.raises(OutputExistsError):
        lay.save_layout(layout, tmp_path)
    lay.save_layout(lay.Layout("phase planes", layout.charts[:1]), tmp_path, force=True)
    assert len(lay.load_layout(p).charts) == 1


@pytest.mark.parametrize(
    "edit, where, why",
    [
        (lambda d: d["charts"][1]["y"].append("zz_m"), "charts[1]", "unknown telemetry column"),
        (lambda d: d.update(version=7), "version", "reads version 1"),
        (lambda d: d.update(format="x"), "format", "expected"),
        (lambda d: d.update(name="../etc/passwd"), "name", "use 1-64 letters"),
        (lambda d: d["charts"][0].update(colour="red"), "charts[0]", "unknown key(s) colour"),
        (lambda d: d["charts"][0].update(y="z_m"), "charts[0].y", "expected a list"),
    ],
)
def test_a_bad_layout_file_names_the_file_the_key_and_the_problem(tmp_path, edit, where, why):
    doc = lay.Layout(
        "ok", (lay.make_chart("z_m", ["zdot_mps"]), lay.make_chart("time", ["x_m"]))
    ).to_dict()
    edit(doc)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(lay.LayoutError) as e:
        lay.load_layout(p)
    msg = str(e.value)
    assert str(p) in msg and where in msg and why in msg, msg


def test_broken_json_says_where(tmp_path):
    p = tmp_path / "broken.json"
    p.write_text('{"format": "jerboa-lab/plot-layout",\n "version": 1,,}')
    with pytest.raises(lay.LayoutError, match=r"broken.json: not JSON: .* line 2"):
        lay.load_layout(p)


class FixedFeed:
    """A telemetry table that is always 'now' (its newest sample is the present)."""

    def __init__(self, tel: Telemetry) -> None:
        self.tel = tel

    def telemetry_window(self, seconds=None):
        t_end = float(self.tel.t[-1])
        part = self.tel if seconds is None else self.tel.window(t_end - seconds, t_end + 1.0)
        meta = copy.copy(part.meta)
        meta.t0_unix = time.time() - t_end
        part.meta = meta
        return part


@pytest.fixture
def dashboard_factory(profile):
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.server import free_port, open_server

    made = []

    def make(tel, **kw):
        web = open_server(port=free_port())
        app = LabApp(web, profile, None)
        made.append((web, app))
        return Dashboard(app, FixedFeed(tel), profile, overlay=None, **kw)

    yield make
    for web, app in made:
        app.stop()
        web.stop()


def test_charts_built_in_the_page_save_and_restore_with_layout(tmp_path, dashboard_factory):
    tel = hop_telemetry(gap=(0.0, 0.0))
    dash = dashboard_factory(tel, layouts_dir=tmp_path)
    b = dash.plot_builder
    # an XY chart and a two-series time chart, picked with the tab's widgets
    b.x_dd.value = "z_m"
    b.y_dd.value = "zdot_mps"
    b._add_series()
    b._create()
    b.x_dd.value = "time"
    b.y_dd.value = "z_m"
    b._add_series()
    b.y_dd.value = "phi1_rad"
    b._add_series()
    b.y_dd.value = "stride:kappa"
    b._add_series()
    b.window_num.value = 3.0
    b.title_text.value = "height and pitch"
    b._create()
    assert [c.spec.title for c in b.charts] == ["zdot_mps vs z_m", "height and pitch"]
    # a refused series says why and is not added
    b.x_dd.value = "z_m"
    b.y_dd.value = "stride:apex_z"
    b._add_series()
    assert "XY chart pairs samples of one table" in b.builder_md.content and not b.pending
    dash.update()
    x, y = b.charts[0].plot.data
    z = tel["z_m"]
    # every plotted pair is a row of the telemetry, and the newest row is the last one
    rows = np.searchsorted(tel.t, tel.t[-1] - 5.0) + decimate_index(
        len(tel) - np.searchsorted(tel.t, tel.t[-1] - 5.0), pb.MAX_XY_POINTS
    )
    np.testing.assert_array_equal(x[1:-1], z[rows])
    np.testing.assert_array_equal(y[1:-1], tel["zdot_mps"][rows])
    t3 = b.charts[1].plot.data
    assert t3[0][0] >= -3.0 and len(t3) == 1 + 3 + len(CATEGORIES)
    # saved under its name, listed, refused a second time without "replace"
    b.name_text.value = "hops"
    b._save()
    saved = lay.load_layout(tmp_path / "hops.json")
    assert [c.to_dict() for c in saved.charts] == [c.spec.to_dict() for c in b.charts]
    assert saved.charts[1].window_s == 3.0 and "stride:kappa" in saved.charts[1].y
    assert "hops" in b.saved_dd.options
    b._save()
    assert "Not saved" in b.layout_md.content and "exists" in b.layout_md.content
    # a layout someone shared, dropped into the folder, appears on Refresh list
    lay.save_layout(lay.Layout("shared", saved.charts[:1]), tmp_path)
    assert "shared" not in b.saved_dd.options
    b._refresh_saved()
    assert set(b.saved_dd.options) == {"hops", "shared"}
    # removed, then loaded back from the list
    for c in list(b.charts):
        b.remove_chart(c)
    assert not b.charts
    b.saved_dd.value = "hops"
    b._load()
    assert [c.spec for c in b.charts] == list(saved.charts)
    # and a new dashboard started with --layout opens with the same charts
    dash2 = dashboard_factory(tel, layout=lay.load_layout(tmp_path / "hops.json"))
    assert [c.spec for c in dash2.plot_builder.charts] == list(saved.charts)


def test_a_bad_layout_is_refused_before_the_server_starts(tmp_path, capsys):
    from jerboa_lab.cli import main

    p = tmp_path / "l.json"
    doc = lay.Layout("l", (lay.make_chart("z_m", ["zdot_mps"]),)).to_dict()
    doc["charts"][0]["y"] = ["zdot_mp"]
    p.write_text(json.dumps(doc))
    rc = main(["dashboard", "--replay", str(tmp_path / "none.mcap"), "--layout", str(p)])
    err = capsys.readouterr().err
    assert rc == 1
    assert "unknown telemetry column 'zdot_mp'" in err and "did you mean zdot_mps" in err, err
    assert "Traceback" not in err
