"""Stride numbers and before/after statistics of a live session fed by the simulator.

The simulator's frames (a headless run with a gain change half-way, through the same bus frames
a robot sends) are fed batch by batch into the live converter, as the live source does, and the
dashboard's analysis runs after every half second of data on its sliding window (shortened to
3 s, so the session outlives several windows in a short test). Driving the clock by hand keeps
the test independent of the machine's load; the code under test is the live path's. The ground
truth is the offline analysis (``jerboa_lab.analysis.strides.analyze``, as ``strides`` runs it)
of the whole session: the live table must number each touchdown as the offline table does (from
the session's first touchdown) and keep that number while the window slides; the before/after
statistics must count every stride since the change (more than a window holds) and as many
before it, with the offline table's values.
"""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.model.profile import load_profile
from jerboa_lab.webui import views

pytestmark = pytest.mark.slow

WINDOW_S = 3.0
STEP_S = 0.5  # the analysis period
CHANGE_AT_S = 7.5
DURATION_S = 14.0


class LiveFeed:
    """The live source's reading surface over a converter fed by hand."""

    def __init__(self, profile, frames, t0: float) -> None:
        from jerboa_lab.model.convert import LiveTelemetry

        self.frames = frames
        self.t0 = t0
        self.live = LiveTelemetry(profile, t0_unix=t0)
        self.fed_to = t0

    def advance(self, seconds: float) -> None:
        t = self.frames.t
        a, b = np.searchsorted(t, [self.fed_to, self.fed_to + seconds])
        self.live.feed(self.frames.take(np.arange(a, b)))
        self.live.update()
        self.fed_to += seconds

    def telemetry_window(self, seconds: float | None = None):
        return self.live.window(seconds)


def test_live_stride_numbers_and_before_after_match_the_offline_analysis(monkeypatch):
    from jerboa_lab.analysis.strides import analyze
    from jerboa_lab.model.convert import frames_to_telemetry
    from jerboa_lab.sim2d.canbus import FrameGenerator, TickBlock
    from jerboa_lab.sim2d.headless import simulate
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.server import free_port, open_server

    # the figure costs a worker process a few hundred ms per analysis; this test reads tables
    monkeypatch.setattr("jerboa_lab.webui.render.render", lambda fn, *a: np.zeros((2, 2, 3)))
    profile = load_profile()
    spec = profile.gains["k_t"]
    target = spec.max if spec.default < spec.max else spec.min
    run = simulate(
        profile, "point-mass", duration_s=DURATION_S, gain_schedule=[(CHANGE_AT_S, "k_t", target)]
    )
    t0 = 1.7e9
    # the gains the firmware had at each tick, so its GainReports carry the change
    in_force = {g: run.firmware[f"gain_{g}"] for g in profile.gains}
    frames = FrameGenerator(profile, "point-mass", t0_unix=t0).frames(
        TickBlock.from_simrun(run), gains=in_force
    )
    order = np.argsort(frames.t, kind="stable")
    frames = frames.take(order)
    feed = LiveFeed(profile, frames, t0)
    web = open_server(port=free_port())
    app = LabApp(web, profile, None)
    try:
        dash = Dashboard(app, feed, profile, overlay=None, analysis_window_s=WINDOW_S)
        seen: dict[float, set[int]] = {}  # touchdown time -> every number the live table gave
        while feed.fed_to < t0 + DURATION_S:
            feed.advance(STEP_S)
            dash._update_strides()  # what the stride and figure threads do
            dash._update_figure()
            table = dash.session_strides.table
            if table is not None:
                for t, k in zip(table["t_td"], table["stride"], strict=True):
                    seen.setdefault(round(float(t), 4), set()).add(int(k))
        tuning = dash.tuning_md.content
    finally:
        app.stop()
        web.stop()
    live = dash.session_strides.table
    offline = analyze(frames_to_telemetry(frames, profile, t0_unix=t0), profile)  # as `strides`
    offline = offline.table

    # every touchdown kept one number while the window slid over it
    assert len(seen) > 3 * WINDOW_S * 4  # many more strides than a window holds (about 4 Hz)
    assert all(len(ks) == 1 for ks in seen.values()), {t: k for t, k in seen.items() if len(k) > 1}
    # numbered from the session's first touchdown, as in the offline table of the whole session
    t_live, t_off = live["t_td"].to_numpy(float), offline["t_td"].to_numpy(float)
    j = np.clip(np.searchsorted(t_off, t_live - 1e-6), 0, len(t_off) - 1)
    assert np.allclose(t_off[j], t_live, atol=1e-6)
    assert np.array_equal(live["stride"].to_numpy(int), offline["stride"].to_numpy(int)[j])
    assert live["stride"].iloc[0] == 0 and np.all(np.diff(live["stride"].to_numpy(int)) == 1)
    assert len(live) >= len(offline) - 1  # only the newest stride may not be complete yet

    # the change is found in the robot's reported gains (no control path here)...
    t_change = views.last_gain_change_t(live)
    k_t = live["gain_k_t"].to_numpy(float)
    assert t_change is not None and abs(t_change - CHANGE_AT_S) < 0.6
    assert np.all(k_t[t_live >= t_change] == pytest.approx(target))
    assert np.all(k_t[t_live < t_change] == pytest.approx(spec.default))
    # ...and before/after counts every valid stride since it, and the same number before it
    ok = offline["valid"].astype(bool).to_numpy()
    after = offline[ok & (t_off >= t_change)]
    before = offline[ok & (t_off < t_change)].tail(len(after))
    assert len(after) > WINDOW_S * 4 and len(before) == len(after)
    assert tuning.startswith("**Before / after the last gain change**")
    rows = {
        r.split("|")[1].strip(): [c.strip() for c in r.split("|")[2:-1]]
        for r in tuning.splitlines()[4:]
    }
    assert rows["since change"][0] == str(len(after)) and rows["before"][0] == str(len(after))
    assert float(rows["since change"][1]) == pytest.approx(after["apex_z"].mean(), abs=1e-3)
    assert float(rows["before"][1]) == pytest.approx(before["apex_z"].mean(), abs=1e-3)
