"""The template panel: vertical phase plane with the predicted limit cycle, attitude against stride
phase, w and κ per stride with their return maps. Computed by the analysis code, drawn with
matplotlib (Agg) into an image once a second: uPlot only draws x-sorted series, and a phase
plane is not one.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from jerboa_lab.model.frames import Mode
from jerboa_lab.model.profile import GAIN_NAMES, Profile
from jerboa_lab.webui import views

FIG_SIZE_IN = (6.4, 4.8)
FIG_DPI = 75
MAX_POINTS = 1500


@dataclass
class TemplateResult:
    """What the panel shows, from one analysis of the newest telemetry."""

    table: Any  # stride table (pandas)
    series: dict[str, np.ndarray]
    t: np.ndarray
    td_t: np.ndarray
    gains: dict[str, float]
    radius_m: float  # predicted limit-cycle radius |x|*
    sag_m: float  # static sag g / omega^2 (the measured cycle's offset)


def gains_in_force(tel: Any, profile: Profile) -> dict[str, float]:
    """Newest reported gains (telemetry gain_* columns), defaults where never reported."""
    out = profile.default_gains()
    for g in GAIN_NAMES:
        col = tel.columns.get(f"gain_{g}")
        if col is not None and len(col):
            ok = np.flatnonzero(np.isfinite(col))
            if ok.size:
                out[g] = float(col[ok[-1]])
    return out


def analyse(tel: Any, profile: Profile, events: str = "kinematic") -> TemplateResult:
    """Run the analysis on a telemetry window."""
    from jerboa_lab.analysis.strides import analyze

    sa = analyze(tel, profile, events=events)
    gains = gains_in_force(tel, profile)
    omega = profile.leg.omega_radps
    beta = profile.leg.damping_ratio
    radius = gains["k_t"] / (2 * beta * omega**2) - gains["eps"]
    sag = profile.robot.gravity_mps2 / omega**2
    return TemplateResult(
        sa.table, sa.series, tel.t, np.asarray(sa.events.td["t"]), gains, radius, sag
    )


def stride_phase(t: np.ndarray, td_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stride index and phase in [0, 1) of each sample (NaN outside complete strides)."""
    k = np.searchsorted(td_t, t, side="right") - 1
    phase = np.full(t.shape, np.nan)
    ok = (k >= 0) & (k < len(td_t) - 1)
    kk = k[ok]
    phase[ok] = (t[ok] - td_t[kk]) / (td_t[kk + 1] - td_t[kk])
    return np.where(ok, k, -1), phase


