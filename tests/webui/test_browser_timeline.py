"""The timeline in headless chromium, clicked and typed as a user would.

An in-process dashboard replays a simulator run whose bus lost 0.5 s of frames (the converter
marks those samples invalid). The replay waits for the browser; then the test pauses it with the
Pause button (the drawn newest time stops while the server keeps ticking), types a time into
the seek box (the charts jump there, full, with the gap drawn as a break: a null in the uPlot
series), zooms a chart by dragging across it, checks that the cursor is shared by the charts,
plays again (the zoom is kept), and sets the chart window, speed and loop from their widgets.
The charts are read through viser's uPlot testpoint
(``window.__viserTestpoints.uplots``). A second test drives the live buffer's timeline (a feed
with the live source's surface): Pause holds the charts while data keeps arriving and the alarm
banner stays quiet, "−1 s" steps back in the buffer, Go live returns to the newest sample.
"""

from __future__ import annotations

import time
from contextlib import contextmanager

import pytest

from .browser import browser_page, button, field, have_browser, screenshot, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not have_browser(), reason="needs playwright and /usr/bin/chromium"),
]

GAP = (6.0, 6.5)  # telemetry seconds of the frames lost on the bus

CHART = """([uuid]) => {
  const tp = window.__viserTestpoints && window.__viserTestpoints.uplots;
  const e = tp && tp[uuid];
  if (!e) return null;
  const u = e.chart;
  const y = Array.from(u.data[1]);
  return {x0: u.data[0][0], n: u.data[0].length, nulls: y.filter(v => v === null).length,
          last: y[y.length - 1], xmin: u.scales.x.min, xmax: u.scales.x.max,
          left: u.cursor.left, idx: u.cursor.idx};
}"""


def gappy_replay(profile):
    from jerboa_lab.model.convert import frames_to_telemetry
    from jerboa_lab.sim2d.canbus import FrameGenerator, TickBlock
    from jerboa_lab.sim2d.headless import simulate

    run = simulate(profile, "point-mass", n_strides=60, max_duration_s=60.0)
    frames = FrameGenerator(profile, "point-mass", t0_unix=time.time()).frames(
        TickBlock.from_simrun(run), gains=run.gains
    )
    t = frames.t - frames.t.min()
    return frames_to_telemetry(frames.take(~((t >= GAP[0]) & (t < GAP[1]))), profile)


def pick(page, label: str, option: str) -> None:
    """Choose ``option`` in the viser dropdown labelled ``label`` (type to filter, click)."""
    box = field(page, label)
    box.click()
    box.fill(option)
    page.get_by_role("option", name=option, exact=True).click()
    wait_until(lambda: box.input_value() == option, what=f"{label} = {option}", page=page)


def timeline_attr(page, name: str) -> str:
    return page.locator("#jerboa-timeline").get_attribute(f"data-{name}") or ""


def drawn_t(page) -> float:
    return float(timeline_attr(page, "t"))


def settle(page, timeout_s: float = 240.0) -> None:
    """Wait until the page renders frames again: software WebGL on two loaded cores can keep
    its main thread busy for tens of seconds after loading, and a click needs animation frames."""
    raf = "() => new Promise(r => requestAnimationFrame(() => r(1)))"

    def quick() -> bool:
        t = time.monotonic()
        page.evaluate(raf)
        return time.monotonic() - t < 0.5

    wait_until(quick, timeout_s, "the page to render frames", page)


