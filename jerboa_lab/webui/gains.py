"""The per-browser control panel: E-stop, unlock with the token, arm/disarm, live gain tuning.

Built separately for each connection (``client.gui``), never shared: viser lets any client write
the value of a shared input, so a shared slider would let one browser choose the value another
browser applies. Every button here goes through :class:`~jerboa_lab.webui.control.ControlPath`
with this connection's :class:`Caller`; the ``disabled`` flags are only a hint to the user.
"""

from __future__ import annotations

import html
import json
import math
import threading
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from jerboa_lab.errors import SafetyError
from jerboa_lab.model.frames import Mode
from jerboa_lab.model.profile import GainSpec, Profile
from jerboa_lab.webui.control import (
    Caller,
    ControlPath,
    GainResult,
    Outcome,
    parse_number,
    tokens_equal,
)

ESTOP_LABEL = "E-STOP"
KILL_SWITCH_NOTE = (
    "**A software e-stop does not replace the robot's hardware kill switch.** "
    "Keep a hand on the kill switch whenever the robot is armed."
)
LOCKED_NOTE = "Controls are **locked**: enter the control token printed in the terminal."
NO_ESTOP_NOTE = (
    "<span style='color:#c00'>**No software e-stop**</span>: this robot's profile has no e-stop "
    "message (lab.estop), so the lab cannot stop it. **The hardware kill switch is the only stop.**"
)
READ_ONLY_NOTE = (
    "**Read-only robot**: this profile has no gain set/ack messages (lab.gain_set, lab.gain_ack), "
    "so gains are not changed from the lab; they are shown as the profile describes them."
)
NO_ARM_NOTE = "This profile has no arm message (lab.arm): the robot is not armed from the lab."

_MODE_TEXT = {
    Mode.IDLE: "idle",
    Mode.STANCE: "stance",
    Mode.FLIGHT: "flight",
    Mode.FAULT: "**FAULT**",
    Mode.ESTOPPED: "<span style='color:#c00'>**E-STOPPED**</span>",
}


def _step(spec: GainSpec) -> float:
    span = spec.max - spec.min
    return float(f"{span / 1000:.1g}") if span > 0 else 0.001


def estop_pin_css(button_id: str) -> str:
    """A style pinning the E-STOP button (viser renders it as ``<button id=uuid>``) to the
    bottom-right corner of the viewport, above everything, at every width."""
    sel = f'button[id="{html.escape(button_id)}"]'
    return (
        f"<style>{sel}{{position:fixed;right:16px;bottom:16px;width:180px !important;"
        "height:56px !important;z-index:10000;font-size:20px;font-weight:700;"
        "box-shadow:0 2px 8px rgba(0,0,0,.45);border:3px solid #ffd400}}</style>"
        '<div style="font-size:11px;color:#666;padding:0 12px">E-STOP: the red button pinned '
        "to the bottom-right corner of the window</div>"
    )


def hide_slider_boxes_css(slider_ids: Iterable[str]) -> str:
    """A style hiding the clamping number box viser puts beside each of these sliders."""
    sel = ",".join(f'[id="{html.escape(i)}"] ~ *' for i in slider_ids)
    return f"<style>{sel}{{display:none !important}}</style>" if sel else ""


def _check_html(verdict: tuple[bool, str], extra: str | None = None, verb: str = "Apply") -> str:
    """The line beside a gain entry: what Apply would send, or why it would send nothing."""
    ok, why = verdict
    if ok:
        body = f"{verb} sends {html.escape(why)}"
        colour = "#2b6a2b"
    else:
        body = f"✗ not sent: {html.escape(why)}"
        colour = "#b00000"
    tail = f"<br>{html.escape(extra)}" if extra else ""
    return (
        f'<div class="gain-check" style="font-size:12px;color:{colour};padding:0 12px 4px">'
        f"{body}{tail}</div>"
    )


def _verb(name: str) -> str:
    return "Leap" if name == "leap" else "Apply"


def mode_text(mode: int | None, armed: int | None) -> str:
    """Robot status line from telemetry (mode and armed flag)."""
    if mode is None or mode < 0:
        return "Robot: *no data*"
    m = _MODE_TEXT.get(Mode(mode), str(mode)) if mode in Mode._value2member_map_ else str(mode)
    arm = {1: "armed", 0: "disarmed"}.get(int(armed) if armed is not None else -1, "?")
    return f"Robot: {m} · {arm}"


