"""The session's event log: gain changes, trial markers, arm/disarm, e-stop, faults, leaps.

Two sources feed one bounded log (:class:`EventLog`):

- what this app did or was told, through :meth:`Dashboard.mark` (trial markers, notes, and the
  control path's actions: a gain change with the value in force before and the value the robot
  reported after, arm/disarm, e-stop and release, refused bursts);
- what the robot reported, found in the telemetry by :class:`RobotEvents` (vectorised over the
  rows since its last scan): armed/disarmed, FAULT and e-stopped modes, fault bits, a leap spent
  at touchdown, and (in a session without controls, e.g. a replay) changes of the gains it
  reports.

Every event carries its time on the telemetry clock (``t_s``: seconds since the session
started), so it can be drawn on the time charts (:func:`marker_series`: a near-vertical line per
event, one series per category, since uPlot options sent through viser cannot carry drawing
hooks) and listed in the Events tab (:func:`events_html`), newest first. No viser import except
in :class:`EventsView`.
"""

from __future__ import annotations

import dataclasses
import html
import math
import threading
import time
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jerboa_lab.model.frames import Fault, Mode
from jerboa_lab.webui import views

MAX_EVENTS = 1000
SHOWN_EVENTS = 60

CATEGORIES: dict[str, tuple[str, str]] = {
    # category -> (legend label, colour)
    "gain": ("gain / leap", "#ff7f0e"),
    "trial": ("trial / note", "#2ca02c"),
    "safety": ("arm / e-stop / fault", "#d62728"),
}


@dataclass(frozen=True)
class Event:
    """One entry of the log. ``t_s``: telemetry seconds (session clock), None if unknown."""

    t_s: float | None
    t_unix: float
    kind: str
    details: str
    category: str
    data: Mapping[str, Any] = field(default_factory=dict)


