"""Overlay, compare, replay and the dashboard loop on simulated data (no browser)."""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from jerboa_lab.cli.simbridge import predict_stride, run_simulation
from jerboa_lab.model.profile import load_profile
from jerboa_lab.webui.compare import (
    Entry,
    SimRequest,
    composition,
    entry_from_telemetry,
    group_key,
    groups_of,
    summary_markdown,
)
from jerboa_lab.webui.overlay import Overlay, state_at, touchdowns
from jerboa_lab.webui.replay import ReplayFeed
from jerboa_lab.webui.template_panel import gains_in_force, stride_phase


@pytest.fixture(scope="module")
def profile():
    return load_profile()


@pytest.fixture(scope="module")
def sim_tel(profile):
    """Telemetry of a headless point-mass run, through bus frames (as a recording would be)."""
    return run_simulation(SimRequest(body="point-mass", n_strides=12), profile)


def test_touchdowns_are_flight_to_stance_edges(sim_tel):
    mode = sim_tel.columns["mode"]
    tds = touchdowns(sim_tel)
    assert tds.size >= 10
    assert np.all(mode[tds] == 1) and np.all(mode[tds - 1] == 2)


def test_state_at_touchdown_puts_the_toe_on_the_ground(sim_tel, profile):
    i = int(touchdowns(sim_tel)[3])
    s = SimpleNamespace(**state_at(sim_tel, i, profile))
    th_s = s.theta1 + s.phi1
    assert s.in_contact and s.theta2 <= profile.robot.leg_length_m
    assert s.z - s.theta2 * math.cos(th_s) == pytest.approx(0.0, abs=1e-9)
    assert s.toe_x == pytest.approx(s.x + s.theta2 * math.sin(th_s))
    assert s.zdot < 0  # falling at touchdown


def test_overlay_predicts_the_simulators_own_stride(sim_tel, profile):
    """Predicting a simulated robot from its own touchdown state must be close to what it did."""
    ov = Overlay(profile, predict_stride)
    part = sim_tel.slice(0, int(touchdowns(sim_tel)[6]) + 1)
    assert ov.submit(part)
    deadline = time.monotonic() + 60
    while not ov.predictions and time.monotonic() < deadline and ov.failures == 0:
        time.sleep(0.05)
    assert ov.failures == 0 and len(ov.predictions) == 1, ov.last_error
    assert not ov.submit(part)  # the same touchdown is not predicted twice
    from jerboa_lab.webui.template_panel import analyse

    table = analyse(sim_tel, profile).table
    err = ov.errors(table)
    assert err is not None and err["stride"].size == 1
    assert abs(err["apex_z"][0]) < 0.01  # m
    assert abs(err["kappa"][0]) < 0.15
    ghost = ov.ghost(sim_tel.slice(0, int(touchdowns(sim_tel)[6]) + 40))
    assert ghost is not None and 0.0 < ghost["z_m"] < 0.2


def test_gains_in_force_and_stride_phase(sim_tel, profile):
    g = gains_in_force(sim_tel, profile)
    assert g["k_t"] == pytest.approx(profile.gains["k_t"].default, rel=1e-6)
    td = np.array([0.0, 1.0, 3.0])
    k, ph = stride_phase(np.array([-0.5, 0.0, 0.5, 2.0, 3.5]), td)
    assert list(k) == [-1, 0, 0, 1, -1]
    assert ph[1:4] == pytest.approx([0.0, 0.5, 0.5])
    assert np.isnan(ph[0]) and np.isnan(ph[4])


