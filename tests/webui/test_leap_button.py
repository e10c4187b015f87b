"""The tuning panel's one-shot "Leap (next stride)" button, on the real viser server.

It sends exactly one GainSet of the typed leap angle, through the same guards as every Apply
(token, the robot's armed check, the session log), never a 0 that would do nothing, and no reset
of its own: the robot spends the leap at its next touchdown and reports 0, which the panel shows.
"""

from __future__ import annotations

import time

import pytest

from jerboa_lab.model.profile import load_profile
from jerboa_lab.webui.app import LabApp
from jerboa_lab.webui.control import ControlPath
from jerboa_lab.webui.server import free_port, open_server

from .fakes import FakeRobotBus
from .test_security import client, set_exact

TOKEN = "tok-leap-123"
LEAP = "Leap (next stride)"


@pytest.fixture(scope="module")
def profile():
    return load_profile()


@pytest.fixture
def lab(profile):
    bus = FakeRobotBus(profile, require_armed=True)
    bus.armed = True
    ctl = ControlPath(bus, profile, TOKEN, min_apply_interval_s=0.0).start()
    events: list[tuple[str, dict]] = []
    ctl.on_event(lambda kind, payload: events.append((kind, payload)))
    web = open_server("127.0.0.1", free_port(), token=TOKEN)
    app = LabApp(web, profile, ctl)
    yield web, bus, ctl, app, events
    app.stop()
    ctl.close()
    web.stop()


def _gainsets(bus):
    return [s for _, n, s in bus.sent if n == "GainSet"]


def _wait(pred, c, timeout=3.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return True
        c.pump(0.1)
    return pred()


def _unlocked(web):
    c = client(web)
    c.set_value(c.uuid_of("GuiTextMessage", "Token"), TOKEN)
    c.click(c.uuid_of("GuiButtonMessage", "Unlock"))
    c.pump(0.5)
    return c


def test_leap_sends_one_gainset_then_the_robot_spends_it(lab, profile) -> None:
    web, bus, ctl, app, events = lab
    spec = profile.gains["leap"]
    angle = spec.max  # the largest leap the profile allows
    c = _unlocked(web)
    try:
        (panel,) = app.sessions.values()
        # the entry still holds the default 0: a leap of nothing is not sent
        c.click(c.uuid_of("GuiButtonMessage", LEAP))
        assert _wait(lambda: "nothing sent" in panel.message_md.content, c)
        assert _gainsets(bus) == []
        set_exact(c, "leap", angle)
        c.pump(0.3)
        c.click(c.uuid_of("GuiButtonMessage", LEAP))
        assert _wait(lambda: len(_gainsets(bus)) == 1 and "sent" in panel.message_md.content, c)
        (gs,) = _gainsets(bus)
        assert gs["param"] == spec.id and gs["value"] == pytest.approx(angle)
        assert ctl.confirmed_gains()["leap"] == pytest.approx(angle)
        assert [p["name"] for k, p in events if k == "gain"] == ["leap"]  # in the session log
        # the robot's touchdown: it spends the leap and reports 0 (docs/sim2d.md)
        bus._emit("GainReport", {"param": spec.id, "value": 0.0})
        assert _wait(lambda: "spent" in panel.checks["leap"].content, c)
        c.pump(0.5)
        assert len(_gainsets(bus)) == 1  # no reset from the panel: the robot did it
        assert ctl.confirmed_gains()["leap"] == 0.0
    finally:
        c.close()


def test_leap_on_a_disarmed_robot_is_refused_by_the_robot(lab, profile) -> None:
    web, bus, ctl, app, _ = lab
    bus.armed = False
    c = _unlocked(web)
    try:
        (panel,) = app.sessions.values()
        set_exact(c, "leap", profile.gains["leap"].max)
        c.pump(0.3)
        panel._leap()  # the button's own handler (its 'disabled' flag is only a hint)
        assert len(_gainsets(bus)) == 1
        assert "rejected" in panel.message_md.content and not panel._leap_sent
        assert ctl.confirmed_gains().get("leap", 0.0) == 0.0
    finally:
        c.close()


def test_leap_without_the_token_sends_nothing(lab, profile) -> None:
    web, bus, _ctl, app, _ = lab
    c = client(web)
    try:
        (panel,) = app.sessions.values()
        set_exact(c, "leap", profile.gains["leap"].max)
        c.click(c.uuid_of("GuiButtonMessage", LEAP))
        c.pump(0.5)
        panel.numbers["leap"].value = f"{profile.gains['leap'].max:g}"
        assert panel._leap().outcome.name == "REFUSED"
        assert bus.sent == []
    finally:
        c.close()