def button_states(
    *,
    unlocked: bool,
    latched: bool,
    armed_intent: bool,
    mode: int | None,
    armed: int | None,
    can_arm: bool = True,
    can_tune: bool = True,
) -> dict[str, bool]:
    """Which controls can succeed now (True = enabled). Only a hint: the server still checks.

    Arm needs the e-stop released and a robot that is not armed; Disarm a robot that is armed
    (or an arm intent: the heartbeat is running); Release a latched e-stop; Apply and Leap an
    armed robot (the firmware rejects gains while disarmed or e-stopped) and no latched e-stop.
    Without telemetry the robot's state is unknown and Arm/Disarm/Apply stay enabled (the
    robot's answer says what happened). Everything but the E-STOP needs the token. A profile
    without an arm message (``can_arm`` False) or gain messages (``can_tune`` False) keeps
    those controls disabled.
    """
    known = mode is not None and mode >= 0 and armed is not None
    robot_armed = known and int(armed) == 1 and mode not in (Mode.FAULT, Mode.ESTOPPED)
    return {
        "arm": can_arm and unlocked and not latched and not (known and robot_armed),
        "disarm": can_arm and unlocked and (armed_intent or not known or robot_armed),
        "release": unlocked and latched,
        "gains": can_tune and unlocked and not latched and (not known or robot_armed),
        "entries": can_tune and unlocked,
        "presets": unlocked,
    }


def save_preset(path: str | Path, gains: Mapping[str, float], profile: Profile) -> Path:
    """Write a gain set to a JSON file (name -> value, with the profile name)."""
    p = Path(path).expanduser()
    p.write_text(
        json.dumps({"profile": profile.name, "gains": dict(gains)}, indent=2) + "\n",
        encoding="utf-8",
    )
    return p


def load_preset(path: str | Path, profile: Profile) -> dict[str, float]:
    """Read a preset; unknown names are dropped, values are not yet validated (Apply does)."""
    data = json.loads(Path(path).expanduser().read_text(encoding="utf-8"))
    gains = data.get("gains", data)
    return {k: float(v) for k, v in gains.items() if k in profile.gains}


