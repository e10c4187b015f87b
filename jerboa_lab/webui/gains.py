"""The per-browser control panel: E-stop, unlock with the token, arm/disarm, live gain tuning.

Built separately for each connection (``client.gui``), never shared: viser lets any client write
the value of a shared input, so a shared slider would let one browser choose the value another
browser applies. Every button here goes through :class:`~jerboa_lab.webui.control.ControlPath`
with this connection's :class:`Caller`; the ``disabled`` flags are only a hint to the user.
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from jerboa_lab.errors import SafetyError
from jerboa_lab.model.frames import Mode
from jerboa_lab.model.profile import GainSpec, Profile
from jerboa_lab.webui.control import Caller, ControlPath, GainResult, Outcome, tokens_equal

ESTOP_LABEL = "E-STOP"
KILL_SWITCH_NOTE = (
    "**A software e-stop does not replace the robot's hardware kill switch.** "
    "Keep a hand on the kill switch whenever the robot is armed."
)
LOCKED_NOTE = "Controls are **locked**: enter the control token printed in the terminal."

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


def mode_text(mode: int | None, armed: int | None) -> str:
    """Robot status line from telemetry (mode and armed flag)."""
    if mode is None or mode < 0:
        return "Robot: *no data*"
    m = _MODE_TEXT.get(Mode(mode), str(mode)) if mode in Mode._value2member_map_ else str(mode)
    arm = {1: "armed", 0: "disarmed"}.get(int(armed) if armed is not None else -1, "?")
    return f"Robot: {m} · {arm}"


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
    ) -> None:
        self.client = client
        self.control = control
        self.profile = profile
        self.origin_ok = origin_ok
        self._token: str | None = None
        self._status = status
        self._lock = threading.Lock()
        self.last_results: dict[str, GainResult] = {}
        self.closed = False  # set when the browser tab disconnects: no more UI writes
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
        self.estop_button = gui.add_button(
            ESTOP_LABEL,
            color="red",
            icon=None,
            order=0.0,
            hint="Sends EStop at 10 Hz until released",
        )
        self.estop_button.on_click(lambda _e: self._estop())
        self.status_md = gui.add_markdown("Robot: *no data*", order=0.1)
        gui.add_markdown(KILL_SWITCH_NOTE, order=0.2)
        with gui.add_folder("Control", order=1.0):
            self.lock_md = gui.add_markdown(LOCKED_NOTE)
            self.token_text = gui.add_text("Token", "", hint="printed in the terminal")
            self.unlock_button = gui.add_button("Unlock")
            self.unlock_button.on_click(lambda _e: self._unlock())
            self.arm_button = gui.add_button("Arm", color="green", disabled=True)
            self.arm_button.on_click(lambda _e: self._arm(True))
            self.disarm_button = gui.add_button("Disarm", disabled=True)
            self.disarm_button.on_click(lambda _e: self._arm(False))
            self.release_button = gui.add_button("Release e-stop", disabled=True)
            self.release_button.on_click(lambda _e: self._release())
            self.message_md = gui.add_markdown("")
        self.sliders: dict[str, Any] = {}
        self.numbers: dict[str, Any] = {}
        self.applies: dict[str, Any] = {}
        self.in_force_md: dict[str, Any] = {}
        with gui.add_folder("Gains", order=2.0):
            for name, spec in self.profile.gains.items():
                self._add_gain(gui, name, spec)
            self.leap_button = gui.add_button("Leap (next stride)", color="orange", disabled=True)
            self.leap_button.on_click(lambda _e: self._apply("leap"))
            self.preset_path = gui.add_text("Preset file", "gains.json", disabled=True)
            self.save_button = gui.add_button("Save preset", disabled=True)
            self.save_button.on_click(lambda _e: self._save_preset())
            self.load_button = gui.add_button("Load preset", disabled=True)
            self.load_button.on_click(lambda _e: self._load_preset())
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
        s = gui.add_slider(
            label, spec.min, spec.max, step, float(spec.default), disabled=True, hint=hint
        )
        n = gui.add_number(
            f"{name} exact",
            float(spec.default),
            min=spec.min,
            max=spec.max,
            step=step / 10,
            disabled=True,
            hint=hint,
        )
        guard = {"busy": False}

        def sync(src: Any, dst: Any) -> None:
            if guard["busy"]:
                return
            guard["busy"] = True
            try:
                v = src.value
                if isinstance(v, int | float) and math.isfinite(v) and dst.value != v:
                    dst.value = v
            finally:
                guard["busy"] = False

        s.on_update(lambda _e: sync(s, n))
        n.on_update(lambda _e: sync(n, s))
        md = gui.add_markdown(f"in force: — {spec.unit}")
        if name != "leap":  # the leap is sent by its own one-shot button
            b = gui.add_button(f"Apply {name}", disabled=True)
            b.on_click(lambda _e, _n=name: self._apply(_n))
            self.applies[name] = b
        self.sliders[name] = s
        self.numbers[name] = n
        self.in_force_md[name] = md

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
        value = self.numbers[name].value
        result = self.control.set_gain(self.caller(), name, value)
        self.last_results[name] = result
        mark = {
            Outcome.APPLIED: "applied",
            Outcome.CLAMPED: "clamped",
            Outcome.REJECTED: "rejected",
            Outcome.NO_ANSWER: "no answer",
            Outcome.REFUSED: "refused",
        }[result.outcome]
        self._say(f"{name} = {result.requested:g}: **{mark}** — {result.message}")
        self.refresh()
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
            spec = self.profile.gains[name]
            v = min(max(v, spec.min), spec.max)
            self.numbers[name].value = v
            self.sliders[name].value = v
        self._say(f"Loaded {len(gains)} gains into the entries: press Apply to send each.")

    # ------------------------------------------------------------------ refresh
    def refresh(self) -> None:
        """Show the robot's status and the gains in force (the robot's reports, not sliders)."""
        if self.closed:
            return
        mode, armed = self._status()
        latched = " · e-stop latched (sending)" if self.control.estop_latched else ""
        self.status_md.content = mode_text(mode, armed) + latched
        confirmed = self.control.confirmed_gains()
        for name, md in self.in_force_md.items():
            v = confirmed.get(name)
            unit = self.profile.gains[name].unit
            text = f"in force: {v:.4g} {unit}" if v is not None else f"in force: — {unit}"
            if md.content != text:
                md.content = text
