"""The stability envelope: the robot hops inside the profile's bounds, falls aft, lies when off.

Scored on the simulator's ground truth (touchdown events, fall events, the true hip height).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jerboa_lab.errors import ConfigError
from jerboa_lab.model.frames import ESTOP_MAGIC, Mode
from jerboa_lab.sim2d.envelope import Axis, Point, grid, parse_axis, run_grid, run_point
from jerboa_lab.sim2d.headless import SimLoop, simulate
from jerboa_lab.sim2d.params import SimParams


def _corner(profile, **ends: str) -> dict[str, float]:
    """Gains at the named ends ('min'/'max') of the profile's bounds, the rest at defaults."""
    return {g: getattr(profile.gains[g], end) for g, end in ends.items()}


# the hardest corners the envelope found (docs/sim2d.md): largest k_p and t_s, each speed sign
CORNERS = {
    "point-mass": [
        dict(xdot_star="max", k_t="max", k_p="max", t_s="max"),
        dict(xdot_star="min", k_t="min", k_p="max", t_s="max"),
    ],
    "planar": [
        dict(xdot_star="max", k_t="max", k_p="max", t_s="max"),
        dict(xdot_star="min", k_t="min", k_p="min", t_s="min"),
    ],
    "vertical": [dict(k_t="max", k="max", k_g="max")],
}


@pytest.mark.slow
@pytest.mark.parametrize(
    "body,ends", [(b, e) for b, es in CORNERS.items() for e in es], ids=lambda v: str(v)
)
def test_hops_60_s_from_rest_at_the_corners_of_the_bounds(profile, body, ends):
    gains = _corner(profile, **ends)
    row = run_point(Point(body, gains, 60.0))
    assert not row["fell"], (gains, row)
    # hopping, not standing: a stride every ~0.25 s (stance ~0.11 s + flight ~0.13 s)
    assert row["strides"] > 180, row
    if body != "vertical":  # and it goes the commanded way
        assert math.copysign(1.0, row["speed_mps"]) == math.copysign(1.0, gains["xdot_star"])


@pytest.mark.slow
def test_beyond_the_bounds_it_falls_as_the_issue_reported(profile):
    """Why the bounds were narrowed: 0.8 m/s and a weak pump fall within seconds."""
    for gains in ({"xdot_star": 0.8}, {"k_t": 6.0}):
        row = run_point(Point("point-mass", gains, 10.0))
        assert row["fell"] and row["fell_at_s"] < 5.0, (gains, row)


def test_apex_rises_with_k_t(profile):
    """Vertical body, unclamped k_t from 6 to 12: the mean apex of the last strides rises."""
    apex = [run_point(Point("vertical", {"k_t": k_t}, 6.0))["apex_z_m"] for k_t in (6.0, 9.0, 12.0)]
    assert np.all(np.diff(apex) > 0.003), apex


@pytest.mark.parametrize("body", ["point-mass", "planar"])
@pytest.mark.parametrize("how", ["disarm", "estop", "heartbeat"])
def test_an_unpowered_robot_collapses_onto_the_ground_and_lies_there(profile, body, how):
    """Disarmed, e-stopped or faulted (heartbeat lost) after 1 s of hopping: the robot falls and
    its hip comes to rest on its collision circle on the ground (centre at hip_radius_m above
    the ground surface, which is toe_radius_m below z = 0), never below it, the toe stays above
    the ground and the leg does not spin (it used to sink to z = -1.05 m, the leg at -60 rad)."""
    loop = SimLoop(profile, body, armed=True, require_heartbeat=how == "heartbeat")
    loop.on_frame("LabHeartbeat", {"counter": 0})
    for _ in range(500):
        loop.advance()
    if how == "disarm":
        loop.on_frame("Arm", {"arm": 0, "seq": 1})
    elif how == "estop":
        loop.on_frame("EStop", {"magic": ESTOP_MAGIC, "reason": 0})
    z, th1, toe = [], [], []
    for _ in range(2500):  # 5 s
        loop.advance()
        s = loop.last_state  # TRUE_FIELDS order: t, x, z, ..., phi1 5, theta1 7, theta2 9
        z.append(s[2])
        th1.append(s[7])
        toe.append(s[2] - s[9] * math.cos(s[5] + s[7]))
    fw = loop.firmware
    assert not fw.armed
    assert fw.mode == {"disarm": Mode.IDLE, "estop": Mode.ESTOPPED, "heartbeat": Mode.FAULT}[how]
    p = loop.params
    resting = p.hip_radius_m - p.toe_radius_m
    assert min(z) > resting - 0.003
    assert np.ptp(z[-500:]) < 1e-3  # lying still
    assert abs(z[-1] - resting) < 0.003
    assert min(toe) > -2 * p.toe_radius_m  # the toe never goes through the ground either
    # the unpowered leg may still swing about the frictionless hip like a pendulum, but it no
    # longer spins round: less than half a turn over the last second
    assert np.ptp(th1[-500:]) < math.pi


