"""The live dashboard: scene, time series, template panel, health, trial markers.

Shared (broadcast) views only: every browser sees the same plots, drawn from telemetry and the
analysis code, never from frames. A background thread updates the time series and the 2-D
robot drawing (:mod:`jerboa_lab.webui.sagittal`) at ``rate_hz`` (32 Hz by default) when new
rows exist (with a feed that hands on batches, right after the first batch that follows each
tick, and drawing its provisional newest rows too, so the page shows frames a few ms old), the
3-D scene only every ``scene_period_s`` or on request (a scene message costs
the browser 250 ms of continuous WebGL rendering; see docs/webui.md, Performance), health twice
a second, the stride table once a stride has ended (checked every ``stride_period_s``) and the
template figure every ``analysis_period_s`` (two threads: the figure's render never holds the
stride table up). Each tick's messages go out as
one batch (:func:`~jerboa_lab.webui.server.one_batch`), so the browser draws them in one frame,
and a tick waits while a page is still drawing older ones (:mod:`~jerboa_lab.webui.pacing`: a
page short of CPU draws fewer updates instead of falling ever further behind).
The alarm banner (:func:`jerboa_lab.webui.views.alarms`: FAULT, e-stop, heartbeat lost, stale
data, motor temperature, implausible pose, recorder failure) is pinned over every tab and updated
with the page; the stride table is the session's (:class:`~jerboa_lab.webui.template_panel.
SessionStrides`), numbered from its first touchdown. The timeline panel
(:mod:`jerboa_lab.webui.timeline`) pauses, seeks, loops and sets the speed of a replay or of the
live buffer: the charts, robot and plot builder draw the timeline's position, while the alarms
and health always read the newest rows. Chart lines break at data gaps (sent as ``null``); every
chart has uPlot's drag-zoom and a cursor shared by all of them. The per-browser controls live in
:mod:`jerboa_lab.webui.gains`.

The feed is anything with ``telemetry_window(seconds) -> Telemetry`` and, optionally,
``provisional_window(seconds)``, ``add_batch_tap(fn)`` / ``remove_batch_tap(fn)``, ``stats()``,
``write_event(kind, data)`` (a :class:`~jerboa_lab.ingest.livebus.LiveBusSource`, or
:class:`~jerboa_lab.webui.replay.ReplayFeed`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

import numpy as np

from jerboa_lab.model.frames import Body
from jerboa_lab.model.profile import Profile
from jerboa_lab.webui import events as event_log
from jerboa_lab.webui import pacing, plotbuilder, sagittal, template_panel, timeline, views
from jerboa_lab.webui import render as figures
from jerboa_lab.webui.app import LabApp
from jerboa_lab.webui.server import one_batch

log = logging.getLogger(__name__)

BODY_DIMS = (0.21, 0.10, 0.10)
GROUND_HALF_M = 1.5
TRACE_S = 3.0


def _series(label: str, stroke: str, *, scale: str | None = None) -> dict:
    # One-pixel solid lines: a browser without a GPU rasterises the charts in software on
    # every update, and wider or dashed strokes cost it 2-3x as much (docs/webui.md,
    # Performance). Commanded values are drawn in a light tint of the measured colour.
    s: dict[str, Any] = {"label": label, "stroke": stroke, "width": 1.0}
    if scale:
        s["scale"] = scale
    return s


STANCE_SERIES = {
    "label": "stance",
    "stroke": "rgba(0,0,0,0)",
    "fill": "rgba(120,120,120,0.18)",
    "scale": "stance",
    "width": 0.0,
}
STANCE_RIBBON = 8.0
"""The stance ribbon fills the bottom 1/STANCE_RIBBON of each live chart: a browser without a GPU
fills the shaded area in software on every update, and across the whole height it cost 1.9 ms
of the page's main thread per update for the four charts, about 0.4 ms as a ribbon
(docs/webui.md, Performance)."""
STANCE_SCALE = {"x": {"time": False}, "stance": {"auto": False, "range": (0.0, STANCE_RIBBON)}}
PLOTS: dict[str, tuple[str, list[tuple[str, dict]]]] = {
    "height": ("hip height z (m)", [("z_m", _series("z (m)", "#1f77b4"))]),
    "leg": (
        "absolute leg angle θ1+φ1 vs commanded TD angle (rad)",
        [
            ("theta_s_rad", _series("θ1+φ1", "#d62728")),
            ("td_angle_cmd_rad", _series("TD cmd", "#000000")),
        ],
    ),
    "attitude": (
        "body pitch φ1 and tail φ2 (rad)",
        [("phi1_rad", _series("φ1", "#2ca02c")), ("phi2_rad", _series("φ2", "#9467bd"))],
    ),
    "torque": (
        "torques measured / commanded (N·m)",
        [
            ("tau_hip_nm", _series("hip", "#ff7f0e")),
            ("tau_hip_cmd_nm", _series("hip cmd", "#ffbb78")),
            ("tau_tail_nm", _series("tail", "#17becf")),
            ("tau_tail_cmd_nm", _series("tail cmd", "#9edae5")),
        ],
    ),
}


def alarm_banner_html(lines: list[str]) -> str:
    """The alarm banner: fixed at the top of the window (over every tab), empty when all is
    well. Plain HTML (no markdown pipeline): it can change on every page update."""
    import html

    if not lines:
        return '<div id="jerboa-alarm" data-alarms="0"></div>'
    items = "".join(f"<div>⚠ {html.escape(s)}</div>" for s in lines)
    return (
        f'<div id="jerboa-alarm" role="alert" data-alarms="{len(lines)}" '
        'style="position:fixed;top:0;left:50%;transform:translateX(-50%);z-index:9999;'
        "max-width:70vw;background:#b00000;color:#fff;font:600 15px/1.35 sans-serif;"
        'padding:6px 14px;border-radius:0 0 6px 6px;box-shadow:0 2px 8px rgba(0,0,0,.4)">'
        f"{items}</div>"
    )


def status_banner(st: timeline.TimelineState | None, age_s: float | None) -> str:
    """The Live tab's one-line banner: what the page shows, truthfully.

    ``age_s``: seconds since the newest frame arrived (None: no frame yet). Older than
    :data:`views.STALE_AFTER_S`: **STALE**. Otherwise **live** (with the timeline's pause or
    review of the buffer), or for a replay **replay** / **replay · paused** / **end of
    replay** / **replay · press Play**, per the timeline ``st``. A session with nothing to
    show (``dashboard --compare`` alone: an empty replay) says so instead of STALE.
    """
    if age_s is None and st is not None and st.empty:
        return (
            "**no live data in this session**: it compares recordings (the Compare tab). "
            "Start the dashboard with `--can` or `--replay` to watch a robot here."
        )
    if age_s is None or age_s > views.STALE_AFTER_S:
        age = "" if age_s is None else f" for {age_s:.1f} s"
        return f"### ⚠ STALE — no data{age}"
    if st is None or st.live:
        if st is None or st.following:
            return "**live**"
        return "**live** · charts paused" if not st.playing else "**live** · reviewing the buffer"
    if not st.started:
        return "**replay** · press Play"
    if st.at_end:
        return "**end of replay**"
    return f"**replay** ×{st.speed:g}" if st.playing else "**replay · paused**"


SCENE_OFF_STYLE = (
    "<style>"
    # react-three-fiber's container around viser's WebGL canvas (three.js marks its canvas with
    # data-engine), shrunk to one hidden pixel: the renderer follows the container's size, so
    # each frame it still draws is one pixel, and a hidden canvas is not read back
    "div:has(> div > canvas[data-engine]) { position: absolute !important;"
    " width: 1px !important; height: 1px !important; visibility: hidden !important; }"
    "div:has(> div > div > canvas[data-engine])::before {"
    " content: '3-D view off: tick \"3-D view\" in the Live tab to show it';"
    " position: absolute; inset: 0; display: flex; align-items: center;"
    " justify-content: center; font: 14px sans-serif; color: #888; }"
    "</style>"
)
"""The style sheet that hides the 3-D view. viser re-renders its WebGL view once a second
whether or not anything changed; a browser without a GPU renders it in software and reads
each frame back, a 20-600 ms stall of the page's main thread (docs/webui.md, Performance)."""