class ClientControls:
    """The control panel of one browser connection."""

    def __init__(
        self,
        client: Any,
        control: ControlPath,
        profile: Profile,
        *,
        origin_ok: bool,
        status: Callable[[], tuple[int | None, int | None]],
        gain_warnings: Callable[[Mapping[str, float]], list[str]] | None = None,
        alarms: Callable[[], list[str]] | None = None,
    ) -> None:
        """``gain_warnings(gains)``: warnings about a gain set (the envelope check), shown under
        the Gains heading for the gains in force overlaid with the entries that may be sent;
        ``alarms()``: the dashboard's alarm lines, repeated beside the E-STOP."""
        self.client = client
        self.gain_warnings = gain_warnings
        self._alarms = alarms
        self.control = control
        self.profile = profile
        self.origin_ok = origin_ok
        self._token: str | None = None
        self._status = status
        self._lock = threading.Lock()
        self.last_results: dict[str, GainResult] = {}
        self.closed = False  # set when the browser tab disconnects: no more UI writes
        self._leap_sent = False  # a Leap the robot has not yet reported spent
        self._build()

    # ------------------------------------------------------------------ identity
    @property
    def unlocked(self) -> bool:
        return self.control.authorized(self.caller())

    def caller(self) -> Caller:
        return Caller(int(self.client.client_id), self.origin_ok, self._token)

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        gui = self.client.gui
        estop_msg = self.profile.lab.estop
        self.estop_button = gui.add_button(
            ESTOP_LABEL,
            color="red",
            icon=None,
            order=0.0,
            # without an e-stop message the button stays disabled: a red button that stops
            # nothing must not look like one that does (ControlPath.estop refuses anyway)
            disabled=not self.control.estop_available,
            hint=f"Sends {estop_msg} at 10 Hz until released"
            if estop_msg
            else "No e-stop message in this profile: use the hardware kill switch",
        )
        self.estop_button.on_click(lambda _e: self._estop())
        # Pinned to the viewport: the panel scrolls with the gain list, the E-STOP must not.
        gui.add_html(estop_pin_css(self.estop_button._impl.uuid), order=0.05)
        self.status_md = gui.add_markdown("Robot: *no data*", order=0.1)
        if not self.control.estop_available:
            gui.add_markdown(NO_ESTOP_NOTE, order=0.15)
        gui.add_markdown(KILL_SWITCH_NOTE, order=0.2)
        with gui.add_folder("Control", order=1.0):
            self.lock_md = gui.add_markdown(LOCKED_NOTE)
            self.token_text = gui.add_text("Token", "", hint="printed in the terminal")
            self.unlock_button = gui.add_button("Unlock")
            self.unlock_button.on_click(lambda _e: self._unlock())
            if not self.control.can_arm:
                gui.add_markdown(NO_ARM_NOTE)
            self.arm_button = gui.add_button("Arm", color="green", disabled=True)
            self.arm_button.on_click(lambda _e: self._arm(True))
            self.disarm_button = gui.add_button("Disarm", disabled=True)
            self.disarm_button.on_click(lambda _e: self._arm(False))
            self.release_button = gui.add_button("Release e-stop", disabled=True)
            self.release_button.on_click(lambda _e: self._release())
            self.message_md = gui.add_markdown("")
        self.sliders: dict[str, Any] = {}
        self.numbers: dict[str, Any] = {}
        self.checks: dict[str, Any] = {}
        self.applies: dict[str, Any] = {}
        self.in_force_md: dict[str, Any] = {}
        with gui.add_folder("Gains", order=2.0):
            # envelope warnings about the gains (``gain_warnings``): empty while none
            if not self.control.can_tune:
                gui.add_markdown(READ_ONLY_NOTE)
            self.warnings_md = gui.add_markdown("")
            for name, spec in self.profile.gains.items():
                self._add_gain(gui, name, spec)
            self.leap_button = gui.add_button("Leap (next stride)", color="orange", disabled=True)
            self.leap_button.on_click(lambda _e: self._leap())
            self.preset_path = gui.add_text("Preset file", "gains.json", disabled=True)
            self.save_button = gui.add_button("Save preset", disabled=True)
            self.save_button.on_click(lambda _e: self._save_preset())
            self.load_button = gui.add_button("Load preset", disabled=True)
            self.load_button.on_click(lambda _e: self._load_preset())
        # viser draws a number box beside each slider that clamps what is typed into it to the
        # slider's range (50 would silently become the bound): hidden, the exact entry is the
        # text box above
        gui.add_html(hide_slider_boxes_css(s._impl.uuid for s in self.sliders.values()))
        # room at the bottom, so the pinned E-STOP never covers the last control
        gui.add_html('<div style="height:84px"></div>', order=1000.0)
        self._locked_widgets = [
            self.arm_button,
            self.disarm_button,
            self.release_button,
            self.leap_button,
            self.preset_path,
            self.save_button,
            self.load_button,
            *self.sliders.values(),
            *self.numbers.values(),
            *self.applies.values(),
        ]

    def _add_gain(self, gui: Any, name: str, spec: GainSpec) -> None:
        label = f"{name} [{spec.unit}]"
        hint = f"{spec.description} ({spec.min:g} to {spec.max:g} {spec.unit})"
        step = _step(spec)
        # The slider shows the range (its ends are marked); the exact entry is a text box, not
        # a number input: a browser number input clamps to its min/max before anything reaches
        # the server (50 became 12 and was applied), so the box keeps exactly what was typed and
        # the server's bound check (ControlPath.validate) decides, with its reason shown here.
        s = gui.add_slider(
            label,
            spec.min,
            spec.max,
            step,
            float(spec.default),
            marks=((spec.min, f"{spec.min:g}"), (spec.max, f"{spec.max:g}")),
            disabled=True,
            hint=hint,
        )
        n = gui.add_text(f"{name} exact", f"{spec.default:g}", disabled=True, hint=hint)
        check = gui.add_html(_check_html(self._verdict(name, n.value), verb=_verb(name)))
        guard = {"busy": False}

        def from_slider() -> None:
            if guard["busy"]:
                return
            guard["busy"] = True
            try:
                v = s.value
                if isinstance(v, int | float) and math.isfinite(v):
                    text = f"{v:g}"
                    if parse_number(n.value) != v:
                        n.value = text
                    self._show_check(name)
            finally:
                guard["busy"] = False

        def from_text() -> None:
            self._show_check(name)
            if guard["busy"]:
                return
            guard["busy"] = True
            try:
                ok, _why = self._verdict(name, n.value)
                v = parse_number(n.value)
                if ok and v is not None and s.value != v:
                    s.value = v  # only a value that may be sent moves the slider
            finally:
                guard["busy"] = False

        s.on_update(lambda _e: from_slider())
        n.on_update(lambda _e: from_text())
        md = gui.add_markdown(f"in force: — {spec.unit}")
        if name != "leap":  # the leap is sent by its own one-shot button
            b = gui.add_button(f"Apply {name}", disabled=True)
            b.on_click(lambda _e, _n=name: self._apply(_n))
            self.applies[name] = b
        self.sliders[name] = s
        self.numbers[name] = n
        self.checks[name] = check
        self.in_force_md[name] = md

    def _verdict(self, name: str, text: Any) -> tuple[bool, str]:
        """Whether the typed value may be sent, and why not (the server's own check)."""
        try:
            v = self.control.validate(name, text)
        except SafetyError as e:
            return False, str(e)
        return True, f"{v:g} {self.profile.gains[name].unit}"

    def _show_check(self, name: str, extra: str | None = None) -> None:
        if self.closed:
            return
        ok, why = self._verdict(name, self.numbers[name].value)
        html = _check_html((ok, why), extra, verb=_verb(name))
        if self.checks[name].content != html:
            self.checks[name].content = html
        self._show_warnings()

    def typed_gains(self) -> dict[str, float]:
        """The gains as they would be after applying every entry that may be sent."""
        out = self.control.confirmed_gains()
        for name, box in self.numbers.items():
            ok, _ = self._verdict(name, box.value)
            v = parse_number(box.value)
            if ok and v is not None:
                out[name] = v
        return out

    def _show_warnings(self) -> None:
        """The envelope warnings line (empty without a ``gain_warnings`` source)."""
        if self.gain_warnings is None or self.closed:
            return
        try:
            warnings = list(self.gain_warnings(self.typed_gains()))
        except Exception as e:  # a broken check must not take the panel down
            warnings = [f"envelope check unavailable: {e}"]
        text = "\n".join(f"- ⚠ {w}" for w in warnings)
        if self.warnings_md.content != text:
            self.warnings_md.content = text

    # ------------------------------------------------------------------ actions
    def _say(self, text: str) -> None:
        if not self.closed:
            self.message_md.content = text

    def _estop(self) -> None:
        try:
            self.control.estop(self.caller())
            self._say("E-stop sent: repeating at 10 Hz until released.")
        except SafetyError as e:
            self._say(f"Refused: {e}")

    def _unlock(self) -> None:
        presented = str(self.token_text.value).strip()
        if self.origin_ok and tokens_equal(presented, self.control.token):
            self._token = presented
            self.token_text.value = ""
            self.lock_md.content = "Controls **unlocked** for this browser tab."
            for w in self._locked_widgets:
                w.disabled = False
            self._say("")
            self.refresh()  # then only the buttons that can succeed now stay enabled
        else:
            self._token = None
            self.lock_md.content = "Wrong token. " + LOCKED_NOTE

    def _guarded(self, fn: Callable[[Caller], None], done: str) -> None:
        try:
            fn(self.caller())
            self._say(done)
        except SafetyError as e:
            self._say(f"Refused: {e}")

    def _arm(self, arm: bool) -> None:
        if arm:
            self._guarded(self.control.arm, "Armed: lab heartbeat running at 10 Hz.")
        else:
            self._guarded(self.control.disarm, "Disarmed.")

    def _release(self) -> None:
        self._guarded(self.control.release_estop, "E-stop released: arm again to run.")

    def _apply(self, name: str) -> GainResult:
        typed = self.numbers[name].value
        result = self.control.set_gain(self.caller(), name, typed)
        self.last_results[name] = result
        mark = {
            Outcome.APPLIED: "applied",
            Outcome.CLAMPED: "clamped",
            Outcome.REJECTED: "rejected",
            Outcome.NO_ANSWER: "no answer",
            Outcome.REFUSED: "refused, nothing sent",
        }[result.outcome]
        shown = typed.strip() if isinstance(typed, str) else f"{typed:g}"
        self._say(f"{name} = {shown or '(empty)'}: **{mark}** — {result.message}")
        self._show_check(name, f"last Apply: {mark} — {result.message}")
        self.refresh()
        return result

    def _leap(self) -> GainResult | None:
        """The one-shot "Leap (next stride)": one guarded GainSet of the typed angle (token,
        e-stop, rate limit, the robot's armed check and the session log, as every Apply). The
        robot adds it to its next touchdown angle and resets it to 0 there itself, with a
        GainReport (the profile's leap is one-shot): the panel sends no reset of its own, which
        could reach the robot before that touchdown and cancel the leap."""
        v = parse_number(self.numbers["leap"].value)
        if self.unlocked and (v is None or not v > 0):
            self._say(
                "Leap: **nothing sent** — type the extra touchdown angle (rad, above 0) in "
                "*leap exact* first"
            )
            return None
        result = self._apply("leap")
        if result.outcome in (Outcome.APPLIED, Outcome.CLAMPED):
            self._leap_sent = True
            self._say(
                f"Leap {result.value_in_force:g} rad **sent**: the robot adds it to the next "
                "touchdown angle, then resets it to 0 (one stride)."
            )
        return result

    def _save_preset(self) -> None:
        if not self.unlocked:
            self._say("Refused: " + LOCKED_NOTE)
            return
        try:
            p = save_preset(self.preset_path.value, self.control.confirmed_gains(), self.profile)
            self._say(f"Saved the gains in force to {p}")
        except (OSError, ValueError) as e:
            self._say(f"Could not save: {e}")

    def _load_preset(self) -> None:
        if not self.unlocked:
            self._say("Refused: " + LOCKED_NOTE)
            return
        try:
            gains = load_preset(self.preset_path.value, self.profile)
        except (OSError, ValueError) as e:
            self._say(f"Could not load: {e}")
            return
        for name, v in gains.items():
            # exactly the file's value: one outside the bounds shows why it would not be sent
            self.numbers[name].value = f"{v:g}"
            self._show_check(name)
            ok, _ = self._verdict(name, v)
            if ok:
                self.sliders[name].value = v
        self._say(f"Loaded {len(gains)} gains into the entries: press Apply to send each.")

    # ------------------------------------------------------------------ refresh
    def refresh(self) -> None:
        """Show the robot's status and the gains in force (the robot's reports, not sliders),
        and enable only the buttons that can succeed in this state."""
        if self.closed:
            return
        mode, armed = self._status()
        latched = self.control.estop_latched
        status = mode_text(mode, armed) + (" · e-stop latched (sending)" if latched else "")
        alarms = self._alarms() if self._alarms is not None else []
        if alarms:
            status += "\n\n" + "\n".join(
                f"- <span style='color:#c00'>**{a}**</span>" for a in alarms
            )
        if self.status_md.content != status:
            self.status_md.content = status
        self._set_enabled(
            button_states(
                unlocked=self.unlocked,
                latched=latched,
                armed_intent=self.control.armed_intent,
                mode=mode,
                armed=armed,
                can_arm=self.control.can_arm,
                can_tune=self.control.can_tune,
            )
        )
        confirmed = self.control.confirmed_gains()
        for name, md in self.in_force_md.items():
            v = confirmed.get(name)
            unit = self.profile.gains[name].unit
            text = f"in force: {v:.4g} {unit}" if v is not None else f"in force: — {unit}"
            if md.content != text:
                md.content = text
            last = self.last_results.get(name)
            if (
                last is not None
                and last.outcome is Outcome.NO_ANSWER
                and v is not None
                and v == last.requested
            ):
                # the answer came late: the robot's report settles it, no stale "no answer"
                self.last_results[name] = GainResult(
                    name, last.requested, Outcome.APPLIED, v, "confirmed late", last.seq
                )
                self._show_check(
                    name, f"last Apply: no answer within 200 ms, then in force: {v:g} {unit}"
                )

        if self._leap_sent and confirmed.get("leap") == 0.0:
            self._leap_sent = False  # the robot's GainReport: spent at the touchdown
            self._show_check("leap", "last Leap: spent at the touchdown (the robot reports 0)")

    def _set_enabled(self, states: Mapping[str, bool]) -> None:
        widgets: dict[str, list[Any]] = {
            "arm": [self.arm_button],
            "disarm": [self.disarm_button],
            "release": [self.release_button],
            "gains": [self.leap_button, *self.applies.values()],
            "entries": [*self.sliders.values(), *self.numbers.values()],
            "presets": [self.preset_path, self.save_button, self.load_button],
        }
        for key, ws in widgets.items():
            for w in ws:
                want = not states[key]
                if w.disabled != want:
                    w.disabled = want
