"""The live stride table against ``jerboa-lab strides`` on the same recording, under gaps and stalls.

A 20 s point-mass recording from ``jerboa-lab sim`` loses every frame in two 0.5 s spans (a cable
pulled twice) and is written back as an MCAP; ``jerboa-lab strides`` analyses that file, and the
same frames are played into the live path: a :class:`~jerboa_lab.ingest.livebus.LiveBusSource`
over a bus that releases the recorded frames against the wall clock (at twice real time), with a
running :class:`~jerboa_lab.webui.dashboard.Dashboard` on it. The feeder pauses twice (frames pile
up and arrive in one burst, as after a host stall) and the analysis thread stalls once for longer
than its analysis window. The live table must list the strides the CLI lists: the same touchdown
times (within one telemetry sample), the same session numbers, which never change while the
session runs, the same valid flags and reasons, and κ within a tolerance taken from the data.

The latency ("each stride's row appears within one stride of its touchdown") is checked on the
telemetry clock with the dashboard's stride update driven by hand at its own period, so the test
does not depend on the machine's load: a stride's row must be listed before another stride's
worth of data has come in after the stride ended (its row needs the next touchdown). The
wall-clock figure of the same thing is a benchmark's (docs/benchmarks.md).
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.webui import template_panel

GAPS_S = ((5.0, 5.5), (11.3, 11.8))  # recording seconds with every frame dropped
SPEED = 2.0  # the feeder's pace, times real time
FEEDER_PAUSES = ((3.0, 0.6), (14.0, 0.6))  # (recording second, wall seconds paused)
ANALYSIS_STALL_S = 3.0  # wall seconds; at SPEED, twice the live analysis window of data


def _cli(args: list[str], cwd: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "jerboa_lab", *args, "--no-progress"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert r.returncode == 0, r.stderr


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """(frames with the gaps, the CLI's stride table of the file holding exactly them)."""
    import pandas as pd

    from jerboa_lab.ingest.mcap import RecordingWriter, read_recording

    d = tmp_path_factory.mktemp("live_vs_strides")
    _cli(["sim", "--body", "point-mass", "--duration", "20", "-o", "run.mcap"], d)
    rec = read_recording(d / "run.mcap")
    profile = rec.profile()
    frames = rec.frames.sorted_by_time()
    rel = frames.t - frames.t[0]
    keep = np.ones(len(frames), bool)
    for a, b in GAPS_S:
        keep &= ~((rel >= a) & (rel < b))
    frames = frames.take(np.flatnonzero(keep))
    with RecordingWriter(d / "gaps.mcap", profile) as w:
        w.write_frames(frames)
    _cli(["strides", "gaps.mcap", "-o", "strides.csv", "--jobs", "1"], d)
    offline = pd.read_csv(d / "strides.csv", keep_default_na=False, na_values=[""])
    assert len(offline) > 60 and (~offline["valid"]).sum() >= len(GAPS_S)  # the gaps show
    return profile, frames, offline


class _Msg:
    """The part of ``can.Message`` the live source's receive loop reads."""

    __slots__ = (
        "timestamp",
        "arbitration_id",
        "dlc",
        "data",
        "is_extended_id",
        "is_error_frame",
        "is_remote_frame",
        "is_fd",
    )

    def __init__(self, t: float, arb: int, dlc: int, flags: int, data: bytes) -> None:
        self.timestamp, self.arbitration_id, self.dlc, self.data = t, arb, dlc, data
        self.is_extended_id = bool(flags & 1)
        self.is_error_frame = bool(flags & 2)
        self.is_remote_frame = bool(flags & 4)
        self.is_fd = False


class ReplayBus:
    """A python-can bus (``recv``, ``shutdown``) whose frames a feeder thread releases at
    ``speed`` times real time; at each ``(recording second, wall seconds)`` of ``pauses`` the
    feeder stops releasing, then releases at once every frame that fell due meanwhile."""

    def __init__(self, frames, speed: float, pauses) -> None:
        from jerboa_lab.model.frames import FrameFlags

        self._t = frames.t - frames.t[0]
        flags = frames.flags & (FrameFlags.EXTENDED | FrameFlags.ERROR | FrameFlags.REMOTE)
        self._msgs = [
            _Msg(float(t), int(a), int(n), int(f), bytes(d[:n]))
            for t, a, n, f, d in zip(
                frames.t, frames.arb_id, frames.dlc, flags, frames.data, strict=True
            )
        ]
        self.speed = speed
        self.pauses = sorted(pauses)
        self.paused_at: list[float] = []  # recording seconds of the frames released last
        self._released = 0
        self._pos = 0
        self._stop = threading.Event()
        self.done = threading.Event()
        self._thread = threading.Thread(target=self._feed, name="replay-feeder", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _feed(self) -> None:
        w0 = time.monotonic()
        pauses = list(self.pauses)
        n = len(self._msgs)
        while self._released < n and not self._stop.is_set():
            due = (time.monotonic() - w0) * self.speed
            if pauses and due >= pauses[0][0]:
                self.paused_at.append(float(self._t[self._released - 1]))
                self._stop.wait(pauses.pop(0)[1])  # the host stalls; the frames pile up
                continue
            self._released = int(np.searchsorted(self._t, due, side="right"))
            self._stop.wait(0.002)
        self.done.set()

    def recv(self, timeout: float | None = None):
        deadline = time.monotonic() + (timeout or 0.0)
        while self._pos >= self._released:
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.001)
        m = self._msgs[self._pos]
        self._pos += 1
        return m

    def shutdown(self) -> None:
        self._stop.set()


def _matched(live, offline, atol: float):
    """Index into ``offline`` of each live row's touchdown (asserts that every one is there)."""
    t_off, t_live = offline["t_td"].to_numpy(float), live["t_td"].to_numpy(float)
    j = np.clip(np.searchsorted(t_off, t_live), 1, len(t_off) - 1)
    j = np.where(np.abs(t_off[j - 1] - t_live) <= np.abs(t_off[j] - t_live), j - 1, j)
    assert np.all(np.abs(t_off[j] - t_live) <= atol), np.abs(t_off[j] - t_live).max()
    return j


def _assert_same_strides(live, offline, profile) -> None:
    sample_s = 1.0 / profile.bus.telemetry_rate_hz
    assert live is not None
    # every stride the CLI lists, except perhaps the last (its next touchdown may fall in the
    # converter's hold-back when the data end), and no other
    assert len(offline) - 1 <= len(live) <= len(offline)
    j = _matched(live, offline, sample_s)
    assert np.array_equal(j, np.arange(len(live)))
    assert np.array_equal(live["stride"].to_numpy(int), offline["stride"].to_numpy(int)[j])
    assert np.array_equal(live["valid"].to_numpy(bool), offline["valid"].to_numpy(bool)[j])
    reason_live = live["reason"].fillna("").astype(str).to_numpy()
    reason_off = offline["reason"].fillna("").astype(str).to_numpy()[j]
    assert np.array_equal(reason_live, reason_off), list(zip(reason_live, reason_off, strict=True))
    # κ: the live window's estimate of the CoM offset and its velocity filters' edges differ a
    # little from the whole file's; a tenth of κ's own stride-to-stride spread is far below
    # anything a reader of the table could act on, and far above float noise
    ok = offline["valid"].to_numpy(bool)
    tol = 0.1 * float(np.std(offline["kappa"].to_numpy(float)[ok]))
    k_live, k_off = live["kappa"].to_numpy(float), offline["kappa"].to_numpy(float)[j]
    both = np.isfinite(k_live) & np.isfinite(k_off)
    assert np.array_equal(both, np.isfinite(k_live) | np.isfinite(k_off))
    assert np.max(np.abs(k_live[both] - k_off[both])) <= tol


def _dashboard(feed, profile, monkeypatch):
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.server import free_port, open_server

    # the figure costs a worker process a few hundred ms per analysis; these tests read tables
    monkeypatch.setattr("jerboa_lab.webui.render.render", lambda fn, *a: np.zeros((2, 2, 3)))
    web = open_server(port=free_port())
    app = LabApp(web, profile, None)
    return web, app, Dashboard(app, feed, profile, overlay=None)


@pytest.mark.slow
def test_live_table_under_gaps_and_stalls_equals_the_cli_table(recording, monkeypatch):
    from jerboa_lab.ingest.livebus import LiveBusSource

    profile, frames, offline = recording
    bus = ReplayBus(frames, SPEED, FEEDER_PAUSES)
    src = LiveBusSource("virtual:replay", profile, bus=bus)
    # the analysis thread stalls once, mid-session, for more than a window of data
    real = template_panel.analyse
    stall: dict[str, float] = {}

    def analyse(tel, *a, **k):
        if not stall and tel.t[-1] > 8.0:
            stall["from"] = float(src.telemetry_window(0.1).t[-1])
            time.sleep(ANALYSIS_STALL_S)
            stall["to"] = float(src.telemetry_window(0.1).t[-1])
        return real(tel, *a, **k)

    monkeypatch.setattr(template_panel, "analyse", analyse)
    web, app, dash = _dashboard(src, profile, monkeypatch)
    numbers: dict[float, set[int]] = {}  # touchdown -> every number the live table gave it
    merge = dash.session_strides.update

    def update(*a, **k):
        table = merge(*a, **k)
        for t, n in zip(table["t_td"], table["stride"], strict=True):
            numbers.setdefault(round(float(t), 3), set()).add(int(n))
        return table

    dash.session_strides.update = update
    try:
        src.start()
        dash.start()
        bus.start()
        assert bus.done.wait(120.0)
        t_end = float(frames.t[-1] - frames.t[0])
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:  # the last stride is in once its analysis has run
            last = dash.live_strides.table
            if last is not None and last["t_next_td"].iloc[-1] >= offline["t_td"].iloc[-1]:
                break
            if dash.live_strides._t_analysed is not None and (
                dash.live_strides._t_analysed >= t_end - 0.02
            ):
                break
            time.sleep(0.1)
    finally:
        dash.stop()
        src.stop()
        app.stop()
        web.stop()

    # the stalls happened as planned: the analysis missed more than a window of data, the
    # feeder held frames back twice
    assert stall["to"] - stall["from"] > dash.live_strides.window_s
    assert len(bus.paused_at) == len(FEEDER_PAUSES)
    assert all(len(ns) == 1 for ns in numbers.values()), {
        t: ns for t, ns in numbers.items() if len(ns) > 1
    }
    _assert_same_strides(dash.session_strides.table, offline, profile)


class _HandFeed:
    """The live source's reading surface over a converter fed by hand."""

    def __init__(self, profile, frames) -> None:
        from jerboa_lab.model.convert import LiveTelemetry

        self.frames = frames
        self.live = LiveTelemetry(profile, t0_unix=float(frames.t[0]))
        self.fed_to = float(frames.t[0])

    def advance(self, seconds: float) -> None:
        a, b = np.searchsorted(self.frames.t, [self.fed_to, self.fed_to + seconds])
        self.live.feed(self.frames.take(np.arange(a, b)))
        self.fed_to += seconds

    def telemetry_window(self, seconds: float | None = None):
        return self.live.window(seconds)


@pytest.mark.slow
def test_each_stride_is_listed_within_one_stride_of_data(recording, monkeypatch):
    profile, frames, offline = recording
    feed = _HandFeed(profile, frames)
    web, app, dash = _dashboard(feed, profile, monkeypatch)
    try:
        while feed.fed_to < frames.t[-1]:
            feed.advance(dash.stride_period_s)  # the analysis thread's period, on data time
            dash._update_strides()
    finally:
        app.stop()
        web.stop()
    live = dash.session_strides.table
    _assert_same_strides(live, offline, profile)
    # the row needs the next touchdown: it is due at t_next_td, and must be there before a
    # stride's worth of data more has come in (strides whose next stride is cut by a gap wait
    # for the data after it: they are listed with the first analysis after the gap)
    end, dur = live["t_next_td"].to_numpy(float), live["t_next_td"] - live["t_td"]
    late = live["t_listed"].to_numpy(float) - end
    assert np.all(late >= 0.0)
    gap = np.zeros(len(live), bool)
    for a, b in GAPS_S:
        gap |= (end + dur.to_numpy(float) > a) & (end < b)
    assert gap.sum() <= 2 * len(GAPS_S) and (~gap).sum() > 60
    assert np.all(late[~gap] <= dur.to_numpy(float)[~gap]), live[~gap & (late > dur)]
    # and is analysed once per stride or so, not on every call
    assert dash.live_strides.analyses < 1.5 * len(live)
