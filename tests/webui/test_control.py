"""The guarded control path, against a fake robot bus: nothing reaches the bus unless allowed."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from jerboa_lab.errors import SafetyError
from jerboa_lab.model.frames import ESTOP_MAGIC
from jerboa_lab.model.profile import load_profile
from jerboa_lab.webui.control import Caller, ControlPath, Outcome, tokens_equal

from .fakes import FakeRobotBus, FirmwareBus

TOKEN = "s3cret-token"


@pytest.fixture(scope="module")
def profile():
    return load_profile()


def make(profile, **bus_kw):
    bus = FakeRobotBus(profile, **bus_kw)
    ctl = ControlPath(bus, profile, TOKEN, min_apply_interval_s=0.0)
    return bus, ctl


GOOD = Caller(1, True, TOKEN)


def inside(profile, name: str, frac: float) -> float:
    """A value of a gain a fraction of the way through its safe bounds (bounds change)."""
    spec = profile.gains[name]
    return round(spec.min + frac * (spec.max - spec.min), 6)


def test_token_compare():
    assert tokens_equal(TOKEN, TOKEN)
    assert not tokens_equal(None, TOKEN)
    assert not tokens_equal("", TOKEN)
    assert not tokens_equal(TOKEN + "x", TOKEN)
    assert not tokens_equal("anything", "")


@pytest.mark.parametrize(
    "caller",
    [Caller(2, True, None), Caller(3, True, "wrong"), Caller(4, False, TOKEN)],
    ids=["no-token", "wrong-token", "foreign-origin"],
)
def test_unauthorised_callers_send_nothing(profile, caller):
    bus, ctl = make(profile)
    r = ctl.set_gain(caller, "k_t", inside(profile, "k_t", 0.5))
    assert r.outcome is Outcome.REFUSED and not r.sent
    for action in (ctl.arm, ctl.disarm, ctl.release_estop):
        with pytest.raises(SafetyError):
            action(caller)
    assert bus.sent == []
    assert ctl.confirmed_gains() == {}


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, "1e400", "abc", None])
def test_non_finite_or_garbage_refused_before_sending(profile, value):
    bus, ctl = make(profile)
    r = ctl.set_gain(GOOD, "k_t", value)
    assert r.outcome is Outcome.REFUSED
    assert bus.sent == []


def test_out_of_bounds_refused_at_both_edges(profile):
    bus, ctl = make(profile)
    spec = profile.gains["k_t"]
    for v in (spec.max + 1e-9, spec.min - 1e-9, 1e9):
        assert ctl.set_gain(GOOD, "k_t", v).outcome is Outcome.REFUSED
    assert ctl.set_gain(GOOD, "nope", 1.0).outcome is Outcome.REFUSED
    assert bus.sent == []
    # the bounds themselves are allowed
    assert ctl.set_gain(GOOD, "k_t", spec.max).outcome is Outcome.APPLIED
    assert ctl.set_gain(GOOD, "k_t", spec.min).outcome is Outcome.APPLIED
    assert bus.count("GainSet") == 2


def test_applied_value_is_the_robots_report(profile):
    bus, ctl = make(profile)
    v = inside(profile, "k_p", 0.4)
    r = ctl.set_gain(GOOD, "k_p", v)
    assert r.outcome is Outcome.APPLIED and r.value_in_force == pytest.approx(v)
    ((_, name, sig),) = bus.sent
    assert name == "GainSet" and sig["param"] == profile.gains["k_p"].id
    assert sig["seq"] == r.seq and sig["value"] == v
    assert ctl.confirmed_gains() == {"k_p": pytest.approx(v)}


def test_clamped_shows_the_clamped_value(profile):
    lim = inside(profile, "k_t", 0.5)  # the robot's own (tighter) limit
    bus, ctl = make(profile, clamp={"k_t": lim})
    r = ctl.set_gain(GOOD, "k_t", inside(profile, "k_t", 0.9))
    assert r.outcome is Outcome.CLAMPED
    assert r.value_in_force == lim and f"{lim:g}" in r.message
    assert ctl.confirmed_gains()["k_t"] == lim


def test_rejected_leaves_the_previous_confirmed_gain(profile):
    bus, ctl = make(profile, require_armed=True)
    bus.armed = True
    first = inside(profile, "k", 0.25)
    assert ctl.set_gain(GOOD, "k", first).outcome is Outcome.APPLIED
    bus.armed = False
    r = ctl.set_gain(GOOD, "k", inside(profile, "k", 0.75))
    assert r.outcome is Outcome.REJECTED and "not armed" in r.message
    assert ctl.confirmed_gains()["k"] == first


def test_no_answer_after_timeout_and_late_ack_still_updates_in_force(profile):
    bus, ctl = make(profile, delay_s=0.5)
    t0 = time.monotonic()
    v = inside(profile, "k_g", 0.6)
    r = ctl.set_gain(GOOD, "k_g", v)
    waited = time.monotonic() - t0
    assert r.outcome is Outcome.NO_ANSWER and r.sent
    assert 0.19 <= waited < 0.45  # gave up at the 200 ms timeout, not at the late answer
    assert "k_g" not in ctl.confirmed_gains()
    time.sleep(0.5)
    assert ctl.confirmed_gains()["k_g"] == v  # the robot's late report is what is in force


def test_ack_with_wrong_seq_is_not_matched(profile):
    bus, ctl = make(profile, wrong_seq=True)
    r = ctl.set_gain(GOOD, "k_t", inside(profile, "k_t", 0.5))
    assert r.outcome is Outcome.NO_ANSWER


def test_seq_increments_and_wraps(profile):
    bus, ctl = make(profile)
    v = inside(profile, "k_t", 0.5)
    seqs = [ctl.set_gain(GOOD, "k_t", v).seq for _ in range(300)]
    assert seqs[:3] == [1, 2, 3]
    assert all(s is not None and 0 <= s <= 255 for s in seqs)
    assert seqs[255] == 0 and seqs[256] == 1


def test_rate_limit(profile):
    bus = FakeRobotBus(profile)
    now = [100.0]
    ctl = ControlPath(bus, profile, TOKEN, min_apply_interval_s=0.2, clock=lambda: now[0])
    a, b = inside(profile, "k_t", 0.3), inside(profile, "k_t", 0.6)
    assert ctl.set_gain(GOOD, "k_t", a).outcome is Outcome.APPLIED
    now[0] += 0.05
    r = ctl.set_gain(GOOD, "k_t", b)
    assert r.outcome is Outcome.REFUSED and "fast" in r.message
    now[0] += 0.2
    assert ctl.set_gain(GOOD, "k_t", b).outcome is Outcome.APPLIED
    assert bus.count("GainSet") == 2


def test_estop_needs_no_token_repeats_at_10hz_and_blocks_gains(profile):
    bus, ctl = make(profile)
    ctl.start()
    try:
        ctl.estop(Caller(9, True, None))  # no token
        time.sleep(1.05)
        n = bus.count("EStop")
        assert 10 <= n <= 13  # one immediately, then 10 Hz
        assert all(s["magic"] == ESTOP_MAGIC for _, name, s in bus.sent if name == "EStop")
        assert ctl.set_gain(GOOD, "k_t", inside(profile, "k_t", 0.5)).outcome is Outcome.REFUSED
        with pytest.raises(SafetyError):
            ctl.arm(GOOD)
        with pytest.raises(SafetyError):
            ctl.release_estop(Caller(9, True, None))  # release needs the token
        ctl.release_estop(GOOD)
        time.sleep(0.15)
        n_after = bus.count("EStop")
        time.sleep(0.4)
        assert bus.count("EStop") == n_after  # stopped repeating
    finally:
        ctl.close()


def test_estop_refused_from_foreign_origin(profile):
    bus, ctl = make(profile)
    with pytest.raises(SafetyError):
        ctl.estop(Caller(5, False, TOKEN))
    assert bus.sent == []


def test_heartbeat_only_while_armed(profile):
    bus, ctl = make(profile)
    ctl.start()
    try:
        time.sleep(0.3)
        assert bus.count("LabHeartbeat") == 0
        ctl.arm(GOOD)
        assert bus.names()[:2] == ["LabHeartbeat", "Arm"]  # never Arm without a heartbeat
        time.sleep(1.0)
        hb = [s["counter"] for _, n, s in bus.sent if n == "LabHeartbeat"]
        assert 10 <= len(hb) <= 13
        assert hb == [(hb[0] + i) % 256 for i in range(len(hb))]  # counter advances by one
        ctl.disarm(GOOD)
        arm_frames = [s for _, n, s in bus.sent if n == "Arm"]
        assert [f["arm"] for f in arm_frames] == [1, 0]
        time.sleep(0.15)
        n = bus.count("LabHeartbeat")
        time.sleep(0.4)
        assert bus.count("LabHeartbeat") == n
    finally:
        ctl.close()


def test_gain_reports_update_in_force(profile):
    bus, ctl = make(profile)
    bus._emit("GainReport", {"param": profile.gains["t_s"].id, "value": 0.12})
    assert ctl.confirmed_gains() == {"t_s": pytest.approx(0.12)}
    bus._emit("GainReport", {"param": 200, "value": 1.0})  # unknown id ignored
    assert set(ctl.confirmed_gains()) == {"t_s"}


def test_events_are_logged(profile):
    bus, ctl = make(profile)
    events = []
    ctl.on_event(lambda k, p: events.append((k, p)))
    ctl.set_gain(GOOD, "k_t", inside(profile, "k_t", 0.5))
    ctl.set_gain(Caller(2, True, None), "k_t", inside(profile, "k_t", 0.5))
    ctl.close()  # refusals are logged once per burst: closing ends the open one
    kinds = [k for k, _ in events]
    assert kinds == ["gain", "refused"]
    assert events[0][1]["name"] == "k_t" and events[0][1]["outcome"] == "applied"


def _firmware(profile):
    from jerboa_lab.sim2d.firmware import Firmware

    return Firmware(profile, "point-mass", armed=True, require_heartbeat=False)


@pytest.mark.parametrize("wire", ["arbitration", "gainset-lost"])
def test_estop_during_pending_gain_change(profile, wire):
    """E-stop while a GainSet waits for its ack: nothing more is sent but EStop, the change is
    not applied (the robot, e-stopped, refuses it, or never saw it), and the robot shows e-stopped.

    "arbitration": both frames wait in the transmit queue; EStop (lower CAN ID) wins, so the
    firmware is e-stopped when the GainSet reaches it. "gainset-lost": the GainSet never arrives.
    """
    import threading

    from jerboa_lab.model.frames import Mode
    from jerboa_lab.webui.gains import mode_text

    codec = profile.codec
    assert codec.messages["EStop"].frame_id < codec.messages["GainSet"].frame_id
    fw = _firmware(profile)
    lose = ["GainSet"] if wire == "gainset-lost" else []
    bus = FirmwareBus(profile, fw, hold=True, lose=lose)
    ctl = ControlPath(bus, profile, TOKEN, min_apply_interval_s=0.0).start()
    try:
        spec = profile.gains["k_t"]
        before = fw.gains["k_t"]
        wanted = spec.max if before != spec.max else spec.min
        out: dict[str, object] = {}
        worker = threading.Thread(target=lambda: out.update(r=ctl.set_gain(GOOD, "k_t", wanted)))
        worker.start()
        for _ in range(200):  # until the GainSet is on the bus (no ack: the queue is held)
            if bus.count("GainSet"):
                break
            time.sleep(0.005)
        assert bus.count("GainSet") == 1 and "r" not in out
        ctl.estop(Caller(7, True, None))  # from a tab without the token
        bus.deliver()
        worker.join(timeout=2.0)
        r = out["r"]
        assert r.outcome in (Outcome.REJECTED, Outcome.NO_ANSWER), r
        assert r.outcome is (Outcome.REJECTED if wire == "arbitration" else Outcome.NO_ANSWER)
        assert fw.gains["k_t"] == before  # the robot did not take it
        assert ctl.confirmed_gains().get("k_t", before) == before  # nor does the page say so
        assert ctl.set_gain(GOOD, "k_t", wanted).outcome is Outcome.REFUSED
        n_sent = len(bus.sent)
        time.sleep(0.35)  # a few e-stop repeats
        later = bus.names()[n_sent:]
        assert later and set(later) == {"EStop"}
        assert bus.count("GainSet") == 1  # no further GainSet, ever
        assert [n for n in bus.names() if n != "EStop"] == ["GainSet"]
        bus.deliver()
        state = fw.periodic(1.0)
        ((_, cs),) = [(n, s) for n, s in state if n == "ControllerState"]
        assert fw.mode == Mode.ESTOPPED and not fw.armed
        assert int(cs["mode"]) == Mode.ESTOPPED and int(cs["armed"]) == 0
        shown = mode_text(int(cs["mode"]), int(cs["armed"]))
        assert "E-STOPPED" in shown and "disarmed" in shown
        assert ctl.estop_latched
    finally:
        ctl.close()


def test_apply_flood_sends_at_most_the_rate_limits_worth(profile):
    """100 Apply requests spread over 1 s (10 ms apart): one change per 200 ms gets through."""
    fw = _firmware(profile)
    bus = FirmwareBus(profile, fw)
    now = [100.0]
    ctl = ControlPath(bus, profile, TOKEN, min_apply_interval_s=0.2, clock=lambda: now[0])
    spec = profile.gains["k_t"]
    values = np.linspace(spec.min, spec.max, 100)
    results = []
    for i, v in enumerate(values):
        now[0] = 100.0 + 0.01 * i
        results.append(ctl.set_gain(GOOD, "k_t", float(v)))
    sent = [r for r in results if r.sent]
    limit = math.floor(1.0 / 0.2)  # requests span [0, 0.99] s: at 0, 0.2, 0.4, 0.6, 0.8
    assert bus.count("GainSet") == len(sent) == limit
    idx = [results.index(r) for r in sent]
    assert idx[0] == 0 and all(20 <= b - a <= 21 for a, b in zip(idx, idx[1:], strict=False))
    assert all(r.outcome is Outcome.APPLIED for r in sent)
    refused = [r for r in results if not r.sent]
    assert len(refused) == 100 - limit
    assert all(r.outcome is Outcome.REFUSED and "fast" in r.message for r in refused)
    assert fw.gains["k_t"] == pytest.approx(values[idx[-1]])  # the last change that got through
    assert ctl.confirmed_gains()["k_t"] == pytest.approx(values[idx[-1]])


def test_concurrent_apply_flood_sends_one_gainset(profile):
    """100 tabs pressing Apply at the same instant while the robot takes its time: one GainSet."""
    import threading

    fw = _firmware(profile)
    bus = FirmwareBus(profile, fw, hold=True)
    ctl = ControlPath(bus, profile, TOKEN, min_apply_interval_s=0.2, clock=lambda: 100.0)
    results: list = []
    lock = threading.Lock()

    def press(i: int) -> None:
        r = ctl.set_gain(Caller(i, True, TOKEN), "k_t", inside(profile, "k_t", 0.5))
        with lock:
            results.append(r)

    threads = [threading.Thread(target=press, args=(i,)) for i in range(100)]
    for t in threads:
        t.start()
    for _ in range(100):
        if bus.count("GainSet"):
            break
        time.sleep(0.005)
    bus.deliver()
    for t in threads:
        t.join(timeout=5.0)
    assert len(results) == 100
    assert bus.count("GainSet") == 1
    assert sum(r.sent for r in results) == 1
    assert sum(r.outcome is Outcome.REFUSED for r in results) == 99


@pytest.mark.parametrize(
    ("text", "value"),
    [("12", 12.0), (" -3 ", -3.0), ("1e-3", 1e-3), (".5", 0.5), ("5.", 5.0), (2, 2.0)],
)
def test_typed_numbers_parse_exactly(text, value):
    from jerboa_lab.webui.control import parse_number

    assert parse_number(text) == value


@pytest.mark.parametrize("text", ["", "  ", "1_2", "0x10", "12 m/s", "1,5", "abc", True, None])
def test_typed_garbage_is_not_a_number_and_is_refused(profile, text):
    from jerboa_lab.webui.control import parse_number

    assert parse_number(text) is None
    bus, ctl = make(profile)
    r = ctl.set_gain(GOOD, "k_t", text)
    assert r.outcome is Outcome.REFUSED and "is not a number" in r.message and not r.sent
    assert bus.sent == []


def test_typed_text_is_validated_like_a_number(profile):
    bus, ctl = make(profile)
    spec = profile.gains["k_t"]
    for text, why in (
        (f"{spec.max + 38:g}", "outside"),
        (f"{spec.min - 3:g}", "outside"),
        ("nan", "not finite"),
        ("-inf", "not finite"),
    ):
        r = ctl.set_gain(GOOD, "k_t", text)
        assert r.outcome is Outcome.REFUSED and why in r.message
    assert bus.sent == []
    v = inside(profile, "k_t", 0.5)
    assert ctl.set_gain(GOOD, "k_t", f" {v:g} ").outcome is Outcome.APPLIED
    assert [s["value"] for _, n, s in bus.sent if n == "GainSet"] == [v]


def test_buttons_are_enabled_only_where_they_can_succeed():
    from jerboa_lab.model.frames import Mode
    from jerboa_lab.webui.gains import button_states

    def st(**kw):
        base = dict(unlocked=True, latched=False, armed_intent=False, mode=Mode.IDLE, armed=0)
        return button_states(**{**base, **kw})

    locked = st(unlocked=False, latched=True, armed_intent=True, mode=Mode.STANCE, armed=1)
    assert not any(locked.values())  # without the token only the E-STOP works
    idle = st()
    assert idle["arm"] and not idle["disarm"] and not idle["release"] and not idle["gains"]
    hopping = st(armed_intent=True, mode=Mode.FLIGHT, armed=1)
    assert not hopping["arm"] and hopping["disarm"] and hopping["gains"]
    latched = st(latched=True, mode=Mode.ESTOPPED, armed=0)
    assert latched["release"] and not latched["arm"] and not latched["gains"]
    # heartbeat lost: the robot disarmed itself while the app still means it armed
    lost = st(armed_intent=True, mode=Mode.FAULT, armed=1)
    assert lost["arm"] and lost["disarm"] and not lost["gains"]
    unknown = st(mode=None, armed=None)  # no telemetry: the robot's answer will tell
    assert unknown["arm"] and unknown["disarm"] and unknown["gains"]
