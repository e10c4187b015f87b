"""The Plots tab: charts the user chooses, of any telemetry or stride-table column.

A chart (:class:`~jerboa_lab.webui.layouts.ChartSpec`) draws one or more series against time
(the newest ``window_s``, min/max decimated like the Live charts, with the session's events as
vertical markers, :func:`jerboa_lab.webui.events.marker_series`) or against another column of
the same table (XY: a phase plane such as ``z_m`` against ``zdot_mps``, or one stride
quantity against another). Stride-table series come from the session's stride table (the
analysis panel's, :class:`~jerboa_lab.webui.template_panel.SessionStrides`); on a time chart
each stride is a point at its touchdown.

The chart data are pure functions (:func:`time_chart_data`, :func:`xy_chart_data`): array
slices of the telemetry window, a few numpy calls per series, no per-row Python, so a page
update with several charts costs a fraction of a millisecond. The charts in the page are
shared by every browser, like the Live tab's; the whole set is saved and loaded as a named
layout (:mod:`jerboa_lab.webui.layouts`).

XY charts in uPlot's aligned mode: uPlot assumes the x array ascending and finds the drawn
span by binary search on it, so an unsorted trajectory would be drawn in part. Each XY data
array therefore starts with a point just below the smallest x and ends with one just above the
largest (their y values are NaN: nothing is drawn there); between them the arrays are the
table's columns, sample for sample, in time order. A sample whose x is unknown (a gap) keeps
the previous x with every y NaN, so gaps are drawn as gaps. Arrays with NaN go to the browser
as lists with ``null`` (:func:`jerboa_lab.webui.timeline.push_uplot`): uPlot breaks a line
only at ``null``, and a NaN in a y array would also void the chart's automatic y range.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.errors import JerboaError
from jerboa_lab.webui import events as ev
from jerboa_lab.webui import layouts as lay
from jerboa_lab.webui import timeline
from jerboa_lab.webui.views import decimate_index

log = logging.getLogger(__name__)

COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2")
MAX_TIME_POINTS = 440
MAX_XY_POINTS = 800
MAX_STRIDE_POINTS = 2000
NONE_SAVED = "(no saved layouts)"


# ------------------------------------------------------------------------------------- data
class StrideColumns:
    """The session stride table's columns as float arrays, converted once per table.

    The analysis thread replaces the table (a new object) every couple of seconds; between
    replacements every page update reuses the arrays.
    """

    def __init__(self) -> None:
        self._table: Any = None
        self._cols: dict[str, np.ndarray] = {}

    def of(self, table: Any) -> StrideColumns:
        if table is not self._table:
            self._table = table
            self._cols = {}
        return self

    def __len__(self) -> int:
        return 0 if self._table is None else len(self._table)

    def get(self, name: str) -> np.ndarray:
        """A column as float64 (NaN where the table has no value; all NaN if it has no such
        column, e.g. a producer that leaves an optional one out)."""
        a = self._cols.get(name)
        if a is None:
            n = len(self)
            if n and name in self._table:
                a = np.asarray(self._table[name].to_numpy(dtype=float, na_value=np.nan), float)
            else:
                a = np.full(n, np.nan)
            self._cols[name] = a
        return a


def _col(tel: Any, name: str, i0: int) -> np.ndarray:
    a = tel.columns.get(name)
    if a is None:
        return np.full(len(tel) - i0, np.nan)
    return a[i0:].astype(np.float64)


def time_chart_data(
    spec: lay.ChartSpec,
    tel: Any,
    strides: StrideColumns | None = None,
    log_: ev.EventLog | None = None,
    max_points: int = MAX_TIME_POINTS,
) -> tuple[np.ndarray, ...]:
    """(x, *series, *event markers) of a time chart; x is seconds before the newest sample.

    Telemetry series are min/max decimated with their gaps kept as breaks, as on the Live tab
    (:func:`jerboa_lab.webui.timeline.chart_series`);
    a stride series is NaN except at the sample nearest each touchdown in the window, where it
    holds that stride's value.
    """
    n_series = len(spec.y)
    n_markers = len(ev.CATEGORIES)
    t = tel.t if len(tel) else np.zeros(0)
    if len(t) < 2:
        return (
            np.array([-spec.window_s, 0.0]),
            *(np.full(2, np.nan) for _ in range(n_series + n_markers)),
        )
    t_new = float(t[-1])
    i0 = int(np.searchsorted(t, t_new - spec.window_s))
    tel_refs = [r for r in spec.y if lay.table_of(r) == "telemetry"]
    raw = {r: _col(tel, r, i0) for r in tel_refs}
    gap_s = timeline.GAP_PERIODS / (getattr(tel.meta, "rate_hz", 0.0) or 500.0)
    x, dec = timeline.chart_series(t[i0:] - t_new, raw, max_points, gap_s)
    out = []
    for r in spec.y:
        if r in dec:
            out.append(dec[r])
            continue
        y = np.full(len(x), np.nan)
        if strides is not None and len(strides) and len(x) >= 2:
            td = strides.get("t_td") - t_new
            val = strides.get(lay.column_of(r))
            inside = np.flatnonzero((td >= x[0]) & (td <= x[-1]))
            if inside.size:
                j = np.clip(np.searchsorted(x, td[inside]), 1, len(x) - 1)
                j = np.where(np.abs(x[j - 1] - td[inside]) <= np.abs(x[j] - td[inside]), j - 1, j)
                y[j] = val[inside]
        out.append(y)
    markers = (
        ev.marker_series(x, t_new, log_)
        if log_ is not None
        else [np.full(len(x), np.nan)] * n_markers
    )
    return (x, *out, *markers)


def _forward_fill(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x with each unknown sample given the previous known x, known mask)."""
    known = np.isfinite(x)
    idx = np.where(known, np.arange(len(x)), 0)
    np.maximum.accumulate(idx, out=idx)
    filled = x[idx]
    if not known[0]:  # leading unknowns: the first known x
        first = np.flatnonzero(known)
        filled[: first[0]] = x[first[0]]
    return filled, known


