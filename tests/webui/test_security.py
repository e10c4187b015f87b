"""Attacks on the real viser server with a raw protocol client: foreign origins, no token, share URL.

Every test checks the bus of a fake robot: the question is always "did any CAN frame go out?".
A positive control (the right origin and token do send a GainSet; a tokenless E-stop does send
EStop) shows the raw client really speaks viser's protocol, so the negative results mean something.
"""

from __future__ import annotations

import socket
import time

import pytest
from viser import _messages

from jerboa_lab.model.profile import load_profile
from jerboa_lab.webui.app import LabApp
from jerboa_lab.webui.control import ControlPath
from jerboa_lab.webui.security import allowed_hosts, host_allowed, origin_allowed
from jerboa_lab.webui.server import PortInUseError, free_port, open_server

from .fakes import FakeRobotBus
from .viser_client import RawViserClient

TOKEN = "tok-123-secret"


@pytest.fixture(scope="module")
def profile():
    return load_profile()


@pytest.fixture
def lab(profile):
    bus = FakeRobotBus(profile)
    ctl = ControlPath(bus, profile, TOKEN, min_apply_interval_s=0.0).start()
    web = open_server("127.0.0.1", free_port(), token=TOKEN)
    app = LabApp(web, profile, ctl)
    yield web, bus, ctl, app
    app.stop()
    ctl.close()
    web.stop()


def client(web, origin="same", host_header=None):
    o = f"http://127.0.0.1:{web.port}" if origin == "same" else origin
    c = RawViserClient("127.0.0.1", web.port, origin=o, host_header=host_header)
    c.hello()
    c.pump(1.5)
    return c


# ------------------------------------------------------------------------------------ pure checks
def test_origin_rules():
    hosts = allowed_hosts("127.0.0.1", 8080)
    assert origin_allowed("http://127.0.0.1:8080", hosts)
    assert origin_allowed("http://localhost:8080", hosts)
    assert not origin_allowed("http://127.0.0.1:8081", hosts)
    assert not origin_allowed("http://evil.example", hosts)
    assert not origin_allowed("http://127.0.0.1.evil.example:8080", hosts)
    assert not origin_allowed("null", hosts)
    assert not origin_allowed(None, hosts)
    assert not origin_allowed("file://", hosts)
    assert host_allowed("127.0.0.1:8080", hosts)
    assert not host_allowed("evil.example:8080", hosts)  # DNS rebinding
    import socket as _s

    wild = allowed_hosts("0.0.0.0", 8080)
    assert origin_allowed("http://127.0.0.1:8080", wild)
    assert origin_allowed(f"http://{_s.gethostname()}:8080", wild)
    assert not origin_allowed("http://evil.example:8080", wild)
    lan = allowed_hosts("192.168.1.5", 9000)
    assert origin_allowed("http://192.168.1.5:9000", lan)
    assert not origin_allowed("http://127.0.0.1:8080", lan)


def test_default_bind_is_loopback_and_taken_port_is_an_error():
    port = free_port()
    blocker = socket.socket()
    blocker.bind(("127.0.0.1", port))
    blocker.listen()
    try:
        with pytest.raises(PortInUseError, match=f"port {port}"):
            open_server(port=port)
    finally:
        blocker.close()
    web = open_server(port=port)
    try:
        assert web.viser.get_host() == "127.0.0.1" and web.viser.get_port() == port
    finally:
        web.stop()


# ------------------------------------------------------------------------------------ attacks
def test_foreign_origin_is_closed_and_sends_nothing(lab):
    web, bus, ctl, app = lab
    c = client(web, origin="http://evil.example")
    try:
        assert c.closed is not None and c.closed.rcvd is not None
        assert c.closed.rcvd.code == 1008
        assert not c.find("GuiButtonMessage", "Apply k_t")  # no controls were built for it
        assert web.guard.rejected[-1]["origin"] == "http://evil.example"
    finally:
        c.close()
    assert bus.sent == []


def test_rebinding_host_header_is_refused(lab):
    web, bus, *_ = lab
    c = client(web, host_header=f"evil.example:{web.port}")
    try:
        assert c.closed is not None
    finally:
        c.close()
    assert bus.sent == []


def test_no_token_client_can_change_nothing(lab):
    web, bus, ctl, app = lab
    c = client(web)
    try:
        assert c.closed is None
        number = c.uuid_of("GuiNumberMessage", "k_t exact")
        apply = c.uuid_of("GuiButtonMessage", "Apply k_t")
        c.set_value(number, 11.0)
        # a hostile page can also flip the 'disabled' hint: the server does not care
        c.send(_messages.GuiUpdateMessage(uuid=apply, updates={"disabled": False}))
        for label in (
            "Apply k_t",
            "Arm",
            "Disarm",
            "Release e-stop",
            "Leap (next stride)",
            "Save preset",
            "Load preset",
        ):
            c.click(c.uuid_of("GuiButtonMessage", label))
        c.set_value(c.uuid_of("GuiTextMessage", "Token"), "wrong-token")
        c.click(c.uuid_of("GuiButtonMessage", "Unlock"))
        c.click(apply)
        c.pump(1.0)
    finally:
        c.close()
    assert bus.sent == []
    assert ctl.confirmed_gains() == {}
    assert not ctl.armed_intent


