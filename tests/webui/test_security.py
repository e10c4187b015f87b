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


def exact_entry(c, gain: str) -> tuple[str, bool]:
    """The uuid of a gain's exact-value entry, and whether it is a text box (else a number)."""
    if c.find("GuiTextMessage", f"{gain} exact"):
        return c.uuid_of("GuiTextMessage", f"{gain} exact"), True
    return c.uuid_of("GuiNumberMessage", f"{gain} exact"), False


def set_exact(c, gain: str, value: float) -> None:
    uuid, text = exact_entry(c, gain)
    c.set_value(uuid, repr(value) if text else value)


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
    # exactly the documented origins (docs/webui.md): http only, no path, no user part
    assert not origin_allowed("https://127.0.0.1:8080", hosts)
    assert not origin_allowed("https://localhost:8080", hosts)
    assert not origin_allowed("ws://127.0.0.1:8080", hosts)
    assert not origin_allowed("http://127.0.0.1:8080/page", hosts)
    assert not origin_allowed("http://me@127.0.0.1:8080", hosts)
    assert origin_allowed("http://[::1]:8080", hosts)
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
    """A DNS-rebinding page: its one Host header names the attacker's domain, its Origin too
    (or ours, forged): the handshake completes, then the guard closes with 1008."""
    web, bus, ctl, app = lab
    n = len(web.guard.rejected)
    for origin in (f"http://evil.example:{web.port}", f"http://127.0.0.1:{web.port}"):
        head = _upgrade(web.port, f"Host: evil.example:{web.port}\r\nOrigin: {origin}\r\n")
        with socket.create_connection(("127.0.0.1", web.port), timeout=5) as s:
            s.sendall(head.encode())
            got = b""
            deadline = time.monotonic() + 5
            while b"\x88" not in got.partition(b"\r\n\r\n")[2] and time.monotonic() < deadline:
                part = s.recv(4096)
                if not part:
                    break
                got += part
        head_resp, _, frames = got.partition(b"\r\n\r\n")
        assert head_resp.startswith(b"HTTP/1.1 101")
        k = frames.index(b"\x88")  # close frame: 2-byte length header, then the status code
        assert int.from_bytes(frames[k + 2 : k + 4], "big") == 1008
    assert [r["host"] for r in web.guard.rejected[n:]] == [f"evil.example:{web.port}"] * 2
    # a client that sends its own Host and a forged one: two Host headers, a 400
    with pytest.raises(Exception, match="HTTP 400"):
        client(web, host_header=f"evil.example:{web.port}")
    assert bus.sent == []


def test_no_token_client_can_change_nothing(lab):
    web, bus, ctl, app = lab
    c = client(web)
    try:
        assert c.closed is None
        apply = c.uuid_of("GuiButtonMessage", "Apply k_t")
        set_exact(c, "k_t", 11.0)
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
        set_exact(c, "k_t", 9.5)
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
        apply = c.uuid_of("GuiButtonMessage", "Apply k_t")
        for bad in (1e6, float("nan"), float("inf"), -5.0):
            set_exact(c, "k_t", bad)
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
        set_exact(c, "k_p", 0.25)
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


# ------------------------------------------------------------------------------------ malformed HTTP
def _raw_request(port: int, head: str) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(head.encode())
        got = b""
        while b"\r\n\r\n" not in got:
            part = s.recv(4096)
            if not part:
                break
            got += part
    return got


def _upgrade(port: int, extra: str) -> str:
    import base64
    import os

    import viser

    key = base64.b64encode(os.urandom(16)).decode()
    return (
        "GET / HTTP/1.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
        f"Sec-WebSocket-Protocol: viser-v{viser.__version__}\r\n{extra}\r\n"
    )


