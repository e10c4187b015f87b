"""The 2-D robot drawing: the SVG's pixel coordinates read back into metres, checked as geometry."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from jerboa_lab.model.profile import load_profile
from jerboa_lab.webui import sagittal
from jerboa_lab.webui.sagittal import SagittalView, sagittal_svg

NS = {"s": "http://www.w3.org/2000/svg"}
VIEW = SagittalView()


@pytest.fixture(scope="module")
def profile():
    return load_profile()


def parse(svg: str) -> ET.Element:
    return ET.fromstring(svg)  # also proves the text is well-formed XML


def by_id(root: ET.Element, ident: str) -> ET.Element | None:
    return root.find(f".//*[@id='{ident}']")


def line_world(root: ET.Element, ident: str) -> tuple[np.ndarray, np.ndarray]:
    e = by_id(root, ident)
    assert e is not None, ident
    a = VIEW.world(float(e.get("x1")), float(e.get("y1")))
    b = VIEW.world(float(e.get("x2")), float(e.get("y2")))
    return np.array(a, float), np.array(b, float)


def points_world(root: ET.Element, ident: str) -> np.ndarray:
    e = by_id(root, ident)
    assert e is not None, ident
    uv = np.array([[float(c) for c in p.split(",")] for p in e.get("points").split()])
    x, z = VIEW.world(uv[:, 0], uv[:, 1])
    return np.column_stack([x, z])


def row(**kw) -> dict[str, float]:
    r = {"x_m": 0.0, "z_m": 0.3, "theta1_rad": 0.0, "phi1_rad": 0.0, "phi2_rad": 0.0}
    r.update(kw)
    return r


TOL = 1.0 / VIEW.px_per_m  # coordinates are written to 0.1 px; one pixel is plenty


def test_view_maps_x_right_z_up_and_round_trips():
    u0, v0 = VIEW.px(0.0, 0.0)
    u1, v1 = VIEW.px(0.1, 0.2)
    assert u1 - u0 == pytest.approx(0.1 * VIEW.px_per_m)  # forward is to the right
    assert v0 - v1 == pytest.approx(0.2 * VIEW.px_per_m)  # up is up the screen
    x, z = VIEW.world(*VIEW.px(np.array([-0.7, 0.3]), np.array([0.05, -0.1])))
    assert np.allclose(x, [-0.7, 0.3]) and np.allclose(z, [0.05, -0.1])
    assert VIEW.px(VIEW.x_lo_m, VIEW.z_hi_m) == pytest.approx((0.0, 0.0))
    assert VIEW.px(VIEW.x_hi_m, VIEW.z_lo_m) == pytest.approx((VIEW.width_px, VIEW.height_px))


def test_compressed_leg_ends_on_the_ground_ahead_of_the_hip(profile):
    rho = profile.robot.leg_length_m
    theta_s = 0.25  # absolute leg angle θ1 + φ1
    z = 0.85 * rho * math.cos(theta_s)
    root = parse(sagittal_svg(row(z_m=z, theta1_rad=0.2, phi1_rad=0.05), profile))
    hip, toe = line_world(root, "leg")
    assert hip == pytest.approx([0.0, z], abs=TOL)
    assert toe[1] == pytest.approx(0.0, abs=TOL)  # the toe stands on the ground line
    ground = by_id(root, "ground")
    assert float(ground.get("y1")) == pytest.approx(VIEW.px(0.0, 0.0)[1])
    # compressed to z / cos θs, swept forward by θs
    assert toe[0] == pytest.approx(z * math.tan(theta_s), abs=TOL)
    assert np.hypot(*(toe - hip)) == pytest.approx(0.85 * rho, abs=TOL)
    assert by_id(root, "phase").text == "stance"


def test_flight_leg_has_rest_length_and_points_down(profile):
    rho = profile.robot.leg_length_m
    root = parse(sagittal_svg(row(z_m=0.3), profile))
    hip, toe = line_world(root, "leg")
    assert toe == pytest.approx([0.0, 0.3 - rho], abs=TOL)
    assert by_id(root, "phase").text == "flight"


def test_body_is_a_rigid_rectangle_pitched_nose_up_for_positive_phi1(profile):
    phi1 = 0.3
    root = parse(sagittal_svg(row(z_m=0.2, phi1_rad=phi1), profile))
    c = points_world(root, "body")
    assert c.mean(axis=0) == pytest.approx([0.0, 0.2], abs=TOL)  # centred on the hip
    edges = np.hypot(*np.diff(np.vstack([c, c[:1]]), axis=0).T)
    assert sorted(edges) == pytest.approx(
        sorted([sagittal.BODY_LENGTH_M] * 2 + [sagittal.BODY_HEIGHT_M] * 2), abs=2 * TOL
    )
    front = c[c[:, 0] > 0]
    back = c[c[:, 0] < 0]
    assert front[:, 1].mean() > back[:, 1].mean()  # CCW seen from the right: nose up
    # the long axis is at φ1 from the horizontal
    long_edge = c[0] - c[3]
    assert math.atan2(long_edge[1], long_edge[0]) == pytest.approx(phi1, abs=0.02)


def test_tail_points_aft_and_turns_down_with_positive_phi2(profile):
    rho_t = profile.robot.tail_length_m
    root = parse(sagittal_svg(row(z_m=0.3), profile))
    _, tip = line_world(root, "tail")
    assert tip == pytest.approx([-rho_t, 0.3], abs=TOL)
    root = parse(sagittal_svg(row(z_m=0.3, phi2_rad=math.pi / 2), profile))
    _, tip = line_world(root, "tail")
    assert tip == pytest.approx([0.0, 0.3 - rho_t], abs=TOL)
    mass = by_id(root, "tail-mass")
    assert VIEW.world(float(mass.get("cx")), float(mass.get("cy"))) == pytest.approx(
        (0.0, 0.3 - rho_t), abs=TOL
    )


def tick_x(root: ET.Element) -> np.ndarray:
    d = by_id(root, "ticks").get("d")
    us = [float(seg.split()[0]) for seg in d.split("M")[1:]]
    return np.asarray(VIEW.world(np.array(us), 0.0)[0])


@pytest.mark.parametrize("x_now", [0.0, 0.034, 1.2345, -0.71])
def test_ground_ticks_stay_fixed_to_the_ground(profile, x_now):
    root = parse(sagittal_svg(row(x_m=x_now), profile))
    xs = tick_x(root)  # relative to the hip
    absolute = xs + x_now
    k = absolute / sagittal.TICK_SPACING_M
    assert np.allclose(k, np.round(k), atol=TOL / sagittal.TICK_SPACING_M)
    assert np.allclose(np.diff(xs), sagittal.TICK_SPACING_M, atol=TOL)
    # every tick inside the view is drawn
    assert xs.min() - sagittal.TICK_SPACING_M < VIEW.x_lo_m <= xs.min() + TOL
    assert xs.max() <= VIEW.x_hi_m + TOL < xs.max() + sagittal.TICK_SPACING_M


def trace_runs_world(root: ET.Element) -> list[np.ndarray]:
    """The hip trace's polylines (one per run between gaps), in world metres."""
    g = by_id(root, "trace")
    assert g is not None
    out = []
    for e in g.findall("s:polyline", NS):
        uv = np.array([[float(c) for c in p.split(",")] for p in e.get("points").split()])
        out.append(np.column_stack(VIEW.world(uv[:, 0], uv[:, 1])))
    return out


