"""The control path and the panel on profiles other than the Jerboa's own bus.

- odrive-hopper-v1 is read-only to the lab (no [lab] messages): arming and gain changes are refused
  with the reason and nothing reaches the bus; it has no e-stop message either, so the e-stop is
  refused (the hardware kill switch is the only stop) and the panel says so.
- A Jerboa whose ``[lab]`` table names its own messages at other IDs: the control path sends at
  those IDs on a python-can virtual bus, reads the robot's answer there, and the recorder files
  the frames under the usual event kinds.
"""

from __future__ import annotations

import re
import threading
import time
import uuid
from pathlib import Path

import pytest

from jerboa_lab.errors import SafetyError
from jerboa_lab.model.frames import ESTOP_MAGIC, AckStatus
from jerboa_lab.model.profile import DATA_DIR, load_profile
from jerboa_lab.webui.control import Caller, ControlPath, Outcome

from .fakes import FakeRobotBus

TOKEN = "tok-profiles-42"
GOOD = Caller(1, True, TOKEN)


@pytest.fixture(scope="module")
def odrive():
    return load_profile("odrive-hopper-v1")


# ----------------------------------------------------------------------------- read-only robot
def test_read_only_profile_refuses_arm_gains_and_estop_with_the_reason(odrive):
    bus = FakeRobotBus(odrive)
    ctl = ControlPath(bus, odrive, TOKEN, min_apply_interval_s=0.0)
    assert not ctl.can_arm and not ctl.can_tune and not ctl.estop_available
    assert bus.listeners == []  # no gain ack/report to listen for
    for action in (ctl.arm, ctl.disarm):
        with pytest.raises(SafetyError, match="no Arm message .*read-only to the lab"):
            action(GOOD)
    name = next(iter(odrive.gains))
    spec = odrive.gains[name]
    r = ctl.set_gain(GOOD, name, (spec.min + spec.max) / 2)
    assert r.outcome is Outcome.REFUSED and not r.sent
    assert "no GainSet message" in r.message and "read-only to the lab" in r.message
    with pytest.raises(SafetyError, match="no EStop message .*hardware kill switch is the only"):
        ctl.estop(GOOD)
    assert not ctl.estop_latched and not ctl.armed_intent
    ctl.start()
    time.sleep(0.25)  # the ticker runs and has nothing to send
    ctl.close()
    assert bus.sent == []


def test_jerboa_profile_still_arms_tunes_and_stops():
    """The positive control of the refusals above: the same calls send on the Jerboa."""
    prof = load_profile()
    bus = FakeRobotBus(prof)
    ctl = ControlPath(bus, prof, TOKEN, min_apply_interval_s=0.0)
    assert ctl.can_arm and ctl.can_tune and ctl.estop_available
    ctl.arm(GOOD)
    r = ctl.set_gain(GOOD, "k_t", prof.gains["k_t"].min)
    assert r.outcome is Outcome.APPLIED
    ctl.estop(GOOD)
    assert bus.names() == ["LabHeartbeat", "Arm", "GainSet", "EStop"]


def _texts(messages) -> str:
    """Every string the server put in a GUI element (markdown content, hints, labels)."""
    out: list[str] = []

    def walk(x):
        if isinstance(x, str):
            out.append(x)
        elif isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list | tuple):
            for v in x:
                walk(v)

    walk(messages)
    return "\n".join(out)


def test_read_only_panel_says_so_and_its_buttons_send_nothing(odrive):
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.server import free_port, open_server

    from .test_security import client, set_exact

    bus = FakeRobotBus(odrive)
    ctl = ControlPath(bus, odrive, TOKEN, min_apply_interval_s=0.0).start()
    web = open_server("127.0.0.1", free_port(), token=TOKEN)
    app = LabApp(web, odrive, ctl)
    name = next(iter(odrive.gains))
    try:
        c = client(web)
        try:
            c.set_value(c.uuid_of("GuiTextMessage", "Token"), TOKEN)
            c.click(c.uuid_of("GuiButtonMessage", "Unlock"))
            c.pump(0.5)
            set_exact(c, name, odrive.gains[name].default)
            for label in ("E-STOP", "Arm", "Disarm", f"Apply {name}"):
                c.click(c.uuid_of("GuiButtonMessage", label))
                c.pump(0.3)
            estop = c.find("GuiButtonMessage", "E-STOP")[-1]
            text = _texts(c.messages)
        finally:
            c.close()
    finally:
        app.stop()
        ctl.close()
        web.stop()
    assert bus.sent == []
    assert estop["props"]["disabled"] is True  # a red button that stops nothing looks disabled
    assert "No software e-stop" in text and "hardware kill switch is the only stop" in text
    assert "Read-only robot" in text and "no arm message" in text


# ----------------------------------------------------------------------------- moved lab IDs
MOVED = {  # Jerboa message -> (new name, new ID); the senders are not "LabApp"
    "EStop": ("RigStop", 0x600),
    "Arm": ("RigArm", 0x601),
    "LabHeartbeat": ("RigHeartbeat", 0x602),
    "GainSet": ("RigGainSet", 0x603),
    "GainAck": ("RigGainAck", 0x604),
}
ROLES = {
    "estop": "EStop",
    "arm": "Arm",
    "heartbeat": "LabHeartbeat",
    "gain_set": "GainSet",
    "gain_ack": "GainAck",
}