def _with_ends(x: np.ndarray, ys: Sequence[np.ndarray]) -> tuple[np.ndarray, ...]:
    lo, hi = float(np.min(x)), float(np.max(x))
    pad = 0.04 * (hi - lo) or max(1e-3, 0.04 * abs(hi))
    nan = np.array([np.nan])
    return (
        np.concatenate([[lo - pad], x, [hi + pad]]),
        *(np.concatenate([nan, y, nan]) for y in ys),
    )


def xy_arrays(x: np.ndarray, ys: Sequence[np.ndarray]) -> tuple[np.ndarray, ...]:
    """The XY data of columns ``x`` and ``ys`` (same rows): see the module docstring."""
    x = np.asarray(x, np.float64)
    if not np.isfinite(x).any():
        return (np.array([0.0, 1.0]), *(np.full(2, np.nan) for _ in ys))
    filled, known = _forward_fill(x)
    out = []
    for y in ys:
        y = np.asarray(y, np.float64)
        out.append(y if known.all() else np.where(known, y, np.nan))
    return _with_ends(filled, out)


def xy_chart_data(
    spec: lay.ChartSpec,
    tel: Any,
    strides: StrideColumns | None = None,
    max_points: int = MAX_XY_POINTS,
) -> tuple[np.ndarray, ...]:
    """(x, *series) of an XY chart: telemetry rows of the newest ``window_s`` (every k-th,
    at most ``max_points``), or the session's strides (the newest ``MAX_STRIDE_POINTS``)."""
    if lay.table_of(spec.x) == "strides":
        if strides is None or not len(strides):
            return xy_arrays(np.zeros(0), [np.zeros(0) for _ in spec.y])
        sl = slice(max(0, len(strides) - MAX_STRIDE_POINTS), None)
        return xy_arrays(
            strides.get(lay.column_of(spec.x))[sl],
            [strides.get(lay.column_of(r))[sl] for r in spec.y],
        )
    if not len(tel):
        return xy_arrays(np.zeros(0), [np.zeros(0) for _ in spec.y])
    t = tel.t
    i0 = int(np.searchsorted(t, float(t[-1]) - spec.window_s))
    idx = i0 + decimate_index(len(t) - i0, max_points)
    c = tel.columns
    nan = np.full(len(idx), np.nan)

    def pick(name: str) -> np.ndarray:
        a = c.get(name)
        return nan if a is None else a[idx].astype(np.float64)

    return xy_arrays(pick(spec.x), [pick(r) for r in spec.y])


def chart_config(spec: lay.ChartSpec) -> dict[str, Any]:
    """The uPlot options (series, scales, cursor) of a chart."""
    stride_xy = spec.xy and lay.table_of(spec.x) == "strides"
    series: list[dict[str, Any]] = [{"label": "t (s)" if not spec.xy else spec.x}]
    for i, r in enumerate(spec.y):
        colour = COLOURS[i % len(COLOURS)]
        s: dict[str, Any] = {"label": r, "stroke": colour, "width": 1.0}
        if stride_xy:  # strides are separate points, not a path
            s.update(
                stroke="rgba(0,0,0,0)",
                points={"show": True, "size": 5, "stroke": colour, "fill": colour},
            )
        elif not spec.xy and lay.table_of(r) == "strides":
            s.update(
                spanGaps=True, points={"show": True, "size": 5, "stroke": colour, "fill": colour}
            )
        else:
            s["points"] = {"show": False}
        series.append(s)
    if spec.xy:
        # zooming in x would cut an unsorted trajectory (see the module docstring): off
        return {
            "series": tuple(series),
            "scales": {"x": {"time": False}},
            "cursor": {"drag": {"x": False, "y": False}},
            "legend": {"show": True, "live": False},
        }
    series.extend(ev.marker_config())
    return {
        "series": tuple(series),
        "scales": {"x": {"time": False, "range": (-spec.window_s, 0.0)}, **ev.MARKER_SCALE},
        "legend": {"show": True},
    }