def test_hip_trace_ends_at_the_hip_and_trails_behind(profile):
    x_now = 2.0
    trace = np.array([[1.5, 0.2], [1.75, 0.25], [1.9, 0.24], [2.0, 0.22]])
    root = parse(sagittal_svg(row(x_m=x_now, z_m=0.22), profile, trace_xz=trace))
    (p,) = trace_runs_world(root)
    assert len(p) == 4
    assert p[-1] == pytest.approx([0.0, 0.22], abs=TOL)
    assert p[0] == pytest.approx([-0.5, 0.2], abs=TOL)
    assert by_id(parse(sagittal_svg(row(), profile)), "trace") is None


def test_hip_trace_breaks_at_an_unknown_sample(profile):
    trace = np.array([[1.5, 0.2], [1.75, 0.25], [np.nan, 0.1], [1.9, 0.24], [2.0, 0.22]])
    runs = trace_runs_world(parse(sagittal_svg(row(x_m=2.0, z_m=0.22), profile, trace_xz=trace)))
    # two lines, none joining (1.75, 0.25) to (1.9, 0.24) across the unknown sample
    assert [len(r) for r in runs] == [2, 2]
    assert runs[0][-1] == pytest.approx([-0.25, 0.25], abs=TOL)
    assert runs[1][0] == pytest.approx([-0.1, 0.24], abs=TOL)
    # a lone known sample between two gaps has no line to draw
    lone = np.array([[1.5, 0.2], [np.nan, np.nan], [1.8, 0.2], [np.nan, 0.1], [1.9, 0.2], [2, 0.2]])
    runs = trace_runs_world(parse(sagittal_svg(row(x_m=2.0), profile, trace_xz=lone)))
    assert [len(r) for r in runs] == [2]