def test_compare_groups_and_composition(sim_tel, profile):
    a = entry_from_telemetry(sim_tel, profile, "a.mcap")
    b = entry_from_telemetry(sim_tel, profile, "b.mcap", body="vertical", tail_mass_kg=0.1)
    assert a.body == "point-mass"  # read from the ControllerState body signal
    assert group_key(b, "tail mass") == "tail 100 g"
    assert group_key(a, "gain k_t").startswith("k_t = ")
    groups = groups_of([a, b], "body")
    assert set(groups) == {"point-mass", "vertical"}
    comp = composition(groups["point-mass"], profile, n_strides=5)
    assert comp is not None and comp.n_strides == 5
    # chi is defined in stance only: the mean is finite at the start and NaN late in flight
    mid = int(np.searchsorted(comp.t, comp.stance_s / 2))
    assert np.isfinite(comp.mean["chi_m"][mid]) and np.isnan(comp.mean["chi_m"][-1])
    assert 0.05 < comp.stance_s < 0.2
    assert np.nanmax(comp.mean["chi_m"]) > 0.005  # the leg compresses by millimetres
    # the vertical template's prediction from the measured TD rate has the same stance depth
    ratio = np.nanmax(comp.prediction["chi_m"]) / np.nanmax(comp.mean["chi_m"])
    assert 0.5 < ratio < 2.0
    md = summary_markdown(groups)
    assert md.count("\n") == 3 and "| point-mass | 1 |" in md


def test_composition_of_nothing_is_none(profile):
    import pandas as pd

    empty = Entry("x", None, pd.DataFrame(), {}, np.zeros(0))
    assert composition([empty], profile) is None


def test_replay_feed_plays_at_speed(sim_tel):
    feed = ReplayFeed(sim_tel, speed=4.0)
    time.sleep(0.5)
    w = feed.telemetry_window(1.0)
    assert len(w) > 0
    pos = float(w.t[-1]) - float(sim_tel.t[0])
    assert 1.5 <= pos <= 3.5  # about 0.5 s x 4
    assert float(w.t[-1]) - float(w.t[0]) <= 1.0 + 1e-9
    newest = w.meta.t0_unix + w.t[-1]
    assert abs(newest - time.time()) < 0.2  # the newest sample is "now" while playing
    assert sim_tel.meta.t0_unix != w.meta.t0_unix  # the source table is not modified
    with pytest.raises(ValueError):
        ReplayFeed(sim_tel, speed=0)


def test_dashboard_update_pushes_the_feed(sim_tel, profile):
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import PLOTS, Dashboard
    from jerboa_lab.webui.events import CATEGORIES, MARKER_BASE
    from jerboa_lab.webui.server import free_port, open_server

    feed = ReplayFeed(sim_tel, speed=1.0)
    web = open_server(port=free_port())
    try:
        app = LabApp(web, profile, None)
        dash = Dashboard(app, feed, profile, overlay=None, show_3d=True)
        assert not dash.scene_off_html.visible  # shown: no style sheet hiding it
        time.sleep(1.0)
        dash.update()
        z = dash.plots["height"].data
        # t, z, stance, then one event-marker series per category (events.py)
        assert len(z) == len(PLOTS["height"][1]) + 2 + len(CATEGORIES)
        assert z[0][-1] == 0.0 and np.nanmax(z[1]) < 0.2
        stance = z[len(PLOTS["height"][1]) + 1]
        mode = feed.telemetry_window(dash.window_s).columns["mode"]
        assert set(np.unique(stance)) == {0.0, 1.0} and (mode == 1).any()  # hopping: shaded
        # no event yet: every marker is below its 0..1 scale (off the chart)
        assert all(np.all(m == MARKER_BASE) for m in z[-len(CATEGORIES) :])
        assert "newest frame:" in dash.clock_html.content
        assert dash.body_box.position[2] == pytest.approx(z[1][-1], abs=0.01)
        # the gain panel's envelope check asks for the reported body (a method, not the 3-D box)
        from jerboa_lab.model.frames import Body

        code = sim_tel.columns["body"]
        assert dash.body() == Body(int(code[code > 0][-1])).label
        # the 2-D robot is drawn in the same update: its hip at the newest height
        import xml.etree.ElementTree as ET

        from jerboa_lab.webui.sagittal import SagittalView

        leg = ET.fromstring(dash.robot_html.content).find(".//*[@id='leg']")
        _, hip_z = SagittalView().world(float(leg.get("x1")), float(leg.get("y1")))
        assert hip_z == pytest.approx(z[1][-1], abs=0.01)
        # the 3-D scene is a snapshot: not redrawn by the next update, redrawn when asked
        dash.body_box.position = (0.0, 0.0, -1.0)
        n = dash.updates
        time.sleep(0.2)
        dash.update()
        assert dash.updates == n + 1  # a real page update (new rows)...
        assert dash.body_box.position[2] == -1.0  # ...that left the 3-D scene alone
        dash.request_scene()
        time.sleep(0.2)
        dash.update()
        assert dash.body_box.position[2] == pytest.approx(
            dash.plots["height"].data[1][-1], abs=0.01
        )
        # switched off (the Live tab's checkbox): hidden on every page, and not sent even when
        # asked; switched on again, redrawn at the next update
        dash.set_3d_view(False)
        assert dash.scene_off_html.visible and dash.scene_button.disabled
        assert not dash.scene_toggle.value
        dash.body_box.position = (0.0, 0.0, -1.0)
        dash.request_scene()
        time.sleep(0.2)
        dash.update()
        assert dash.body_box.position[2] == -1.0
        dash.set_3d_view(True)
        assert not dash.scene_off_html.visible and not dash.scene_button.disabled
        time.sleep(0.2)
        dash.update()
        assert dash.body_box.position[2] == pytest.approx(
            dash.plots["height"].data[1][-1], abs=0.01
        )
        # a replay playing is called a replay, never "live"
        assert dash.stale_md.content == "**replay** ×1"
        feed.timeline.pause()
        dash.update()
        assert dash.stale_md.content == "**replay · paused**"
        feed.timeline.seek(float(sim_tel.t[-1]))
        feed.timeline.play()
        time.sleep(0.1)
        dash.update()
        assert feed.finished and dash.stale_md.content == "**end of replay**"
        app.stop()
    finally:
        web.stop()


