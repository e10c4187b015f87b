"""A bus that goes silent turns the page visibly stale, and it recovers when frames come back.

The dashboard runs in this process over a feed the test controls: a headless simulator run played
back (as ``dashboard --replay`` does) behind a switch that freezes it, as a silent bus freezes the
live source (its newest sample stops advancing and ages). Headless chromium shows the page;
screenshots go to artifacts/.
"""

from __future__ import annotations

import re
import time
from typing import Any

import pytest

from .browser import browser_page, have_browser, screenshot, text_of

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not have_browser(), reason="needs playwright and /usr/bin/chromium"),
]


class SwitchableFeed:
    """A feed that can go silent: while silent it returns the last table it served, unchanged."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.silent = False
        self._last: Any = None

    def telemetry_window(self, seconds: float | None = None) -> Any:
        if self.silent and self._last is not None:
            return self._last
        self._last = self.inner.telemetry_window(seconds)
        return self._last

    def stats(self) -> None:
        return None


def newest(page) -> float:
    return float(re.search(r"newest frame: (\d+\.\d+)", page.inner_text("body")).group(1))


def robot_label(page) -> str:
    return page.locator("svg text#phase").first.text_content()


def test_silent_bus_turns_the_page_stale_and_it_recovers():
    from jerboa_lab.cli.simbridge import run_simulation
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.compare import SimRequest
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.replay import ReplayFeed
    from jerboa_lab.webui.server import free_port, open_server

    profile = load_profile()
    tel = run_simulation(SimRequest(body="point-mass", n_strides=80), profile)
    # ~75 s of replay: a CPU-starved browser (two busy cores) must not see the replay end
    feed = SwitchableFeed(ReplayFeed(tel, speed=0.25))
    web = open_server(port=free_port())
    app = LabApp(web, profile, None)
    dash = Dashboard(app, feed, profile, overlay=None).start()
    try:
        with browser_page() as page:
            page.goto(f"http://127.0.0.1:{web.port}")
            text_of(page, r"newest frame: \d+\.\d+")
            text_of(page, r"\blive\b")
            t_live = newest(page)
            time.sleep(1.0)
            assert newest(page) > t_live  # advancing while frames arrive
            assert robot_label(page) in ("stance", "flight")

            feed.silent = True
            silent_at = time.time()
            banner = text_of(page, r"STALE — no data for \d+\.\d s", timeout_s=20)
            seen_after = time.time() - silent_at
            assert seen_after >= 0.9  # not before the 1 s threshold...
            assert robot_label(page) == "STALE"  # ...and the robot is marked, not just frozen
            frozen = newest(page)
            time.sleep(1.5)
            assert newest(page) == frozen  # no new data is shown while silent
            later = text_of(page, r"STALE — no data for \d+\.\d s")
            age = lambda s: float(re.search(r"(\d+\.\d) s", s).group(1))  # noqa: E731
            assert age(later) > age(banner)  # the age keeps counting: the page is not frozen
            screenshot(page, "stale-01-silent")

            feed.silent = False
            text_of(page, r"\blive\b", timeout_s=20)
            end = time.monotonic() + 20
            while robot_label(page) == "STALE" and time.monotonic() < end:
                time.sleep(0.2)
            assert robot_label(page) in ("stance", "flight")
            t_back = newest(page)
            assert t_back > frozen
            time.sleep(1.0)
            assert newest(page) > t_back  # advancing again
            screenshot(page, "stale-02-recovered")
    finally:
        dash.stop()
        app.stop()
        web.stop()
