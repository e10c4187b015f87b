"""The timeline: pause, seek, speed and loop of a replay and of the live buffer; gaps as breaks.

The replay is a headless simulator run through bus frames (the path a recording takes). Clocks
are fake where the test is about the clock's arithmetic (a ratio of sim time to wall time is
then exact); the wire checks read what a websocket client receives. A gap is made the way a
real one happens: 0.5 s of the bus's frames are dropped before conversion, so the converter
itself marks those samples invalid (NaN).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from jerboa_lab.errors import ConfigError
from jerboa_lab.webui import views
from jerboa_lab.webui.replay import ReplayFeed
from jerboa_lab.webui.timeline import (
    Timeline,
    chart_series,
    gap_breaks,
    parse_time,
    push_uplot,
    status_html,
    uplot_wire,
)

from .browser import wait_until

GAP = (6.0, 6.5)  # telemetry seconds of the dropped frames


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


@pytest.fixture(scope="module")
def frames(profile):
    from jerboa_lab.sim2d.canbus import FrameGenerator, TickBlock
    from jerboa_lab.sim2d.headless import simulate

    run = simulate(profile, "point-mass", n_strides=50, max_duration_s=50.0)
    gen = FrameGenerator(profile, "point-mass", t0_unix=time.time())
    return gen.frames(TickBlock.from_simrun(run), gains=run.gains)


@pytest.fixture(scope="module")
def tel(frames, profile):
    from jerboa_lab.model.convert import frames_to_telemetry

    return frames_to_telemetry(frames, profile, source="sim")


@pytest.fixture(scope="module")
def gappy(frames, profile):
    """The same run with every frame of GAP (telemetry seconds) lost on the bus."""
    from jerboa_lab.model.convert import frames_to_telemetry

    t = frames.t - frames.t.min()
    keep = ~((t >= GAP[0]) & (t < GAP[1]))
    return frames_to_telemetry(frames.take(keep), profile, source="sim-gap")


def newest_drawn(feed, span=5.0) -> float:
    return float(feed.telemetry_window(span).t[-1])


def period(tel) -> float:
    return 1.0 / tel.meta.rate_hz


# ---------------------------------------------------------------------------------- replay
def test_pause_stops_the_replay_clock(tel):
    clk = FakeClock()
    feed = ReplayFeed(tel, speed=1.0, clock=clk)
    t0 = float(tel.t[0])
    clk.advance(2.0)
    assert newest_drawn(feed) == pytest.approx(t0 + 2.0, abs=period(tel))
    feed.timeline.pause()
    held = newest_drawn(feed)
    clk.advance(3.0)
    assert newest_drawn(feed) == held  # the drawn newest time stops advancing
    w = feed.telemetry_window(1.0)
    assert abs(views.newest_unix(w) - time.time()) < 0.5  # paused is not stale
    feed.timeline.play()
    clk.advance(1.0)
    assert newest_drawn(feed) == pytest.approx(held + 1.0, abs=period(tel))


def test_seek_jumps_the_data_window_there_and_holds_the_whole_window(tel):
    clk = FakeClock()
    feed = ReplayFeed(tel, speed=1.0, clock=clk)
    feed.timeline.pause()
    target = float(tel.t[0]) + 9.0
    assert feed.timeline.seek(target) == target
    w = feed.telemetry_window(5.0)
    assert float(w.t[-1]) == pytest.approx(target, abs=period(tel))
    assert float(w.t[-1] - w.t[0]) == pytest.approx(5.0, abs=period(tel))
    clk.advance(10.0)
    assert float(feed.telemetry_window(5.0).t[-1]) == float(w.t[-1])  # seek kept it paused
    # outside the recording: clamped to its ends; a time that is no time: refused
    assert feed.timeline.seek(1e6) == pytest.approx(float(tel.t[-1]))
    assert feed.timeline.seek(-50.0) == pytest.approx(float(tel.t[0]))
    with pytest.raises(ConfigError):
        feed.timeline.seek(float("nan"))
    feed.timeline.step(2.5)
    assert feed.position_s == pytest.approx(float(tel.t[0]) + 2.5)


def test_speed_two_advances_twice_as_fast(tel):
    clk = FakeClock()
    one, two = ReplayFeed(tel, speed=1.0, clock=clk), ReplayFeed(tel, speed=2.0, clock=clk)
    a1, a2 = one.position_s, two.position_s
    clk.advance(3.0)
    assert (two.position_s - a2) / (one.position_s - a1) == pytest.approx(2.0)
    # a change of speed mid-play: no jump, then the new rate
    p = one.position_s
    one.timeline.set_speed(2.0)
    assert one.position_s == pytest.approx(p)
    clk.advance(1.0)
    assert one.position_s - p == pytest.approx(2.0)
    with pytest.raises(ConfigError):
        one.timeline.set_speed(0.0)


def test_speed_ratio_on_the_real_clock(tel):
    """The same ratio with the wall clock: both feeds read over one and the same interval."""
    one, two = ReplayFeed(tel, speed=1.0), ReplayFeed(tel, speed=2.0)
    t0 = float(tel.t[0])
    time.sleep(0.3)  # let both play; the check is the ratio, not the duration
    d1, d2 = one.position_s - t0, two.position_s - t0
    assert d1 > 0 and d2 / d1 == pytest.approx(2.0, rel=0.02)


def test_end_of_replay_stops_on_the_last_frame_with_a_full_window(tel, profile):
    clk = FakeClock()
    feed = ReplayFeed(tel, speed=4.0, clock=clk)
    clk.advance(tel.duration_s / 4.0 + 30.0)  # long after the end
    assert feed.finished
    w = feed.telemetry_window(5.2)
    assert float(w.t[-1]) == float(tel.t[-1])  # on the last frame
    assert float(w.t[-1] - w.t[0]) == pytest.approx(5.2, abs=period(tel))  # not ≈2.3 s
    lines = views.alarms(w, profile)
    assert not any("STALE" in s for s in lines)  # "end of replay", not "STALE — no data"
    st = feed.timeline.state()
    assert 'data-state="ended"' in status_html(st, float(w.t[-1]))
    feed.timeline.play()  # Play at the end starts over
    clk.advance(1.0)
    assert feed.position_s == pytest.approx(float(tel.t[0]) + 4.0)  # 1 s at x4


def test_loop_restarts(tel):
    clk = FakeClock()
    feed = ReplayFeed(tel, speed=1.0, loop=True, clock=clk)
    clk.advance(tel.duration_s + 1.5)
    assert not feed.finished
    assert feed.position_s == pytest.approx(float(tel.t[0]) + 1.5)
    clk.advance(tel.duration_s)  # a second time round
    assert feed.position_s == pytest.approx(float(tel.t[0]) + 1.5)
    feed.timeline.set_loop(False)
    clk.advance(tel.duration_s)
    assert feed.finished


def test_replay_waits_for_a_client_or_play(tel):
    clk = FakeClock()
    feed = ReplayFeed(tel, start="connect", clock=clk)
    t0 = float(tel.t[0])
    clk.advance(60.0)
    assert feed.position_s == t0 and len(feed.telemetry_window(5.0)) == 1
    assert 'data-state="waiting"' in status_html(feed.timeline.state(), t0)
    feed.timeline.on_client()
    clk.advance(1.5)
    assert feed.position_s == pytest.approx(t0 + 1.5)
    feed.timeline.on_client()  # a second browser changes nothing
    assert feed.position_s == pytest.approx(t0 + 1.5)

    paused = ReplayFeed(tel, start="paused", clock=clk)
    paused.timeline.on_client()
    clk.advance(5.0)
    assert paused.position_s == t0
    paused.timeline.play()
    clk.advance(0.5)
    assert paused.position_s == pytest.approx(t0 + 0.5)


# ---------------------------------------------------------------------------------- live
def test_live_timeline_pauses_reviews_and_returns_to_the_live_edge():
    clk = FakeClock()
    tl = Timeline(live=True, speed=2.0, clock=clk)
    assert tl.position(0.0, 10.0) == 10.0  # following the newest sample
    tl.pause()
    clk.advance(2.0)
    assert tl.position(0.0, 12.0) == 10.0  # held while the buffer grows
    tl.play()  # review from 10 s at x2
    clk.advance(1.0)
    assert tl.position(0.0, 13.0) == pytest.approx(12.0)
    clk.advance(1.0)  # 14 s: past the newest (13.5 s): live again
    assert tl.position(0.0, 13.5) == 13.5 and tl.following
    tl.seek(4.0)
    assert not tl.following and tl.position(0.0, 14.0) == pytest.approx(4.0)
    tl.seek(99.0)  # at or past the newest: follow
    assert tl.following
    tl.pause()
    tl.go_live()
    assert tl.position(0.0, 20.0) == 20.0
    # a buffer that dropped the paused rows carries on from its oldest
    tl.pause()
    assert tl.position(25.0, 40.0) == 25.0
    # loop: at the live edge, back to the oldest kept sample
    tl.set_loop(True)
    tl.play()
    clk.advance(10.0)  # 25 + 20 = 45 > 40: wraps by the overshoot
    assert tl.position(25.0, 40.0) == pytest.approx(30.0)


# ---------------------------------------------------------------------------------- gaps
def test_a_short_gap_survives_decimation_and_a_time_jump_breaks_the_line():
    x = np.arange(10_000) * 0.002
    y = np.sin(x)
    y[4000:4006] = np.nan  # 12 ms: shorter than a decimation bucket (~45 ms)
    xd, yd = views.minmax_decimate(x, {"y": y}, 440)
    assert not np.isnan(yd["y"]).any()  # decimation alone joins across the gap...
    xs, ys = chart_series(x, {"y": y, "other": np.cos(x)}, 440, 0.006)
    i = np.flatnonzero(np.isnan(ys["y"]))
    assert i.size and np.all((xs[i] >= x[4000]) & (xs[i] <= x[4005]))  # ...the break is in it
    assert not np.isnan(ys["other"]).any()  # the other series: its own value there
    assert np.all(np.diff(xs) >= 0) and len(xs) <= 440 + 110

    xj = np.concatenate([x[:5000], x[5000:] + 0.5])  # no rows at all for 0.5 s
    xb, yb = gap_breaks(xj, {"y": np.sin(xj)}, 0.006)
    assert xb.size == 1 and xj[4999] < xb[0] < xj[5000] and np.isnan(yb["y"][0])
    clean = chart_series(x, {"y": np.sin(x)}, 440, 0.006)
    assert np.array_equal(clean[0], views.minmax_decimate(x, {"y": np.sin(x)}, 440)[0])


def test_uplot_wire_sends_nan_as_null():
    a = np.array([1.0, np.nan, 3.0])
    assert uplot_wire(a) == [1.0, None, 3.0]
    b = np.array([1.0, 2.0])
    assert uplot_wire(b) is b


class _Handle:
    """What push_uplot touches of a viser chart handle."""

    class _Impl:
        removed = False

        class props:  # noqa: N801
            data = None

    def __init__(self) -> None:
        self._impl = self._Impl()
        self.sent: list = []
        self.data = None

    def _queue_update(self, name, value):
        self.sent.append((name, value))


def test_push_uplot_keeps_arrays_and_sends_nulls():
    h = _Handle()
    push_uplot(h, (np.array([0.0, 1.0]), np.array([2.0, 3.0])))
    assert h.sent == [] and h.data[1].tolist() == [2.0, 3.0]  # the public path
    push_uplot(h, (np.array([0.0, 1.0]), np.array([np.nan, 3.0])))
    ((name, wire),) = h.sent
    assert name == "data" and wire[1] == [None, 3.0]
    assert np.isnan(h._impl.props.data[1][0])  # Python reads back float arrays


def test_parse_time():
    assert parse_time(" 12.5 s") == 12.5
    for bad in ("", "abc", "nan", "inf"):
        with pytest.raises(ConfigError):
            parse_time(bad)


# ---------------------------------------------------------------------------------- dashboard
@pytest.fixture
def server():
    from jerboa_lab.webui.server import free_port, open_server

    web = open_server(port=free_port())
    yield web
    web.stop()


def make_dashboard(web, feed, profile, tmp_path):
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import Dashboard

    app = LabApp(web, profile, None)
    return app, Dashboard(app, feed, profile, overlay=None, layouts_dir=tmp_path)


def test_dashboard_replay_pause_seek_and_the_gap_on_the_wire(gappy, profile, server, tmp_path):
    from .viser_client import RawViserClient

    feed = ReplayFeed(gappy, speed=1.0, start="connect")
    app, dash = make_dashboard(server, feed, profile, tmp_path)
    try:
        assert not feed.timeline.state().started
        c = RawViserClient("127.0.0.1", server.port, origin=f"http://127.0.0.1:{server.port}")
        c.hello()
        wait_until(lambda: feed.timeline.state().started, 10.0, "the replay to start")
        feed.timeline.pause()
        dash.update()
        n = dash.updates
        dash.update()
        assert dash.updates == n  # paused: nothing new to draw, nothing sent
        assert 'data-state="paused"' in dash.timeline_controls.status.content
        assert dash.timeline_controls.play_button.label == "Play"

        # seek so that the dropped frames are inside the 5 s window
        target = float(gappy.t[0]) + GAP[1] + 2.0
        feed.timeline.seek(target)
        dash.update()
        assert dash.updates == n + 1
        x, z = dash.plots["height"].data[0], dash.plots["height"].data[1]
        assert x[0] == pytest.approx(-dash.window_s, abs=0.05)  # the whole window is filled
        assert float(dash._drawn_key[0]) == pytest.approx(target, abs=period(gappy))
        in_gap = (x > GAP[0] - target - 1e-9) & (x < GAP[1] - target)
        assert np.isnan(z[in_gap]).any() and not np.isnan(z[~in_gap]).any()
        uuid = dash.plots["height"]._impl.uuid
        server.viser.flush()

        def nulls() -> list:
            c.pump(0.3)
            ups = [
                m["updates"]["data"]
                for m in c.find("GuiUpdateMessage")
                if m["uuid"] == uuid and "data" in m["updates"]
            ]
            return [d for d in ups if isinstance(d[1], list) and None in d[1]]

        wait_until(lambda: bool(nulls()), 10.0, "a chart update with a null")
        c.close()
    finally:
        dash.stop()
        app.stop()


def test_dashboard_robot_drawing_breaks_the_hip_trace_at_the_gap(gappy, profile, server, tmp_path):
    import xml.etree.ElementTree as ET

    from jerboa_lab.webui.sagittal import SagittalView

    feed = ReplayFeed(gappy, speed=1.0, start="paused")
    app, dash = make_dashboard(server, feed, profile, tmp_path)
    try:
        t_pos = float(gappy.t[0]) + GAP[1] + 1.0  # the gap inside the drawing's last 3 s
        feed.timeline.seek(t_pos)
        dash.update()
        t, x = gappy.t, gappy["x_m"]
        ok = np.isfinite(x)
        i_now = int(np.searchsorted(t, t_pos, side="right")) - 1
        before = x[ok & (t < float(t[0]) + GAP[0])][-1] - x[i_now]  # the hip's x either side
        after = x[ok & (t >= float(t[0]) + GAP[1])][0] - x[i_now]
        assert after - before > 0.05  # the robot moved forward across the gap
        root = ET.fromstring(dash.robot_html.content)
        ns = {"s": "http://www.w3.org/2000/svg"}
        lines = root.find(".//*[@id='trace']").findall("s:polyline", ns)
        view = SagittalView()
        sides = []
        for e in lines:
            uv = np.array([[float(c) for c in p.split(",")] for p in e.get("points").split()])
            xr, _ = view.world(uv[:, 0], uv[:, 1])
            # a run is all before the gap or all after it: no line joins the two sides
            assert np.all(xr <= before + 1e-2) or np.all(xr >= after - 1e-2)
            sides.append(bool(np.all(xr >= after - 1e-2)))
        assert len(lines) >= 2 and sides[0] is False and sides[-1] is True
    finally:
        dash.stop()
        app.stop()


class LiveLike:
    """A feed with no timeline of its own (the live source's surface) over a replay."""

    def __init__(self, inner) -> None:
        self.inner = inner

    def telemetry_window(self, seconds=None):
        return self.inner.telemetry_window(seconds)


def test_dashboard_live_pause_holds_the_charts_while_data_arrives(tel, profile, server, tmp_path):
    clk = FakeClock()
    src = ReplayFeed(tel, speed=1.0, clock=clk)
    clk.advance(7.0)
    app, dash = make_dashboard(server, LiveLike(src), profile, tmp_path)
    try:
        assert dash.timeline.live and dash.timeline.following
        dash.update()
        live_t = float(dash._drawn_key[0])
        dash.timeline.pause()
        clk.advance(2.0)  # data keeps arriving
        dash.update()
        assert float(dash._drawn_key[0]) == live_t  # the charts hold
        assert 'data-state="paused"' in dash.timeline_controls.status.content
        assert not dash.timeline_controls.live_button.disabled
        dash.timeline.seek(live_t - 3.0)  # back in the kept buffer
        dash.update()
        assert float(dash._drawn_key[0]) == pytest.approx(live_t - 3.0, abs=period(tel))
        dash.timeline.go_live()
        dash.update()
        assert float(dash._drawn_key[0]) == pytest.approx(live_t + 2.0, abs=period(tel))
        assert dash.timeline_controls.live_button.disabled
    finally:
        dash.stop()
        app.stop()


def test_a_replay_of_nothing_says_so(profile, server, tmp_path):
    """Compare-only sessions replay an empty table: the timeline says there is nothing."""
    from jerboa_lab.model.telemetry import Telemetry

    feed = ReplayFeed(Telemetry.empty(), label="compare")
    app, dash = make_dashboard(server, feed, profile, tmp_path)
    try:
        dash.update()
        assert 'data-state="empty"' in dash.timeline_controls.status.content
        assert dash.updates == 0  # nothing drawn
    finally:
        dash.stop()
        app.stop()


def test_dashboard_replay_flags(frames, profile, tmp_path, capsys):
    from jerboa_lab.cli import main
    from jerboa_lab.ingest.mcap import RecordingWriter
    from jerboa_lab.webui.server import free_port

    rec = tmp_path / "run.mcap"
    with RecordingWriter(rec, profile) as w:
        w.write_frames(frames)
    argv = ["dashboard", "--replay", str(rec), "--duration", "1", "--port", str(free_port())]
    assert main([*argv, "--paused", "--loop"]) == 0
    assert f"replay:                {rec} at 1x (loop), press Play" in capsys.readouterr().out
    assert main([*argv[:-1], str(free_port()), "--speed", "2"]) == 0
    assert "at 2x, starts with the first browser" in capsys.readouterr().out


def test_a_compare_only_session_says_it_has_no_live_data_instead_of_stale(tel):
    """``dashboard --compare`` alone runs on an empty replay: the Live tab says what the session
    is for, not "STALE"; a live feed without frames, or a replay that has rows, still warns."""
    from jerboa_lab.model.telemetry import Telemetry
    from jerboa_lab.webui.dashboard import status_banner

    empty = ReplayFeed(Telemetry.empty(), label="compare")
    banner = status_banner(empty.timeline.state(), None)
    assert "no live data in this session" in banner and "STALE" not in banner
    assert "--can" in banner and "--replay" in banner
    live = Timeline(live=True, clock=FakeClock())
    assert "STALE" in status_banner(live.state(0.0, 0.0), None)  # live, no frame yet
    assert "STALE" in status_banner(None, None)  # a live feed before its first frame
    playing = ReplayFeed(tel, speed=1.0, clock=FakeClock())
    assert "STALE" in status_banner(playing.timeline.state(), 5.0)  # rows, but none lately
