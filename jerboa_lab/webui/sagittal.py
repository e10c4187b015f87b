"""The robot in the sagittal plane as a small SVG drawing (the dashboard's live robot view).

Why SVG and not the 3-D scene: viser's WebGL view re-renders continuously for 250 ms after each
scene message, and a browser without a GPU (software WebGL, software compositing) reads every
such frame back from the GPU process, which delays the page's own frames by tens of ms. An SVG
in the GUI panel is a plain DOM update drawn with the charts in the same frame.

The drawing follows :func:`jerboa_lab.webui.views.robot_drawing` (x forward to the right, z up,
seen from the robot's right side, angles CCW positive), in a frame that moves with the hip's x:
the hip is always at x = 0 and the ground ticks and the hip's trace slide back as it advances.
No viser here: text out, tested by reading the coordinates back. The hip's trace breaks at
data gaps (:func:`hip_trace`), as the charts' lines do: a polyline per run of known samples.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from jerboa_lab.model.profile import Profile
from jerboa_lab.webui.views import decimate_index, robot_drawing

BODY_LENGTH_M = 0.21
BODY_HEIGHT_M = 0.10
TICK_SPACING_M = 0.1
TICK_DEPTH_M = 0.02
TAIL_MASS_RADIUS_M = 0.02
LIVE_BODY = "#3c5aa0"
STALE_BODY = "#969696"
GHOST = "#dc3c3c"


@dataclass(frozen=True)
class SagittalView:
    """The window of the sagittal plane that is drawn, and its size in pixels.

    World x is measured from the hip (m), z from the ground (m); pixel v grows downwards.
    """

    width_px: int = 560
    height_px: int = 230
    x_lo_m: float = -0.95
    x_hi_m: float = 0.45
    z_lo_m: float = -0.125

    @property
    def px_per_m(self) -> float:
        return self.width_px / (self.x_hi_m - self.x_lo_m)

    @property
    def z_hi_m(self) -> float:
        return self.z_lo_m + self.height_px / self.px_per_m

    def px(self, x_m: np.ndarray | float, z_m: np.ndarray | float) -> tuple:
        """Pixel coordinates (u right, v down) of world points (x from the hip, z up)."""
        s = self.px_per_m
        return (np.asarray(x_m) - self.x_lo_m) * s, (self.z_hi_m - np.asarray(z_m)) * s

    def world(self, u_px: np.ndarray | float, v_px: np.ndarray | float) -> tuple:
        """The inverse of :meth:`px`."""
        s = self.px_per_m
        return np.asarray(u_px) / s + self.x_lo_m, self.z_hi_m - np.asarray(v_px) / s


def body_corners(hip_x: float, hip_z: float, pitch_rad: float) -> np.ndarray:
    """The body's rectangle centred on the hip, pitched CCW by ``pitch_rad``: (4, 2) x, z."""
    hx, hz = BODY_LENGTH_M / 2, BODY_HEIGHT_M / 2
    local = np.array([[hx, hz], [hx, -hz], [-hx, -hz], [-hx, hz]])
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + (hip_x, hip_z)


def _pts(view: SagittalView, xz: np.ndarray) -> str:
    u, v = view.px(xz[:, 0], xz[:, 1])
    return " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(u.tolist(), v.tolist(), strict=True))


def _line(view: SagittalView, a: tuple, b: tuple, ident: str, stroke: str, width: float) -> str:
    (u0, u1), (v0, v1) = view.px(np.array([a[0], b[0]]), np.array([a[1], b[1]]))
    return (
        f'<line id="{ident}" x1="{u0:.1f}" y1="{v0:.1f}" x2="{u1:.1f}" y2="{v1:.1f}" '
        f'stroke="{stroke}" stroke-width="{width}" stroke-linecap="round"/>'
    )


def hip_trace(
    t: np.ndarray, x: np.ndarray, z: np.ndarray, max_points: int, gap_s: float
) -> np.ndarray:
    """The hip's path as (n, 2) x, z for :func:`sagittal_svg`, a NaN row at each data gap.

    Evenly decimated to about ``max_points`` (x and z stay paired: no min/max per series), with
    the break points of :func:`jerboa_lab.webui.timeline.gap_breaks` merged in by time, so a
    gap (a run of unknown samples, or a jump of ``t`` longer than ``gap_s``) is never joined
    across, however short it is next to the decimation step.
    """
    from jerboa_lab.webui.timeline import gap_breaks  # (timeline imports the views too)

    t, x, z = (np.asarray(a, np.float64) for a in (t, x, z))
    idx = decimate_index(len(t), max_points)
    tb, yb = gap_breaks(t, {"x": x, "z": z}, gap_s)
    ts = np.concatenate([t[idx], tb])
    xz = np.column_stack([np.concatenate([x[idx], yb["x"]]), np.concatenate([z[idx], yb["z"]])])
    return xz[np.argsort(ts, kind="stable")]


def trace_runs(trace_xz: np.ndarray) -> list[np.ndarray]:
    """The runs of finite rows of a trace (at least two points each: a line to draw)."""
    tr = np.asarray(trace_xz, float).reshape(-1, 2)
    ok = np.isfinite(tr).all(axis=1)
    if not ok.any():
        return []
    d = np.diff(ok.astype(np.int8), prepend=0, append=0)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [tr[a:b] for a, b in zip(starts.tolist(), ends.tolist(), strict=True) if b - a >= 2]