def test_vertical_body_disarmed_stands_on_its_leg(profile):
    """With x, pitch and leg angle locked it cannot fall over: it settles on the spring."""
    loop = SimLoop(profile, "vertical", armed=False)
    for _ in range(2500):
        loop.advance()
    p = loop.params
    sag = p.total_mass_kg * p.gravity_mps2 / p.leg_stiffness_npm
    assert loop.last_state[2] == pytest.approx(p.leg_length_m - sag, abs=0.003)


def test_a_run_beyond_the_bounds_is_unclamped_only_on_request(profile):
    high = profile.gains["k_t"].max + 2.0
    assert simulate(profile, "vertical", duration_s=0.01, gains={"k_t": high}).gains["k_t"] == (
        profile.gains["k_t"].max
    )
    run = simulate(profile, "vertical", duration_s=0.01, gains={"k_t": high}, clamp_gains=False)
    assert run.gains["k_t"] == high


def test_parse_axis_and_grid(profile):
    assert parse_axis("k_p=0:0.5:0.25", profile) == Axis("k_p", (0.0, 0.25, 0.5))
    assert parse_axis("com_x_m=-0.01,0", profile).values == (-0.01, 0.0)
    for bad in ("k_p", "nope=1:2:1", "k_p=1:0:0.1", "k_p=0:1:0", "k_p=a,b"):
        with pytest.raises(ConfigError):
            parse_axis(bad, profile)
    pts = grid("planar", [Axis("k_t", (9.0, 10.0)), Axis("k", (10.0, 15.0, 20.0))], duration_s=1)
    assert len(pts) == 6 and pts[1].values == {"k_t": 9.0, "k": 15.0}


def test_com_x_is_the_whole_robot_com(profile):
    """com_x_m places the whole robot's CoM (tail level) that far ahead of the hip."""
    from jerboa_lab.sim2d.envelope import _overrides

    _, over = _overrides(profile, {"com_x_m": -0.01})
    p = SimParams.from_profile(profile, "planar", **over)
    assert p.robot_com_offset_m[0] == pytest.approx(-0.01, abs=1e-12)


def test_grid_in_parallel_equals_serial(profile):
    pts = grid("vertical", [Axis("k_t", (9.0, 10.0))], duration_s=1.5)
    a, b = (run_grid(pts, jobs=j).drop(columns="cpu_s") for j in (1, 2))
    assert a.equals(b)  # the physics is deterministic: the same table from any number of workers
    assert list(a.k_t) == [9.0, 10.0] and (a.strides > 0).all()