@pytest.fixture(scope="module")
def moved(tmp_path_factory) -> object:
    """The Jerboa's profile with its lab messages renamed and moved (a lab's own ID scheme)."""
    d: Path = tmp_path_factory.mktemp("moved")
    dbc = (DATA_DIR / "jerboa-boom-v1.dbc").read_text()
    toml = (DATA_DIR / "jerboa-boom-v1.toml").read_text()
    for old, (new, fid) in MOVED.items():
        old_id = load_profile().frame_id(old)
        line = next(ln for ln in dbc.splitlines() if ln.startswith(f"BO_ {old_id} {old}:"))
        size = line.split(":")[1].split()[0]
        dbc = dbc.replace(line, f"BO_ {fid} {new}: {size} RigMaster")
        # the ID in comments, attributes, value tables, float types (CM_ BO_ 16, VAL_ 321, ...)
        dbc = re.sub(rf"(?<=[A-Z]_ ){old_id} ", f"{fid} ", dbc)
    dbc = dbc.replace("BU_:", "BU_: RigMaster", 1)
    for role, old in ROLES.items():
        toml = toml.replace(f'{role} = "{old}"', f'{role} = "{MOVED[old][0]}"', 1)
    (d / "jerboa-boom-v1.dbc").write_text(dbc)
    p = d / "moved.toml"
    p.write_text(toml.replace('name = "jerboa-boom-v1"', 'name = "jerboa-moved-ids"', 1))
    return load_profile(p)


def test_moved_profile_names_the_new_messages(moved):
    assert moved.lab.named() == {
        "estop": "RigStop",
        "arm": "RigArm",
        "heartbeat": "RigHeartbeat",
        "gain_set": "RigGainSet",
        "gain_ack": "RigGainAck",
        "gain_report": "GainReport",
    }
    assert moved.can_command and not moved.is_jerboa_bus
    assert moved.frame_id("RigStop") == 0x600


def test_control_path_sends_at_the_configured_ids_on_a_virtual_bus(moved, tmp_path):
    import can

    from jerboa_lab.ingest.livebus import LiveBusSource
    from jerboa_lab.ingest.mcap import read_recording

    ch = f"test-{uuid.uuid4().hex[:8]}"
    db = moved.db
    robot = can.Bus(interface="virtual", channel=ch)
    got: list[can.Message] = []
    stop = threading.Event()

    def firmware() -> None:  # answers each gain set with an ack, at the moved IDs
        while not stop.is_set():
            m = robot.recv(0.05)
            if m is None:
                continue
            got.append(m)
            if m.arbitration_id == MOVED["GainSet"][1]:
                s = db.decode_message(m.arbitration_id, m.data)
                ack = db.get_message_by_name("RigGainAck")
                payload = ack.encode(
                    {"param": s["param"], "seq": s["seq"], "status": 0, "value": s["value"]}
                )
                robot.send(
                    can.Message(arbitration_id=ack.frame_id, data=payload, is_extended_id=False)
                )

    out = tmp_path / "moved.mcap"
    src = LiveBusSource(f"virtual:{ch}", moved, record_path=out)
    src.start()
    th = threading.Thread(target=firmware, daemon=True)
    th.start()
    k_t = moved.gains["k_t"]
    try:
        ctl = ControlPath(src, moved, TOKEN, min_apply_interval_s=0.0, ack_timeout_s=2.0)
        ctl.arm(GOOD)
        r = ctl.set_gain(GOOD, "k_t", k_t.max)
        ctl.estop(GOOD, reason=3)
        time.sleep(0.3)
        ctl.close()
    finally:
        stop.set()
        th.join(2.0)
        src.stop()
        robot.shutdown()
    assert r.outcome is Outcome.APPLIED and r.value_in_force == pytest.approx(k_t.max)
    ids = [m.arbitration_id for m in got]
    assert ids[:4] == [0x602, 0x601, 0x603, 0x600]  # heartbeat, arm, gain set, e-stop
    assert set(ids) == {0x600, 0x601, 0x602, 0x603}  # nothing at the Jerboa's 0x010-0x012, 0x140
    es = db.decode_message(got[3].arbitration_id, got[3].data)
    assert es["magic"] == ESTOP_MAGIC and es["reason"] == 3
    ev = read_recording(out).events
    kinds = {(e.kind, e.data.get("sent_by_host")) for e in ev}
    assert {("Arm", True), ("GainSet", True), ("GainAck", False), ("EStop", True)} <= kinds
    ack = next(e for e in ev if e.kind == "GainAck")
    assert ack.data["gain"] == "k_t"
    assert ack.data["status_name"] == AckStatus.APPLIED.name.lower()


def test_fake_robot_answers_at_the_moved_names(moved):
    bus = FakeRobotBus(moved, require_armed=True)
    ctl = ControlPath(bus, moved, TOKEN, min_apply_interval_s=0.0)
    r = ctl.set_gain(GOOD, "k_p", moved.gains["k_p"].min)
    assert r.outcome is Outcome.REJECTED  # the fake's firmware: not armed
    ctl.arm(GOOD)
    assert ctl.set_gain(GOOD, "k_p", moved.gains["k_p"].min).outcome is Outcome.APPLIED
    assert bus.names() == ["RigGainSet", "RigHeartbeat", "RigArm", "RigGainSet"]
