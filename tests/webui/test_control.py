"""The guarded control path, against a fake robot bus: nothing reaches the bus unless allowed."""

from __future__ import annotations

import math
import time

import pytest

from jerboa_lab.errors import SafetyError
from jerboa_lab.model.frames import ESTOP_MAGIC
from jerboa_lab.model.profile import load_profile
from jerboa_lab.webui.control import Caller, ControlPath, Outcome, tokens_equal

from .fakes import FakeRobotBus

TOKEN = "s3cret-token"


@pytest.fixture(scope="module")
def profile():
    return load_profile()


def make(profile, **bus_kw):
    bus = FakeRobotBus(profile, **bus_kw)
    ctl = ControlPath(bus, profile, TOKEN, min_apply_interval_s=0.0)
    return bus, ctl


GOOD = Caller(1, True, TOKEN)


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
    r = ctl.set_gain(caller, "k_t", 9.0)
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
    r = ctl.set_gain(GOOD, "k_p", 0.2)
    assert r.outcome is Outcome.APPLIED and r.value_in_force == pytest.approx(0.2)
    ((_, name, sig),) = bus.sent
    assert name == "GainSet" and sig["param"] == profile.gains["k_p"].id
    assert sig["seq"] == r.seq and sig["value"] == 0.2
    assert ctl.confirmed_gains() == {"k_p": pytest.approx(0.2)}


def test_clamped_shows_the_clamped_value(profile):
    bus, ctl = make(profile, clamp={"k_t": 10.0})
    r = ctl.set_gain(GOOD, "k_t", 11.5)
    assert r.outcome is Outcome.CLAMPED
    assert r.value_in_force == 10.0 and "10" in r.message
    assert ctl.confirmed_gains()["k_t"] == 10.0


def test_rejected_leaves_the_previous_confirmed_gain(profile):
    bus, ctl = make(profile, require_armed=True)
    bus.armed = True
    assert ctl.set_gain(GOOD, "k", 20.0).outcome is Outcome.APPLIED
    bus.armed = False
    r = ctl.set_gain(GOOD, "k", 30.0)
    assert r.outcome is Outcome.REJECTED and "not armed" in r.message
    assert ctl.confirmed_gains()["k"] == 20.0


def test_no_answer_after_timeout_and_late_ack_still_updates_in_force(profile):
    bus, ctl = make(profile, delay_s=0.5)
    t0 = time.monotonic()
    r = ctl.set_gain(GOOD, "k_g", 50.0)
    waited = time.monotonic() - t0
    assert r.outcome is Outcome.NO_ANSWER and r.sent
    assert 0.19 <= waited < 0.45  # gave up at the 200 ms timeout, not at the late answer
    assert "k_g" not in ctl.confirmed_gains()
    time.sleep(0.5)
    assert ctl.confirmed_gains()["k_g"] == 50.0  # the robot's late report is what is in force


def test_ack_with_wrong_seq_is_not_matched(profile):
    bus, ctl = make(profile, wrong_seq=True)
    r = ctl.set_gain(GOOD, "k_t", 9.0)
    assert r.outcome is Outcome.NO_ANSWER


def test_seq_increments_and_wraps(profile):
    bus, ctl = make(profile)
    seqs = [ctl.set_gain(GOOD, "k_t", 8.0).seq for _ in range(300)]
    assert seqs[:3] == [1, 2, 3]
    assert all(s is not None and 0 <= s <= 255 for s in seqs)
    assert seqs[255] == 0 and seqs[256] == 1


def test_rate_limit(profile):
    bus = FakeRobotBus(profile)
    now = [100.0]
    ctl = ControlPath(bus, profile, TOKEN, min_apply_interval_s=0.2, clock=lambda: now[0])
    assert ctl.set_gain(GOOD, "k_t", 8.5).outcome is Outcome.APPLIED
    now[0] += 0.05
    r = ctl.set_gain(GOOD, "k_t", 9.0)
    assert r.outcome is Outcome.REFUSED and "fast" in r.message
    now[0] += 0.2
    assert ctl.set_gain(GOOD, "k_t", 9.0).outcome is Outcome.APPLIED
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
        assert ctl.set_gain(GOOD, "k_t", 9.0).outcome is Outcome.REFUSED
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
    ctl.set_gain(GOOD, "k_t", 9.0)
    ctl.set_gain(Caller(2, True, None), "k_t", 9.0)
    kinds = [k for k, _ in events]
    assert kinds == ["gain", "refused"]
    assert events[0][1]["name"] == "k_t" and events[0][1]["outcome"] == "applied"