def test_a_page_still_drawing_holds_the_next_update_and_its_report_releases_it(sim_tel, profile):
    """Flow control (pacing.py) in the dashboard: the clock line carries the update number the
    page's script reports; while a page is ``in_flight`` updates behind, an update sends no
    chart, clock or robot message, and the alarm lines beside the E-STOP still follow."""
    import re

    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.pacing import PagePacer
    from jerboa_lab.webui.server import free_port, open_server

    feed = ReplayFeed(sim_tel, speed=1.0)
    web = open_server(port=free_port())
    try:
        app = LabApp(web, profile, None)
        dash = Dashboard(app, feed, profile, overlay=None, pacer=PagePacer(in_flight=2))
        time.sleep(0.5)
        dash.update()
        number = re.search(r'data-update="(\d+)"', dash.clock_html.content)
        assert number and int(number.group(1)) == dash.updates == 1
        dash.pacer.report(42, "1")  # a page drew update 1
        for n in (2, 3):
            assert dash.pacer.holding() == []
            time.sleep(0.2)
            dash.update()
            assert dash.updates == n
        assert dash.pacer.holding() == [42]  # two behind: hold
        clock, chart = dash.clock_html.content, dash.plots["height"].data[1].copy()
        time.sleep(0.2)
        dash.update()
        assert dash.updates == 3 and dash.pacer.held == 1
        assert dash.clock_html.content == clock
        np.testing.assert_array_equal(dash.plots["height"].data[1], chart)
        dash.alarm_lines = ["stale"]  # what the held tick recomputes (no alarm on a replay)
        dash.update()
        assert dash.alarm_lines != ["stale"] and dash.updates == 3
        dash.pacer.report(42, "2")
        time.sleep(0.2)
        dash.update()
        assert dash.updates == 4  # drawn: the next update goes
        dash.pacer.report(42, "2 hidden")  # a background tab draws nothing: not waited for
        for _ in range(3):
            time.sleep(0.1)
            dash.update()
        assert dash.updates == 7
    finally:
        web.stop()


