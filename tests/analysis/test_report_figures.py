"""The report's figures and tables as a paper would need them (issue 13 item 3 and 4).

One palette and units across figures, means only where enough strides contribute, variable
names on row labels, templates dashed, the PNG at the documented dpi, real tables in HTML/PDF.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jerboa_lab.analysis import style
from jerboa_lab.analysis.averages import group_averages, stride_samples
from jerboa_lab.analysis.report import (
    composition_figure,
    mean_min_strides,
    return_map_figure,
    summary_cells,
    summary_table,
    table_figure,
    write_report,
)
from jerboa_lab.analysis.returnmaps import template_return_maps
from jerboa_lab.analysis.strides import analyze
from tests.analysis.synth import SynthSpec, generate


@pytest.fixture(scope="module")
def bodies():
    """Two synthetic runs labelled as the planar and vertical bodies (strides of varied length,
    so the time-aligned averages thin out towards the end of the window)."""
    runs = {
        "planar": analyze(generate(SynthSpec(n_strides=9, seed=1)).tel, file="p"),
        "vertical": analyze(
            generate(SynthSpec(n_strides=9, seed=2, tail_amp=0.3, pump=7.0)).tel, file="v"
        ),
    }
    for body, a in runs.items():
        a.table["body"] = body
    samples = []
    for a in runs.values():
        s = stride_samples(a, align="time", n=160, t_max=0.34)
        s.table["body"] = a.table["body"].iloc[0]
        samples.append(s)
    table = pd.concat([a.table for a in runs.values()], ignore_index=True)
    avg = group_averages(samples, "body")
    maps = template_return_maps(table, group_by="body", n_boot=50)
    return avg, table, maps


@pytest.fixture(scope="module")
def figs(bodies):
    """The composition and return-map figures of ``bodies`` (drawn once, read by many tests)."""
    avg, _table, maps = bodies
    comp, rm = composition_figure(avg), return_map_figure(maps)
    yield comp, rm
    _close(comp)
    _close(rm)


def _close(fig) -> None:
    import matplotlib.pyplot as plt

    plt.close(fig)


def _data_lines(ax):
    """The solid, coloured (non-black, non-grey) lines of an axes: the measured means."""
    import matplotlib.colors as mc

    out = []
    for ln in ax.lines:
        rgb = mc.to_rgb(ln.get_color())
        if ln.get_linestyle() == "-" and not np.allclose(rgb, rgb[0]):
            out.append(ln)
    return out


def test_rows_are_bodies_in_paper_order_with_one_palette(bodies, figs) -> None:
    avg, _table, _maps = bodies
    comp, rm = figs
    axes = np.array(comp.axes).reshape(-1, 4)
    assert axes.shape == (2, 4)  # rows = bodies, columns = the four templates
    import matplotlib.colors as mc

    for row, body in zip(axes, ("vertical", "planar"), strict=True):  # the paper's order
        want = mc.to_hex(style.BODY_COLOURS[body])
        for ax in row:
            (line,) = _data_lines(ax)
            assert mc.to_hex(line.get_color()) == want
    # the same body, the same colour in the return maps (scatter markers)
    kappa = rm.axes[0]
    marker_colours = {mc.to_hex(ln.get_color()) for ln in kappa.lines if ln.get_marker() == "."}
    assert marker_colours == {mc.to_hex(style.BODY_COLOURS[b]) for b in avg}
    # one legend per figure naming both bodies and the template
    for fig in (comp, rm):
        (leg,) = fig.legends
        texts = [t.get_text() for t in leg.get_texts()]
        assert {"vertical", "planar", "template"} <= set(texts)


def test_same_units_for_a1_in_both_figures_and_every_axis_labelled(bodies, figs) -> None:
    avg, table, _maps = bodies
    comp, rm = figs
    axes = np.array(comp.axes).reshape(-1, 4)
    for ax in [*comp.axes, *[a for a in rm.axes if a.axison]]:
        for label in (ax.get_xlabel(), ax.get_ylabel()):
            assert re.search(r"\(.+\)", label) or label.startswith("κ"), label
    assert "g·m²·rad" in axes[0, 2].get_ylabel() and "g·m²·rad" in rm.axes[2].get_ylabel()
    # the numbers are in that unit: the mean a1 curve is 1000 x the SI mean
    (line,) = _data_lines(axes[1, 2])
    g = avg["planar"]
    ok = np.isfinite(line.get_ydata())
    np.testing.assert_allclose(line.get_ydata()[ok], 1e3 * g.mean["a1"][ok])
    pitch = rm.axes[2]
    planar = table[(table["body"] == "planar") & table["valid"]]
    xs = np.concatenate([ln.get_xdata() for ln in pitch.lines if ln.get_marker() == "."])
    assert np.isin(np.round(1e3 * planar["a1_td"].to_numpy()[:-1], 9), np.round(xs, 9)).all()


def test_means_only_where_n_strides_contribute_and_n_is_stated(bodies) -> None:
    avg, _, _ = bodies
    g = avg["vertical"]
    assert g.count["a2"].min() < g.n_strides  # the window outlasts some strides: a thinning tail
    for n_min in (None, 7):
        comp = composition_figure(avg, min_strides=n_min)
        try:
            want = mean_min_strides(g.n_strides, n_min)
            axes = np.array(comp.axes).reshape(-1, 4)
            (line,) = _data_lines(axes[0, 3])  # vertical row, shape column
            y = np.asarray(line.get_ydata(), float)
            enough = g.count["a2"] >= want
            assert np.isfinite(y[enough]).all() and np.isnan(y[~enough]).all()
            assert (~enough).any() and enough.any()
            texts = [t.get_text() for t in axes[0, 0].texts]
            assert any(f"n = {g.n_strides}, mean where ≥ {want}" in t for t in texts)
        finally:
            _close(comp)


def test_row_labels_name_their_variable_and_sit_outside_the_axes(bodies) -> None:
    avg, _, _ = bodies
    relabelled = {k.replace("planar", "10.0").replace("vertical", "8.0"): v for k, v in avg.items()}
    comp = composition_figure(relabelled, group_by="gain_k_t")
    try:
        comp.canvas.draw()
        renderer = comp.canvas.get_renderer()
        axes = np.array(comp.axes).reshape(-1, 4)
        labels = []
        for row in axes:
            (t,) = row[0].texts
            labels.append(t.get_text().splitlines()[0])
            box = t.get_window_extent(renderer)
            for ax in comp.axes:  # the label overlaps no axes (no curve, no template arc)
                assert not box.overlaps(ax.get_window_extent(renderer))
        assert labels[0].startswith("k_t = 8") and labels[1].startswith("k_t = 10")  # by value
        assert all("N·m" in lb or "rad" in lb or "=" in lb for lb in labels)
    finally:
        _close(comp)


def test_template_dashed_data_solid(figs) -> None:
    comp, _ = figs
    import matplotlib.colors as mc

    axes = np.array(comp.axes).reshape(-1, 4)
    for ax in axes[:, [0, 1, 3]].ravel():  # vertical, leg and shape have a template
        black = [ln for ln in ax.lines if mc.to_hex(ln.get_color()) == "#000000"]
        assert black and all(ln.get_linestyle() == "--" for ln in black)
        assert all(ln.get_linestyle() == "-" for ln in _data_lines(ax))


def test_png_is_written_at_200_dpi(bodies, tmp_path: Path) -> None:
    from PIL import Image

    avg, table, maps = bodies
    out = write_report(tmp_path / "fig.png", avg, table, maps)
    im = Image.open(out)
    assert im.info["dpi"] == pytest.approx((style.DPI, style.DPI), abs=0.01)
    comp = composition_figure(avg, title="Jerboa Lab report")
    try:
        comp.canvas.draw()
        bbox = comp.get_tightbbox(comp.canvas.get_renderer())  # inches
        pad = 2 * 0.1  # savefig's default pad_inches around the tight box
        want = (np.array([bbox.width, bbox.height]) + pad) * style.DPI
        np.testing.assert_allclose(im.size, want, atol=8)  # text hinting differs by dpi
        assert im.size[0] > 1200  # not the 724 px of a 100 dpi save
    finally:
        _close(comp)


def test_summary_cells_fixed_decimals_in_display_units(bodies) -> None:
    _, table, _ = bodies
    summ = summary_table(table, "body")
    assert list(summ["group"]) == ["vertical", "planar"]  # the paper's order
    head, rows = summary_cells(summ)
    assert "stance (ms)" in head and "apex z (mm)" in head
    v = table[(table["body"] == "vertical") & table["valid"]]
    st = rows[0][head.index("stance (ms)")]
    assert st == f"{1e3 * v['stance_s'].mean():.1f} ± {1e3 * v['stance_s'].std(ddof=0):.1f}"
    # never scientific notation, even for a tiny value
    tiny = summ.copy()
    tiny["kappa std"] = 2.348e-06
    _, trows = summary_cells(tiny)
    assert all("e-" not in c and "e+" not in c for r in trows for c in r)


def test_html_summary_is_a_real_table_that_fits(bodies, tmp_path: Path) -> None:
    avg, table, maps = bodies
    out = write_report(tmp_path / "r.html", avg, table, maps)
    text = out.read_text()
    summary = text[text.index('<table class="summary">') :]
    summary = summary[: summary.index("</table>")]
    assert summary.count("<tr>") == 1 + 2  # header + the two bodies
    assert "<th>stance (ms)</th>" in summary
    assert not re.search(r"\d[eE][-+]\d", summary)
    assert "max-width" in text and "overflow-x:auto" in text
    v = table[(table["body"] == "planar") & table["valid"]]
    cells = re.sub(r"<[^>]+>", "", summary.replace("<td", "|<td"))
    assert f"|{v['kappa'].mean():.3f} ± {v['kappa'].std(ddof=0):.3f}|" in cells


def test_pdf_table_page_is_a_table_inside_the_page(bodies, tmp_path: Path) -> None:
    from matplotlib.table import Table

    avg, table, maps = bodies
    head, rows = summary_cells(summary_table(table, "body"))
    fig = table_figure("report", [("Stride summary", head, rows)], notes=["bad.log: damaged"])
    try:
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        (tab,) = [c for ax in fig.axes for c in ax.get_children() if isinstance(c, Table)]
        cells = tab.get_celld()
        assert cells[(1, 0)].get_text().get_text() == rows[0][0]
        assert cells[(0, head.index("apex z (mm)"))].get_text().get_text().startswith("apex z")
        page = fig.bbox
        for cell in cells.values():  # every cell, and its text, on the page
            ext = cell.get_window_extent(r)
            assert page.x0 <= ext.x0 and ext.x1 <= page.x1 and page.y0 <= ext.y0
            txt = cell.get_text().get_window_extent(r)
            assert txt.width <= ext.width + 1.0
    finally:
        _close(fig)
    out = write_report(tmp_path / "r.pdf", avg, table, maps)
    data = out.read_bytes()
    assert data[:4] == b"%PDF" and len(re.findall(rb"/Type\s*/Page\b", data)) == 3


def test_palette_is_one_colour_per_body_whatever_else_is_grouped() -> None:
    mixed = style.group_colours(["planar", "0.1", "vertical", "0.15"])
    assert mixed["planar"] == style.BODY_COLOURS["planar"]
    assert mixed["vertical"] == style.BODY_COLOURS["vertical"]
    assert len(set(mixed.values())) == 4  # the extra groups take distinct extra colours
    assert style.group_colours(["0.15", "0.1"]) == {"0.1": mixed["0.1"], "0.15": mixed["0.15"]}
    assert style.ordered_groups(["10.0", "planar", "8.0", "vertical"]) == [
        "vertical",
        "planar",
        "8.0",
        "10.0",
    ]
    assert style.group_label("gain_k_t", "10.0", "N·m") == "k_t = 10 N·m"
    assert style.group_label("body", "planar") == "planar"