def test_pause_seek_play_zoom_and_cursor_in_the_browser(profile, tmp_path):
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.replay import ReplayFeed
    from jerboa_lab.webui.server import free_port, open_server

    tel = gappy_replay(profile)
    # slow enough, and looping, that a CPU-starved page never sees the replay run out
    feed = ReplayFeed(tel, speed=0.5, loop=True, start="connect")
    web = open_server(port=free_port())
    app = LabApp(web, profile, None)
    # 5 page updates a second: this is about the timeline, and a starved browser keeps up
    dash = Dashboard(app, feed, profile, overlay=None, rate_hz=5.0, layouts_dir=tmp_path)
    ticks = [0]
    update = dash.update

    def counted() -> None:
        ticks[0] += 1
        update()

    dash.update = counted  # the loop calls self.update(): count the server's ticks
    dash.start()
    height = dash.plots["height"]._impl.uuid
    leg = dash.plots["leg"]._impl.uuid
    try:
        wait_until(lambda: ticks[0] >= 10, 30.0, "server ticks")
        assert not feed.timeline.state().started  # nobody connected: not started
        assert feed.position_s == float(tel.t[0])
        with browser_page(1400, 1000) as page:
            page.set_default_timeout(120_000)
            page.goto(f"http://127.0.0.1:{web.port}")
            page.locator("#jerboa-timeline").wait_for()
            settle(page)
            wait_until(lambda: timeline_attr(page, "state") == "playing", what="playing", page=page)
            wait_until(lambda: drawn_t(page) > 1.0, what="the replay advancing", page=page)

            # Pause: the drawn newest time stops while the server keeps ticking
            button(page, "Pause").click()
            wait_until(lambda: timeline_attr(page, "state") == "paused", what="paused", page=page)
            held = drawn_t(page)
            chart = page.evaluate(CHART, [height])
            n0 = ticks[0]
            wait_until(lambda: ticks[0] >= n0 + 10, 60.0, "10 server ticks while paused")
            button(page, "Play").wait_for()  # the page is still being updated...
            assert drawn_t(page) == held  # ...but the drawn time stands still
            assert page.evaluate(CHART, [height]) == chart
            assert abs(feed.position_s - held) < 0.1
            screenshot(page, "timeline-01-paused")

            # Seek: typed into the box, the charts jump there, whole, with the gap as a break
            target = GAP[1] + 2.0
            field(page, "Seek to t (s)").fill(f"{target:g}")
            button(page, "Seek").click()
            wait_until(
                lambda: abs(drawn_t(page) - target) < 0.11, what="the seek target", page=page
            )
            assert timeline_attr(page, "state") == "paused"  # seeking kept it paused

            def seeked() -> dict | None:
                c = page.evaluate(CHART, [height])
                return c if c and c["nulls"] > 0 else None

            wait_until(lambda: seeked() is not None, what="a null in the chart", page=page)
            c = seeked()
            assert c["x0"] == pytest.approx(-dash.window_s, abs=0.05)  # a full window
            screenshot(page, "timeline-02-seek-gap")

            # Zoom: a drag across the height chart narrows its x range, and data pushes keep it
            box = page.evaluate(
                "([u]) => { const o = window.__viserTestpoints.uplots[u].chart.over;"
                " o.scrollIntoView({block: 'center'}); const r = o.getBoundingClientRect();"
                " return {x: r.x, y: r.y, width: r.width, height: r.height}; }",
                [height],
            )
            y = box["y"] + box["height"] / 2
            page.mouse.move(box["x"] + 0.5 * box["width"], y)
            page.mouse.down()
            page.mouse.move(box["x"] + 0.7 * box["width"], y, steps=8)
            page.mouse.move(box["x"] + 0.8 * box["width"], y, steps=4)
            page.mouse.up()

            def zoomed() -> bool:
                c = page.evaluate(CHART, [height])
                return c is not None and c["xmax"] - c["xmin"] < 0.5 * dash.window_s

            wait_until(zoomed, what="a zoomed chart", page=page)

            # Cursor: hovering one chart puts the cursor on the others at the same time
            page.mouse.move(box["x"] + 0.3 * box["width"], y)
            page.mouse.move(box["x"] + 0.35 * box["width"], y, steps=3)
            wait_until(
                lambda: (page.evaluate(CHART, [leg]) or {}).get("idx") is not None,
                what="the shared cursor on another chart",
                page=page,
            )
            screenshot(page, "timeline-03-zoom-cursor")

            # Play: the clock runs again from there
            button(page, "Play").click()
            wait_until(lambda: drawn_t(page) > target + 0.3, what="playing again", page=page)
            assert timeline_attr(page, "state") == "playing"
            wait_until(zoomed, what="the zoom kept across data pushes", page=page)

            # the chart window (the timeline's zoom out), speed and loop, from their widgets
            pick(page, "Chart window (s)", "10")

            def window_10() -> bool:
                c = page.evaluate(CHART, [height])
                return c is not None and c["xmin"] == -10.0 and c["x0"] < -9.9

            wait_until(window_10, what="10 s charts, full", page=page)
            pick(page, "Speed", "×2")
            wait_until(lambda: timeline_attr(page, "speed") == "2", what="x2", page=page)
            assert feed.timeline.speed == 2.0
            field(page, "Loop").click()
            wait_until(lambda: timeline_attr(page, "loop") == "0", what="loop off", page=page)
            assert not feed.timeline.loop
            screenshot(page, "timeline-04-window-speed")
    finally:
        dash.stop()
        app.stop()
        web.stop()