SCROLL_LAYER_STYLE = "<style>.mantine-ScrollArea-viewport { will-change: scroll-position; }</style>"
"""The style sheet that gives each scrolling panel a compositor layer of its own. Without it,
the charts' canvases (each a layer) sit in a panel that scrolls on the page's layer, and the
browser re-decides the page's layers after every update: 4.2 ms of the page's main thread per
update in chromium, 1.3 ms with it (docs/webui.md, Performance)."""


def _clock_html(text: str, update: int | None = None) -> str:
    # id and data-update: the page's pacing script reads the update number here (pacing.py)
    number = "" if update is None else f' data-update="{update}"'
    return (
        f'<div id="jerboa-clock"{number} style="font-size:12px;color:#555;padding:0 12px 8px">'
        f"{text}</div>"
    )


class Dashboard:
    """Shared live views over one feed, attached to a :class:`LabApp`."""

    def __init__(
        self,
        app: LabApp,
        feed: Any,
        profile: Profile,
        *,
        window_s: float = 5.0,
        rate_hz: float = pacing.PAGE_RATE_HZ,
        max_points: int = 440,
        scene_period_s: float = 30.0,
        overlay: Any = None,
        layouts_dir: Any = None,
        layout: Any = None,
        analysis_period_s: float = 2.0,
        analysis_window_s: float = 20.0,
        stride_period_s: float = 0.05,
        show_3d: bool = False,
        pacer: pacing.PagePacer | None = None,
    ) -> None:
        self.app = app
        # flow control: the next page update waits for pages still drawing (pacing.py)
        self.pacer = pacer if pacer is not None else pacing.PagePacer()
        self.show_3d = show_3d
        self.feed = feed
        self.profile = profile
        self.window_s = window_s
        self.period_s = 1.0 / rate_hz
        self.max_points = max_points
        self.scene_period_s = scene_period_s
        self._scene_t = -math.inf  # time.monotonic() of the last 3-D scene update
        self.overlay = overlay
        self.analysis_period_s = analysis_period_s
        self.analysis_window_s = analysis_window_s
        self.stride_period_s = stride_period_s  # how often the stride table looks for a stride
        self.updates = 0  # page updates pushed (benchmarks read it)
        self.last_gain_change_t: float | None = None  # telemetry seconds of the last change
        self.trial: dict[str, Any] | None = None
        self.events: list[tuple[str, dict[str, Any]]] = []
        self.live_strides = template_panel.LiveStrides(profile)
        self.session_strides = self.live_strides.session
        self.alarm_lines: list[str] = []
        self._stats: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_health = 0.0
        self._stale: bool | None = None
        self._plotted_t: float | None = None  # newest sample time already on the charts
        # The timeline (timeline.py): a replay's own clock, or one over the live buffer that
        # follows the newest sample until paused or moved. _review: the kept rows (views)
        # drawn while the live timeline is away from the live edge; _drawn_key: what is drawn.
        self.timeline: timeline.Timeline = getattr(feed, "timeline", None) or timeline.Timeline(
            live=True
        )
        self._review: Any = None
        self._drawn_key: tuple | None = None
        self._fresh = threading.Event()  # set by the feed's batch tap: new frames are in
        self._tapped = False
        # the Events tab and the markers on the Live and Plots charts (events.py); layouts:
        # plotbuilder.py
        self.event_log = event_log.EventLog(units=event_log.gain_units(profile))
        self._layouts = (layouts_dir, layout)
        self._build()
        app.alarms = self.current_alarms
        # a replay waiting for its first browser starts when one connects
        app.on_trusted_client(lambda _client: self.timeline.on_client())
        app.on_trusted_client(self._attach_pacer)
        app.web.viser.on_client_disconnect(lambda client: self.pacer.forget(client.client_id))
        if app.control is not None:  # markers need a token, and a live session to mark
            app.on_trusted_client(self._build_client_markers)
            app.control.on_event(self._on_control_event)

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        srv = self.app.web.viser
        gui, scene = srv.gui, srv.scene
        srv.initial_camera.position = (0.0, -1.1, 0.18)
        srv.initial_camera.look_at = (0.0, 0.0, 0.12)
        srv.initial_camera.up = (0.0, 0.0, 1.0)
        scene.set_up_direction("+z")
        # Shadows cost a shadow pass on every WebGL frame and a sagittal drawing needs none.
        # (The environment map stays: without it the lit meshes render black.)
        scene.configure_default_lights(True, cast_shadow=False)
        self._scene(scene)
        # The alarm banner: pinned to the top of the window, over every tab and panel.
        self.alarm_html = gui.add_html("", order=-100.0)
        # While the 3-D view is off, a style sheet hides viser's WebGL canvas (set_3d_view).
        self.scene_off_html = gui.add_html(SCENE_OFF_STYLE, order=-99.0, visible=not self.show_3d)
        gui.add_html(SCROLL_LAYER_STYLE, order=-98.0)
        panel = gui.add_panel()
        with panel.add_tab("Live"):
            self.stale_md = gui.add_markdown("*waiting for data…*")
            # The live robot, drawn as SVG in the panel (see the module docstring).
            self.robot_html = gui.add_html(self._robot_placeholder())
            gui.add_markdown(
                "<small>The robot from its right side, following the hip: body pitched by φ1, "
                "leg to the toe (shortened while compressed), tail, hip path over the last "
                f"{TRACE_S:.0f} s; red: the simulator's ghost of this stride. The 3-D view "
                f"(off at start) is a snapshot, refreshed every {self.scene_period_s:g} s or on "
                "request; viser renders it once a second as well, which costs a browser "
                "without a GPU 20-600 ms of its main thread each time.</small>"
            )
            self.scene_toggle = gui.add_checkbox("3-D view", self.show_3d)
            self.scene_toggle.on_update(lambda _e: self.set_3d_view(self.scene_toggle.value))
            self.scene_button = gui.add_button("Refresh 3-D view", disabled=not self.show_3d)
            self.scene_button.on_click(lambda _e: self.request_scene())
            self.timeline_controls = timeline.TimelineControls(
                gui, self.timeline, window_s=self.window_s, on_window=self.set_window
            )
            self.plots: dict[str, Any] = {}
            for key, (title, series) in PLOTS.items():
                self.plots[key] = self._uplot(gui, title, series)
            # Plain HTML, not markdown: it changes on every update, and the browser's markdown
            # pipeline costs several ms per change where HTML costs a fraction of one.
            self.clock_html = gui.add_html(_clock_html("newest frame: —"))
        with panel.add_tab("Template"):
            self.template_img = gui.add_image(np.full((240, 320, 3), 255, np.uint8), format="png")
            self.pred_plot = gui.add_uplot(
                (np.zeros(1), *(np.full(1, np.nan) for _ in range(4))),
                (
                    {"label": "stride"},
                    _series("apex err (m)", "#1f77b4"),
                    _series("speed err (m/s)", "#2ca02c"),
                    _series("κ err", "#d62728"),
                    _series("TD angle err (rad)", "#9467bd"),
                ),
                title="overlay: measured − predicted, per stride",
                scales={"x": {"time": False}},
                aspect=2.0,
            )
            self.strides_md = gui.add_markdown("*no strides yet*")
            self.tuning_md = gui.add_markdown("*no gain change yet*")
        with panel.add_tab("Health"):
            self.health_md = gui.add_markdown("*waiting for data…*")
        with panel.add_tab("Plots"):
            self.plot_builder = plotbuilder.PlotBuilder(
                gui,
                layouts_dir=self._layouts[0],
                layout=self._layouts[1],
                events=self.event_log,
                strides=self.session_strides,
            )
        with panel.add_tab("Events"):
            robot = event_log.RobotEvents(
                gains=self.app.control is None, units=self.event_log.units
            )
            self.events_view = event_log.EventsView(gui, self.event_log, robot)
        self.panel = panel
        panel.dock_left()
        panel.set_width(520)
        # The robot controls (E-stop, gains) docked at the right edge rather than floating over
        # the 3-D view: always in view, and the 3-D canvas is narrower, which matters to a
        # browser without a GPU (it reads the whole canvas back on each 3-D frame, once a
        # second even when idle).
        srv.gui.main_panel.dock_right()

    def _uplot(self, gui: Any, title: str, series: list[tuple[str, dict]]) -> Any:
        n = len(series)
        markers = event_log.marker_config()  # the session's events as vertical lines
        data = (
            np.zeros(2),
            *(np.zeros(2) for _ in range(n)),
            np.zeros(2),
            *(np.full(2, event_log.MARKER_BASE) for _ in markers),
        )
        cfg = ({"label": "t − t_newest (s)"}, *(s for _, s in series), STANCE_SERIES, *markers)
        # A fixed x range (seconds before the newest drawn sample): the client then skips its
        # re-scaling pass, which would redraw each chart a second time per data push, and keeps
        # a drag-zoom across data pushes (double-click resets it). The cursor is synchronised
        # across the charts: the legends read every chart at the same time.
        return gui.add_uplot(
            data,
            cfg,
            title=title,
            aspect=2.4,
            scales=self._scales(),
            legend={"show": True},
            cursor={"sync": {"key": "jerboa-live"}, "drag": {"x": True, "y": False}},
        )

    def _scales(self) -> dict[str, Any]:
        return {
            **STANCE_SCALE,
            **event_log.MARKER_SCALE,
            "x": {"time": False, "range": (-self.window_s, 0.0)},
        }

    def set_window(self, window_s: float) -> None:
        """Show ``window_s`` seconds on the time-series charts (the timeline's zoom out)."""
        if not (math.isfinite(window_s) and window_s > 0):
            return
        self.window_s = float(window_s)
        for plot in self.plots.values():
            plot.scales = self._scales()
        self._drawn_key = None  # redraw at the next update

    def _scene(self, scene: Any) -> None:
        p = self.profile.robot
        gx = np.array([[[-GROUND_HALF_M, 0.0, 0.0], [GROUND_HALF_M, 0.0, 0.0]]], np.float32)
        scene.add_line_segments("/ground", gx, (90, 90, 90), thickness=0.004)
        self.ticks = scene.add_line_segments(
            "/ground_ticks", self._ticks(0.0), (150, 150, 150), thickness=0.003
        )
        self.body_box = scene.add_box(
            "/robot/body", (60, 90, 160), BODY_DIMS, position=(0, 0, 0.15)
        )
        seg = np.zeros((1, 2, 3), np.float32)
        self.leg = scene.add_line_segments("/robot_leg", seg, (30, 30, 30), thickness=0.008)
        self.tail = scene.add_line_segments("/robot_tail", seg, (200, 120, 0), thickness=0.006)
        self.tail_mass = scene.add_icosphere("/robot_tail_mass", 0.02, (200, 120, 0))
        self.trace = scene.add_line_segments("/hip_trace", seg, (31, 119, 180), thickness=0.002)
        self.ghost_leg = scene.add_line_segments(
            "/ghost_leg", seg, (220, 60, 60), thickness=0.005, visible=False
        )
        self.ghost_body = scene.add_box(
            "/ghost/body", (220, 60, 60), BODY_DIMS, opacity=0.35, visible=False
        )
        del p

    @staticmethod
    def _robot_placeholder() -> str:
        v = sagittal.SagittalView()
        return (
            f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {v.width_px} {v.height_px}" '
            'width="100%" style="display:block;background:#fbfbfb"><text x="8" y="18" '
            'font-size="14" font-family="sans-serif" fill="#444">waiting for data…</text></svg>'
        )

    @staticmethod
    def _ticks(x_now: float) -> np.ndarray:
        xs = np.arange(-GROUND_HALF_M, GROUND_HALF_M + 1e-9, 0.1) - (x_now % 0.1)
        pts = np.zeros((xs.size, 2, 3), np.float32)
        pts[:, 0, 0] = pts[:, 1, 0] = xs
        pts[:, 1, 2] = -0.02
        return pts

    def _build_client_markers(self, client: Any) -> None:
        gui = client.gui
        with gui.add_folder("Trial markers", order=3.0):
            label = gui.add_text("Event label", "")
            note = gui.add_text("Note", "", multiline=True)
            start = gui.add_button("Start trial")
            stop = gui.add_button("Stop trial")
            drop = gui.add_button("Drop event")
            add_note = gui.add_button("Add note")
            status = gui.add_markdown("")

        def act(kind: str, payload: dict[str, Any]) -> None:
            session = self.app.sessions.get(client.client_id)
            if session is None or not session.unlocked:
                status.content = "Refused: unlock with the control token first."
                return
            self.mark(kind, payload)
            status.content = f"Recorded **{kind}** at {time.strftime('%H:%M:%S')}"

        start.on_click(lambda _e: act("trial_start", {"label": label.value}))
        stop.on_click(lambda _e: act("trial_stop", {"label": label.value}))
        drop.on_click(lambda _e: act("event", {"label": label.value}))
        add_note.on_click(lambda _e: act("note", {"text": note.value}))

    # ------------------------------------------------------------------ events
    def mark(self, kind: str, payload: dict[str, Any]) -> None:
        """Record a trial marker / event / note in the session (MCAP when recording)."""
        payload = {"t_unix": time.time(), **payload}
        if kind == "trial_start":
            self.trial = payload
        elif kind == "trial_stop":
            self.trial = None
        self.events.append((kind, payload))
        self.event_log.record(kind, payload, event_log.feed_t0_unix(self.feed))
        writer = getattr(self.feed, "write_event", None)
        if writer is not None:
            try:
                writer(kind, payload, payload["t_unix"])
            except Exception as e:  # recording problems show in Health, never block the UI
                log.warning("could not record %s: %s", kind, e)

    def _on_control_event(self, kind: str, payload: dict[str, Any]) -> None:
        if kind == "gain" and payload.get("outcome") in ("applied", "clamped"):
            # On the telemetry clock: the newest sample when the robot confirmed the change
            # (not wall time minus t0, which a robot clock or a lagging source would offset).
            tel = self.feed.telemetry_window(0.5)
            if len(tel):
                self.last_gain_change_t = float(tel.t[-1])
        if kind in ("gain", "refused", "estop", "estop_release", "arm", "disarm"):
            self.mark(f"control_{kind}", payload)

    def request_scene(self) -> None:
        """Redraw the 3-D scene at the next page update (the Refresh 3-D view button)."""
        self._scene_t = -math.inf

    def set_3d_view(self, on: bool) -> None:
        """Show or hide the 3-D view on every page (the Live tab's checkbox); shown, it is
        redrawn at once."""
        self.show_3d = bool(on)
        self.scene_off_html.visible = not self.show_3d
        self.scene_button.disabled = not self.show_3d
        if self.scene_toggle.value != self.show_3d:
            self.scene_toggle.value = self.show_3d
        if self.show_3d:
            self.request_scene()

    def _attach_pacer(self, client: Any) -> None:
        """The page's hidden report box and the script that fills it (pacing.py)."""
        from viser import _messages

        # In a panel of its own (the page's script hides it): a panel's inputs share one
        # sender that keeps only the newest message of each 50 ms, so a report beside the
        # token box could make the typed token be lost (pacing.py).
        panel = client.gui.add_panel(order=1e9)
        with panel.add_tab("page report"):
            box = client.gui.add_text(pacing.REPORT_LABEL, "")
        pacer, page = self.pacer, client.client_id

        async def on_report(_event: Any) -> None:  # on viser's event loop: no thread hop
            pacer.report(page, box.value)

        box.on_update(on_report)
        # viser's own way to run a script in one page (it sends plotly.js so)
        client.gui._websock_interface.queue_message(
            _messages.RunJavascriptMessage(source=pacing.page_script())
        )

    # ------------------------------------------------------------------ loop
    def _on_batch(self, _batch: Any) -> None:
        self._fresh.set()  # the feed's pump thread: keep it short

    def start(self) -> Dashboard:
        tap = getattr(self.feed, "add_batch_tap", None)
        if tap is not None:
            tap(self._on_batch)
            self._tapped = True
        self._thread = threading.Thread(target=self._loop, name="jerboa-dashboard", daemon=True)
        self._thread.start()
        # two threads: the figure waits up to seconds on its render worker, and the stride
        # table must not wait with it (its rows are due within a stride of each touchdown)
        self._analysis_threads = [
            threading.Thread(target=loop, name=name, daemon=True)
            for loop, name in (
                (self._stride_loop, "jerboa-strides"),
                (self._figure_loop, "jerboa-figure"),
            )
        ]
        for th in self._analysis_threads:
            th.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._tapped:
            self.feed.remove_batch_tap(self._on_batch)
            self._tapped = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _stride_loop(self) -> None:
        """The stride table after every stride (a check every ``stride_period_s``)."""
        while not self._stop.wait(self.stride_period_s):
            try:
                self._update_strides()
            except Exception:
                log.exception("stride table update failed")

    def _figure_loop(self) -> None:
        """The template figure every ``analysis_period_s``, on its own thread: a render waits
        on the figure worker (1 s and more on a loaded machine), which the stride table's rows
        must not wait behind."""
        while not self._stop.wait(self.analysis_period_s):
            try:
                self._update_figure()
            except figures.RenderTimeout as e:
                log.warning("template figure skipped: %s", e)  # named, no traceback
            except Exception:
                log.exception("template figure update failed")

    def _loop(self) -> None:
        # With a batch tap, each tick waits for the feed's next batch (the pump hands one on
        # every batch_interval_s) and draws at once: the newest frames are then a few ms old,
        # instead of up to a pump interval older. The tick clock stays fixed, so the rate too.
        fresh_wait_s = min(0.5 * self.period_s, 1.5 * getattr(self.feed, "batch_interval_s", 0.01))
        next_t = time.monotonic()
        while not self._stop.is_set():
            if self._tapped:
                self._fresh.clear()
                self._fresh.wait(fresh_wait_s)
            self.pacer.wait(self.period_s)  # a page still drawing: send when it has drawn
            try:
                self.update()
            except Exception:
                log.exception("dashboard update failed")
            next_t += self.period_s
            delay = next_t - time.monotonic()
            if delay < -1.0:
                next_t = time.monotonic()
            self._stop.wait(max(0.0, delay))

    def status(self) -> tuple[int | None, int | None]:
        """(mode, armed) of the newest sample that has them, for the control panels."""
        tel = views.converted_rows(self.feed, 3.0)
        if not len(tel):
            return None, None
        mode, armed = tel.columns["mode"], tel.columns["armed"]
        known = np.flatnonzero(mode >= 0)
        if not known.size:
            return None, None
        i = int(known[-1])
        return int(mode[i]), int(armed[i])

    def body(self) -> str | None:
        """The body the robot reports (ControllerState.body) in its newest sample, as a label
        (``point-mass`` ...); None while unknown. The gain panel checks gains against it."""
        tel = views.converted_rows(self.feed, 3.0)
        if not len(tel) or "body" not in tel.columns:
            return None
        code = tel.columns["body"]
        known = np.flatnonzero((code >= 1) & (code <= 3))
        return Body(int(code[known[-1]])).label if known.size else None

    def update(self) -> None:
        """One page update: scene + time series; health and analysis when due. While a page
        is the pacer's ``in_flight`` updates behind or more, only the alarm lines beside each
        E-STOP are refreshed and nothing is sent (pacing.py)."""
        now = time.time()
        span = max(self.window_s, TRACE_S) + 0.2
        if self.pacer.holding():
            self.pacer.held += 1
            tel = self.feed.telemetry_window(span)
            if len(tel):
                self._refresh_alarm_lines(tel, now)
            return
        provisional = getattr(self.feed, "provisional_window", None)
        # drawn: the final rows plus the provisional newest ones; the overlay and health read
        # final rows only
        tel, n_prov = provisional(span) if provisional else (self.feed.telemetry_window(span), 0)
        final = tel.slice(0, len(tel) - n_prov) if n_prov else tel
        newest = views.newest_unix(tel)
        stale = newest is None or now - newest > views.STALE_AFTER_S
        # what the timeline shows: tel itself at the live edge (staleness, alarms, health and
        # the overlay always read the newest rows, whatever is drawn)
        view = self._drawn(tel, span)
        key = (float(view.t[-1]), len(view)) if len(view) else None
        srv = self.app.web.viser
        # Only new rows (or a change of staleness) are worth a message: an unchanged chart or
        # robot costs the browser a redraw all the same (a paused timeline sends nothing).
        redraw = key is not None and (key != self._drawn_key or stale != self._stale)
        with one_batch(srv):  # one batch of messages per tick, drawn in one browser frame
            if redraw:
                # The 3-D view is the costly part of a browser frame (each scene message starts
                # 250 ms of WebGL renders, and with software compositing a read-back of the whole
                # canvas per render): it is refreshed every ``scene_period_s`` (and when the page
                # turns stale or live); the 2-D robot, the charts and the text on every update.
                mono = time.monotonic()
                if self.show_3d and (
                    mono - self._scene_t >= self.scene_period_s or stale != self._stale
                ):
                    self._scene_t = mono
                    self._update_scene(view, stale)
                self._plotted_t = newest
                self._drawn_key = key
                self._update_robot(view, stale)
                self._update_plots(view)
                self.plot_builder.update(view)
                self.updates += 1
                shown = views.newest_unix(view)
                self.clock_html.content = _clock_html(
                    views.clock_text(
                        shown, float(view.t[-1]), self.updates, 1000 * (time.time() - shown)
                    ),
                    self.updates,
                )
                self.pacer.sent(self.updates)
            self.timeline_controls.refresh(self._tl_state, key[0] if key else None)
            self._stale = stale
            banner = status_banner(self._tl_state, None if newest is None else now - newest)
            if banner != self.stale_md.content:  # a markdown change costs the browser ms
                self.stale_md.content = banner
        if redraw:
            srv.flush()  # send the batch now, not at the end of viser's 16 ms send window
        # After the flush: the batch with the newest data does not wait for them (a change of
        # the alarm lines or the event log, rare, follows within viser's 16 ms send window)
        with one_batch(srv):
            self._update_alarms(tel if len(tel) else final, now)
            self.events_view.update(self.feed)  # the feed's newest rows, not the charts'
        if now - self._last_health >= 0.5:
            self._last_health = now
            stats = self.feed.stats() if hasattr(self.feed, "stats") else None
            self._stats = stats
            self.health_md.content = views.health_markdown(stats, final, self.profile, now)
        if self.overlay is not None and len(final):
            self.overlay.submit(final)

    def current_alarms(self) -> list[str]:
        """The alarm lines now (for the control panels beside the E-STOP)."""
        return list(self.alarm_lines)

    def _update_alarms(self, tel: Any, now: float) -> None:
        lines = self._alarms(tel, now)
        if lines == self.alarm_lines and self._alarm_shown:
            return
        self.alarm_lines = lines
        self._alarm_shown = True
        self.alarm_html.content = alarm_banner_html(lines)

    def _refresh_alarm_lines(self, tel: Any, now: float) -> None:
        """The alarm lines without the banner (held by the pacer): the per-page E-STOP panels
        read them; the banner follows at the next page update."""
        lines = self._alarms(tel, now)
        if lines != self.alarm_lines:
            self.alarm_lines = lines
            self._alarm_shown = False

    def _alarms(self, tel: Any, now: float) -> list[str]:
        control = self.app.control
        return views.alarms(
            tel,
            self.profile,
            now=now,
            stats=self._stats,
            estop_latched=bool(control is not None and control.estop_latched),
            expect_data=control is not None or self._plotted_t is not None,
            last_seen_unix=self._plotted_t,
        )

    _alarm_shown = False

    def _update_scene(self, tel: Any, stale: bool) -> None:
        row = views.last_row(tel)
        if row is None:
            return
        d = views.robot_drawing(row, self.profile)
        z = d.hip[1]
        self.body_box.position = (0.0, 0.0, z)
        self.body_box.wxyz = views.quat_pitch(d.pitch_rad)
        self.body_box.color = (150, 150, 150) if stale else (60, 90, 160)
        self.leg.points = np.array([[[0.0, 0.0, z], [d.toe[0], 0.0, d.toe[1]]]], np.float32)
        self.tail.points = np.array(
            [[[0.0, 0.0, z], [d.tail_tip[0], 0.0, d.tail_tip[1]]]], np.float32
        )
        self.tail_mass.position = (d.tail_tip[0], 0.0, d.tail_tip[1])
        x_now = row["x_m"]
        self.ticks.points = self._ticks(x_now if math.isfinite(x_now) else 0.0)
        tr = self._hip_trace(tel, 300)
        xs, zs = tr[:, 0] - x_now, tr[:, 1]
        # segments between neighbouring known samples only: none across a gap
        seg = np.isfinite(xs[:-1] + zs[:-1] + xs[1:] + zs[1:])
        if seg.any():
            a, b = np.flatnonzero(seg), np.flatnonzero(seg) + 1
            pts = np.zeros((a.size, 2, 3), np.float32)
            pts[:, 0, 0], pts[:, 0, 2] = xs[a], zs[a]
            pts[:, 1, 0], pts[:, 1, 2] = xs[b], zs[b]
            self.trace.points = pts
        if self.overlay is not None:
            ghost = self.overlay.ghost(tel)
            if ghost is None:
                self.ghost_leg.visible = False
                self.ghost_body.visible = False
            else:
                g = views.robot_drawing(ghost, self.profile)
                gx = float(ghost["x_m"]) - x_now
                self.ghost_body.position = (gx, 0.0, g.hip[1])
                self.ghost_body.wxyz = views.quat_pitch(g.pitch_rad)
                self.ghost_leg.points = np.array(
                    [[[gx, 0.0, g.hip[1]], [gx + g.toe[0], 0.0, g.toe[1]]]], np.float32
                )
                self.ghost_leg.visible = True
                self.ghost_body.visible = True

    def _update_robot(self, tel: Any, stale: bool) -> None:
        """The 2-D robot drawing: newest sample, hip trace, ghost."""
        row = views.last_row(tel)
        if row is None:
            return
        trace = self._hip_trace(tel, 240)
        ghost = self.overlay.ghost(tel) if self.overlay is not None else None
        self.robot_html.content = sagittal.sagittal_svg(
            row, self.profile, trace_xz=trace, ghost=ghost, stale=stale
        )

    @staticmethod
    def _hip_trace(tel: Any, max_points: int) -> np.ndarray:
        """The hip's path over the last ``TRACE_S`` as (n, 2) x, z, NaN rows at the data gaps
        (sagittal.hip_trace: the drawing breaks there, as the charts do)."""
        t = tel.t
        i0 = int(np.searchsorted(t, t[-1] - TRACE_S))
        c = tel.columns
        gap_s = timeline.GAP_PERIODS / (tel.meta.rate_hz or 500.0)
        return sagittal.hip_trace(t[i0:], c["x_m"][i0:], c["z_m"][i0:], max_points, gap_s)

    def _drawn(self, tel: Any, span: float) -> Any:
        """The rows the charts and the robot show, per the timeline.

        A replay positions its own rows (the feed reads the same timeline): ``tel``. Live:
        ``tel`` while following the newest sample; paused or reviewing, the ``span`` up to the
        timeline's position out of the kept rows (views of the live buffer, taken again when
        the timeline is moved, when playback runs past them, and each second while following).
        """
        tl = self.timeline
        if not tl.live or not len(tel):
            self._tl_state = tl.state()  # a replay feed set its extent when it was read
            return tel
        mono = time.monotonic()
        kept = self._review
        if (
            kept is None
            or not len(kept)
            or self._review_gen != tl.generation
            or (tl.following and mono - self._review_at > 1.0)
        ):
            kept = self._take_review(mono)
        newest_t = float(tel.t[-1])
        st = tl.state(float(kept.t[0]) if len(kept) else newest_t, newest_t)
        self._tl_state = st
        if st.following or not len(kept):  # (no final rows yet: nothing to hold)
            return tel
        if st.position_s > float(kept.t[-1]):
            kept = self._take_review(mono)
        ts = kept.t
        i1 = int(np.searchsorted(ts, st.position_s, side="right"))
        i0 = int(np.searchsorted(ts, st.position_s - span, side="left"))
        return kept.slice(i0, max(i0, i1))

    def _take_review(self, mono: float) -> Any:
        self._review = views.converted_rows(self.feed, None)
        self._review_at = mono
        self._review_gen = self.timeline.generation
        return self._review

    _review_at = -math.inf
    _review_gen = -1
    _tl_state: timeline.TimelineState | None = None

    def _update_plots(self, tel: Any) -> None:
        # every sample of the window (no decimation yet), then min/max decimation that keeps
        # the gaps as breaks in the lines (timeline.chart_series; NaN is sent as null)
        raw = views.time_series(tel, self.window_s, 1 << 62)
        if not raw:
            return
        x = raw.pop("t")
        gap_s = timeline.GAP_PERIODS / (tel.meta.rate_hz or 500.0)
        xs, s = timeline.chart_series(x, raw, self.max_points, gap_s)
        # the event log's markers (gain changes, trials, arm/e-stop/faults) at their times
        markers = event_log.marker_series(xs, float(tel.t[-1]), self.event_log)
        for key, (_title, series) in PLOTS.items():
            timeline.push_uplot(
                self.plots[key], (xs, *(s[k] for k, _ in series), s["stance"], *markers)
            )

    def _update_strides(self, *, force: bool = False) -> None:
        """The session's stride table (numbered from its first touchdown, each row listed once
        the next touchdown is in) and the before/after statistics, when a stride has ended."""
        done = self.live_strides.analyses
        try:
            table = self.live_strides.update(self.feed, force=force)
        except Exception as e:  # too little data, a fall... the panel says so, the page lives on
            self.strides_md.content = f"*analysis unavailable: {e}*"
            return
        if self.live_strides.analyses == done:
            return
        self.strides_md.content = "**Last strides**\n\n" + views.stride_table_markdown(table)
        gains = template_panel.gains_in_force(views.converted_rows(self.feed, 0.5), self.profile)
        t_change = self.last_gain_change_t
        if t_change is None:  # no change made here (a replay): the robot's reported gains
            t_change = views.last_gain_change_t(table)
        self.tuning_md.content = "**Before / after the last gain change**\n\n" + views.before_after(
            table, t_change, gains.get("xdot_star")
        )

    def _update_figure(self) -> None:
        """The template figure of ``analysis_window_s`` and the overlay's error chart."""
        tel = views.converted_rows(self.feed, self.analysis_window_s)
        if len(tel) < 200:
            return
        try:
            result = template_panel.analyse(tel, self.profile)
        except Exception as e:  # the stride table says why; the figure keeps its last state
            log.debug("template figure skipped: %s", e)
            return
        self.template_img.image = figures.render(template_panel.figure, result)
        if self.overlay is not None:
            err = self.overlay.errors(result.table)
            if err is not None and len(err["stride"]):
                self.pred_plot.data = (
                    err["stride"],
                    err["apex_z"],
                    err["speed_mean"],
                    err["kappa"],
                    err["beta_td"],
                )
