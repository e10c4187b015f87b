"""The simulated robot live: socketcand server with python-can's own client, and a virtual bus."""

from __future__ import annotations

import time

import can
import numpy as np
import pytest
from can.interfaces.socketcand.socketcand import (
    convert_ascii_message_to_can_message,
    convert_can_message_to_ascii_message,
)

from jerboa_lab.errors import ConfigError, SafetyError
from jerboa_lab.model.frames import AckStatus, FrameBatch, FrameFlags, Mode
from jerboa_lab.model.profile import load_profile
from jerboa_lab.sim2d.robot import SimulatedRobot, parse_bus_spec, parse_host_port
from jerboa_lab.sim2d.socketcand import SocketcandServer, format_frames, parse_send


@pytest.fixture(scope="module")
def profile():
    return load_profile()


def test_frames_format_as_python_can_parses_them():
    rng = np.random.default_rng(0)
    n = 200
    t = 1_765_000_000.0 + np.sort(rng.uniform(0, 10, n))
    ids = rng.integers(0, 0x800, n)
    ids[:5] = [0, 0x7FF, 0x100, 0x010, 0x141]
    dlc = rng.integers(0, 9, n)
    data = rng.integers(0, 256, (n, 8)).astype(np.uint8)
    data[np.arange(8)[None, :] >= dlc[:, None]] = 0
    ext = np.zeros(n, np.uint8)
    ext[-3:] = FrameFlags.EXTENDED
    ids[-3:] = [0x1FFFFFFF, 0x18FF0001, 0x800]
    fb = FrameBatch(t, ids.astype(np.uint32), dlc.astype(np.uint8), data, ext)
    text = format_frames(fb).decode("ascii")
    # fixed 64-byte elements: python-can's 1024-byte reads always end on an element's ">"
    assert len(text) == 64 * n and all(text[64 * k + 63] == ">" for k in range(n))
    parts = [text[64 * k : 64 * k + 64] for k in range(n)]
    msgs = [convert_ascii_message_to_can_message(p[p.index("<") :]) for p in parts]
    assert len(msgs) == n
    for i, m in enumerate(msgs):
        assert m.arbitration_id == ids[i]
        assert m.is_extended_id == bool(ext[i])
        assert bytes(m.data) == bytes(data[i, : dlc[i]])
        assert m.timestamp == pytest.approx(t[i], abs=1e-6)  # us text, float64 at 1.7e9 s


def test_send_commands_from_python_can_parse_back():
    for arb, payload, ext in [(0x140, b"\x01\x02\x00\x00\x00\x00\x80\x3f", False), (0x10, b"\xa5", False),
                              (0x12345, b"", True)]:  # fmt: skip
        msg = can.Message(arbitration_id=arb, data=payload, is_extended_id=ext)
        text = convert_can_message_to_ascii_message(msg)
        got = parse_send(text.strip("<> "))
        assert got == (arb, ext, payload)
    assert parse_send("send 140 3 1 2") is None  # DLC says 3, two bytes given
    assert parse_send("send zz 1 1") is None


def test_refuses_non_loopback_bind_unless_asked():
    with pytest.raises(SafetyError):
        SocketcandServer("0.0.0.0", 0)
    SocketcandServer("localhost", 0)  # loopback by name is fine (not started)


def test_bus_specs():
    s = parse_bus_spec("virtual:jerboa")
    assert (s.interface, s.channel) == ("virtual", "jerboa") and s.is_simulation_only
    s = parse_bus_spec("socketcand:127.0.0.1:29536")
    assert (s.interface, s.channel, s.kwargs["port"]) == ("socketcand", "can0", 29536)
    assert parse_bus_spec("pcan:PCAN_USBBUS1").channel == "PCAN_USBBUS1"
    with pytest.raises(ConfigError):
        parse_bus_spec("can0")
    assert parse_host_port("127.0.0.1:29536", 1) == ("127.0.0.1", 29536)
    assert parse_host_port(":0", 1) == ("127.0.0.1", 0)
    with pytest.raises(SafetyError):
        SimulatedRobot(None, "vertical", "socketcan:can0")  # real interface: refused


def _recv_until(bus, pred, timeout_s: float):
    end = time.monotonic() + timeout_s
    seen = []
    while time.monotonic() < end:
        m = bus.recv(0.1)
        if m is None:
            continue
        seen.append(m)
        if pred(m):
            return m, seen
    return None, seen


