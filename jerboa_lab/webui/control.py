"""The one guarded control path: every CAN frame the web UI causes goes through :class:`ControlPath`.

Why one class: the dashboard can move motors, and viser 1.1 has no authentication, so every rule is
enforced here, on the server, for each action, whatever the browser shows:

- the caller's connection must have passed the origin check (see :mod:`jerboa_lab.webui.security`);
- every action except the e-stop needs the control token (compared in constant time);
- gain values are validated (known name, finite, inside the profile's bounds) before anything is
  sent; Apply is rate-limited and only one GainSet is in flight at a time;
- a GainSet carries a sequence number; the outcome comes from the matching GainAck (param and seq)
  or is "no answer" after 200 ms. The gains shown as "in force" are only ever the robot's own reports
  (GainAck / GainReport), never a slider's value, so a client that disconnects mid-change leaves the
  last confirmed gains on screen and on the robot;
- e-stop needs no token, is latched and repeats EStop at 10 Hz until released (release needs the
  token); arming starts the 10 Hz lab heartbeat so the robot disarms itself if this app dies.

Messages are the profile's lab roles (``[lab]``: ``profile.lab.estop``, ``.arm``, ...), never the
Jerboa's literal names, so a lab's own names and IDs are used. A role the profile lacks refuses
its action with the reason, before anything is sent: a read-only robot (no Arm, no GainSet) is
not armed or tuned from here, and a robot without an e-stop message has only its hardware kill
switch (:attr:`ControlPath.estop_available` is False and :meth:`ControlPath.estop` refuses).

The bus is anything with ``send(name, signals)`` and ``add_listener(names, callback(name, t,
signals))`` (the live source, or a fake in tests). No viser import here: the rules are testable alone.
"""

from __future__ import annotations

import contextlib
import hmac
import math
import re
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from jerboa_lab.errors import SafetyError
from jerboa_lab.model.frames import ESTOP_MAGIC, AckStatus
from jerboa_lab.model.profile import Profile
from jerboa_lab.webui.security import RefusalBursts

ACK_TIMEOUT_S = 0.2
HEARTBEAT_HZ = 10.0
ESTOP_REPEAT_HZ = 10.0
MIN_APPLY_INTERVAL_S = 0.2
ESTOP_REASON_OPERATOR = 1


class ControlBus(Protocol):
    """What the control path needs from a live source."""

    def send(self, name: str, signals: Mapping[str, float]) -> Any: ...

    def add_listener(
        self, names: Iterable[str], callback: Callable[[str, Any, Mapping[str, Any]], None]
    ) -> Any: ...


@dataclass(frozen=True)
class Caller:
    """Who asks: a connection id, whether its origin passed, and the token it presented."""

    client_id: int
    origin_ok: bool
    token: str | None = None

    @classmethod
    def local(cls, token: str) -> Caller:
        """The app itself (the demo arming its own robot), holding the server's token."""
        return cls(-1, True, token)


class Outcome(StrEnum):
    APPLIED = "applied"
    CLAMPED = "clamped"
    REJECTED = "rejected"  # the robot refused (unknown param, not armed, not finite)
    NO_ANSWER = "no answer"  # no matching GainAck within the timeout
    REFUSED = "refused"  # refused here, before anything was sent


@dataclass(frozen=True)
class GainResult:
    """The outcome of one Apply, for the panel and the session log."""

    name: str
    requested: float
    outcome: Outcome
    value_in_force: float | None  # as reported by the robot; None if unknown
    message: str
    seq: int | None = None  # None when nothing was sent

    @property
    def sent(self) -> bool:
        return self.seq is not None


@dataclass
class _Pending:
    param: int
    seq: int
    event: threading.Event = field(default_factory=threading.Event)
    status: int | None = None
    value: float | None = None


_ROLE_TEXT = {
    "estop": "EStop",
    "arm": "Arm",
    "heartbeat": "LabHeartbeat",
    "gain_set": "GainSet",
    "gain_ack": "GainAck",
    "gain_report": "GainReport",
}
"""How a refusal names a missing ``[lab]`` role: by the Jerboa's message of that role."""
_READ_ONLY = "the robot is read-only to the lab"
_NO_ESTOP = "the robot's hardware kill switch is the only stop"


def tokens_equal(presented: str | None, expected: str) -> bool:
    """Constant-time token comparison (``None`` never matches)."""
    if presented is None or not expected:
        return False
    return hmac.compare_digest(presented.encode("utf-8"), expected.encode("utf-8"))


_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf|infinity)", re.I)