def test_a_gain_change_is_a_marker_at_its_time_on_the_live_charts(sim_tel, profile):
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import PLOTS, Dashboard
    from jerboa_lab.webui.events import CATEGORIES, MARKER_BASE, feed_t0_unix
    from jerboa_lab.webui.server import free_port, open_server

    feed = ReplayFeed(sim_tel, speed=1.0, start="paused")  # a still position: exact times
    web = open_server(port=free_port())
    try:
        app = LabApp(web, profile, None)
        dash = Dashboard(app, feed, profile, overlay=None)
        t_pos = float(sim_tel.t[np.searchsorted(sim_tel.t, sim_tel.t[-1] - 0.5)])  # a sample
        assert t_pos - float(sim_tel.t[0]) > dash.window_s * 0.5
        feed.timeline.seek(t_pos)
        t0 = feed_t0_unix(feed)
        t_event = t_pos - 1.7  # 1.7 s before the newest drawn sample
        dash._on_control_event(
            "gain",
            {
                "name": "k_t",
                "outcome": "applied",
                "value_before": 6.0,
                "value_in_force": 7.0,
                "requested": 7.0,
                "t_unix": t0 + t_event,
            },
        )
        dash.update()
        assert dash._drawn_key[0] == t_pos  # the newest drawn sample: x = 0
        d = dash.plots["height"].data
        n = len(PLOTS["height"][1])
        x, z = d[0], d[1]
        gain = d[n + 2 + list(CATEGORIES).index("gain")]
        hit = np.flatnonzero(gain == 1.0)
        assert hit.size == 1  # one event, one spike
        step = float(np.max(np.diff(x)))  # the chart's coarsest sample spacing
        assert x[hit[0]] == pytest.approx(t_event - t_pos, abs=step)
        assert np.all(np.delete(gain, hit) == MARKER_BASE)  # off the chart elsewhere
        assert np.isfinite(z[hit[0]])  # the height itself is still charted there
        # the other categories have no event; every Live chart carries the same marker
        for k, name in enumerate(CATEGORIES):
            if name != "gain":
                assert np.all(d[n + 2 + k] == MARKER_BASE)
        for key, (_t, series) in PLOTS.items():
            other = dash.plots[key].data
            assert np.array_equal(other[len(series) + 2 + list(CATEGORIES).index("gain")], gain)
        app.stop()
    finally:
        web.stop()


class _LiveLikeFeed(ReplayFeed):
    """A replay with the live source's extras: provisional rows and a batch tap."""

    batch_interval_s = 0.01
    N_PROVISIONAL = 5

    def __init__(self, tel, **kw):
        super().__init__(tel, **kw)
        self.taps: list = []

    def provisional_window(self, seconds=None):
        # the newest N rows of the replay stand in for the not-yet-final rows
        self.last = (self.telemetry_window(seconds), self.N_PROVISIONAL)
        return self.last

    def add_batch_tap(self, fn):
        self.taps.append(fn)

    def remove_batch_tap(self, fn):
        self.taps.remove(fn)


class _RecordingOverlay:
    def __init__(self):
        self.submitted: list[float] = []

    def submit(self, tel):
        self.submitted.append(float(tel.t[-1]))

    def ghost(self, tel):
        return None

    def errors(self, table):
        return None


def test_dashboard_draws_provisional_rows_and_feeds_the_overlay_final_ones(sim_tel, profile):
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.server import free_port, open_server

    feed = _LiveLikeFeed(sim_tel, speed=1.0)
    web = open_server(port=free_port())
    try:
        app = LabApp(web, profile, None)
        overlay = _RecordingOverlay()
        dash = Dashboard(app, feed, profile, overlay=overlay)
        time.sleep(1.0)
        dash.update()
        drawn = float(dash.clock_html.content.split("newest frame: ")[1].split()[0])
        window, n = feed.last  # what the update drew
        # the charts end at the newest (provisional) row, not at the last final one
        z = dash.plots["height"].data[1]
        assert z[-1] == window["z_m"][-1] != window["z_m"][-1 - n]
        newest = window.meta.t0_unix + float(window.t[-1])
        assert drawn == pytest.approx(newest, abs=0.05)
        # the overlay was handed the final rows only: N grid steps older than the drawn one
        assert overlay.submitted, "overlay not fed"
        step = 1.0 / profile.bus.telemetry_rate_hz
        gap = float(window.t[-1]) - overlay.submitted[-1]
        assert gap == pytest.approx(n * step, abs=0.6 * step)
        app.stop()
    finally:
        web.stop()


