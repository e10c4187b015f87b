"""The dashboard's timeline: play, pause, seek, speed and loop over a replay or the live buffer.

:class:`Timeline` is the clock. A replay (:class:`~jerboa_lab.webui.replay.ReplayFeed`) reads
its position from one, so every reader of the feed (charts, stride table, Foxglove bridge) sees
the same moment of the recording. A live dashboard has one too: it follows the newest sample
until the user pauses or seeks, then the charts show the kept buffer (120 s by default) at the
timeline's position while the alarms keep watching the live data.

Positions are telemetry seconds (``t_s``, the time axis of the stride table). The clock is
anchored: ``position = anchor + (clock() - anchor_wall) * speed`` while playing, so pausing,
seeking or changing speed only moves the anchor and costs nothing per page update.

Charts: :func:`chart_series` min/max-decimates a window and inserts a break (NaN, sent as
``null``) wherever the data has a gap (a run of NaN samples, or a jump of the time base longer
than a few sample periods); :func:`push_uplot` sends NaN as ``null``, because uPlot draws a gap
only at ``null`` (a NaN in viser's Float64Array is joined across). :class:`TimelineControls` is
the shared (broadcast) panel: Play/Pause, Go live, step, seek, speed, loop and the chart window.
"""

from __future__ import annotations

import html
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from jerboa_lab.errors import ConfigError
from jerboa_lab.webui import views

Start = Literal["now", "connect", "paused"]
STARTS: tuple[str, ...] = ("now", "connect", "paused")
SPEEDS: tuple[float, ...] = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
WINDOWS_S: tuple[float, ...] = (2.0, 5.0, 10.0, 20.0, 60.0)
STEPS: dict[str, float] = {"−5 s": -5.0, "−1 s": -1.0, "+1 s": 1.0, "+5 s": 5.0}
GAP_PERIODS = 3.0  # a jump of the time base longer than this many sample periods is a gap


@dataclass(frozen=True)
class TimelineState:
    """One consistent reading of the timeline (for the status line and the controls)."""

    position_s: float
    t_start: float
    t_end: float
    playing: bool
    following: bool  # live only: at the live edge
    at_end: bool  # replay only: stopped at the last frame
    started: bool
    speed: float
    loop: bool
    live: bool

    @property
    def empty(self) -> bool:
        """A replay with no rows to play (``dashboard --compare`` alone runs on one)."""
        return not self.live and self.t_end <= self.t_start


def check_speed(speed: float) -> float:
    speed = float(speed)
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"speed {speed:g}: must be a positive number")
    return speed


