"""The event log: what it records, from where, with which values, and where it is drawn.

A gain change made through the real control path (to a fake robot that clamps) must log the
value in force before and the value the robot reported after, not the value asked for; the
robot's own events (armed, FAULT, fault bits, a leap spent) are found in the telemetry at the
sample where they happen, once each however the rows arrive, and a gap is not an event.
"""

from __future__ import annotations

import numpy as np
import pytest

from jerboa_lab.model.frames import Fault, Mode
from jerboa_lab.model.telemetry import COLUMNS, Telemetry, TelemetryMeta, empty_column
from jerboa_lab.webui import events as ev

from .fakes import FakeRobotBus
from .test_plotbuilder import FixedFeed, hop_telemetry

RATE_HZ = 500.0


def robot_telemetry() -> Telemetry:
    """10 s at 500 Hz: armed at 1 s, a 0.2 s gap at 3 s (state unknown), heartbeat lost at
    5 s (fault bit, disarmed), FAULT mode at 5.5 s, another gap at 6 s, a leap set at 7 s and
    spent at 8 s."""
    t = np.arange(0.0, 10.0, 1.0 / RATE_HZ)
    n = len(t)
    cols = {c.name: empty_column(c.name, n) for c in COLUMNS}
    cols["t_s"] = t
    armed = np.where(t >= 1.0, 1, 0).astype(np.int8)
    mode = np.where(t >= 1.0, Mode.STANCE, Mode.IDLE).astype(np.int8)
    faults = np.zeros(n, np.int32)
    gap = (t >= 3.0) & (t < 3.2)
    armed[gap] = mode[gap] = faults[gap] = -1
    faults[t >= 5.0] = Fault.HEARTBEAT_LOST
    armed[t >= 5.0] = 0
    mode[t >= 5.5] = Mode.FAULT
    gap2 = (t >= 6.0) & (t < 6.1)  # a gap during the fault: still the same fault after it
    armed[gap2] = mode[gap2] = faults[gap2] = -1
    leap = np.zeros(n)
    leap[(t >= 7.0) & (t < 8.0)] = 0.15
    cols.update(armed=armed, mode=mode, faults=faults, gain_leap=leap)
    return Telemetry(cols, TelemetryMeta(t0_unix=1.7e9))


def at(events, kind):
    return [e.t_s for e in events if e.kind == kind]


def test_robot_events_are_found_where_they_happen_and_a_gap_is_none():
    tel = robot_telemetry()
    found = ev.RobotEvents(units={"leap": "rad"}).scan(tel)
    assert at(found, "robot armed") == [1.0]
    assert at(found, "robot disarmed") == [5.0]
    assert at(found, "fault") == [5.0]
    assert "heartbeat lost" in next(e.details for e in found if e.kind == "fault")
    assert at(found, "FAULT") == [5.5]
    assert at(found, "leap") == [8.0]
    assert "0.15 rad leap spent" in next(e.details for e in found if e.kind == "leap")
    assert len(found) == 5  # nothing for the gaps (the same state before and after is no change)
    assert [e.t_s for e in found] == sorted(e.t_s for e in found)
    assert all(e.t_unix == pytest.approx(1.7e9 + e.t_s) for e in found)


def test_rows_arriving_in_pieces_give_the_same_events_once():
    tel = robot_telemetry()
    whole = ev.RobotEvents().scan(tel)
    det = ev.RobotEvents()
    pieces = []
    # growing windows, as the dashboard sees them: each ends later, starts wherever
    for end in np.arange(0.3, 10.01, 0.37):
        i1 = int(np.searchsorted(tel.t, end))
        i0 = max(0, i1 - 1500)
        pieces += det.scan(tel.slice(i0, i1))
    assert [(e.kind, e.t_s) for e in pieces] == [(e.kind, e.t_s) for e in whole]
    assert det.scan(tel) == []  # nothing new
    # a replay sought back and played again: the same events are not logged twice
    assert det.scan(tel.slice(0, int(RATE_HZ * 2))) == []
    assert det.scan(tel) == []


def test_reported_gain_changes_are_logged_only_without_controls():
    tel = robot_telemetry()
    k_t = np.full(len(tel), np.nan)
    k_t[tel.t >= 0.5] = 3.0  # first report: not a change
    k_t[tel.t >= 6.0] = 4.5
    tel.columns["gain_k_t"] = k_t
    logged = ev.RobotEvents(gains=True, units={"k_t": "N*m/rad"}).scan(tel)
    (change,) = [e for e in logged if e.kind == "gain change"]
    assert change.t_s == 6.0 and change.details == "k_t: 3 N*m/rad → 4.5 N*m/rad (reported)"
    assert not [e for e in ev.RobotEvents(gains=False).scan(tel) if e.kind == "gain change"]


def test_log_is_bounded_and_newest_first():
    log = ev.EventLog(maxlen=5)
    for i in range(8):
        log.add(ev.Event(float(i), 0.0, "note", f"n{i}", "trial"))
    assert len(log) == 5 and log.version == 8
    assert [e.details for e in log.newest()] == ["n7", "n6", "n5", "n4", "n3"]
    html = ev.events_html(log.newest(3), len(log))
    assert html.index("n7") < html.index("n6") < html.index("n5") and "n4" not in html
    assert "newest 3 of 5" in html
    log.add(ev.Event(1.0, 0.0, "note", "<b>x</b>", "trial"))
    assert "&lt;b&gt;x&lt;/b&gt;" in ev.events_html(log.newest(1))
    assert ev.fmt_session_time(75.25) == "1:15.2" and ev.fmt_session_time(3725.0) == "1:02:05.0"