def test_envelope_cli_writes_figure_table_and_safe_json_and_refuses_to_overwrite(tmp_path):
    import json

    import pandas as pd

    from jerboa_lab.cli import main

    png, table, safe = tmp_path / "e.png", tmp_path / "e.parquet", tmp_path / "safe.json"
    args = ["envelope", "--body", "vertical", "--vary", "k_t=9,10", "--duration", "1.5",
            "--jobs", "1", "--no-progress", "-o", str(png), "-o", str(table),
            "--safe-json", str(safe)]  # fmt: skip
    assert main(args) == 0
    t = pd.read_parquet(table)
    assert list(t.k_t) == [9.0, 10.0] and not t.fell.any() and (t.strides > 3).all()
    assert png.stat().st_size > 10_000
    doc = json.loads(safe.read_text())
    assert doc["bodies"]["vertical"]["k_t"] == {
        "safe": [9.0, 10.0], "values": [9.0, 10.0], "fell": [False, False]
    }  # fmt: skip
    assert main(args) == 1  # the outputs exist: refused without --force
    assert main([*args, "--force"]) == 0


def test_a_point_without_a_touchdown_is_a_row_of_zero_strides(profile):
    """A run too short to reach the ground (1 ms; the robot starts 40 mm above touchdown) is a
    row of 0 strides and NaN metrics, not a crash (it used to fail reshaping an empty array)."""
    row = run_point(Point("point-mass", {"k_p": 0.25}, 0.001))
    assert row["strides"] == 0 and not row["fell"]
    for col in ("speed_mps", "spectral_radius", "spectral_radius_vertical", "apex_z_m",
                "fell_at_s", "strides_to_failure"):  # fmt: skip
        assert math.isnan(row[col]), col
    table = run_grid(grid("point-mass", [Axis("k_p", (0.25, 0.3))], duration_s=0.001), jobs=1)
    assert list(table.strides) == [0, 0] and table.speed_mps.isna().all()


@pytest.mark.parametrize("body", ["vertical", "point-mass", "planar"])
def test_the_hot_loops_fused_read_is_read_and_sensor_values(profile, body):
    """SimLoop.advance reads the state and the sensors in one call (HopperSim._read_sensors);
    it must give exactly (==) what _read and sensor_values give, tick after tick, hopping."""
    loop = SimLoop(profile, body)
    sim = loop.sim
    for _ in range(1500):
        v = sim._read()
        fused = sim._read_sensors()
        assert fused == (v, *sim.sensor_values(v[1], v[2], v[5], v[7], v[8], v[11], v[12])[:5])
        loop.advance()
        assert loop.last_state == v
    assert any(k == "td" for k, _ in sim.events)


def test_default_start_is_a_new_sims_default_initial(profile):
    """run_point and simulate take the start state without building a physics space for it."""
    from jerboa_lab.sim2d.model import HopperSim, default_start

    for body in ("vertical", "point-mass", "planar"):
        p = SimParams.from_profile(profile, body)
        for seed in (0, 7):
            assert default_start(p, seed) == HopperSim(p, seed=seed).default_initial()


def test_a_points_error_in_a_worker_reaches_the_caller_as_itself(profile):
    """run_grid's clean-up after a failed point used to raise an AttributeError of its own
    (the executor's process table is gone after shutdown), hiding the point's error."""
    bad = Point("vertical", {}, 0.01, gains={"no_such_gain": 1.0})
    with pytest.raises(ConfigError, match="no_such_gain"):
        run_grid([bad, bad, bad], jobs=2)


def test_envelope_cli_names_points_too_short_for_a_whole_stride(tmp_path, capsys):
    """`--duration 0.001` (the robot starts above the ground): the table is written, and the
    summary says the points took no whole stride instead of "hopped throughout"."""
    import pandas as pd

    from jerboa_lab.cli import main

    out = tmp_path / "short.csv"
    args = ["envelope", "--body", "point-mass", "--vary", "k_p=0.25:0.3:0.05", "--duration",
            "0.001", "--jobs", "2", "--no-progress", "-o", str(out)]  # fmt: skip
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "0 hopped throughout (2 without a whole stride" in err and "internal error" not in err
    assert list(pd.read_csv(out).strides) == [0, 0]
