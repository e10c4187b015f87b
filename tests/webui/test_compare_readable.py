"""Compare's content, readable: the composition as interactive charts holding the composition's
own numbers, tables with plain headings, the invalid strides with the reason in words, and the
verdicts as a table with the CLI's numbers (the browser side is test_browser_compare.py)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from jerboa_lab.webui import compare, views

RAW_NAMES = ("t_td", "t_next_td", "valid False", "valid True", "apex_z", "speed_mean")


@pytest.fixture(scope="module")
def entries(profile):
    """Two simulated bodies; the point-mass run loses 0.3 s of data (a gap) mid-run."""
    from jerboa_lab.cli.simbridge import run_simulation

    pm = run_simulation(compare.SimRequest(body="point-mass", n_strides=14), profile)
    gap = (pm.t > 1.5) & (pm.t < 1.8)
    pm.columns["valid"][gap] = False  # what the converter marks where frames are missing
    for c in ("x_m", "z_m", "theta1_rad", "phi1_rad"):
        pm.columns[c][gap] = np.nan
    planar = run_simulation(compare.SimRequest(body="planar", n_strides=10), profile)
    return [
        compare.entry_from_telemetry(pm, profile, "pm.mcap"),
        compare.entry_from_telemetry(planar, profile, "planar.mcap"),
    ]


def _table_rows(md: str) -> list[list[str]]:
    return [
        [c.strip() for c in ln.strip()[1:-1].split("|")]
        for ln in md.splitlines()
        if ln.startswith("|")
    ]


def test_composition_charts_carry_the_composition(entries, profile):
    groups = compare.groups_of(entries, "body")
    comps = {k: compare.composition(v, profile) for k, v in groups.items()}
    assert all(c is not None for c in comps.values())
    for key, title in compare.COLUMNS:
        chart = compare.composition_chart(comps, key, title)
        data, series = chart["data"], chart["series"]
        assert len(data) == len(series) == 2 + 3 * len(comps) + 1
        assert len({len(d) for d in data}) == 1  # one x grid for every series
        t = data[0]
        assert np.all(np.diff(t) > 0) and t[0] == 0.0
        assert t[-1] == pytest.approx(max(c.t[-1] for c in comps.values()))
        for k, (label, c) in enumerate(comps.items()):
            m, hi, lo = data[2 + 3 * k : 5 + 3 * k]
            assert series[2 + 3 * k]["label"] == f"{label} (n={c.n_strides})"
            # the group's mean at its own grid points, NaN past its own stride
            inside = t <= c.t[-1] + 1e-12
            want = np.interp(t[inside], c.t, c.mean[key])
            np.testing.assert_allclose(m[inside], want, rtol=0, atol=1e-12)
            assert np.all(np.isnan(m[~inside]))
            ok = np.isfinite(m)
            np.testing.assert_allclose((hi - lo)[ok] / 2, np.interp(t[ok], c.t, c.std[key]))
            assert {"series": (3 + 3 * k, 4 + 3 * k)} == {"series": chart["bands"][k]["series"]}
        # stance of the first group shaded, on its own 0..1 scale
        first = next(iter(comps.values()))
        assert np.array_equal(data[1] > 0, t <= first.stance_s)
        assert series[1]["scale"] == "stance"
        assert series[-1]["label"] == "template"
    assert compare.composition_chart({}, "chi_m", "x") is None


def test_summary_and_invalid_strides_in_plain_words(entries):
    groups = compare.groups_of(entries, "body")
    md = compare.summary_markdown(groups)
    head = _table_rows(md)[0]
    assert head[:3] == ["group", "runs", "valid strides"]
    assert all(re.search(r"\(|κ|group|runs|strides|events", h) for h in head)  # units given
    pm = entries[0].table
    bad = pm[~pm["valid"].astype(bool)]
    assert len(bad) >= 1 and all("gap" in r for r in bad["reason"])  # the gap shows
    inv = compare.invalid_strides_markdown(entries)
    assert f"- pm.mcap: {len(bad)} of {len(pm)} strides invalid" in inv
    pl = entries[1].table
    assert f"- planar.mcap: {(~pl['valid']).sum()} of {len(pl)} strides invalid" in inv
    rows = _table_rows(inv)
    assert rows[0] == ["run", "stride", "TD at (s)", "why"]
    listed = {(r[0], int(r[1])): r for r in rows[2:]}
    for _, r in bad.iterrows():
        run, stride, t_td, why = listed[("pm.mcap", int(r["stride"]))]
        assert float(t_td) == pytest.approx(float(r["t_td"]), abs=0.005)
        assert why == views.reason_text(r["reason"]) and why.startswith("data gap")
    for text in (md, inv):
        assert not any(name in text for name in RAW_NAMES)


def test_invalid_strides_list_is_bounded():
    import pandas as pd

    table = pd.DataFrame(
        {
            "stride": np.arange(30),
            "t_td": 0.25 * np.arange(30),
            "valid": np.zeros(30, bool),
            "reason": ["slip"] * 30,
        }
    )
    e = compare.Entry("many.mcap", None, table, {}, np.zeros(0))
    md = compare.invalid_strides_markdown([e], max_rows=12)
    rows = _table_rows(md)
    assert [int(r[1]) for r in rows[2:]] == list(range(18, 30))  # the newest twelve
    assert "… and 18 more before these" in md and "toe slipped" in md


def test_verdicts_table_has_the_clis_numbers(entries, profile):
    import pandas as pd

    from jerboa_lab.analysis.returnmaps import format_verdicts, template_return_maps

    groups = compare.groups_of(entries, "body")
    tabs = []
    for label, es in groups.items():
        for e in es:
            t = e.table.copy()
            t["file"], t["group"] = e.label, label
            tabs.append(t)
    maps = template_return_maps(
        pd.concat(tabs, ignore_index=True), group_by="group", profile=profile, n_boot=50
    )
    md = compare.verdicts_table(maps)
    rows = _table_rows(md)
    assert rows[0][:3] == ["group", "map", "pairs"] and "full model" not in rows[0]
    assert all(len(r) == len(rows[0]) for r in rows)  # no cell broke the table
    cli = format_verdicts(maps).splitlines()
    for r in rows[2:]:
        group, name, pairs, eig = r[:4]
        rm = maps[group][name]
        assert int(pairs) == rm.n_pairs
        line = next(ln for ln in cli if ln.split()[:2] == [group, name])
        assert eig.split(" (")[0] in line  # the measured eigenvalues as the CLI prints them
        if rm.degenerate is None and np.isfinite(rm.radius_ci[0]):
            assert r[4] == f"{rm.radius_ci[0]:.2f} – {rm.radius_ci[1]:.2f}"
    assert len(rows) - 2 == sum(len(res) for res in maps.values())