def test_positive_control_token_applies_and_estop_needs_none(lab):
    web, bus, ctl, app = lab
    c = client(web)
    try:
        c.click(c.uuid_of("GuiButtonMessage", "Apply k_t"))
        c.pump(0.5)
        assert bus.sent == []  # still locked
        c.set_value(c.uuid_of("GuiTextMessage", "Token"), TOKEN)
        c.click(c.uuid_of("GuiButtonMessage", "Unlock"))
        c.pump(0.5)
        c.set_value(c.uuid_of("GuiNumberMessage", "k_t exact"), 9.5)
        c.pump(0.3)
        c.click(c.uuid_of("GuiButtonMessage", "Apply k_t"))
        c.pump(1.0)
        gainsets = [s for _, n, s in bus.sent if n == "GainSet"]
        assert len(gainsets) == 1 and gainsets[0]["value"] == 9.5
        assert ctl.confirmed_gains()["k_t"] == 9.5
    finally:
        c.close()
    other = client(web)  # a second tab, no token: the E-stop works for it
    try:
        other.click(other.uuid_of("GuiButtonMessage", "E-STOP"))
        other.pump(0.5)
    finally:
        other.close()
    assert "EStop" in bus.names()
    assert ctl.estop_latched


def test_out_of_range_from_the_wire_is_refused(lab):
    web, bus, ctl, app = lab
    c = client(web)
    try:
        c.set_value(c.uuid_of("GuiTextMessage", "Token"), TOKEN)
        c.click(c.uuid_of("GuiButtonMessage", "Unlock"))
        c.pump(0.3)
        number = c.uuid_of("GuiNumberMessage", "k_t exact")
        apply = c.uuid_of("GuiButtonMessage", "Apply k_t")
        for bad in (1e6, float("nan"), float("inf"), -5.0):
            c.set_value(number, bad)
            c.pump(0.2)
            c.click(apply)
            c.pump(0.3)
    finally:
        c.close()
    assert bus.count("GainSet") == 0


def test_share_url_cannot_be_opened_from_a_client(lab, monkeypatch):
    import viser._viser as vv

    opened = []
    monkeypatch.setattr(vv, "ViserTunnel", lambda *a, **k: opened.append(a))
    web, bus, *_ = lab
    c = client(web)
    try:
        themes = c.find("ThemeConfigurationMessage")
        assert themes and themes[-1]["show_share_button"] is False
        c.send(_messages.ShareUrlRequest())
        c.pump(1.0)
    finally:
        c.close()
    assert opened == []
    assert web.viser._share_tunnel is None
    assert web.guard.share_requests >= 1
    assert web.viser.request_share_url() is None and opened == []


def test_disconnect_mid_change_keeps_last_confirmed(profile):
    bus = FakeRobotBus(profile, delay_s=0.1)
    ctl = ControlPath(bus, profile, TOKEN, min_apply_interval_s=0.0).start()
    web = open_server("127.0.0.1", free_port(), token=TOKEN)
    app = LabApp(web, profile, ctl)
    try:
        c = client(web)
        c.set_value(c.uuid_of("GuiTextMessage", "Token"), TOKEN)
        c.click(c.uuid_of("GuiButtonMessage", "Unlock"))
        c.pump(0.3)
        c.set_value(c.uuid_of("GuiSliderMessage", "k_p [rad*s/m]"), 0.3)  # dragged, not applied
        c.pump(0.2)
        c.close()  # gone mid-change: nothing may be sent on its behalf
        time.sleep(0.5)
        assert bus.count("GainSet") == 0
        c = client(web)
        c.set_value(c.uuid_of("GuiTextMessage", "Token"), TOKEN)
        c.click(c.uuid_of("GuiButtonMessage", "Unlock"))
        c.pump(0.3)
        c.set_value(c.uuid_of("GuiNumberMessage", "k_p exact"), 0.25)
        c.pump(0.2)
        c.click(c.uuid_of("GuiButtonMessage", "Apply k_p"))
        time.sleep(0.02)
        c.close()  # closes while the GainAck is still 100 ms away
        time.sleep(0.6)
        assert bus.count("GainSet") == 1  # no retry, no revert
        assert ctl.confirmed_gains()["k_p"] == bus.gains["k_p"] == 0.25
    finally:
        app.stop()
        ctl.close()
        web.stop()
