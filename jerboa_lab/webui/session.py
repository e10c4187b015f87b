"""Composition of a whole dashboard session: feed + control path + server + views, and its life.

Used by ``jerboa-lab demo`` and ``jerboa-lab dashboard``. :class:`DashboardSession` starts things in
an order that never leaves a half-guarded server: the server (with its origin guard) and the
control path exist before any view that could call them, and everything stops in reverse.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from jerboa_lab.model.profile import Profile
from jerboa_lab.webui.pacing import PAGE_RATE_HZ
from jerboa_lab.webui.server import DEFAULT_HOST, DEFAULT_PORT, open_server

SAFETY_BANNER = (
    "A software e-stop does not replace the robot's hardware kill switch: keep it within reach."
)


@dataclass
class DashboardSession:
    """A running dashboard. ``feed``: live source or replay; ``control_bus``: None = read-only."""

    profile: Profile
    feed: Any
    control_bus: Any = None
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    token: str | None = None
    overlay: bool = True
    compare_paths: Sequence[str | Path] = ()
    compare_only: bool = False
    """No live data and no replay (``dashboard --compare``): the Compare panel takes the room of
    the live panel, which starts minimised."""
    simulator: Any = None
    """(SimRequest, Profile) -> Telemetry for Compare's Simulate tab (``cli.simbridge``); None:
    no Simulate tab. The web UI never imports ``sim2d``: the CLI passes the simulator in."""
    predictor: Any = None
    """(Profile, state, gains, Body) -> SimRun for the overlay's ghost; None: no overlay."""
    full_model: Any = None
    """(stride table, Profile) -> {body: maps} for Compare's full-model verdict column."""
    label: str = "Jerboa Lab"
    layouts_dir: str | Path | None = None
    """Where the Plots tab saves and finds layouts (None: ~/.config/jerboa-lab/layouts)."""
    layout: Any = None
    """A :class:`~jerboa_lab.webui.layouts.Layout` the Plots tab starts with (``--layout``)."""
    show_3d: bool = False
    """Start with the 3-D view shown (``--3d-view``; the Live tab's checkbox switches it)."""
    rate_hz: float = PAGE_RATE_HZ
    """Page updates a second (``--page-rate``)."""
    closers: list[Callable[[], None]] = field(default_factory=list)

    def start(self) -> DashboardSession:
        """Open the server and start every part; if any step fails, close what was opened.

        Exception-safe: a failure after the server is listening (a view that cannot be built, a
        control path that cannot start) stops everything started so far, in reverse order, so
        the port is free again and no thread is left running, then re-raises.
        """
        from jerboa_lab.webui.app import LabApp
        from jerboa_lab.webui.control import ControlPath
        from jerboa_lab.webui.dashboard import Dashboard
        from jerboa_lab.webui.overlay import Overlay

        try:
            self.web = open_server(self.host, self.port, token=self.token, label=self.label)
            self.closers.append(self.web.stop)
            self.control = None
            if self.control_bus is not None:
                self.control = ControlPath(self.control_bus, self.profile, self.web.token).start()
                self.closers.append(self.control.close)
            holder: dict[str, Any] = {}
            self.app = LabApp(
                self.web,
                self.profile,
                self.control,
                status=lambda: holder["dash"].status() if "dash" in holder else (None, None),
            )
            self.closers.append(self.app.stop)
            self.app.gain_warnings = lambda gains: envelope_warnings(
                self.profile, holder["dash"].body() if "dash" in holder else None, gains
            )
            ov = Overlay(self.profile, self.predictor) if self.overlay and self.predictor else None
            self.dashboard = Dashboard(
                self.app,
                self.feed,
                self.profile,
                overlay=ov,
                layouts_dir=self.layouts_dir,
                layout=self.layout,
                show_3d=self.show_3d,
                rate_hz=self.rate_hz,
            )
            self.closers.append(self.dashboard.stop)  # safe before start: stops what started
            holder["dash"] = self.dashboard
            if self.control is None:
                self.web.viser.gui.add_markdown(
                    "**Read-only session** (replay or no bus to send on): no robot controls.",
                    order=0.0,
                )
            from jerboa_lab.webui.compare import CompareView

            self.compare = CompareView(
                self.app,
                self.profile,
                paths=self.compare_paths,
                simulate=self.simulator,
                full_model=self.full_model,
                primary=self.compare_only,
            )
            if self.compare_only:
                self.dashboard.panel.minimize()
            self.closers.append(self.compare.stop)
            self.dashboard.start()
        except BaseException:  # Ctrl-C during start too: never leave the server listening
            self.stop()
            raise
        return self

    def arm_locally(self) -> None:
        """Arm the robot as the app itself (the demo's simulated robot only); nothing for a
        profile without an arm message (the simulated robot then runs as it starts)."""
        from jerboa_lab.webui.control import Caller

        assert self.control is not None
        if self.control.can_arm:
            self.control.arm(Caller.local(self.web.token))

    def announce(self, out: TextIO = sys.stdout, extra: Sequence[str] = ()) -> None:
        lines = [
            "",
            f"  Jerboa Lab dashboard:  {self.web.url}",
            f"  control token:         {self.web.token}"
            if self.control is not None
            else "  (read-only: no controls)",
            *extra,
            f"  {SAFETY_BANNER}",
            "  Ctrl-C to quit.",
            "",
        ]
        print("\n".join(lines), file=out, flush=True)

    def wait(
        self, duration_s: float | None = None, alive: Callable[[], bool] = lambda: True
    ) -> None:
        end = None if duration_s is None else time.monotonic() + duration_s
        while alive() and (end is None or time.monotonic() < end):
            time.sleep(0.1 if end is None else max(0.0, min(0.1, end - time.monotonic())))

    def stop(self) -> None:
        while self.closers:
            fn = self.closers.pop()
            with contextlib.suppress(Exception):
                fn()


def envelope_warnings(profile: Profile, body: str | None, gains: Mapping[str, float]) -> list[str]:
    """The tuning panel's warnings: gains outside the stability envelope of the robot's body
    (:func:`jerboa_lab.model.envelope.check_gains`), shown before anything is sent."""
    from jerboa_lab.model.envelope import check_gains

    if body is None:
        return ["the robot has not reported its body yet: gains not checked against the envelope"]
    return check_gains(profile, body, gains)