def figure(r: TemplateResult) -> np.ndarray:
    """The 2x2 template figure as an RGB image."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    # Fixed margins, not layout="constrained": the layout solver measures every tick label and
    # draws the figure twice, which took 300 of the 600 ms of a figure (a CPU burst every
    # analysis period that the page updates felt on a 2-core machine).
    fig = Figure(figsize=FIG_SIZE_IN, dpi=FIG_DPI)
    fig.subplots_adjust(left=0.1, right=0.92, bottom=0.09, top=0.95, wspace=0.32, hspace=0.42)
    ax = fig.subplots(2, 2)
    s = r.series
    # phase plane (thinned: a figure per second must stay cheap)
    a = ax[0, 0]
    st = np.flatnonzero(s["stance"])[:: max(1, int(s["stance"].sum()) // MAX_POINTS)]
    a.plot(s["x1_m"][st] * 1e3, s["x2_m"][st] * 1e3, ",", color="#1f77b4")
    if r.radius_m > 0:
        th = np.linspace(0, 2 * math.pi, 200)
        a.plot(r.radius_m * 1e3 * np.sin(th), r.radius_m * 1e3 * np.cos(th), "k-", lw=1)
        a.plot(
            (r.radius_m * np.sin(th) + r.sag_m) * 1e3, r.radius_m * 1e3 * np.cos(th), "k:", lw=0.8
        )
    a.set_xlabel("χ (mm)")
    a.set_ylabel("χ̇/ω (mm)")
    a.set_title("vertical: |x|* (black), + sag (dotted)", fontsize=8)
    a.set_aspect("equal", adjustable="datalim")
    # attitude vs stride phase
    a = ax[0, 1]
    k, ph = stride_phase(r.t, r.td_t)
    ok = np.flatnonzero(np.isfinite(ph))
    ok = ok[:: max(1, ok.size // MAX_POINTS)]
    a.plot(ph[ok], s["a1"][ok], ",", color="#2ca02c", label="a1 pitch")
    a.plot(ph[ok], s["a2"][ok], ",", color="#9467bd", label="a2 shape")
    a.set_xlabel("stride phase")
    a.set_title("attitude a = M2 φ", fontsize=8)
    a.legend(fontsize=6, loc="upper right")
    tab = r.table
    # w and kappa per stride
    a = ax[1, 0]
    if tab is not None and len(tab):
        n = tab["stride"].to_numpy(float)
        a.plot(n, tab["w_tan"], "o-", ms=3, label="w_tan (m/s)")
        a.plot(n, tab["w_rad"], "s-", ms=3, label="w_rad (m/s)")
        a.plot(n, tab["kappa"], "^-", ms=3, color="k", label="κ")
        a.axhline(1.0, color="k", lw=0.5, ls=":")
        a.legend(fontsize=6)
    a.set_xlabel("stride")
    a.set_title("w and κ per stride", fontsize=8)
    # return maps
    a = ax[1, 1]
    if tab is not None and len(tab) > 1:
        kap = tab["kappa"].to_numpy(float)
        wr = tab["w_rad"].to_numpy(float)
        a.plot(kap[:-1], kap[1:], "o", ms=3, color="k", label="κ")
        lo = np.nanmin(np.r_[kap, 0.5]) if np.isfinite(kap).any() else 0.5
        hi = np.nanmax(np.r_[kap, 1.5]) if np.isfinite(kap).any() else 1.5
        a.plot([lo, hi], [lo, hi], "k:", lw=0.5)
        a2 = a.twinx()
        a2.plot(wr[:-1], wr[1:], "s", ms=3, color="#ff7f0e")
        a2.tick_params(labelsize=6)
    a.set_xlabel("n")
    a.set_ylabel("n+1")
    a.set_title("return maps: κ (black), w_rad (orange)", fontsize=8)
    for row in ax:
        for a in row:
            a.tick_params(labelsize=6)
            a.xaxis.label.set_size(7)
            a.yaxis.label.set_size(7)
    buf = io.BytesIO()
    fig.savefig(buf, format="raw", dpi=FIG_DPI)
    w, h = fig.canvas.get_width_height()
    img = np.frombuffer(buf.getvalue(), np.uint8).reshape(h, w, 4)
    return np.ascontiguousarray(img[:, :, :3])


class SessionStrides:
    """The strides of the whole session, numbered from its first touchdown, from window analyses.

    The live analysis sees only the newest ``analysis_window_s`` of telemetry, so its own stride
    index restarts at 0 in every window (the touchdown at 95.02 s was stride 73, later 53). Here
    each analysed stride is matched to a touchdown seen before (same ``t_td`` within
    ``match_s``; telemetry seconds are fixed for the session): it keeps that stride's number, and
    a new touchdown gets the next number. Inside the window the newest analysis is the truth
    (rows are replaced, touchdowns it no longer finds are dropped); the first ``settle_s`` of a
    window that no longer starts at the session's start, where a stride may be cut, are left
    as earlier analyses saw them, and older strides
    are kept as they were last analysed. The numbers are identities: one never changes, and
    ``stride`` is increasing in ``t_td`` unless a touchdown is found late between two others.
    """

    def __init__(self, *, match_s: float = 0.02, settle_s: float = 1.0, max_rows: int = 100_000):
        self.match_s = match_s
        self.settle_s = settle_s
        self.max_rows = max_rows
        self.table: Any = None  # pandas, sorted by t_td, ``stride`` = session number
        self._next = 0
        self._t_start: float | None = None  # start of the first window: the session's start

    def __len__(self) -> int:
        return 0 if self.table is None else len(self.table)

    @property
    def last_td(self) -> float | None:
        """The newest touchdown listed (the ``t_next_td`` of the newest stride): the next
        stride starts there."""
        if self.table is None or not len(self.table):
            return None
        return float(self.table["t_next_td"].iloc[-1])

    def update(self, window: Any, t_window_start: float, t_newest: float | None = None) -> Any:
        """Merge the stride table of one analysis window (``t_td`` on the session clock);
        returns the session table.

        ``t_newest``: the newest sample time of the window; a stride listed for the first time
        gets it in ``t_listed`` (when its row appeared, on the telemetry clock), which it keeps.
        """
        import pandas as pd

        if window is None or not len(window):
            return self.table
        new = window.sort_values("t_td").reset_index(drop=True)
        if "t_listed" in new:
            new = new.drop(columns="t_listed")
        if self._t_start is None:
            self._t_start = t_window_start
        cut = t_window_start > self._t_start  # the window no longer starts at the session's start
        if cut and self.table is not None and len(self.table):
            new = new[new["t_td"] >= t_window_start + self.settle_s].reset_index(drop=True)
        if not len(new):
            return self.table
        old = self.table if self.table is not None else new.iloc[0:0]
        t_old = old["t_td"].to_numpy(float)
        t_new = new["t_td"].to_numpy(float)
        numbers = np.empty(len(new), np.int64)
        if t_old.size:
            j = np.clip(np.searchsorted(t_old, t_new), 1, t_old.size) - 1
            j2 = np.minimum(j + 1, t_old.size - 1)
            near = np.where(np.abs(t_old[j2] - t_new) < np.abs(t_old[j] - t_new), j2, j)
            hit = np.abs(t_old[near] - t_new) <= self.match_s
        else:
            near = np.zeros(len(new), np.int64)
            hit = np.zeros(len(new), bool)
        old_numbers = old["stride"].to_numpy(np.int64)
        numbers[hit] = old_numbers[near[hit]]
        fresh = np.flatnonzero(~hit)
        numbers[fresh] = self._next + np.arange(fresh.size)
        self._next += int(fresh.size)
        listed = np.full(len(new), np.nan if t_newest is None else float(t_newest))
        if "t_listed" in old:
            listed[hit] = old["t_listed"].to_numpy(float)[near[hit]]
        new = new.assign(stride=numbers, t_listed=listed)
        # the analysed span's touchdowns replace what was there (found again, or no longer
        # found); the table is sorted by t_td, so what is kept is a head of it
        keep = old.iloc[: int(np.searchsorted(t_old, float(t_new[0]) - self.match_s))]
        merged = pd.concat([keep, new], ignore_index=True) if len(keep) else new
        if not merged["t_td"].is_monotonic_increasing:  # a touchdown found late: re-sort
            merged = merged.sort_values("t_td", kind="stable").reset_index(drop=True)
        if len(merged) > self.max_rows:
            merged = merged.iloc[-self.max_rows :].reset_index(drop=True)
        self.table = merged
        return merged


class LiveStrides:
    """The live stride table of a session: the analysis (:func:`analyse`, as ``jerboa-lab
    strides`` runs it) of the newest telemetry, merged into :class:`SessionStrides`.

    :meth:`update` is cheap enough to call after every stride: it analyses ``window_s`` (a few
    strides), or further back when it was not called for a while (a stalled thread, a burst of
    frames after a stalled source): the window always starts ``settle_s`` (plus a margin) before
    the newest touchdown already listed, so no stride is skipped however late the call, up to
    ``max_span_s``. With the robot's mode in the telemetry, a call does nothing until the robot
    reports a touchdown after the newest one listed (and ``after_td_s`` of data past it, for the
    kinematic touchdown's refinement) or ``max_wait_s`` of new data have come in.
    """

    def __init__(
        self,
        profile: Profile,
        *,
        window_s: float = 3.0,
        settle_s: float = 1.0,
        margin_s: float = 0.1,
        max_span_s: float = 30.0,
        after_td_s: float = 0.03,
        max_wait_s: float = 0.5,
        events: str = "kinematic",
    ) -> None:
        self.profile = profile
        self.window_s = window_s
        self.margin_s = margin_s
        self.max_span_s = max_span_s
        self.after_td_s = after_td_s
        self.max_wait_s = max_wait_s
        self.events = events
        self.session = SessionStrides(settle_s=settle_s)
        self.analyses = 0  # analyses run (the cost is per analysis)
        self._t_analysed: float | None = None  # newest sample of the last analysed window

    @property
    def table(self) -> Any:
        return self.session.table

    def _due(self, tel: Any) -> bool:
        t = tel.t
        if self._t_analysed is None:
            return True
        if t[-1] <= self._t_analysed:
            return False  # nothing new
        if t[-1] - self._t_analysed >= self.max_wait_s:
            return True
        mode = tel.columns.get("mode")
        if mode is None or not np.any(mode >= 0):
            return True  # no robot events to wait for: analyse what is new
        # a robot touchdown not seen (with after_td_s of data past it) by the last analysis,
        # nor the touchdown listed last (the robot's is a few ms from the kinematic one)
        thr = self._t_analysed - self.after_td_s
        last = self.session.last_td
        if last is not None:
            thr = max(thr, last + self.after_td_s)
        i = max(int(np.searchsorted(t, thr, side="right")) - 1, 0)
        stance = mode[i:] == Mode.STANCE
        rises = i + 1 + np.flatnonzero(stance[1:] & ~stance[:-1])
        rises = rises[t[rises] > thr]
        return bool(rises.size) and t[-1] - t[rises[0]] >= self.after_td_s

    def update(self, feed: Any, *, force: bool = False) -> Any:
        """Analyse what is new in ``feed`` (``telemetry_window(seconds)``) if a stride may have
        ended; returns the session table (None before the first stride)."""
        if not force and self._t_analysed is not None:
            # the check reads only what came since the last analysis (and max_wait_s is the
            # most that can have come before it is due anyway): a fraction of the window, and
            # this runs every 50 ms. Before the first analysis, it is due. A live feed's
            # converted rows will do (converting for the check cost the dashboard 0.03 cores);
            # the analysis itself reads the newest.
            probe = views.converted_rows(feed, self.max_wait_s + 2 * self.after_td_s + 0.1)
            if len(probe) < 2 or not self._due(probe):
                return self.table
        tel = feed.telemetry_window(self.window_s)
        if len(tel) < 2:
            return self.table
        last = self.session.last_td
        start = self.session._t_start
        need = last if last is not None else start  # the next stride starts here
        if need is not None:
            reach = need - self.session.settle_s - self.margin_s
            if tel.t[0] > reach:
                span = min(float(tel.t[-1]) - reach, self.max_span_s)
                if span > self.window_s:
                    tel = feed.telemetry_window(span)
        if len(tel) < 200:
            return self.table
        result = analyse(tel, self.profile, self.events)
        self.analyses += 1
        self._t_analysed = float(tel.t[-1])
        return self.session.update(result.table, float(tel.t[0]), float(tel.t[-1]))