class LiveLike:
    """A feed with the live source's surface and no timeline of its own (over a replay)."""

    def __init__(self, inner) -> None:
        self.inner = inner

    def telemetry_window(self, seconds=None):
        return self.inner.telemetry_window(seconds)


@contextmanager
def live_like_page(profile, tmp_path, speed: float, init_script: str | None = None):
    """A looping replay behind a live-like feed, its dashboard (5 updates/s) and a chromium
    page on it (``init_script`` added before it loads), loaded and settled: (dashboard, feed,
    page)."""
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.replay import ReplayFeed
    from jerboa_lab.webui.server import free_port, open_server

    src = ReplayFeed(gappy_replay(profile), speed=speed, loop=True)
    web = open_server(port=free_port())
    app = LabApp(web, profile, None)
    dash = Dashboard(app, LiveLike(src), profile, overlay=None, rate_hz=5.0, layouts_dir=tmp_path)
    dash.start()
    try:
        with browser_page(1400, 1000) as page:
            page.set_default_timeout(120_000)
            if init_script is not None:
                page.add_init_script(init_script)
            page.goto(f"http://127.0.0.1:{web.port}")
            page.locator("#jerboa-timeline").wait_for()
            settle(page)
            yield dash, src, page
    finally:
        dash.stop()
        app.stop()
        web.stop()


def test_live_buffer_pause_step_and_go_live_in_the_browser(profile, tmp_path):
    with live_like_page(profile, tmp_path, speed=0.5) as (_dash, src, page):
        wait_until(lambda: timeline_attr(page, "state") == "live", what="live", page=page)
        assert button(page, "Go live").is_disabled()
        wait_until(lambda: src.position_s > 3.0, 120.0, "3 s of live data")

        button(page, "Pause").click()
        wait_until(lambda: timeline_attr(page, "state") == "paused", what="paused", page=page)
        held = drawn_t(page)
        wait_until(lambda: src.position_s > held + 0.5, 60.0, "more data arriving")
        assert drawn_t(page) == held  # the charts hold while the data keeps arriving
        # the alarms read the newest rows, not the paused charts: no STALE alarm
        assert page.locator("#jerboa-alarm").get_attribute("data-alarms") == "0"

        page.get_by_role("button", name="−1 s", exact=True).click()  # back in the buffer
        wait_until(
            lambda: abs(drawn_t(page) - (held - 1.0)) < 0.11, what="one second back", page=page
        )
        screenshot(page, "timeline-05-live-paused")
        button(page, "Go live").click()
        wait_until(lambda: timeline_attr(page, "state") == "live", what="live again", page=page)
        wait_until(lambda: drawn_t(page) > src.position_s - 1.0, what="the live edge", page=page)
        assert button(page, "Go live").is_disabled()