def chart_data(
    spec: lay.ChartSpec, tel: Any, strides: StrideColumns | None, log_: ev.EventLog | None
) -> tuple[np.ndarray, ...]:
    if spec.xy:
        return xy_chart_data(spec, tel, strides)
    return time_chart_data(spec, tel, strides, log_)


# ------------------------------------------------------------------------------------- page
class _Chart:
    def __init__(self, spec: lay.ChartSpec, folder: Any, plot: Any) -> None:
        self.spec = spec
        self.folder = folder
        self.plot = plot


class PlotBuilder:
    """The Plots tab's widgets and charts (shared by every browser, like the Live tab)."""

    def __init__(
        self,
        gui: Any,
        *,
        layouts_dir: str | Path | None = None,
        layout: lay.Layout | None = None,
        events: ev.EventLog | None = None,
        strides: Any = None,
    ) -> None:
        """``strides``: an object whose ``.table`` is the session stride table (pandas) or None."""
        self.gui = gui
        self.layouts_dir = (
            Path(layouts_dir).expanduser() if layouts_dir else lay.default_layouts_dir()
        )
        self.events = events
        self.strides_source = strides
        self._strides = StrideColumns()
        self._lock = threading.RLock()
        self.charts: list[_Chart] = []
        self.pending: list[str] = []
        self._build()
        if layout is not None:
            self.apply(layout)

    # ------------------------------------------------------------------ widgets
    def _build(self) -> None:
        gui = self.gui
        gui.add_markdown(
            "<small>Pick any telemetry column, or a stride-table column (<code>stride:</code>), "
            "against time or against another column of the same table (XY, e.g. a phase plane "
            "<code>z_m</code> vs <code>zdot_mps</code>). Vertical lines on the time charts are "
            "the session's events (see the Events tab). Save the charts as a named layout: a "
            f"JSON file in <code>{self.layouts_dir}</code> you can share.</small>"
        )
        self.charts_folder = gui.add_folder("Charts")
        with self.charts_folder:
            self.empty_md = gui.add_markdown("*no charts yet: build one below*")
        options = lay.column_options()
        with gui.add_folder("New chart"):
            self.x_dd = gui.add_dropdown("X axis", (lay.TIME, *options), initial_value=lay.TIME)
            self.y_dd = gui.add_dropdown("Series", options, initial_value="z_m")
            self.add_button = gui.add_button("Add series")
            self.pending_md = gui.add_markdown("series: *none yet*")
            self.window_num = gui.add_number(
                "Window (s)", lay.DEFAULT_WINDOW_S, min=0.1, max=lay.MAX_WINDOW_S, step=0.1
            )
            self.title_text = gui.add_text("Chart title", "", hint="empty: named after its series")
            self.create_button = gui.add_button("Create chart")
            self.clear_button = gui.add_button("Clear series")
            self.builder_md = gui.add_markdown("")
        with gui.add_folder("Layout"):
            self.name_text = gui.add_text("Layout name", "", hint="the file's name, without .json")
            self.replace_cb = gui.add_checkbox("Replace an existing file", False)
            self.save_button = gui.add_button("Save layout")
            saved = lay.list_layouts(self.layouts_dir) or [NONE_SAVED]
            self.saved_dd = gui.add_dropdown("Saved layouts", saved, initial_value=saved[0])
            self.load_button = gui.add_button("Load layout")
            self.refresh_button = gui.add_button("Refresh list", hint="files added to the folder")
            self.layout_md = gui.add_markdown("")
        self.add_button.on_click(lambda _e: self._add_series())
        self.clear_button.on_click(lambda _e: self._clear_pending())
        self.create_button.on_click(lambda _e: self._create())
        self.save_button.on_click(lambda _e: self._save())
        self.load_button.on_click(lambda _e: self._load())
        self.refresh_button.on_click(lambda _e: self._refresh_saved())

    def _show_pending(self) -> None:
        text = ", ".join(f"`{r}`" for r in self.pending) or "*none yet*"
        self.pending_md.content = f"series: {text}"

    def _add_series(self) -> None:
        ref = str(self.y_dd.value)
        with self._lock:
            if ref in self.pending:
                self.builder_md.content = f"`{ref}` is already in this chart"
                return
            try:
                lay.make_chart(str(self.x_dd.value), [*self.pending, ref])
            except lay.LayoutError as e:
                self.builder_md.content = f"Not added: {e}"
                return
            self.pending.append(ref)
            self._show_pending()
            self.builder_md.content = ""

    def _clear_pending(self) -> None:
        with self._lock:
            self.pending = []
            self._show_pending()

    def _create(self) -> None:
        with self._lock:
            try:
                spec = lay.make_chart(
                    str(self.x_dd.value),
                    self.pending or [str(self.y_dd.value)],
                    str(self.title_text.value),
                    self.window_num.value,
                )
                self.add_chart(spec)
            except (lay.LayoutError, JerboaError) as e:
                self.builder_md.content = f"Not created: {e}"
                return
            self.pending = []
            self._show_pending()
            self.title_text.value = ""
            self.builder_md.content = f"Created **{spec.title}**"

    def add_chart(self, spec: lay.ChartSpec) -> None:
        """Add a chart to the page (at the end of the Charts folder)."""
        with self._lock:
            if len(self.charts) >= lay.MAX_CHARTS:
                raise lay.LayoutError(f"at most {lay.MAX_CHARTS} charts: remove one first")
            gui = self.gui
            cfg = chart_config(spec)
            n = len(cfg["series"])
            with self.charts_folder:
                folder = gui.add_folder(spec.title)
            with folder:
                plot = gui.add_uplot(
                    (np.array([0.0, 1.0]), *(np.full(2, np.nan) for _ in range(n - 1))),
                    cfg["series"],
                    title=spec.title,
                    scales=cfg["scales"],
                    cursor=cfg.get("cursor"),
                    legend=cfg["legend"],
                    aspect=1.6 if spec.xy else 2.4,
                )
                remove = gui.add_button("Remove chart")
            chart = _Chart(spec, folder, plot)
            remove.on_click(lambda _e, c=chart: self.remove_chart(c))
            self.charts.append(chart)
            self.empty_md.visible = False

    def remove_chart(self, chart: _Chart) -> None:
        with self._lock:
            if chart in self.charts:
                self.charts.remove(chart)
                chart.folder.remove()
            self.empty_md.visible = not self.charts

    def clear(self) -> None:
        with self._lock:
            for c in list(self.charts):
                self.remove_chart(c)

    # ------------------------------------------------------------------ layouts
    def layout(self, name: str) -> lay.Layout:
        """The charts on the page now, as a layout called ``name``."""
        with self._lock:
            return lay.Layout(lay.check_name(name), tuple(c.spec for c in self.charts))

    def apply(self, layout: lay.Layout) -> None:
        """Replace the page's charts with a layout's."""
        with self._lock:
            self.clear()
            for spec in layout.charts:
                self.add_chart(spec)
            self.name_text.value = layout.name
            self.layout_md.content = f"Layout **{layout.name}**: {len(layout.charts)} chart(s)"

    def _save(self) -> None:
        try:
            layout = self.layout(str(self.name_text.value))
            if not layout.charts:
                raise lay.LayoutError("no charts to save: create one first")
            p = lay.save_layout(layout, self.layouts_dir, force=bool(self.replace_cb.value))
        except (JerboaError, OSError) as e:
            self.layout_md.content = f"Not saved: {e}"
            return
        self._refresh_saved(layout.name)
        self.layout_md.content = f"Saved **{layout.name}** ({len(layout.charts)} chart(s)) to `{p}`"

    def _refresh_saved(self, choose: str | None = None) -> None:
        """Re-read the layouts folder into the Saved layouts list."""
        names = lay.list_layouts(self.layouts_dir) or [NONE_SAVED]
        self.saved_dd.options = names
        if choose in names:
            self.saved_dd.value = choose

    def _load(self) -> None:
        name = str(self.saved_dd.value)
        if name == NONE_SAVED:
            self.layout_md.content = f"No saved layouts in `{self.layouts_dir}` yet"
            return
        try:
            self.apply(lay.load_layout(lay.layout_path(self.layouts_dir, name)))
        except (JerboaError, OSError) as e:
            self.layout_md.content = f"Not loaded: {e}"

    # ------------------------------------------------------------------ update
    def update(self, tel: Any) -> None:
        """Push every chart's data for this page update (call inside the update's batch)."""
        with self._lock:
            charts = list(self.charts)
        if not charts:
            return
        table = getattr(self.strides_source, "table", None)
        strides = self._strides.of(table) if table is not None else None
        for c in charts:
            try:
                # NaN goes out as null: uPlot breaks lines only there (timeline.push_uplot)
                timeline.push_uplot(c.plot, chart_data(c.spec, tel, strides, self.events))
            except Exception:  # one bad chart must not stop the page
                with self._lock:
                    still_shown = c in self.charts  # else it was removed during this update
                if still_shown:
                    log.exception("chart %r update failed", c.spec.title)