def test_dashboard_loop_waits_on_the_feeds_batches_and_runs_without_them(sim_tel, profile):
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.server import free_port, open_server

    feed = _LiveLikeFeed(sim_tel, speed=1.0)
    feed.batch_interval_s = 0.2  # a slow pump: each tick waits up to 0.25 s for a batch
    web = open_server(port=free_port())
    try:
        app = LabApp(web, profile, None)
        dash = Dashboard(app, feed, profile, overlay=None, rate_hz=2.0)  # ticks 0.5 s apart
        ticks: list[float] = []
        update = dash.update

        def timed_update() -> None:
            ticks.append(time.monotonic())
            update()

        dash.update = timed_update
        dash.start()
        assert feed.taps == [dash._on_batch]
        # no batch arrives (a quiet bus): each tick gives up waiting after 0.25 s and draws
        time.sleep(1.3)
        assert len(ticks) >= 2
        assert 0.4 < ticks[1] - ticks[0] < 0.6  # the tick clock holds the rate
        # a batch during a tick's wait: the tick draws at once instead of at its timeout.
        # A tick that timed out drew at c + 0.25 (c: its clock time); the next one waits from
        # c + 0.5 to c + 0.75, i.e. from 0.25 to 0.5 s after that draw.
        n = len(ticks)
        while len(ticks) == n:
            time.sleep(0.005)
        t_draw = ticks[-1]
        time.sleep(max(0.0, t_draw + 0.3 - time.monotonic()))
        n = len(ticks)
        t_tap = time.monotonic()
        feed.taps[0](None)
        time.sleep(0.4)
        assert len(ticks) > n
        assert t_tap < t_draw + 0.45  # (the tap did fall inside that wait)
        assert ticks[n] - t_tap < 0.12  # woken by the batch, not by the timeout at t_draw + 0.5
        dash.stop()
        assert feed.taps == []  # the tap is removed with the dashboard
        app.stop()
    finally:
        web.stop()


def test_a_slow_template_figure_does_not_hold_the_stride_table_up(profile, monkeypatch):
    """The template figure waits on its render worker (seconds on a loaded machine): the stride
    table's rows, due within a stride of each touchdown, keep coming while it waits (each has
    its own thread; one thread for both listed no stride during a render)."""
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.server import free_port, open_server

    rendering: list[float] = []

    def slow_render(fn, *args):
        rendering.append(time.monotonic())
        time.sleep(3.0)  # a render worker short of CPU
        return np.zeros((2, 2, 3), np.uint8)

    monkeypatch.setattr("jerboa_lab.webui.render.render", slow_render)
    tel = run_simulation(SimRequest(body="point-mass", n_strides=40), profile)
    feed = ReplayFeed(tel, speed=1.0)
    web = open_server(port=free_port())
    try:
        app = LabApp(web, profile, None)
        dash = Dashboard(app, feed, profile, overlay=None, analysis_period_s=1.5)
        dash.start()
        end = time.monotonic() + 20.0
        while not rendering and time.monotonic() < end:
            time.sleep(0.01)
        assert rendering, "the template figure was never rendered"
        n0 = len(dash.session_strides)
        time.sleep(2.5)  # the render still waits
        assert len(rendering) == 1 and time.monotonic() - rendering[0] < 3.0
        stride_s = 1.0 / 4.0  # the point-mass body hops at about 4 Hz
        assert len(dash.session_strides) - n0 >= 0.5 * 2.5 / stride_s
        dash.stop()
        app.stop()
    finally:
        web.stop()