def test_hip_trace_of_telemetry_breaks_at_nan_runs_and_time_jumps():
    rate = 500.0
    t = np.arange(1500) / rate
    t = np.where(t >= 2.0, t + 0.3, t)  # no rows at all for 0.3 s after t = 2 s
    x, z = 0.5 * t, 0.2 + 0.05 * np.sin(2 * np.pi * 4 * t)
    z[400:403] = np.nan  # a 6 ms gap, shorter than the decimation step (1500 / 240 > 6 rows)
    tr = sagittal.hip_trace(t, x, z, 240, gap_s=3.0 / rate)
    runs = sagittal.trace_runs(tr)
    assert len(runs) == 3  # two gaps, three lines
    # every drawn point is a sample of the hip's path (x and z of the same instant)
    pts = np.concatenate(runs)
    k = np.searchsorted(x, pts[:, 0])
    assert np.allclose(z[k], pts[:, 1])
    # no line crosses a gap: the runs end before it and start after it
    assert runs[0][-1, 0] < x[400] and runs[1][0, 0] > x[402]
    jump = int(np.flatnonzero(np.diff(t) > 0.1)[0])
    assert runs[1][-1, 0] <= x[jump] and runs[2][0, 0] >= x[jump + 1]
    assert len(tr) <= 240 + 2  # decimated, plus one break per gap


def test_ghost_is_drawn_where_the_simulator_puts_it(profile):
    rho = profile.robot.leg_length_m
    ghost = row(x_m=1.1, z_m=0.25, phi1_rad=-0.2)
    root = parse(sagittal_svg(row(x_m=1.0, z_m=0.2), profile, ghost=ghost))
    g = points_world(root, "ghost-body")
    assert g.mean(axis=0) == pytest.approx([0.1, 0.25], abs=TOL)
    front = g[g[:, 0] > 0.1]
    back = g[g[:, 0] < 0.1]
    assert front[:, 1].mean() < back[:, 1].mean()  # nose down for negative φ1
    hip, toe = line_world(root, "ghost-leg")
    # θ1 = 0, so the absolute leg angle is φ1: the leg swings back with the body
    assert toe == pytest.approx([0.1 + rho * math.sin(-0.2), 0.25 - rho * math.cos(-0.2)], abs=TOL)
    assert by_id(parse(sagittal_svg(row(), profile)), "ghost-body") is None


def test_stale_robot_is_grey_and_labelled(profile):
    live = parse(sagittal_svg(row(), profile))
    stale = parse(sagittal_svg(row(), profile, stale=True))
    assert by_id(live, "body").get("fill") == sagittal.LIVE_BODY
    assert by_id(stale, "body").get("fill") == sagittal.STALE_BODY
    assert by_id(stale, "phase").text == "STALE"


def test_unknown_x_draws_the_robot_at_the_origin(profile):
    root = parse(sagittal_svg(row(x_m=float("nan"), z_m=0.3), profile))
    hip, _ = line_world(root, "leg")
    assert hip == pytest.approx([0.0, 0.3], abs=TOL)
    assert len(tick_x(root)) > 5


def test_label_is_the_robots_mode_never_flight_in_fault(profile):
    rho = profile.robot.leg_length_m
    in_the_air = row(z_m=0.3)  # by its geometry this robot would be "flight"
    for mode, text in ((3, "FAULT"), (4, "E-STOPPED"), (0, "idle"), (2, "flight")):
        label = by_id(parse(sagittal_svg({**in_the_air, "mode": mode}, profile)), "phase")
        assert label.text == text
        assert (label.get("fill") == "#c00000") == (mode >= 3)  # FAULT and e-stop in red
    # a robot reporting stance is labelled stance even before the leg is compressed
    touching = row(z_m=rho)
    assert by_id(parse(sagittal_svg({**touching, "mode": 1}, profile)), "phase").text == "stance"
    # no mode (-1: not reported): the geometry decides, as before
    assert by_id(parse(sagittal_svg({**in_the_air, "mode": -1}, profile)), "phase").text == "flight"


def test_hip_outside_the_drawing_is_said_not_silently_lost(profile):
    gone = parse(sagittal_svg(row(z_m=-1.05, mode=1), profile))
    label = by_id(gone, "phase")
    assert label.text == "stance · hip off the drawing at z = -1.05 m"
    assert label.get("fill") == "#c00000"
