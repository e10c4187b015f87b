"""Only the page update converts live frames; the readers beside it read the converted rows.

A live feed converts under a lock, at a few ms per call: a conversion in the control panels'
status, the events scan, the template figure or the review buffer held the next page update
waiting for it (docs/webui.md, Performance, step 4). The simulator's frames are fed by hand into
the live converter, as the live source does; every conversion is counted.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jerboa_lab.model import convert


class CountingFeed:
    """The live source's reading surface over a converter fed by hand."""

    def __init__(self, profile, frames, t0: float) -> None:
        self.frames = frames
        self.live = convert.LiveTelemetry(profile, t0_unix=t0)
        self.fed_to = t0

    def feed(self, seconds: float) -> None:
        a, b = np.searchsorted(self.frames.t, [self.fed_to, self.fed_to + seconds])
        self.live.feed(self.frames.take(np.arange(a, b)))
        self.fed_to += seconds

    def telemetry_window(self, seconds=None):
        return self.live.window(seconds)

    def converted_window(self, seconds=None):
        return self.live.converted_window(seconds)

    def provisional_window(self, seconds=None):
        return self.live.provisional_window(seconds)


@pytest.fixture
def live_dashboard(profile, monkeypatch):
    from jerboa_lab.sim2d.canbus import FrameGenerator, TickBlock
    from jerboa_lab.sim2d.headless import simulate
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.server import free_port, open_server

    monkeypatch.setattr("jerboa_lab.webui.render.render", lambda fn, *a: np.zeros((2, 2, 3)))
    run = simulate(profile, "point-mass", duration_s=3.0)
    t0 = 1.7e9
    frames = FrameGenerator(profile, "point-mass", t0_unix=t0).frames(TickBlock.from_simrun(run))
    feed = CountingFeed(profile, frames.sorted_by_time(), t0)
    calls = {"n": 0}
    real = convert.frames_to_telemetry

    def counted(*a, **k):
        calls["n"] += 1
        return real(*a, **k)

    monkeypatch.setattr(convert, "frames_to_telemetry", counted)
    web = open_server(port=free_port())
    app = LabApp(web, profile, None)
    dash = Dashboard(app, feed, profile, overlay=None)
    try:
        yield dash, feed, calls
    finally:
        app.stop()
        web.stop()


def test_readers_beside_the_page_update_never_convert(live_dashboard):
    dash, feed, calls = live_dashboard
    feed.feed(2.0)
    dash.update()
    assert calls["n"] == 1
    shown = feed.converted_window(None)
    feed.feed(0.3)  # frames waiting for the next page update
    known = np.flatnonzero(shown["mode"] >= 0)
    assert known.size  # the robot's state, read from the converted rows
    assert dash.status() == (int(shown["mode"][known[-1]]), int(shown["armed"][known[-1]]))
    assert dash.body() == "point-mass"
    dash.events_view._last_scan = -math.inf  # scan now
    dash.events_view.update(feed)
    dash._update_figure()
    dash._take_review(0.0)
    assert calls["n"] == 1, "a reader beside the page update converted the pending frames"
    assert np.array_equal(dash._review.t, shown.t)
    dash.update()  # the page update converts them, once
    assert calls["n"] == 2
    assert len(feed.converted_window(None)) >= len(shown) + int(0.25 * feed.live.rate)