def _num(v: Any, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "unknown"
    try:
        return f"{float(v):.4g}" + (f" {unit}" if unit else "")
    except (TypeError, ValueError):
        return str(v)


def describe(
    kind: str, payload: Mapping[str, Any], units: Mapping[str, str] | None = None
) -> tuple[str, str, str]:
    """(kind shown, details, category) of a :meth:`Dashboard.mark` event."""
    units = units or {}
    base = kind.removeprefix("control_")
    if base == "gain":
        name = str(payload.get("name", "?"))
        unit = units.get(name, "")
        outcome = str(payload.get("outcome", ""))
        before = _num(payload.get("value_before"), unit)
        after = _num(payload.get("value_in_force"), unit)
        asked = _num(payload.get("requested"), unit)
        if name == "leap":
            shown = "leap requested"
        elif outcome in ("applied", "clamped"):
            shown = "gain change"
        else:  # rejected by the robot, or no answer: the gain in force is unchanged (or unknown)
            shown = "gain not changed"
        return shown, f"{name}: {before} → {after} ({outcome}; asked {asked})", "gain"
    if base == "refused":
        n = payload.get("count", 1)
        return "refused", f"{n}× {payload.get('action', '?')}: {payload.get('why', '?')}", "safety"
    if base in ("estop", "estop_release", "arm", "disarm"):
        shown = {"estop": "E-STOP", "estop_release": "e-stop released"}.get(base, base)
        who = payload.get("client")
        src = "this app" if who == -1 else f"browser {who}" if who is not None else ""
        return shown, f"sent by {src}" if src else "", "safety"
    if base == "bus_error":
        return "bus error", str(payload.get("error", "")), "safety"
    if kind in ("trial_start", "trial_stop"):
        label = str(payload.get("label", "") or "")
        return kind.replace("_", " "), label or "(no label)", "trial"
    if kind == "event":
        return "event", str(payload.get("label", "") or "(no label)"), "trial"
    if kind == "note":
        return "note", str(payload.get("text", "") or ""), "trial"
    return kind, ", ".join(f"{k}={v}" for k, v in payload.items() if k != "t_unix"), "trial"


class EventLog:
    """Bounded, thread-safe, newest-last list of :class:`Event` (oldest dropped past ``maxlen``).

    ``version`` counts additions, so a view redraws only when something new came in.
    """

    def __init__(self, maxlen: int = MAX_EVENTS, units: Mapping[str, str] | None = None) -> None:
        self._events: deque[Event] = deque(maxlen=maxlen)
        self._lock = threading.Lock()
        self.units = dict(units or {})
        self.version = 0

    def __len__(self) -> int:
        with self._lock:
            return len(self._events)

    def add(self, event: Event) -> Event:
        with self._lock:
            self._events.append(event)
            self.version += 1
        return event

    def record(self, kind: str, payload: Mapping[str, Any], t0_unix: float | None) -> Event:
        """Log a marker / control event; ``t0_unix`` (absolute time of the telemetry's t_s = 0)
        places it on the session clock (None: time unknown, listed but not drawn)."""
        t_unix = float(payload.get("t_unix", time.time()))
        shown, details, cat = describe(kind, payload, self.units)
        t_s = None if t0_unix is None else t_unix - float(t0_unix)
        return self.add(Event(t_s, t_unix, shown, details, cat, dict(payload)))

    def resolve_times(self, t0_unix: float) -> int:
        """Give the events logged before the session clock was known (the demo arming its robot
        before the first frame) their time on it; returns how many were placed."""
        with self._lock:
            if not any(e.t_s is None for e in self._events):
                return 0
            placed = [
                dataclasses.replace(e, t_s=e.t_unix - t0_unix) if e.t_s is None else e
                for e in self._events
            ]
            n = sum(1 for a, b in zip(self._events, placed, strict=True) if a is not b)
            self._events = deque(placed, maxlen=self._events.maxlen)
            self.version += 1
            return n

    def newest(self, n: int | None = None) -> list[Event]:
        """The newest ``n`` events (all if None), newest first."""
        with self._lock:
            items = list(self._events)
        items.reverse()
        return items if n is None else items[:n]

    def times(self) -> tuple[np.ndarray, np.ndarray]:
        """(t_s, category index into :data:`CATEGORIES`) of every event with a known time.

        Rebuilt only after an addition: every time chart asks on every page update."""
        with self._lock:
            cached = self._times
            if cached is not None and cached[0] == self.version:
                return cached[1], cached[2]
            cats = list(CATEGORIES)
            pairs = [(e.t_s, cats.index(e.category)) for e in self._events if e.t_s is not None]
            t = np.asarray([p[0] for p in pairs], float)
            c = np.asarray([p[1] for p in pairs], np.int64)
            self._times = (self.version, t, c)
            return t, c

    _times: tuple[int, np.ndarray, np.ndarray] | None = None


# ------------------------------------------------------------------------------- robot events
def _known(col: np.ndarray) -> np.ndarray:
    """Samples whose value is known: finite floats, non-negative codes (-1 is unknown)."""
    return np.isfinite(col) if col.dtype.kind == "f" else col >= 0


def _edges(col: np.ndarray) -> np.ndarray:
    """Indices i >= 1 where ``col[i] != col[i-1]`` (NaN to NaN is no change)."""
    a, b = col[:-1], col[1:]
    changed = a != b
    if col.dtype.kind == "f":
        changed &= ~(np.isnan(a) & np.isnan(b))
    return np.flatnonzero(changed) + 1


class RobotEvents:
    """Finds the robot's own events in telemetry rows not scanned before.

    Each :meth:`scan` looks at the rows after the last one it saw (plus that one, to compare
    with): a few ``np.diff``-style comparisons per column, no per-row Python unless something
    changed. ``gains``: also report changes of the robot's reported gains (for a session
    without controls; with controls the control path logs them with before and after).
    """

    def __init__(self, *, gains: bool = False, units: Mapping[str, str] | None = None) -> None:
        self.gains = gains
        self.units = dict(units or {})
        self._last_t: float | None = None
        self._prev: dict[str, float] = {}
        self._seen: set[tuple[str, float]] = set()  # a replay sought back finds them again

    def scan(self, tel: Any) -> list[Event]:
        if not len(tel):
            return []
        t = tel.t
        if self._last_t is not None and t[-1] < self._last_t:
            self._last_t = None  # the source went back (a replay seeked or looped): start over
            self._prev = {}
        if self._last_t is None:
            i0 = 0
        else:
            i0 = int(np.searchsorted(t, self._last_t, side="right"))
            if i0 >= len(t):
                return []
        c = tel.columns
        t0_unix = float(tel.meta.t0_unix)
        out: list[Event] = []

        def rows(name: str) -> tuple[np.ndarray, np.ndarray] | None:
            a = c.get(name)
            if a is None:
                return None
            seg = a[i0:]
            prev = self._prev.get(name)
            if prev is None:  # first look: compare from the first row on, no event for it
                return seg, np.arange(len(seg))
            full = np.concatenate([np.asarray([prev], seg.dtype), seg])
            return full, np.arange(-1, len(seg))

        def emit(name: str, fn: Any) -> None:
            got = rows(name)
            if got is None:
                return
            vals, idx = got
            keep = _known(vals)  # unknown samples (a gap) are no transition
            vals, idx = vals[keep], idx[keep]
            for j in _edges(vals):
                before, after = vals[j - 1], vals[j]
                item = fn(float(before), float(after))
                if item is not None:
                    ts = float(t[i0 + idx[j]])
                    out.append(Event(ts, t0_unix + ts, item[0], item[1], item[2]))

        emit("armed", self._armed)
        emit("mode", self._mode)
        emit("faults", self._faults)
        if "gain_leap" in c:
            emit("gain_leap", self._leap)
        if self.gains:
            for name in c:
                if name.startswith("gain_") and name != "gain_leap":
                    emit(name, lambda b, a, _n=name[5:]: self._gain(_n, b, a))
        for name in ("armed", "mode", "faults", *(k for k in c if k.startswith("gain_"))):
            a = c.get(name)
            if a is not None:
                known = np.flatnonzero(_known(a[i0:]))
                if known.size:
                    self._prev[name] = a[i0 + known[-1]]
        self._last_t = float(t[-1])
        out.sort(key=lambda e: e.t_s if e.t_s is not None else 0.0)
        fresh = []
        for e in out:
            key = (e.kind, round(e.t_s or 0.0, 6))
            if key not in self._seen:
                self._seen.add(key)
                fresh.append(e)
        return fresh

    @staticmethod
    def _armed(before: float, after: float) -> tuple[str, str, str] | None:
        if before < 0 or after < 0:
            return None  # unknown at either end: not a transition the robot reported
        return (
            ("robot armed" if after == 1 else "robot disarmed"),
            "reported by the robot",
            "safety",
        )

    @staticmethod
    def _mode(before: float, after: float) -> tuple[str, str, str] | None:
        if after == Mode.FAULT:
            return "FAULT", "the controller entered FAULT", "safety"
        if after == Mode.ESTOPPED:
            return "robot e-stopped", "the controller is e-stopped", "safety"
        if before in (Mode.FAULT, Mode.ESTOPPED) and after >= 0:
            return "recovered", f"mode {Mode(int(after)).name.lower()} again", "safety"
        return None

    @staticmethod
    def _faults(before: float, after: float) -> tuple[str, str, str] | None:
        from jerboa_lab.webui.views import fault_text

        if after < 0:
            return None
        b = int(before) if before > 0 else 0
        new = int(after) & ~b
        if new:
            return (
                "fault",
                fault_text(new)
                + (" (heartbeat lost: disarmed)" if new & Fault.HEARTBEAT_LOST else ""),
                "safety",
            )
        if int(after) == 0 and b:
            return "faults cleared", f"was {fault_text(b)}", "safety"
        return None

    def _leap(self, before: float, after: float) -> tuple[str, str, str] | None:
        unit = self.units.get("leap", "")
        if math.isfinite(before) and before != 0.0 and after == 0.0:
            return "leap", f"{_num(before, unit)} leap spent at touchdown", "gain"
        return None

    def _gain(self, name: str, before: float, after: float) -> tuple[str, str, str] | None:
        if not math.isfinite(after) or not math.isfinite(before):
            return None  # first report (NaN before it) is not a change
        unit = self.units.get(name, "")
        return (
            "gain change",
            f"{name}: {_num(before, unit)} → {_num(after, unit)} (reported)",
            "gain",
        )


# ------------------------------------------------------------------------------------- views
def marker_series(x_rel: np.ndarray, t_newest: float, log: EventLog) -> list[np.ndarray]:
    """One array per category, aligned with a time chart's x (seconds relative to the newest
    sample ``t_newest``): :data:`MARKER_BASE` (below the 0..1 ``events`` scale, so outside the
    chart) except a 1 (its top) at the sample nearest each event, so each event is drawn as a
    narrow spike the height of the chart. No NaN: the arrays go to the browser as they are,
    without the list-with-nulls conversion a gap needs (most ticks have no event in view)."""
    n = len(x_rel)
    out = [np.full(n, MARKER_BASE) for _ in CATEGORIES]
    if n < 2:
        return out
    t_ev, cat = log.times()
    if not t_ev.size:
        return out
    rel = t_ev - t_newest
    inside = (rel >= x_rel[0]) & (rel <= x_rel[-1])
    if not inside.any():
        return out
    rel, cat = rel[inside], cat[inside]
    i = np.clip(np.searchsorted(x_rel, rel), 1, n - 1)
    i = np.where(np.abs(x_rel[i - 1] - rel) <= np.abs(x_rel[i] - rel), i - 1, i)
    for k in range(len(out)):
        out[k][i[cat == k]] = 1.0
    return out


MARKER_BASE = -1.0
"""Marker value where there is no event: below the ``events`` scale's 0..1, off the chart."""


def marker_config() -> list[dict[str, Any]]:
    """uPlot series options of :func:`marker_series` (scale ``events``, fixed 0..1)."""
    return [
        {
            "label": label,
            "stroke": colour,
            "width": 1.0,
            "scale": "events",
            "spanGaps": False,
            "points": {"show": False},
        }
        for label, colour in CATEGORIES.values()
    ]


MARKER_SCALE = {"events": {"auto": False, "range": (0.0, 1.0)}}


def fmt_session_time(t_s: float | None) -> str:
    """Session time as m:ss.s (h:mm:ss past an hour); '—' when unknown."""
    if t_s is None or not math.isfinite(t_s):
        return "—"
    sign = "−" if t_s < 0 else ""
    t = abs(t_s)
    h, rem = divmod(t, 3600)
    m, s = divmod(rem, 60)
    if h:
        return f"{sign}{int(h)}:{int(m):02d}:{s:04.1f}"
    return f"{sign}{int(m)}:{s:04.1f}"


def events_html(events: Sequence[Event], total: int | None = None) -> str:
    """The event log as an HTML table, in the order given (newest first)."""
    if not events:
        return '<div id="jerboa-events" data-events="0" style="padding:0 12px"><i>no events yet</i></div>'
    colours = {k: c for k, (_, c) in CATEGORIES.items()}
    rows = "".join(
        f'<tr data-kind="{html.escape(e.kind)}"><td style="white-space:nowrap">'
        f"{fmt_session_time(e.t_s)}</td>"
        f'<td style="color:{colours.get(e.category, "#333")};white-space:nowrap">'
        f"{html.escape(e.kind)}</td><td>{html.escape(e.details)}</td></tr>"
        for e in events
    )
    more = ""
    if total is not None and total > len(events):
        more = f'<div style="font-size:11px;color:#666">newest {len(events)} of {total}</div>'
    return (
        f'<div id="jerboa-events" data-events="{len(events)}" style="padding:0 12px">'
        '<table style="font-size:12px;border-collapse:collapse;width:100%">'
        '<thead><tr><th align="left">t (since start)</th><th align="left">kind</th>'
        f'<th align="left">details</th></tr></thead><tbody>{rows}</tbody></table>{more}</div>'
    )


class EventsView:
    """The Events tab: the log, newest first (the newest :data:`SHOWN_EVENTS`), redrawn only
    when it changed, and the robot's events found in the feed's newest rows.

    The rows are the feed's own (not the charts' window, which a paused or sought timeline
    holds in the past): every ``scan_period_s`` the rows since the last scan (plus a margin,
    at most ``max_scan_s``) are read and scanned, so nothing the robot reported is skipped
    while the charts look elsewhere.
    """

    def __init__(
        self,
        gui: Any,
        log: EventLog,
        robot: RobotEvents,
        *,
        shown: int = SHOWN_EVENTS,
        scan_period_s: float = 0.25,
        max_scan_s: float = 30.0,
    ):
        self.log = log
        self.robot = robot
        self.shown = shown
        self.scan_period_s = scan_period_s
        self.max_scan_s = max_scan_s
        self._last_scan = -math.inf
        gui.add_markdown(
            "<small>Gain changes (in force before → after, as the robot reported), trial "
            "markers, arm/disarm, e-stops, faults and leaps, newest first. Times are since the "
            "session started; the same events are drawn on the Plots tab's time charts.</small>"
        )
        self.html = gui.add_html(events_html([]))
        self._shown_version = -1

    def update(self, feed: Any) -> None:
        """Scan the feed's new rows for the robot's events (when due); redraw if the log
        changed. ``feed``: anything with ``telemetry_window(seconds)``, read through
        :func:`~jerboa_lab.webui.views.converted_rows` (no second conversion per page update)."""
        now = time.monotonic()
        if now - self._last_scan >= self.scan_period_s:
            span = min(self.max_scan_s, now - self._last_scan + 2.0)
            self._last_scan = now
            tel = views.converted_rows(feed, span)
            for e in self.robot.scan(tel):
                self.log.add(e)
            if len(tel):
                self.log.resolve_times(float(tel.meta.t0_unix))
        if self.log.version != self._shown_version:
            self._shown_version = self.log.version
            self.html.content = events_html(self.log.newest(self.shown), len(self.log))


def gain_units(profile: Any) -> dict[str, str]:
    """Gain name -> unit of a profile (for the details text)."""
    gains: Iterable[tuple[str, Any]] = getattr(profile, "gains", {}).items()
    return {name: str(getattr(spec, "unit", "")) for name, spec in gains}


def feed_t0_unix(feed: Any) -> float | None:
    """Absolute time of the feed's telemetry t_s = 0 (None while it has no rows): what puts an
    event stamped in wall time on the session clock."""
    try:
        tel = feed.telemetry_window(0.5)
    except Exception:  # a feed that cannot answer now: the event is listed without a time
        return None
    return float(tel.meta.t0_unix) if len(tel) else None
