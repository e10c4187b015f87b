"""A recording played through the dashboard, at ``speed`` times real time.

:class:`ReplayFeed` has the live source's reading surface (``telemetry_window``, ``stats``) over a
telemetry table converted once from the recording; the newest sample is "now", so the page
behaves as it does live, and goes stale when the replay has finished.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Any

from jerboa_lab.errors import ConfigError


def load_recording_telemetry(path: str | Path, profile: Any = None) -> tuple[Any, Any]:
    """(Telemetry, Recording) of a Jerboa Lab MCAP recording (or any MCAP the ingest reads)."""
    from jerboa_lab.ingest.mcap import read_recording
    from jerboa_lab.model.convert import frames_to_telemetry

    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{p}: no such recording")
    rec = read_recording(p, profile=profile)
    prof = profile if profile is not None else rec.profile()
    tel = frames_to_telemetry(rec.frames, prof, source=str(p))
    session = rec.session
    if session:
        tel.meta.extra.update(session)
    return tel, rec


class ReplayFeed:
    """Plays a telemetry table back against the wall clock."""

    def __init__(self, tel: Any, *, speed: float = 1.0, label: str = "replay") -> None:
        if not speed > 0:
            raise ConfigError(f"--speed {speed}: must be positive")
        self.tel = tel
        self.speed = float(speed)
        self.label = label
        self._w0 = time.time()
        self._t_first = float(tel.t[0]) if len(tel) else 0.0

    @property
    def position_s(self) -> float:
        """Replay time (telemetry seconds) now."""
        return self._t_first + (time.time() - self._w0) * self.speed

    @property
    def finished(self) -> bool:
        return not len(self.tel) or self.position_s >= float(self.tel.t[-1])

    def telemetry_window(self, seconds: float | None = None) -> Any:
        t = self.position_s
        span = seconds if seconds is not None else t - self._t_first
        part = self.tel.window(t - span, t)
        meta = copy.copy(part.meta)
        if len(part):
            # Sample times map onto the wall clock so that the newest sample is "now" while
            # playing (and ages once the replay is over).
            newest = float(part.t[-1])
            lag = (t - newest) / self.speed
            meta.t0_unix = time.time() - lag - newest
        part.meta = meta
        return part

    def stats(self) -> None:
        return None
