"""Compare readable at 1280x720 in headless chromium, as ``jerboa-lab dashboard --compare`` shows it.

Two recordings from ``jerboa-lab sim`` (the second with 0.4 s of its frames dropped, so two of its
strides are invalid) are opened in the compare-only dashboard. In the browser:

- each composition chart is drawn at the size it is shown (the canvas has at least as many
  pixels as its box: never a picture scaled down) and is at least 700 px wide, and no image in
  the page is shown smaller than it is;
- no table overflows its container horizontally, nor the panel (scrollWidth <= clientWidth);
- the invalid strides are listed with the reason in words, and no raw column name is shown.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from jerboa_lab.webui.compare import COLUMNS

from .browser import browser_page, have_browser, jerboa_lab, screenshot, wait_text

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not have_browser(), reason="needs playwright and /usr/bin/chromium"),
]

GAP_S = (3.0, 3.4)  # recording seconds with every frame dropped


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    from jerboa_lab.ingest.mcap import RecordingWriter, read_recording

    d = tmp_path_factory.mktemp("compare_browser")
    r = subprocess.run(
        [sys.executable, "-m", "jerboa_lab", "sim", "--body", "point-mass", "--duration", "8",
         "-o", "steady.mcap", "--no-progress"],
        cwd=d, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    rec = read_recording(d / "steady.mcap")
    fr = rec.frames.sorted_by_time()
    rel = fr.t - fr.t[0]
    fr = fr.take(np.flatnonzero(~((rel >= GAP_S[0]) & (rel < GAP_S[1]))))
    with RecordingWriter(d / "gap.mcap", rec.profile()) as w:
        w.write_frames(fr)
    # what `jerboa-lab strides gap.mcap` finds invalid (the page must list the same)
    from jerboa_lab.analysis.strides import analyze
    from jerboa_lab.model.convert import frames_to_telemetry

    table = analyze(frames_to_telemetry(fr, rec.profile()), rec.profile()).table
    invalid = table[~table["valid"].astype(bool)]
    assert 1 <= len(invalid) <= 12 and all("gap" in r for r in invalid["reason"])
    return d, ["steady.mcap", "gap.mcap"], len(invalid), len(table)


CHARTS_JS = """(titles) => [...document.querySelectorAll('.uplot')]
  .filter(u => titles.includes((u.querySelector('.u-title') || {}).textContent))
  .map(u => { const c = u.querySelector('canvas'); const r = c.getBoundingClientRect();
              return {title: u.querySelector('.u-title').textContent, px: c.width,
                      shown: r.width, dpr: window.devicePixelRatio}; })"""

PANEL_JS = """() => { let e = [...document.querySelectorAll('strong')]
    .find(s => s.textContent === 'Return maps');
  while (e && !e.querySelector('[role=tab][title=Compare]')) e = e.parentElement;
  return e; }"""

OVERFLOW_JS = f"""() => {{ const panel = ({PANEL_JS})();
  return [...panel.querySelectorAll('table')]
    .filter(t => t.offsetParent !== null && !t.closest('.uplot'))
    .map(t => ({{head: t.innerText.slice(0, 40), table: [t.scrollWidth, t.clientWidth],
                 box: [t.parentElement.scrollWidth, t.parentElement.clientWidth]}})); }}"""

IMAGES_JS = f"""() => [...({PANEL_JS})().querySelectorAll('img')]
  .filter(i => i.offsetParent !== null).map(i => [i.naturalWidth, i.getBoundingClientRect().width])"""


def test_compare_is_readable_at_1280x720(recordings, tmp_path):
    from jerboa_lab.webui.server import free_port

    d, files, n_invalid, n_strides = recordings
    port = free_port()
    with (
        jerboa_lab(["dashboard", "--compare", *files], port, d) as run,
        browser_page(1280, 720) as page,
    ):
        page.set_default_timeout(120_000)
        page.goto(run.url)
        wait_text(page, r"Return maps")
        wait_text(page, rf"gap\.mcap: {n_invalid} of {n_strides} strides invalid")
        titles = [t for _, t in COLUMNS]
        page.wait_for_function(
            f"(t) => ({CHARTS_JS})(t).length === {len(titles)}", arg=titles, polling=500
        )
        screenshot(page, "compare-1280x720")
        charts = page.evaluate(CHARTS_JS, titles)
        for c in charts:  # drawn at its shown size (device pixels), wide enough to read
            assert c["px"] >= c["shown"] * c["dpr"] - 1 and c["shown"] >= 700, c
        for natural, shown in page.evaluate(IMAGES_JS):
            assert shown >= natural - 1, (natural, shown)
        tables = page.evaluate(OVERFLOW_JS)
        heads = " ".join(t["head"] for t in tables)
        assert "group" in heads and "run" in heads and "map" in heads  # summary, invalid, maps
        for t in tables:
            assert t["table"][0] <= t["table"][1] and t["box"][0] <= t["box"][1], t
        # the invalid strides with their reason, in words; no raw column names anywhere
        row = page.locator("table", has_text="why").locator("tbody tr", has_text="gap.mcap")
        assert row.count() == n_invalid
        for cells in (r.locator("td").all_inner_texts() for r in row.all()):
            assert cells[3].startswith("data gap"), cells
        body = page.inner_text("body")
        for raw in ("t_td", "valid False", "apex_z", "speed_mean"):
            assert raw not in body