def test_malformed_requests_get_a_400_and_nothing_escapes(caplog):
    import logging

    web = open_server("127.0.0.1", free_port(), token=TOKEN)
    own = f"127.0.0.1:{web.port}"
    try:
        with caplog.at_level(logging.ERROR):
            two_hosts = _raw_request(
                web.port,
                _upgrade(
                    web.port, f"Host: {own}\r\nHost: evil.example\r\nOrigin: http://{own}\r\n"
                ),
            )
            two_origins = _raw_request(
                web.port,
                _upgrade(
                    web.port, f"Host: {own}\r\nOrigin: http://{own}\r\nOrigin: http://evil\r\n"
                ),
            )
            page_two_hosts = _raw_request(
                web.port, f"GET / HTTP/1.1\r\nHost: {own}\r\nHost: x\r\n\r\n"
            )
            good = _raw_request(
                web.port, _upgrade(web.port, f"Host: {own}\r\nOrigin: http://{own}\r\n")
            )
            page = _raw_request(web.port, f"GET / HTTP/1.1\r\nHost: {own}\r\n\r\n")
            time.sleep(0.3)  # let the server thread log anything it would
        for r in (two_hosts, two_origins, page_two_hosts):
            assert r.startswith(b"HTTP/1.1 400"), r[:200]
        assert b"Host" in two_hosts and b"Host" in page_two_hosts
        assert good.startswith(b"HTTP/1.1 101")  # positive control: a well-formed handshake
        assert page.startswith(b"HTTP/1.1 200")
        assert web.extra["requests"]["bad_requests"] == 3
        assert not [r for r in caplog.records if r.levelno >= logging.ERROR], [
            r.getMessage() for r in caplog.records
        ]
    finally:
        web.stop()


def test_a_burst_of_refused_clicks_is_one_counted_event(lab):
    web, bus, ctl, app = lab
    events: list[tuple[str, dict]] = []
    ctl.on_event(lambda kind, payload: events.append((kind, payload)))
    ctl.refusals.quiet_s = 1.0
    c = client(web)
    try:
        apply = c.uuid_of("GuiButtonMessage", "Apply k_t")
        arm = c.uuid_of("GuiButtonMessage", "Arm")
        for _ in range(1000):
            c.click(apply)
        for _ in range(7):
            c.click(arm)
        deadline = time.monotonic() + 60
        while ctl.refusals.total < 1007 and time.monotonic() < deadline:
            c.pump(0.2)
        assert ctl.refusals.total == 1007
        while not events and time.monotonic() < deadline:  # the burst ends after 1 s quiet
            c.pump(0.2)
    finally:
        c.close()
    refused = [p for k, p in events if k == "refused"]
    assert len(refused) == 1
    rec = refused[0]
    assert rec["count"] == 1007 and rec["reasons"] == {"token": 1007}
    assert rec["actions"] == {"set k_t": 1000, "arm": 7}
    assert rec["first_t_unix"] <= rec["last_t_unix"]
    assert bus.sent == []
    # a second burst after the quiet time is a second event
    ctl.refusals.quiet_s = 0.0
    from jerboa_lab.webui.control import Caller

    with pytest.raises(Exception, match="refused"):
        ctl.arm(Caller(client_id=99, token="nope", origin_ok=True))
    ctl.close()  # closing writes the open burst
    refused = [p for k, p in events if k == "refused"]
    assert len(refused) == 2 and refused[1]["count"] == 1 and refused[1]["clients"] == ["99"]


# ------------------------------------------------------------------------------------ session life
def test_session_start_failing_late_frees_the_port(profile, monkeypatch):
    import jerboa_lab.webui.compare as compare
    from jerboa_lab.model.telemetry import Telemetry
    from jerboa_lab.webui.replay import ReplayFeed
    from jerboa_lab.webui.server import port_free
    from jerboa_lab.webui.session import DashboardSession

    class Broken:
        def __init__(self, *a, **k):
            raise RuntimeError("compare view cannot be built")

    monkeypatch.setattr(compare, "CompareView", Broken)
    port = free_port()
    session = DashboardSession(profile, ReplayFeed(Telemetry.empty(), label="t"), port=port)
    with pytest.raises(RuntimeError, match="compare view"):
        session.start()
    assert session.closers == []  # everything opened was closed
    deadline = time.monotonic() + 10
    while not port_free("127.0.0.1", port) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert port_free("127.0.0.1", port)