class Timeline:
    """Play / pause / seek / speed / loop over ``[t_start, t_end]`` of telemetry time.

    ``live=True``: follows the newest sample (``t_end``) until paused or moved; playing from an
    earlier position runs at ``speed`` up to the live edge and follows again (or, with ``loop``,
    jumps back to the oldest kept sample). ``live=False`` (a replay): ``start`` is ``"now"``
    (play at once), ``"connect"`` (play when :meth:`on_client` is first called: the first
    browser) or ``"paused"`` (wait for :meth:`play`); at the end it stops on the last frame, or
    starts over with ``loop``. ``clock`` is the wall clock (monotonic seconds; tests pass a fake).
    """

    def __init__(
        self,
        *,
        live: bool,
        speed: float = 1.0,
        loop: bool = False,
        start: Start = "now",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if start not in STARTS:
            raise ConfigError(f"start {start!r}: one of {', '.join(STARTS)}")
        self.live = live
        self.start_mode = start
        self._clock = clock
        self._speed = check_speed(speed)
        self._loop = bool(loop)
        self._started = live or start == "now"
        self._playing = self._started
        self._following = live
        self._at_end = False
        self._anchor_t: float | None = None  # None: the start of the data
        self._anchor_wall = clock()
        self._bounds: tuple[float, float] | None = None
        self._lock = threading.Lock()
        self.generation = 0  # bumped by every user action: what is drawn must be redrawn

    # ------------------------------------------------------------------ reading
    @property
    def speed(self) -> float:
        return self._speed

    @property
    def loop(self) -> bool:
        return self._loop

    @property
    def following(self) -> bool:
        return self._following

    def position(self, t_start: float, t_end: float) -> float:
        """The position now within the data's extent ``[t_start, t_end]`` (telemetry s)."""
        with self._lock:
            self._bounds = (float(t_start), float(t_end))
            return self._advance()

    def state(self, t_start: float | None = None, t_end: float | None = None) -> TimelineState:
        """A consistent snapshot; with the extent given, the position is brought up to date."""
        with self._lock:
            if t_start is not None and t_end is not None:
                self._bounds = (float(t_start), float(t_end))
            p = self._advance()
            t0, t1 = self._bounds or (p, p)
            return TimelineState(
                p, t0, t1, self._playing, self._following, self._at_end, self._started,
                self._speed, self._loop, self.live,
            )  # fmt: skip

    def _advance(self) -> float:
        """The position now (lock held); handles the ends: stop, loop, or follow live."""
        now = self._clock()
        if self._bounds is None:
            a = self._anchor_t if self._anchor_t is not None else 0.0
            return a + (now - self._anchor_wall) * self._speed if self._playing else a
        t0, t1 = self._bounds
        if self._following:
            return t1
        if self._anchor_t is None:
            self._anchor_t = t0
        p = self._anchor_t
        if self._playing:
            p += (now - self._anchor_wall) * self._speed
        if p < t0:  # a live buffer dropped the rows at the position: carry on from its oldest
            p = t0
            self._rebase(p, now)
        if p >= t1 and self._playing:
            if self._loop and t1 > t0:
                p = t0 + (p - t1) % (t1 - t0)
                self._rebase(p, now)
            elif self.live:
                self._following = True
                return t1
            else:
                p = t1
                self._playing = False
                self._at_end = True
                self._rebase(p, now)
        return min(p, t1)

    def _rebase(self, p: float, now: float) -> None:
        self._anchor_t = p
        self._anchor_wall = now

    def _clamp(self, t: float) -> float:
        if self._bounds is None:
            return t
        t0, t1 = self._bounds
        return min(max(t, t0), t1)

    # ------------------------------------------------------------------ acting
    def _acted(self) -> None:
        self.generation += 1

    def on_client(self) -> None:
        """A browser connected: a replay waiting for its first browser starts."""
        if self.start_mode == "connect":
            self.begin()

    def begin(self) -> None:
        """Start a replay that has not started yet (no-op otherwise)."""
        with self._lock:
            if self._started:
                return
            self._started = True
            self._playing = True
            self._anchor_wall = self._clock()
            self._acted()

    def play(self) -> None:
        """Play from the position (a finished replay starts over; live at the edge: no-op)."""
        with self._lock:
            if self._following:
                return
            p = self._advance()
            if self._at_end and self._bounds is not None:
                p = self._bounds[0]
            self._at_end = False
            self._started = True
            self._playing = True
            self._rebase(p, self._clock())
            self._acted()

    def pause(self) -> None:
        """Stop the clock where it is (live: the charts hold the newest drawn time)."""
        with self._lock:
            p = self._advance()
            self._following = False
            self._playing = False
            self._started = True
            self._rebase(p, self._clock())
            self._acted()

    def toggle(self) -> None:
        """Pause when playing (or following live), play otherwise."""
        with self._lock:
            playing = self._playing or self._following
        self.pause() if playing else self.play()

    def seek(self, t: float) -> float:
        """Jump to ``t`` (clamped to the data's extent); the play/pause state stays. Returns the
        position jumped to. Live: a time at or past the newest sample follows live again."""
        t = float(t)
        if not math.isfinite(t):
            raise ConfigError(f"seek to {t}: not a finite time")
        with self._lock:
            p = self._clamp(t)
            if self.live and self._bounds is not None and p >= self._bounds[1]:
                self._following = True
                self._playing = True
            else:
                self._following = False
            self._at_end = False
            self._started = True
            self._rebase(p, self._clock())
            self._acted()
            return p

    def step(self, dt: float) -> float:
        """Seek ``dt`` seconds from the position (pan the view)."""
        with self._lock:
            p = self._advance()
        return self.seek(p + dt)

    def set_speed(self, speed: float) -> None:
        speed = check_speed(speed)
        with self._lock:
            self._rebase(self._advance(), self._clock())
            self._speed = speed
            self._acted()

    def set_loop(self, loop: bool) -> None:
        with self._lock:
            self._rebase(self._advance(), self._clock())
            self._loop = bool(loop)
            self._acted()

    def go_live(self) -> None:
        """Follow the newest sample again (live only)."""
        if not self.live:
            return
        with self._lock:
            self._following = True
            self._playing = True
            self._acted()


# ---------------------------------------------------------------------------------- charts
def gap_breaks(
    x: np.ndarray, ys: Mapping[str, np.ndarray], gap_s: float
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Points to insert so that a chart breaks its lines at the gaps of raw samples.

    A gap is a run of NaN samples of a series (the converter's gaps: samples whose frames are
    missing), or a step of ``x`` longer than ``gap_s`` (no rows at all). Each gap gets one point
    inside it: for a NaN run, the run's middle sample with every series' own value there (NaN for
    the series in the gap, its real value for the others); for a time jump, the middle of the
    jump with NaN for every series.
    """
    n = len(x)
    idx: list[np.ndarray] = []
    for y in ys.values():
        m = np.isnan(y)
        if not m.any():
            continue
        d = np.diff(m.astype(np.int8), prepend=0, append=0)
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        idx.append((starts + ends - 1) // 2)
    mid = np.unique(np.concatenate(idx)) if idx else np.zeros(0, np.int64)
    jumps = np.flatnonzero(np.diff(x) > gap_s) if n > 1 else np.zeros(0, np.int64)
    xb = np.concatenate([x[mid], 0.5 * (x[jumps] + x[jumps + 1])])
    yb = {
        k: np.concatenate([y[mid].astype(np.float64), np.full(jumps.size, np.nan)])
        for k, y in ys.items()
    }
    return xb, yb


def chart_series(
    x: np.ndarray, ys: Mapping[str, np.ndarray], max_points: int, gap_s: float
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Min/max decimation (:func:`views.minmax_decimate`) with the gaps kept as breaks.

    Decimation alone hides a gap shorter than a bucket (the bucket's extremes come from either
    side of it) and joins the samples either side of a time jump; the break points of
    :func:`gap_breaks` are merged in by time, at most one per bucket, so every gap shows.
    """
    xd, yd = views.minmax_decimate(x, ys, max_points)
    xb, yb = gap_breaks(x, ys, gap_s)
    if not xb.size:
        return xd, yd
    if xb.size > max(1, max_points // 4):  # flickering data: one break per bucket at most
        width = (x[-1] - x[0]) / max(1, max_points // 4) or 1.0
        _, keep = np.unique(np.floor((xb - x[0]) / width), return_index=True)
        xb, yb = xb[keep], {k: v[keep] for k, v in yb.items()}
    order = np.argsort(np.concatenate([xd, xb]), kind="stable")
    xo = np.concatenate([xd, xb])[order]
    return xo, {k: np.concatenate([yd[k], yb[k]])[order] for k in yd}


def uplot_wire(a: np.ndarray) -> Any:
    """What to send for one chart array: the array itself, or (if it holds NaN) a list with
    ``None`` there, which reaches uPlot as ``null``: a break in the line."""
    nan = np.isnan(a)
    if not nan.any():
        return a
    out = a.tolist()
    for i in np.flatnonzero(nan).tolist():
        out[i] = None
    return out


def push_uplot(handle: Any, data: tuple[np.ndarray, ...]) -> None:
    """Set a uPlot chart's data, NaN drawn as gaps.

    viser casts assigned chart data to float64 arrays (NaN stays NaN, which uPlot joins across),
    so data with NaN goes out as an update message of lists with ``None``; the handle's stored
    props keep the float arrays (what Python reads back). Data without NaN takes the public path.
    """
    arrays = tuple(np.asarray(a, np.float64) for a in data)
    wire = tuple(uplot_wire(a) for a in arrays)
    if all(w is a for w, a in zip(wire, arrays, strict=True)):
        handle.data = arrays
        return
    if handle._impl.removed:
        raise RuntimeError("cannot update a removed chart")
    handle._impl.props.data = arrays
    handle._queue_update("data", wire)


# ---------------------------------------------------------------------------------- panel
def _fmt_speed(s: float) -> str:
    return f"×{s:g}"


def status_html(st: TimelineState, drawn_t: float | None, note: str = "") -> str:
    """The timeline's status line; ``data-*`` attributes carry the numbers (tests read them).

    Times to 0.1 s, as shown: the line then changes about 10 times a second while following
    the newest sample, not on every page update (each change is a new element for the page to
    lay out and paint)."""
    if st.live:
        state = "live" if st.following else ("reviewing" if st.playing else "paused")
        head = {
            "live": "Live",
            "reviewing": f"Reviewing the buffer {_fmt_speed(st.speed)}",
            "paused": "Charts paused (data keeps arriving; the alarms watch it)",
        }[state]
    elif drawn_t is None and st.empty:
        state, head = "empty", "No recording to replay"  # e.g. a compare-only session
    else:
        if not st.started:
            state = "waiting"
            head = "Replay ready: press Play"  # (a browser starts a "connect" replay at once)
        elif st.at_end:
            state, head = "ended", "End of replay"
        elif st.playing:
            state, head = "playing", f"Replay playing {_fmt_speed(st.speed)}"
        else:
            state, head = "paused", "Replay paused"
    t = "—" if drawn_t is None else f"{drawn_t:.1f}"
    span = f"{st.t_start:.1f}–{st.t_end:.1f} s" if st.t_end >= st.t_start else ""
    extra = " · loop" if st.loop else ""
    tail = f' · <span style="color:#b00000">{html.escape(note)}</span>' if note else ""
    return (
        f'<div id="jerboa-timeline" data-state="{state}" data-t="{t}" '
        f'data-start="{st.t_start:.1f}" data-end="{st.t_end:.1f}" data-speed="{st.speed:g}" '
        f'data-loop="{int(st.loop)}" style="font:13px/1.4 sans-serif;padding:2px 12px">'
        f"<b>{html.escape(head)}</b> · t = {t} s of {span}{extra}{tail}</div>"
    )


def parse_time(text: str) -> float:
    """A typed time in seconds; a :class:`ConfigError` with the reason otherwise."""
    s = text.strip().removesuffix("s").strip()
    try:
        v = float(s)
    except ValueError:
        raise ConfigError(f"{text.strip() or '(empty)'!r} is not a time in seconds") from None
    if not math.isfinite(v):
        raise ConfigError(f"{text.strip()!r} is not a finite time")
    return v


class TimelineControls:
    """The shared timeline panel (every browser sees and drives the same timeline)."""

    def __init__(
        self,
        gui: Any,
        tl: Timeline,
        *,
        window_s: float,
        on_window: Callable[[float], None],
    ) -> None:
        self.tl = tl
        self.note = ""
        self._shown = ""
        self._label = ""
        self._on_window = on_window
        speeds = sorted({*SPEEDS, tl.speed})
        windows = sorted({*WINDOWS_S, float(window_s)})
        with gui.add_folder("Timeline"):
            self.status = gui.add_html(status_html(tl.state(), None))
            self.play_button = gui.add_button("Play")
            self.live_button = gui.add_button("Go live", disabled=True) if tl.live else None
            self.step = gui.add_button_group("Step", tuple(STEPS))
            self.seek_text = gui.add_text("Seek to t (s)", "")
            self.seek_button = gui.add_button("Seek")
            self.speed = gui.add_dropdown(
                "Speed", tuple(_fmt_speed(s) for s in speeds), initial_value=_fmt_speed(tl.speed)
            )
            self.loop = gui.add_checkbox("Loop", tl.loop)
            self.window = gui.add_dropdown(
                "Chart window (s)", tuple(f"{w:g}" for w in windows), initial_value=f"{window_s:g}"
            )
            gui.add_markdown(
                "<small>Drag across a chart to zoom in on a time span, double-click it to zoom "
                "out; the legend reads every series at the cursor, and the cursor is shared by "
                "all the charts. x is seconds before the newest drawn sample (its time is t "
                "above).</small>"
            )
        self.play_button.on_click(lambda _e: self._act(self.tl.toggle))
        if self.live_button is not None:
            self.live_button.on_click(lambda _e: self._act(self.tl.go_live))
        self.step.on_click(lambda e: self._act(lambda: self.tl.step(STEPS[e.target.value])))
        self.seek_button.on_click(lambda _e: self._seek())
        self.speed.on_update(
            lambda _e: self._act(lambda: self.tl.set_speed(float(self.speed.value[1:])))
        )
        self.loop.on_update(lambda _e: self._act(lambda: self.tl.set_loop(self.loop.value)))
        self.window.on_update(lambda _e: self._on_window(float(self.window.value)))

    def _act(self, fn: Callable[[], Any]) -> None:
        try:
            fn()
            self.note = ""
        except ConfigError as e:
            self.note = str(e)

    def _seek(self) -> None:
        text = self.seek_text.value
        try:
            t = parse_time(text)
        except ConfigError as e:
            self.note = f"seek refused: {e}"
            return
        p = self.tl.seek(t)
        self.note = "" if abs(p - t) < 1e-9 else f"{t:g} s is outside the data: went to {p:.2f} s"

    def refresh(self, st: TimelineState, drawn_t: float | None) -> None:
        """Bring the status line and the buttons up to date (only what changed is sent)."""
        content = status_html(st, drawn_t, self.note)
        if content != self._shown:
            self._shown = content
            self.status.content = content
        label = "Pause" if (st.playing or st.following) else "Play"
        if label != self._label:
            self._label = label
            self.play_button.label = label
        if self.live_button is not None and self.live_button.disabled != st.following:
            self.live_button.disabled = st.following