def test_socketcand_client_receives_frames_and_gainset_reaches_firmware(profile, caplog):
    caplog.set_level("WARNING", logger="can.interfaces.socketcand.socketcand")
    robot = SimulatedRobot(
        profile, "vertical", None, serve=("127.0.0.1", 0), require_heartbeat=False
    ).start()
    try:
        host, port = robot.server.address
        bus = can.Bus(interface="socketcand", host=host, port=port, channel="can0")
        other = can.Bus(interface="socketcand", host=host, port=port, channel="can0")
        try:
            # every periodic frame of the profile arrives (Health is 10 Hz: within 0.5 s)
            want = {profile.frame_id(n) for n in ("Boom", "MotorStatusTailB", "MotorCommandHipLeft",
                                                    "ControllerState", "ControllerTargets", "Health")}  # fmt: skip
            got: set[int] = set()
            _, seen = _recv_until(bus, lambda m: want <= (got.add(m.arbitration_id) or got), 5.0)
            assert want <= got
            boom = [m for m in seen if m.arbitration_id == profile.frame_id("Boom")]
            assert abs(boom[-1].timestamp - time.time()) < 1.0  # absolute Unix stamps
            arm = profile.db.encode_message("Arm", {"arm": 1, "seq": 1})
            bus.send(
                can.Message(arbitration_id=profile.frame_id("Arm"), data=arm, is_extended_id=False)
            )
            spec = profile.gains["k_t"]
            gs = profile.db.encode_message(
                "GainSet", {"param": spec.id, "seq": 42, "value": spec.max + 5}
            )
            bus.send(
                can.Message(
                    arbitration_id=profile.frame_id("GainSet"), data=gs, is_extended_id=False
                )
            )
            ack_id = profile.frame_id("GainAck")
            ack, _ = _recv_until(bus, lambda m: m.arbitration_id == ack_id, 3.0)
            assert ack is not None
            d = profile.db.decode_message(ack_id, ack.data, decode_choices=False)
            assert d["seq"] == 42 and d["param"] == spec.id
            assert d["status"] == AckStatus.CLAMPED and d["value"] == pytest.approx(spec.max)
            assert robot.firmware.gains["k_t"] == pytest.approx(spec.max)
            assert robot.firmware.armed
            # the other client heard the lab frame on the bus too
            fwd, _ = _recv_until(
                other, lambda m: m.arbitration_id == profile.frame_id("GainSet"), 3.0
            )
            assert fwd is not None and bytes(fwd.data) == bytes(gs)
            # EStop: torque off and ControllerState says e-stopped
            es = profile.db.encode_message("EStop", {"magic": 0xA5, "reason": 1})
            bus.send(
                can.Message(arbitration_id=profile.frame_id("EStop"), data=es, is_extended_id=False)
            )
            cs_id = profile.frame_id("ControllerState")

            def estopped(m):
                return m.arbitration_id == cs_id and m.data[0] == Mode.ESTOPPED

            cs, seen = _recv_until(bus, estopped, 3.0)
            assert cs is not None
            cmd_id = profile.frame_id("MotorCommandTailA")
            later = []

            def fifty_commands(m):
                if m.arbitration_id == cmd_id:
                    later.append(m)
                return len(later) >= 50

            _recv_until(bus, fifty_commands, 5.0)
            assert later and all(
                m.data[0] == 0 and m.data[1] == 0 and m.data[2] == 0 for m in later
            )
        finally:
            bus.shutdown()
            other.shutdown()
    finally:
        robot.stop()
    assert robot.stats.lab_frames >= 3
    # python-can's client warns for every element split across its 1024-byte reads; the padded
    # 64-byte elements keep reads on boundaries (without padding: hundreds of warnings a second)
    split_reads = [r for r in caplog.records if "incomplete" in r.getMessage()]
    assert len(split_reads) < 10


def test_socketcand_handshake_errors():
    import socket

    with SocketcandServer("127.0.0.1", 0, channels=("can0",)) as srv:
        s = socket.create_connection(srv.address, timeout=2)
        try:
            assert s.recv(64) == b"< hi >"
            s.sendall(b"< rawmode >")
            assert s.recv(64).startswith(b"< error")
            s.sendall(b"< open vcan9 >")
            assert s.recv(64).startswith(b"< error")
            s.sendall(b"< open can0 >")
            assert s.recv(64) == b"< ok >"
            s.sendall(b"< echo >")
            assert s.recv(64) == b"< echo >"
        finally:
            s.close()


def test_robot_on_a_virtual_bus_sends_at_dbc_rates(profile):
    lab = can.Bus(interface="virtual", channel="jerboa-test-rates", preserve_timestamps=True)
    robot = SimulatedRobot(
        profile, "vertical", "virtual:jerboa-test-rates", require_heartbeat=False
    )
    counts: dict[int, int] = {}
    with robot:
        time.sleep(0.2)
        while lab.recv(0) is not None:  # drain the start
            pass
        t_first = t_last = None
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            m = lab.recv(0.05)
            if m is None:
                continue
            counts[m.arbitration_id] = counts.get(m.arbitration_id, 0) + 1
            if m.arbitration_id == 0x100:
                t_first = t_first or m.timestamp
                t_last = m.timestamp
    lab.shutdown()
    span = t_last - t_first
    n_boom = counts[profile.frame_id("Boom")]
    assert (n_boom - 1) / span == pytest.approx(500, rel=0.01)  # bus timestamps: exactly 500 Hz
    for name in ("MotorStatusHipLeft", "MotorCommandTailB", "ControllerState"):
        assert abs(counts[profile.frame_id(name)] - n_boom) <= 5
    assert counts[profile.frame_id("ControllerTargets")] == pytest.approx(n_boom / 5, abs=3)


def test_lab_frames_reach_the_firmware_at_their_arrival_in_simulated_time(profile):
    """After a stall the loop catches up; frames queued meanwhile must not all land at once
    (a 0.6 s stall would otherwise look like 0.6 s without heartbeats and disarm the robot)."""
    robot = SimulatedRobot(profile, "vertical", None, armed=True)  # not started: driven by hand
    robot._wall0 = 1000.0
    hb = profile.db.encode_message("LabHeartbeat", {"counter": 0})
    for dt_arrival in (0.1, 0.2, 0.3):
        fb = FrameBatch.from_arrays([0.0], profile.frame_id("LabHeartbeat"), [list(hb)], dlc=1)
        robot._rx.put((1000.0 + dt_arrival, fb))
    assert robot._handle_lab_frames(0.05) == [] and robot.stats.lab_frames == 0
    robot._handle_lab_frames(0.1)
    assert robot.stats.lab_frames == 1
    robot._handle_lab_frames(0.25)
    assert robot.stats.lab_frames == 2
