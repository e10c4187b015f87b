"""The lab app: one viser server, one control path, a control panel per trusted browser.

:class:`LabApp` wires the pieces and owns the refresh thread; the dashboard panels
(:mod:`jerboa_lab.webui.dashboard`) and the compare view attach to it. Connections that failed
the origin check get nothing built and can act on nothing.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from typing import Any

from jerboa_lab.model.profile import Profile
from jerboa_lab.webui.control import ControlPath
from jerboa_lab.webui.gains import ClientControls
from jerboa_lab.webui.server import WebServer


class LabApp:
    """Per-client control panels over a :class:`WebServer` and a :class:`ControlPath`."""

    def __init__(
        self,
        web: WebServer,
        profile: Profile,
        control: ControlPath | None,
        *,
        status: Callable[[], tuple[int | None, int | None]] = lambda: (None, None),
        refresh_hz: float = 4.0,
    ) -> None:
        self.web = web
        self.profile = profile
        self.control = control
        self.status = status
        self.sessions: dict[int, ClientControls] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._refresh_period = 1.0 / refresh_hz
        self._connect_hooks: list[Callable[[Any], None]] = []
        # The dashboard's alarm lines (set by Dashboard), repeated beside each E-STOP.
        self.alarms: Callable[[], list[str]] = lambda: []
        # Warnings about a gain set (the envelope check), shown in each Gains panel; None = none.
        self.gain_warnings: Callable[[Any], list[str]] | None = None
        web.viser.on_client_connect(self._on_connect)
        web.viser.on_client_disconnect(self._on_disconnect)
        self._thread = threading.Thread(target=self._loop, name="jerboa-panels", daemon=True)
        self._thread.start()

    def on_trusted_client(self, hook: Callable[[Any], None]) -> None:
        """Run ``hook(client)`` for each trusted connection (per-client panels of other views)."""
        self._connect_hooks.append(hook)

    def _on_connect(self, client: Any) -> None:
        trusted = self.web.guard.is_trusted(client.client_id)
        if not trusted:
            return  # foreign origin: the guard is closing it; build nothing
        if self.control is not None:
            ctl = ClientControls(
                client,
                self.control,
                self.profile,
                origin_ok=True,
                status=self.status,
                gain_warnings=self.gain_warnings,
                alarms=lambda: self.alarms(),
            )
            with self._lock:
                self.sessions[client.client_id] = ctl
        for hook in self._connect_hooks:
            hook(client)

    def _on_disconnect(self, client: Any) -> None:
        # Nothing to undo on the robot: an Apply in flight finishes (or times out) and the
        # gains in force stay whatever the robot last confirmed.
        with self._lock:
            s = self.sessions.pop(client.client_id, None)
        if s is not None:
            s.closed = True

    def _loop(self) -> None:
        while not self._stop.wait(self._refresh_period):
            with self._lock:
                sessions = list(self.sessions.values())
            for s in sessions:
                with contextlib.suppress(Exception):  # a client mid-disconnect
                    s.refresh()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
