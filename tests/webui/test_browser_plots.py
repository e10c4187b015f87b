"""The Plots and Events tabs in headless chromium, clicked and typed as a user would.

An in-process dashboard over a replayed simulator run, with the control path on a fake robot
bus. In the page:

- pick z_m and zdot_mps in the dropdowns and create an XY chart (a phase plane); the chart's
  arrays, read from the browser's uPlot instance, are pairs of the recording's own
  (z_m, zdot_mps) rows; a series from the other table is refused with the reason; the layout is
  saved under a typed name (the JSON file holds the chart), the chart removed, and the layout
  loaded back from the list;
- start a trial and apply a gain: the Events tab lists both, newest first, the gain with the
  value the robot acknowledged, and the time chart draws a marker of each at its time.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from .browser import browser_page, button, field, have_browser, wait_text, wait_until
from .fakes import FakeRobotBus

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not have_browser(), reason="needs playwright and /usr/bin/chromium"),
]

TITLE = "zdot_mps vs z_m"
TOKEN = "browser-plots-token"
CHART_JS = """([title]) => {
  const reg = (window.__viserTestpoints || {}).uplots || {};
  for (const k in reg) {
    const u = reg[k].chart;
    const t = u.root.querySelector('.u-title');
    if (t && t.textContent === title)
      return u.data.map(a => Array.from(a, v => Number.isFinite(v) ? v : null));
  }
  return null;
}"""


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    from jerboa_lab.cli.simbridge import run_simulation
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.compare import SimRequest
    from jerboa_lab.webui.control import ControlPath
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.replay import ReplayFeed
    from jerboa_lab.webui.server import free_port, open_server

    profile = load_profile()
    tel = run_simulation(SimRequest(body="point-mass", n_strides=60), profile)
    feed = ReplayFeed(tel, speed=0.05)  # slow motion: minutes of data for a loaded machine
    layouts = tmp_path_factory.mktemp("layouts")
    web = open_server(port=free_port(), token=TOKEN)
    bus = FakeRobotBus(profile)
    ctl = ControlPath(bus, profile, web.token).start()
    holder: list = []
    app = LabApp(web, profile, ctl, status=lambda: holder[0].status() if holder else (None, None))
    # 5 page updates a second: this is about the Plots tab, and a CPU-starved browser keeps up
    dash = Dashboard(app, feed, profile, overlay=None, rate_hz=5.0, layouts_dir=layouts).start()
    holder.append(dash)
    try:
        yield tel, web, layouts, profile
    finally:
        dash.stop()
        app.stop()
        ctl.close()
        web.stop()


def pick(page, label: str, option: str) -> None:
    """Choose ``option`` in the viser dropdown labelled ``label`` (type to filter, click)."""
    box = field(page, label)
    box.click()
    box.fill(option)
    page.get_by_role("option", name=option, exact=True).click()
    wait_until(lambda: box.input_value() == option, what=f"{label} = {option}", page=page)


def chart(page, title: str):
    return page.evaluate(CHART_JS, [title])


def test_pick_columns_and_save_and_restore_a_layout(lab):
    tel, web, layouts, _profile = lab
    rows = {(float(a), float(b)) for a, b in zip(tel["z_m"], tel["zdot_mps"], strict=True)}
    with browser_page(1280, 900) as page:
        page.set_default_timeout(120_000)
        page.goto(f"http://127.0.0.1:{web.port}")
        page.get_by_role("tab", name="Plots").click()
        wait_text(page, "no charts yet")
        # a series of the stride table cannot be drawn against a telemetry column
        pick(page, "X axis", "z_m")
        pick(page, "Series", "stride:kappa")
        button(page, "Add series").click()
        wait_text(page, "Not added: an XY chart pairs samples of one table")
        # the phase plane: zdot against z
        pick(page, "Series", "zdot_mps")
        button(page, "Add series").click()
        wait_text(page, "series: zdot_mps")
        button(page, "Create chart").click()
        wait_until(
            lambda: (d := chart(page, TITLE)) is not None and len(d[0]) > 100,
            what="the XY chart with data",
            page=page,
        )
        x, y = chart(page, TITLE)
        pairs = [(a, b) for a, b in zip(x[1:-1], y[1:-1], strict=True) if b is not None]
        assert len(pairs) > 100
        assert all(p in rows for p in pairs)  # every point is a row of the recording
        z = np.array([a for a, _ in pairs])
        assert x[0] < z.min() and x[-1] > z.max() and y[0] is None and y[-1] is None
        # saved under a typed name
        field(page, "Layout name").fill("phase")
        button(page, "Save layout").click()
        wait_text(page, r"Saved phase \(1 chart")
        doc = json.loads((layouts / "phase.json").read_text())
        assert doc["charts"] == [{"title": TITLE, "x": "z_m", "y": ["zdot_mps"], "window_s": 5.0}]
        # removed, then restored from the list of saved layouts
        button(page, "Remove chart").click()
        wait_until(lambda: chart(page, TITLE) is None, what="the chart removed", page=page)
        wait_text(page, "no charts yet")
        pick(page, "Saved layouts", "phase")
        button(page, "Load layout").click()
        wait_text(page, r"Layout phase: 1 chart")
        wait_until(
            lambda: (d := chart(page, TITLE)) is not None and len(d[0]) > 100,
            what="the restored chart with data",
            page=page,
        )
        x, y = chart(page, TITLE)
        assert all((a, b) in rows for a, b in zip(x[1:-1], y[1:-1], strict=True) if b is not None)


def test_trial_and_gain_change_are_listed_and_drawn_as_events(lab):
    from jerboa_lab.webui.events import CATEGORIES

    _tel, web, _layouts, profile = lab
    spec = profile.gains["k_t"]
    value = f"{spec.min + 0.5 * (spec.max - spec.min):.4g}"
    names = list(CATEGORIES)
    with browser_page(1280, 900) as page:
        page.set_default_timeout(120_000)
        page.goto(f"http://127.0.0.1:{web.port}")
        button(page, "E-STOP").wait_for()
        field(page, "Token").fill(TOKEN)
        button(page, "Unlock").click()
        wait_text(page, "unlocked")
        # a time chart of z_m, to draw the events on
        page.get_by_role("tab", name="Plots").click()
        pick(page, "X axis", "time")
        pick(page, "Series", "z_m")
        button(page, "Create chart").click()
        wait_until(lambda: chart(page, "z_m") is not None, what="the time chart", page=page)
        # a trial, then a gain change
        field(page, "Event label").fill("hop A")
        button(page, "Start trial").click()
        wait_text(page, "Recorded trial_start")
        wait_until(lambda: button(page, "Apply k_t").is_enabled(), what="Apply enabled", page=page)
        field(page, "k_t exact").fill(value)
        button(page, "Apply k_t").click()
        wait_text(page, rf"k_t = {value}: applied")

        # both on the time chart: a 1 (the marker's top) in the gain and the trial series
        def marked() -> bool:
            d = chart(page, "z_m")
            return d is not None and all(1.0 in d[2 + names.index(k)] for k in ("gain", "trial"))

        wait_until(marked, what="event markers on the time chart", page=page)
        # ...and in the Events tab, newest first, the gain with the value applied
        page.get_by_role("tab", name="Events").click()
        wait_text(page, "gain change")
        rows = page.locator("#jerboa-events tbody tr").all_inner_texts()
        kinds = [r.split("\t")[1].strip() for r in rows]
        assert kinds.index("gain change") < kinds.index("trial start")
        gain_row = rows[kinds.index("gain change")]
        assert f"→ {float(value):.4g} {spec.unit} (applied" in gain_row
        assert "hop A" in rows[kinds.index("trial start")]
