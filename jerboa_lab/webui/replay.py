"""A recording played through the dashboard: paused, sought, looped, at any speed.

:class:`ReplayFeed` has the live source's reading surface (``telemetry_window``, ``stats``) over a
telemetry table converted once from the recording, positioned by a
:class:`~jerboa_lab.webui.timeline.Timeline` (``feed.timeline``, driven by the dashboard's
timeline panel). The newest sample up to the position is "now", so the page behaves as it does
live; at the end it stays on the last frame (or starts over with ``loop``), never stale.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.errors import ConfigError
from jerboa_lab.webui.timeline import Start, Timeline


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
    """Plays a telemetry table back against the wall clock, positioned by a :class:`Timeline`.

    ``start``: ``"now"`` plays at once; ``"connect"`` when the first browser connects (the
    dashboard calls ``timeline.on_client()``; ``dashboard --replay`` does this, so a short file
    is not over before the page has loaded); ``"paused"`` on Play. ``loop`` starts over at the
    end; without it the replay stops on its last frame (the page says "end of replay").
    """

    def __init__(
        self,
        tel: Any,
        *,
        speed: float = 1.0,
        label: str = "replay",
        loop: bool = False,
        start: Start = "now",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not speed > 0:
            raise ConfigError(f"--speed {speed}: must be positive")
        self.tel = tel
        self.label = label
        self.timeline = Timeline(live=False, speed=speed, loop=loop, start=start, clock=clock)
        self._t_first = float(tel.t[0]) if len(tel) else 0.0
        self._t_last = float(tel.t[-1]) if len(tel) else 0.0

    @property
    def speed(self) -> float:
        return self.timeline.speed

    @property
    def position_s(self) -> float:
        """Replay time (telemetry seconds) now."""
        return self.timeline.position(self._t_first, self._t_last)

    @property
    def finished(self) -> bool:
        """Stopped on the last frame (never, with loop)."""
        return not len(self.tel) or self.timeline.state(self._t_first, self._t_last).at_end

    def telemetry_window(self, seconds: float | None = None) -> Any:
        """The rows of the ``seconds`` up to the position (all rows up to it if None).

        Sample times map onto the wall clock so that the newest row is "now" while playing
        (its age is only the replay's sample spacing), and also while paused or ended: a
        replay that stands still is not stale data.
        """
        st = self.timeline.state(self._t_first, self._t_last)
        t = st.position_s
        ts = self.tel.t
        i1 = int(np.searchsorted(ts, t, side="right"))
        span = seconds if seconds is not None else t - self._t_first
        i0 = int(np.searchsorted(ts, t - span, side="left"))
        part = self.tel.slice(i0, max(i0, i1))
        meta = copy.copy(part.meta)
        if len(part):
            newest = float(part.t[-1])
            lag = (t - newest) / st.speed if st.playing else 0.0
            meta.t0_unix = time.time() - lag - newest
        part.meta = meta
        return part

    def stats(self) -> None:
        return None
