"""Compare's charts colour a body as the report and the experiments do (analysis/style.py), so a
body has one colour in every figure and view; other groups take the style's extra colours."""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.analysis import style
from jerboa_lab.model.frames import Body
from jerboa_lab.webui import compare


def _comp(seed: int) -> compare.GroupComposition:
    """A small mean stride (the chart only reads its grid, means, stds and prediction)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 0.3 + 0.01 * seed, 40)
    keys = [k for k, _ in compare.COLUMNS]
    mean = {k: rng.normal(size=t.size) for k in keys}
    std = {k: np.abs(rng.normal(size=t.size)) for k in keys}
    return compare.GroupComposition(t, mean, std, 0.12, 5 + seed, {k: mean[k] * 0.9 for k in keys})


def _stroke_colours(chart) -> dict[str, str]:
    """Group label -> the stroke of its mean line (labels read ``LABEL (n=N)``)."""
    return {
        s["label"].rsplit(" (n=", 1)[0]: s["stroke"]
        for s in chart["series"]
        if " (n=" in s.get("label", "")
    }


def _hex_to_rgb(hex_colour: str) -> tuple[int, int, int]:
    return tuple(int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))


def test_bodies_take_the_style_colours_in_any_order():
    # grouped by body from entries as Compare groups them, in an order not the paper's
    entries = [
        compare.Entry(f"{b.label}.mcap", None, None, {}, np.zeros(0), body=b.label)
        for b in (Body.PLANAR, Body.VERTICAL, Body.POINT_MASS)
    ]
    groups = compare.groups_of(entries, "body")
    assert list(groups) == ["planar", "vertical", "point-mass"]
    comps = {label: _comp(k) for k, label in enumerate(groups)}
    for key, title in compare.COLUMNS:
        chart = compare.composition_chart(comps, key, title)
        strokes = _stroke_colours(chart)
        assert strokes == {b: style.BODY_COLOURS[b] for b in ("planar", "vertical", "point-mass")}
        # the ± std lines and the band are the group's colour too, fainter
        for k, label in enumerate(comps):
            i = 2 + 3 * k
            rgba = "rgba({},{},{},".format(*_hex_to_rgb(style.BODY_COLOURS[label]))
            for s in chart["series"][i + 1 : i + 3]:
                assert s["stroke"].startswith(rgba)
            assert chart["bands"][k]["fill"].startswith(rgba)
        assert chart["series"][-1]["stroke"] == "#000000"  # template: black, as the style's "k"


@pytest.mark.parametrize("by", ["tail mass", "file"])
def test_other_groups_take_the_styles_colours_for_the_same_groups(by):
    entries = [
        compare.Entry("b.mcap", None, None, {}, np.zeros(0), body="planar", tail_mass_kg=0.15),
        compare.Entry("a.mcap", None, None, {}, np.zeros(0), body="planar", tail_mass_kg=0.10),
    ]
    groups = compare.groups_of(entries, by)
    comps = {label: _comp(k) for k, label in enumerate(groups)}
    strokes = _stroke_colours(compare.composition_chart(comps, "chi_m", "χ"))
    assert strokes == style.group_colours(groups)  # what a report of these groups draws
    assert len(set(strokes.values())) == 2
    assert not set(strokes.values()) & set(style.BODY_COLOURS.values())  # not mistaken for a body