def test_an_event_before_the_first_frame_gets_its_time_once_the_clock_is_known():
    log = ev.EventLog()
    early = log.record("control_arm", {"t_unix": 1000.5, "client": -1}, None)
    assert early.t_s is None and early.details == "sent by this app"
    assert ev.events_html(log.newest()).count("—") == 1  # listed, time unknown
    assert log.times()[0].size == 0  # not drawn
    assert log.resolve_times(999.0) == 1
    (placed,) = log.newest()
    assert placed.t_s == 1.5 and placed.kind == "arm"
    assert log.resolve_times(0.0) == 0  # placed once


@pytest.fixture
def controlled_dashboard(profile):
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.control import ControlPath
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.server import free_port, open_server

    spec = profile.gains["k_t"]
    clamp_at = spec.min + 0.6 * (spec.max - spec.min)
    bus = FakeRobotBus(profile, clamp={"k_t": clamp_at})
    web = open_server(port=free_port(), token="events-token")
    ctl = ControlPath(bus, profile, web.token)
    app = LabApp(web, profile, ctl)
    dash = Dashboard(app, FixedFeed(hop_telemetry(gap=(0.0, 0.0))), profile, overlay=None)
    try:
        yield dash, ctl, bus, clamp_at
    finally:
        app.stop()
        ctl.close()
        web.stop()


def test_a_gain_change_logs_the_values_before_and_after_that_the_robot_applied(
    controlled_dashboard, profile
):
    from jerboa_lab.webui.control import Caller, Outcome

    dash, ctl, bus, clamp_at = controlled_dashboard
    spec = profile.gains["k_t"]
    first = spec.min + 0.3 * (spec.max - spec.min)
    asked = spec.min + 0.9 * (spec.max - spec.min)  # above the robot's clamp
    caller = Caller.local(ctl.token)
    assert ctl.set_gain(caller, "k_t", first).outcome is Outcome.APPLIED
    ctl._last_apply = -1e9  # the rate limit is not what this test is about
    assert ctl.set_gain(caller, "k_t", asked).outcome is Outcome.CLAMPED
    changes = [e for e in dash.event_log.newest() if e.kind == "gain change"]
    assert len(changes) == 2
    newest, older = changes
    # what the robot applied: the clamp, not what was asked; before: the first change's value
    assert newest.data["value_in_force"] == bus.gains["k_t"] == clamp_at
    assert newest.data["value_before"] == older.data["value_in_force"] == first
    assert newest.data["requested"] == asked
    unit = spec.unit
    assert newest.details == (
        f"k_t: {first:.4g} {unit} → {clamp_at:.4g} {unit} (clamped; asked {asked:.4g} {unit})"
    )
    assert older.details.startswith("k_t: unknown → ")  # nothing reported before the first
    # on the session clock (the telemetry's newest sample is "now")
    tel = dash.feed.telemetry_window(1.0)
    assert newest.t_s == pytest.approx(float(tel.t[-1]), abs=2.0)
    # listed in the Events tab, newest first
    dash.update()
    html = dash.events_view.html.content
    assert html.index(f"→ {clamp_at:.4g}") < html.index(f"k_t: unknown → {first:.4g}")


def test_markers_and_control_events_reach_the_log_and_the_charts(controlled_dashboard):
    from jerboa_lab.webui import layouts as lay
    from jerboa_lab.webui.control import Caller

    dash, ctl, _bus, _ = controlled_dashboard
    dash.plot_builder.add_chart(lay.make_chart("time", ["z_m"]))
    dash.mark("trial_start", {"label": "hop test 1"})
    ctl.estop(Caller(7, True, None))
    dash.update()
    kinds = [e.kind for e in dash.event_log.newest()]
    assert kinds[:2] == ["E-STOP", "trial start"]
    assert dash.event_log.newest()[0].details == "sent by browser 7"
    html = dash.events_view.html.content
    assert "hop test 1" in html and html.index("E-STOP") < html.index("trial start")
    # both drawn on the time chart: the trial in its series, the e-stop in the safety one
    data = dash.plot_builder.charts[0].plot.data
    names = list(ev.CATEGORIES)
    trial = data[2 + names.index("trial")]
    safety = data[2 + names.index("safety")]
    assert (trial == 1.0).sum() == 1 and (safety == 1.0).sum() == 1
    x = data[0]
    assert x[np.flatnonzero(safety == 1.0)[0]] > -1.0  # just now


@pytest.mark.parametrize(
    "payload, kind, details",
    [
        (
            {
                "name": "k_p",
                "outcome": "rejected",
                "value_before": 0.2,
                "value_in_force": 0.2,
                "requested": 0.25,
            },
            "gain not changed",
            "k_p: 0.2 rad → 0.2 rad (rejected; asked 0.25 rad)",
        ),
        (
            {
                "name": "leap",
                "outcome": "applied",
                "value_before": 0.0,
                "value_in_force": 0.1,
                "requested": 0.1,
            },
            "leap requested",
            "leap: 0 rad → 0.1 rad (applied; asked 0.1 rad)",
        ),
    ],
)
def test_gain_outcomes_are_named_for_what_happened(payload, kind, details):
    assert ev.describe("control_gain", payload, {"k_p": "rad", "leap": "rad"})[:2] == (
        kind,
        details,
    )