def ground_ticks(x_now_m: float, view: SagittalView) -> np.ndarray:
    """World x (from the hip) of the ground ticks, fixed to the ground as the hip moves."""
    k0 = math.ceil((x_now_m + view.x_lo_m) / TICK_SPACING_M)
    k1 = math.floor((x_now_m + view.x_hi_m) / TICK_SPACING_M)
    return np.arange(k0, k1 + 1) * TICK_SPACING_M - x_now_m


_MODE_LABEL = {0: "idle", 1: "stance", 2: "flight", 3: "FAULT", 4: "E-STOPPED"}


def phase_label(row: Mapping[str, float], geometric_stance: bool, stale: bool) -> tuple[str, bool]:
    """The drawing's label and whether it is an alarm: the robot's own mode when it reports one
    (a robot in FAULT is never labelled 'flight'), else stance/flight from the leg's geometry."""
    if stale:
        return "STALE", True
    mode = row.get("mode", math.nan)
    if math.isfinite(mode) and int(mode) in _MODE_LABEL:
        m = int(mode)
        return _MODE_LABEL[m], m >= 3
    return ("stance" if geometric_stance else "flight"), False


def sagittal_svg(
    row: Mapping[str, float],
    profile: Profile,
    *,
    trace_xz: np.ndarray | None = None,
    ghost: Mapping[str, float] | None = None,
    stale: bool = False,
    view: SagittalView | None = None,
) -> str:
    """The robot at one telemetry sample as an SVG element.

    ``row`` holds x_m, z_m, theta1_rad, phi1_rad, phi2_rad (one telemetry sample); ``trace_xz``
    the hip's recent path as (n, 2) absolute x, z, a row with NaN a break (:func:`hip_trace`),
    drawn as a ``<g id="trace">`` of polylines; ``ghost`` the simulator's predicted state
    (same keys), drawn in red over the robot. A stale robot is drawn grey and labelled.
    """
    view = view or SagittalView()
    d = robot_drawing(row, profile)
    x_now = float(row.get("x_m", 0.0))
    if not math.isfinite(x_now):
        x_now = 0.0
    hip = (0.0, d.hip[1])
    w, h = view.width_px, view.height_px
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w} {h}" width="100%" '
        f'style="display:block;background:#fbfbfb">'
    ]
    # ground and its ticks
    _, v_ground = view.px(0.0, 0.0)
    out.append(
        f'<line id="ground" x1="0" y1="{v_ground:.1f}" x2="{w}" y2="{v_ground:.1f}" '
        'stroke="#5a5a5a" stroke-width="2"/>'
    )
    ticks = ground_ticks(x_now, view)
    u_ticks, _ = view.px(ticks, 0.0)
    depth = TICK_DEPTH_M * view.px_per_m
    path = "".join(f"M{u:.1f} {v_ground:.1f}v{depth:.1f}" for u in np.atleast_1d(u_ticks))
    out.append(f'<path id="ticks" d="{path}" stroke="#969696" stroke-width="1.5" fill="none"/>')
    # the hip's path over the last seconds: one polyline per run, broken at the gaps (NaN rows)
    runs = trace_runs(trace_xz) if trace_xz is not None else []
    if runs:
        lines = "".join(
            f'<polyline points="{_pts(view, np.column_stack([r[:, 0] - x_now, r[:, 1]]))}"/>'
            for r in runs
        )
        out.append(f'<g id="trace" fill="none" stroke="#1f77b4" stroke-width="1.5">{lines}</g>')
    # the simulator's ghost
    if ghost is not None:
        g = robot_drawing(ghost, profile)
        gx = float(ghost["x_m"]) - x_now
        if math.isfinite(gx):
            corners = _pts(view, body_corners(gx, g.hip[1], g.pitch_rad))
            out.append(
                f'<polygon id="ghost-body" points="{corners}" '
                f'fill="{GHOST}" fill-opacity="0.3" stroke="{GHOST}" stroke-width="1"/>'
            )
            out.append(
                _line(view, (gx, g.hip[1]), (gx + g.toe[0], g.toe[1]), "ghost-leg", GHOST, 3)
            )
    # the robot: tail behind the body, leg in front
    body = STALE_BODY if stale else LIVE_BODY
    out.append(_line(view, hip, d.tail_tip, "tail", "#c87800", 3))
    ut, vt = view.px(d.tail_tip[0], d.tail_tip[1])
    r = TAIL_MASS_RADIUS_M * view.px_per_m
    out.append(f'<circle id="tail-mass" cx="{ut:.1f}" cy="{vt:.1f}" r="{r:.1f}" fill="#c87800"/>')
    out.append(
        f'<polygon id="body" points="{_pts(view, body_corners(0.0, hip[1], d.pitch_rad))}" '
        f'fill="{body}" fill-opacity="0.85" stroke="#1e1e1e" stroke-width="1"/>'
    )
    out.append(_line(view, hip, d.toe, "leg", "#1e1e1e", 4))
    label, alarm = phase_label(row, d.stance, stale)
    hip_z = d.hip[1]
    if math.isfinite(hip_z) and not view.z_lo_m <= hip_z <= view.z_hi_m:
        label += f" · hip off the drawing at z = {hip_z:.2f} m"
        alarm = True
    colour = "#c00000" if alarm else "#444"
    out.append(
        f'<text id="phase" x="8" y="18" font-size="14" font-family="sans-serif" '
        f'fill="{colour}">{label}</text>'
    )
    out.append("</svg>")
    return "".join(out)