def parse_number(value: Any) -> float | None:
    """A gain value as typed (text) or sent (a number) -> float, or None if it is not a number.

    Text must be a plain decimal number (``12``, ``-0.5``, ``1e-3``; surrounding blanks allowed):
    Python's ``float`` would also take ``1_2`` as 12, a typo this must not turn into a value.
    ``nan``/``inf`` parse (as non-finite, refused by the bound check with that reason); booleans,
    empty text and anything else are not numbers.
    """
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float | np.floating | np.integer):
        return float(value)
    if isinstance(value, str):
        text = value.strip()
        return float(text) if _NUMBER.fullmatch(text) else None
    return None


def _scalars(v: Any) -> list[float]:
    return [float(x) for x in np.atleast_1d(np.asarray(v, dtype=np.float64))]


class ControlPath:
    """Token-checked, validated, rate-limited, acknowledged commands to the robot."""

    def __init__(
        self,
        bus: ControlBus,
        profile: Profile,
        token: str,
        *,
        ack_timeout_s: float = ACK_TIMEOUT_S,
        min_apply_interval_s: float = MIN_APPLY_INTERVAL_S,
        heartbeat_hz: float = HEARTBEAT_HZ,
        estop_repeat_hz: float = ESTOP_REPEAT_HZ,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not token:
            raise SafetyError("the control token must not be empty")
        self._bus = bus
        self._profile = profile
        self._lab = profile.lab
        self._token = token
        self._ack_timeout_s = ack_timeout_s
        self._min_interval_s = min_apply_interval_s
        self._period_s = 1.0 / max(heartbeat_hz, estop_repeat_hz)
        self._clock = clock
        self._lock = threading.Lock()  # state below
        self._apply_lock = threading.Lock()  # one GainSet in flight
        self._seq = 0
        self._arm_seq = 0
        self._hb_counter = 0
        self._last_apply = -math.inf
        self._pending: _Pending | None = None
        self._confirmed: dict[str, float] = {}
        self._armed_intent = False
        self._estop_latched = False
        self._listeners: list[Callable[[str, dict[str, Any]], None]] = []
        # refused attempts are counted; each burst of them is one "refused" event (security.py)
        self.refusals = RefusalBursts()
        self.frames_sent: dict[str, int] = {}
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None
        answers = [n for n in (self._lab.gain_ack, self._lab.gain_report) if n]
        if answers:
            bus.add_listener(answers, self._on_frames)

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> ControlPath:
        """Start the 10 Hz ticker (heartbeat while armed, EStop while latched)."""
        if self._ticker is None:
            self._ticker = threading.Thread(
                target=self._tick_loop, name="jerboa-control", daemon=True
            )
            self._ticker.start()
        return self

    def close(self) -> None:
        self._stop.set()
        for rec in self.refusals.flush():
            self._emit("refused", rec)
        if self._ticker is not None:
            self._ticker.join(timeout=1.0)
            self._ticker = None

    def on_event(self, callback: Callable[[str, dict[str, Any]], None]) -> None:
        """Call ``callback(kind, payload)`` for every action (for the session log / MCAP)."""
        self._listeners.append(callback)

    # ------------------------------------------------------------------ state
    @property
    def token(self) -> str:
        return self._token

    @property
    def armed_intent(self) -> bool:
        """True after Arm and until Disarm or e-stop: the heartbeat is running."""
        return self._armed_intent

    @property
    def estop_latched(self) -> bool:
        return self._estop_latched

    @property
    def estop_available(self) -> bool:
        """The profile names an e-stop message (``lab.estop``); without one the robot's
        hardware kill switch is the only stop."""
        return bool(self._lab.estop)

    @property
    def can_arm(self) -> bool:
        """The profile names an arm message (``lab.arm``)."""
        return bool(self._lab.arm)

    @property
    def can_tune(self) -> bool:
        """The profile has gains and names its gain set/ack messages (``Profile.can_tune``)."""
        return self._profile.can_tune

    def confirmed_gains(self) -> dict[str, float]:
        """Gains in force as last reported by the robot (GainAck or GainReport)."""
        with self._lock:
            return dict(self._confirmed)

    # ------------------------------------------------------------------ checks
    def authorized(self, caller: Caller) -> bool:
        return caller.origin_ok and tokens_equal(caller.token, self._token)

    def _require(self, caller: Caller, action: str) -> None:
        if not caller.origin_ok:
            self._refusal(action, "origin", caller)
            raise SafetyError(f"{action} refused: connection from a foreign origin")
        if not tokens_equal(caller.token, self._token):
            self._refusal(action, "token", caller)
            raise SafetyError(f"{action} refused: enter the control token printed in the terminal")

    def _missing(self, action: str, role: str, why: str) -> SafetyError:
        """The refusal of an action whose message (``[lab] role``) the profile lacks."""
        return SafetyError(
            f"{action} refused: this profile ({self._profile.name}) has no "
            f"{_ROLE_TEXT[role]} message (lab.{role}): {why}"
        )

    def validate(self, name: str, value: Any) -> float:
        """The value as a float if it may be sent; raises SafetyError (nothing sent) otherwise."""
        spec = self._profile.gains.get(name)
        if spec is None:
            raise SafetyError(f"unknown gain {name!r}")
        v = parse_number(value)
        if v is None:
            raise SafetyError(f"{name}: {value!r} is not a number") from None
        if not math.isfinite(v):
            raise SafetyError(f"{name}: {v} is not finite")
        if not spec.min <= v <= spec.max:
            raise SafetyError(f"{name}: {v:g} {spec.unit} is outside [{spec.min:g}, {spec.max:g}]")
        return v

    # ------------------------------------------------------------------ actions
    def estop(self, caller: Caller, reason: int = ESTOP_REASON_OPERATOR) -> None:
        """Latch the e-stop: the profile's e-stop message now and at 10 Hz until released.
        Needs no token. Refused (nothing latched) when the profile has no e-stop message."""
        if not caller.origin_ok:
            self._refusal("estop", "origin", caller)
            raise SafetyError("estop refused: connection from a foreign origin")
        if not self._lab.estop:
            self._refusal("estop", "no message", caller)
            raise self._missing("e-stop", "estop", _NO_ESTOP)
        with self._lock:
            self._estop_latched = True
            self._armed_intent = False
            self._estop_reason = int(reason)
        self._send(self._lab.estop, {"magic": ESTOP_MAGIC, "reason": int(reason)})
        self._emit("estop", {"client": caller.client_id, "reason": int(reason)})

    def release_estop(self, caller: Caller) -> None:
        """Stop repeating EStop (the robot stays disarmed until armed again)."""
        self._require(caller, "release e-stop")
        with self._lock:
            self._estop_latched = False
        self._emit("estop_release", {"client": caller.client_id})

    def arm(self, caller: Caller) -> None:
        if not self._lab.arm:
            raise self._missing("arm", "arm", _READ_ONLY)
        self._require(caller, "arm")
        if self._estop_latched:
            raise SafetyError("arm refused: the e-stop is latched; release it first")
        with self._lock:
            self._arm_seq = (self._arm_seq + 1) % 256
            seq = self._arm_seq
            self._armed_intent = True
        self._send_heartbeat()  # a heartbeat first, so the controller never sees Arm without one
        self._send(self._lab.arm, {"arm": 1, "seq": seq})
        self._emit("arm", {"client": caller.client_id, "seq": seq})

    def disarm(self, caller: Caller) -> None:
        if not self._lab.arm:
            raise self._missing("disarm", "arm", _READ_ONLY)
        self._require(caller, "disarm")
        with self._lock:
            self._arm_seq = (self._arm_seq + 1) % 256
            seq = self._arm_seq
            self._armed_intent = False
        self._send(self._lab.arm, {"arm": 0, "seq": seq})
        self._emit("disarm", {"client": caller.client_id, "seq": seq})

    def set_gain(self, caller: Caller, name: str, value: Any) -> GainResult:
        """Send one GainSet and wait (<= ack timeout) for its GainAck. Never raises for a refusal:
        the result says what happened, so the panel can show it."""
        if not self.can_tune:
            role = "gain_ack" if self._lab.gain_set else "gain_set"
            return self._refused(name, value, str(self._missing(f"set {name}", role, _READ_ONLY)))
        try:
            self._require(caller, f"set {name}")
            v = self.validate(name, value)
        except SafetyError as e:
            return self._refused(name, value, str(e))
        if self._estop_latched:
            return self._refused(name, v, "e-stop latched: release it before changing gains")
        if not self._apply_lock.acquire(blocking=False):
            return self._refused(name, v, "another change is still waiting for its answer")
        try:
            now = self._clock()
            if now - self._last_apply < self._min_interval_s:
                return self._refused(name, v, "too fast: wait a moment between changes")
            self._last_apply = now
            spec = self._profile.gains[name]
            with self._lock:
                self._seq = (self._seq + 1) % 256
                pending = _Pending(spec.id, self._seq)
                self._pending = pending
                before = self._confirmed.get(name)  # in force before: the event log shows both
            self._send(self._lab.gain_set, {"param": spec.id, "seq": pending.seq, "value": v})
            got = pending.event.wait(self._ack_timeout_s)
            with self._lock:
                self._pending = None
                in_force = self._confirmed.get(name)
            result = self._result(name, v, pending, got, in_force)
        finally:
            self._apply_lock.release()
        self._emit(
            "gain",
            {
                "client": caller.client_id,
                "name": name,
                "requested": v,
                "outcome": str(result.outcome),
                "value_in_force": result.value_in_force,
                "value_before": before,
                "seq": result.seq,
            },
        )
        return result

    # ------------------------------------------------------------------ internals
    def _result(
        self, name: str, v: float, p: _Pending, got: bool, in_force: float | None
    ) -> GainResult:
        unit = self._profile.gains[name].unit
        if not got or p.status is None:
            return GainResult(
                name, v, Outcome.NO_ANSWER, in_force, "no answer within 200 ms", p.seq
            )
        st = p.status
        if st == AckStatus.APPLIED:
            return GainResult(
                name, v, Outcome.APPLIED, p.value, f"applied: {p.value:g} {unit}", p.seq
            )
        if st == AckStatus.CLAMPED:
            return GainResult(
                name, v, Outcome.CLAMPED, p.value, f"clamped to {p.value:g} {unit}", p.seq
            )
        try:
            why = AckStatus(st).name.lower().replace("_", " ")
        except ValueError:
            why = f"status {st}"
        return GainResult(
            name, v, Outcome.REJECTED, in_force, f"rejected by the robot: {why}", p.seq
        )

    def _refused(self, name: str, value: Any, why: str) -> GainResult:
        req = parse_number(value)
        req = math.nan if req is None else req
        with self._lock:
            in_force = self._confirmed.get(name)
        return GainResult(name, req, Outcome.REFUSED, in_force, why, None)

    def _on_frames(self, name: str, t: Any, signals: Mapping[str, Any]) -> None:
        params = _scalars(signals["param"])
        values = _scalars(signals["value"])
        ack = name == self._lab.gain_ack
        statuses = _scalars(signals["status"]) if ack else [None] * len(params)
        seqs = _scalars(signals["seq"]) if ack else [None] * len(params)
        for param, value, status, seq in zip(params, values, statuses, seqs, strict=False):
            spec = self._profile.gain_by_id(int(param))
            if spec is None:
                continue
            with self._lock:
                # every ack but 'unknown param' carries the value in force after it
                reports = status is None or int(status) != AckStatus.UNKNOWN_PARAM
                if reports and math.isfinite(value):
                    self._confirmed[spec.name] = value
                p = self._pending
                if (
                    p is not None
                    and status is not None
                    and seq is not None
                    and int(param) == p.param
                    and int(seq) == p.seq
                    and not p.event.is_set()
                ):
                    p.status = int(status)
                    p.value = value
                    p.event.set()

    def _send(self, name: str | None, signals: Mapping[str, float]) -> None:
        if not name:  # callers check the role first; never send a frame without a message
            raise SafetyError("internal: no message for this action in the profile's [lab]")
        self._bus.send(name, dict(signals))
        self.frames_sent[name] = self.frames_sent.get(name, 0) + 1

    def _send_heartbeat(self) -> None:
        if not self._lab.heartbeat:
            return  # the robot watches no lab heartbeat (nothing disarms it if this app dies)
        with self._lock:
            self._hb_counter = (self._hb_counter + 1) % 256
            c = self._hb_counter
        self._send(self._lab.heartbeat, {"counter": c})

    def _tick_loop(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                if self._estop_latched and self._lab.estop:
                    self._send(
                        self._lab.estop, {"magic": ESTOP_MAGIC, "reason": self._estop_reason}
                    )
                elif self._armed_intent:
                    self._send_heartbeat()
            except Exception as e:  # a failing bus must not kill the ticker
                self._emit("bus_error", {"error": str(e)})
            for rec in self.refusals.ended():
                self._emit("refused", rec)
            next_t += self._period_s
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _refusal(self, action: str, why: str, caller: Caller) -> None:
        for rec in self.refusals.note(action, why, caller.client_id):
            self._emit("refused", rec)

    def _emit(self, kind: str, payload: dict[str, Any]) -> None:
        payload = {"t_unix": time.time(), **payload}
        for cb in list(self._listeners):
            with contextlib.suppress(Exception):  # a broken logger must not block a safety action
                cb(kind, payload)

    _estop_reason: int = ESTOP_REASON_OPERATOR
