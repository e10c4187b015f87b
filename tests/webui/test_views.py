"""The dashboard's pure view computations: geometry, decimation, health, tuning statistics."""

from __future__ import annotations

import math
import time

import numpy as np
import pandas as pd
import pytest

from jerboa_lab.model.profile import load_profile
from jerboa_lab.model.telemetry import COLUMNS, Telemetry, TelemetryMeta, empty_column
from jerboa_lab.webui import views


@pytest.fixture(scope="module")
def profile():
    return load_profile()


def table(n: int, **cols) -> Telemetry:
    c = {col.name: empty_column(col.name, n) for col in COLUMNS}
    c["t_s"] = np.arange(n) / 500.0
    c["valid"] = np.ones(n, bool)
    for k, v in cols.items():
        c[k] = np.broadcast_to(np.asarray(v, dtype=c[k].dtype), (n,)).copy()
    return Telemetry(c, TelemetryMeta(t0_unix=1000.0, rate_hz=500.0))


def rotate(q, v):
    w, x, y, z = q
    u = np.array([x, y, z])
    v = np.asarray(v, float)
    return v + 2 * np.cross(u, np.cross(u, v) + w * v)


def test_leg_in_stance_reaches_the_ground(profile):
    rho = profile.robot.leg_length_m
    theta_s = 0.2
    z = 0.9 * rho * math.cos(theta_s)  # compressed: the hip is lower than a full leg reaches
    d = views.robot_drawing(
        {"z_m": z, "theta1_rad": 0.15, "phi1_rad": 0.05, "phi2_rad": 0.0}, profile
    )
    assert d.stance and d.leg_length_m == pytest.approx(0.9 * rho)
    assert d.toe[1] == pytest.approx(0.0, abs=1e-12)  # toe on the ground
    assert d.toe[0] > 0  # positive angle: toe ahead of the hip
    assert d.toe[0] == pytest.approx(0.9 * rho * math.sin(theta_s))


def test_leg_in_flight_has_rest_length_and_tail_points_aft(profile):
    rho_l, rho_t = profile.robot.leg_length_m, profile.robot.tail_length_m
    d = views.robot_drawing(
        {"z_m": 0.3, "theta1_rad": 0.0, "phi1_rad": 0.0, "phi2_rad": 0.0}, profile
    )
    assert not d.stance and d.leg_length_m == rho_l
    assert d.toe == pytest.approx((0.0, 0.3 - rho_l))
    assert d.tail_tip == pytest.approx((-rho_t, 0.3))
    # turning the tail CCW by 90 degrees from aft (-x) points it straight down (-z)
    d2 = views.robot_drawing(
        {"z_m": 0.3, "theta1_rad": 0.0, "phi1_rad": 0.0, "phi2_rad": math.pi / 2}, profile
    )
    assert d2.tail_tip == pytest.approx((0.0, 0.3 - rho_t), abs=1e-12)


def test_pitch_quaternion_is_ccw_seen_from_the_right(profile):
    phi = 0.3  # nose up
    q = views.quat_pitch(phi)
    nose = rotate(q, [1.0, 0.0, 0.0])
    assert nose == pytest.approx([math.cos(phi), 0.0, math.sin(phi)])
    assert np.linalg.norm(q) == pytest.approx(1.0)


def test_decimate_keeps_newest_and_bounds_points():
    for n, m in [(10, 400), (1000, 400), (2501, 400), (7, 3)]:
        idx = views.decimate_index(n, m)
        assert idx.size <= max(m, 1) and idx[-1] == n - 1
        assert np.all(np.diff(idx) > 0)
    assert np.array_equal(views.decimate_index(5, 10), np.arange(5))


def test_time_series_window_and_stance(profile):
    n = 3000
    mode = np.where((np.arange(n) // 100) % 2 == 0, 1, 2)
    tel = table(n, mode=mode)
    tel.columns["z_m"] = np.linspace(0.1, 0.2, n)
    s = views.time_series(tel, 2.0, 200)
    assert s["t"][-1] == 0.0 and s["t"][0] >= -2.0 - 1e-9
    assert len(s["t"]) <= 200
    assert s["z_m"][-1] == pytest.approx(0.2)
    i = np.searchsorted(tel.t, tel.t[-1] + s["t"])
    assert np.array_equal(s["stance"], (mode[i] == 1).astype(float))


def test_minmax_decimation_keeps_spikes_extremes_and_the_newest_sample():
    rng = np.random.default_rng(3)
    n, m = 2500, 441
    x = np.arange(n) / 500.0 - (n - 1) / 500.0
    y = rng.normal(0.0, 0.01, n)
    y[1234] = 5.0  # a one-sample spike: every-k-th-sample decimation would miss it
    y[777] = -4.0
    gap = np.full(n, np.nan)
    gap[2000:2003] = [1.0, -2.0, 0.5]  # mostly unknown (NaN) with a few values
    xd, out = views.minmax_decimate(x, {"y": y, "gap": gap}, m)
    assert len(xd) <= m and len(out["y"]) == len(xd)
    assert np.all(np.diff(xd) >= 0) and xd[-1] == x[-1]
    nb, step = views.minmax_buckets(n, m)
    assert xd[0] >= x[0] and xd[0] - x[0] < step / 500.0  # drops less than one bucket
    assert out["y"].max() == 5.0 and out["y"].min() == -4.0
    assert out["y"][-1] == y[-1] and out["gap"][-1] != out["gap"][-1]  # newest kept (NaN here)
    assert np.nanmax(out["gap"]) == 1.0 and np.nanmin(out["gap"]) == -2.0
    # each spike is drawn within one bucket of its true time
    for i, v in ((1234, 5.0), (777, -4.0)):
        j = int(np.flatnonzero(out["y"] == v)[0])
        assert abs(xd[j] - x[i]) <= step / 500.0
    # min before max when the min came first, and vice versa
    ramp = np.linspace(0.0, 1.0, n)
    _, r = views.minmax_decimate(x, {"r": ramp, "d": -ramp}, m)
    assert np.all(np.diff(r["r"]) >= 0) and np.all(np.diff(r["d"]) <= 0)
    # short windows pass through untouched
    x2, o2 = views.minmax_decimate(x[:100], {"y": y[:100]}, m)
    assert np.array_equal(x2, x[:100]) and np.array_equal(o2["y"], y[:100])


def test_time_series_shades_every_stance_however_short(profile):
    n = 2500
    mode = np.full(n, 2)
    mode[1500:1503] = 1  # a 6 ms stance: shorter than a bucket
    tel = table(n, mode=mode)
    s = views.time_series(tel, 5.0, 200)
    hit = np.flatnonzero(s["stance"] == 1.0)
    assert hit.size and s["stance"].sum() <= 2
    t_stance = tel.t[1500] - tel.t[-1]
    assert np.all(np.abs(s["t"][hit] - t_stance) <= 2 * 5.0 / 99)


def test_health_goes_stale_and_warns_on_heat(profile):
    tel = table(500, temp_hip_left_c=70.0, battery_v=24.5, faults=0, mode=1)
    newest = tel.meta.t0_unix + tel.t[-1]
    fresh = views.health_markdown(None, tel, profile, now=newest + 0.1)
    assert "STALE" not in fresh and "24.50 V" in fresh and "faults: **none**" in fresh
    assert "hip_left: 70 °C" in fresh
    stale = views.health_markdown(None, tel, profile, now=newest + 3.0)
    assert "STALE: no data for 3.0 s" in stale
    hot = table(500, current_tail_a_a=11.0)
    assert any("tail_a" in w and "A rms" in w for w in views.motor_warnings(hot))
    cool = table(500, current_tail_a_a=9.0, temp_tail_a_c=40.0)
    assert views.motor_warnings(cool) == []


def test_health_lists_drops_and_recording(profile):
    from jerboa_lab.ingest.accounting import BusStats, IdStats

    now = time.time()
    st = BusStats(
        frames_per_s=5000.0,
        bus_load_pct=42.0,
        bus_load_max_pct=50.0,
        per_id={256: IdStats(256, "Boom", last_t=now - 0.02, dropped=3)},
        recording_path="/tmp/x.mcap",
        recording_bytes=2_500_000,
    )
    md = views.health_markdown(st, table(10), profile, now=now)
    assert "5,000 frames/s" in md and "42.0 %" in md
    assert "| 0x100 | Boom | 3 | 20 ms |" in md
    assert "`/tmp/x.mcap` · 2.5 MB" in md


def test_before_after_statistics():
    rng = np.random.default_rng(1)
    n = 20
    df = pd.DataFrame(
        {
            "t_td": np.arange(n) * 0.25,
            "apex_z": np.r_[np.full(10, 0.11), np.full(10, 0.13)],
            "kappa": rng.normal(1.0, 0.02, n),
            "speed_mean": np.r_[np.full(10, 0.25), np.full(10, 0.32)],
            "a1_td": rng.normal(0, 1e-3, n),
            "a1_lo": rng.normal(0, 1e-3, n),
            "a2_td": rng.normal(0, 1e-3, n),
            "a2_lo": rng.normal(0, 1e-3, n),
            "valid": True,
        }
    )
    md = views.before_after(df, t_change=2.5, xdot_star=0.3)
    rows = {
        r.split("|")[1].strip(): [c.strip() for c in r.split("|")[2:-1]]
        for r in md.splitlines()[2:]
    }
    assert rows["before"][0] == "10" and rows["since change"][0] == "10"
    assert rows["before"][1] == "0.110" and rows["since change"][1] == "0.130"
    k_after = df["kappa"][10:]
    assert rows["since change"][2] == f"{k_after.mean():.3f} ± {k_after.std(ddof=0):.3f}"
    assert rows["before"][3] == "-0.050" and rows["since change"][3] == "+0.020"
    a2 = np.abs(df[["a2_td", "a2_lo"]][:10].to_numpy()).max()
    assert rows["before"][5] == f"{a2:.4f}"


# ------------------------------------------------------------------------------------- alarms
def test_alarms_name_each_condition_nobody_may_miss(profile):
    from jerboa_lab.ingest.accounting import BusStats
    from jerboa_lab.model.frames import Fault, Mode

    limit = profile.torque.motor_temp_limit_c
    ok = table(500, mode=Mode.FLIGHT, armed=1, faults=0, z_m=0.12, phi1_rad=0.1)
    now = ok.meta.t0_unix + ok.t[-1] + 0.05
    assert views.alarms(ok, profile, now=now) == []

    def one(tel, **kw):
        out = views.alarms(tel, profile, now=now, **kw)
        assert len(out) >= 1, out
        return " | ".join(out)

    stale = views.alarms(ok, profile, now=now + 1.95)
    assert stale == ["STALE — no data for 2.0 s (what is shown is old)"]
    assert "E-STOP latched" in one(ok, estop_latched=True)
    assert "Robot E-STOPPED" in one(table(500, mode=Mode.ESTOPPED, faults=0, z_m=0.12))
    fault = one(table(500, mode=Mode.FAULT, faults=int(Fault.TAIL_A), z_m=0.12))
    assert "FAULT (tail a)" in fault and "Driver/encoder fault: tail a" in fault
    hb = one(table(500, mode=Mode.IDLE, faults=int(Fault.HEARTBEAT_LOST), z_m=0.12))
    assert "heartbeat lost" in hb.lower() and "Driver" not in hb
    hot = one(table(500, mode=Mode.STANCE, faults=0, z_m=0.1, temp_tail_b_c=limit + 5))
    assert f"tail_b at {limit + 5:.0f} °C, past its {limit:.0f} °C limit" in hot
    at_limit = table(500, mode=Mode.STANCE, faults=0, z_m=0.1, temp_tail_b_c=limit)
    assert views.alarms(at_limit, profile, now=now) == []  # the limit itself is allowed
    # the robot on its boom cannot be below the ground, above the boom's reach, or upside down
    assert "below the ground" in one(table(500, mode=Mode.STANCE, faults=0, z_m=-1.05))
    reach = profile.boom.pivot_height_m + profile.boom.radius_m
    assert "above the boom's reach" in one(table(500, mode=1, faults=0, z_m=reach + 0.01))
    assert "pitched +1.50 rad" in one(table(500, mode=2, faults=0, z_m=0.1, phi1_rad=1.5))
    assert "Recording failed: OSError: disk full" in one(
        ok, stats=BusStats(recorder_error="OSError: disk full")
    )
    empty = table(0)
    assert views.alarms(empty, profile, now=now) == ["NO DATA from the robot"]
    assert views.alarms(empty, profile, now=now, expect_data=False) == []  # compare-only
    assert views.alarms(empty, profile, now=now, last_seen_unix=now - 3.0)[0].startswith(
        "STALE — no data for 3.0 s"
    )


def test_temperature_limits_come_from_the_profile(profile):
    import dataclasses

    warn, limit = views.temp_limits(profile)
    assert (warn, limit) == (profile.torque.motor_temp_warn_c, profile.torque.motor_temp_limit_c)
    cooler = dataclasses.replace(
        profile, torque=dataclasses.replace(profile.torque, motor_temp_limit_c=50.0)
    )
    tel = table(500, mode=1, faults=0, z_m=0.1, temp_hip_left_c=55.0)
    now = tel.meta.t0_unix + tel.t[-1]
    assert views.alarms(tel, profile, now=now) == []
    assert any("hip_left at 55 °C" in a for a in views.alarms(tel, cooler, now=now))


# ------------------------------------------------------------------------------------- health
def test_health_per_id_is_one_markdown_table_never_negative(profile):
    from jerboa_lab.ingest.accounting import BusStats, IdStats

    now = 5000.0
    st = BusStats(
        per_id={
            256: IdStats(256, "Boom", last_t=now + 0.015, dropped=0),  # stamped after "now"
            18: IdStats(18, "LabHeartbeat", last_t=now - 30.0, dropped=256),
            0x7FF: IdStats(0x7FF, None),
        }
    )
    md = views.health_markdown(st, table(10), profile, now=now)
    lines = md.splitlines()
    i = lines.index("| ID | message | drops | last seen |")
    rows = lines[i : i + 5]  # header, rule, three rows: consecutive lines make one table
    assert rows[1] == "|---|---|---|---|" and all(r.startswith("| 0x") for r in rows[2:])
    assert "| 0x100 | Boom | 0 | 0 ms |" in rows  # never "-15 ms"
    assert "| 0x012 | LabHeartbeat | — (sent here, paused on purpose) | 30 s |" in rows
    assert "| 0x7FF | ? | 0 | never |" in rows


def test_a_paused_heartbeat_is_not_counted_as_drops(profile):
    """A counter that resumes +1 after a 25.7 s pause reads as 256 lost frames to the counter
    arithmetic (it cannot tell a pause from a loss of 256 k frames); the lab's own messages are
    paused on purpose, so the accounting counts neither drops nor gaps for them and the Health
    table says why. A robot message's real loss still shows."""
    from jerboa_lab.ingest.accounting import FrameAccounting
    from jerboa_lab.model.frames import FrameBatch

    codec = profile.codec
    hb_id, boom_id = profile.frame_id("LabHeartbeat"), profile.frame_id("Boom")
    t_hb = np.r_[np.arange(20) * 0.1, 1.9 + 25.7 + np.arange(10) * 0.1]
    c_hb = np.arange(t_hb.size) % 256  # the counter goes on where it stopped
    t_boom = np.arange(1000) * 0.002
    keep = np.ones(t_boom.size, bool)
    keep[500:503] = False  # three Boom frames lost on the wire
    c_boom = (np.arange(t_boom.size) % 256)[keep]
    t_boom = t_boom[keep]
    hb = codec.batch(
        "LabHeartbeat", t_hb, codec.encode_raw("LabHeartbeat", t_hb.size, counter=c_hb)
    )
    boom = codec.batch("Boom", t_boom, codec.encode_raw("Boom", t_boom.size, counter=c_boom))
    acc = FrameAccounting(profile)
    both = FrameBatch.concat([hb, boom])
    acc.update(both.take(np.argsort(both.t, kind="stable")))
    st = acc.snapshot()
    hb_stats = st.per_id[hb_id]
    assert hb_stats.on_demand and not hb_stats.has_counter
    assert hb_stats.dropped == 0 and hb_stats.gaps == 0 and hb_stats.frames == t_hb.size
    assert st.per_id[boom_id].dropped == 3 and st.dropped == 3
    md = views.health_markdown(st, table(10), profile, now=float(t_hb[-1]) + 0.05)
    assert "| 0x012 | LabHeartbeat | — (sent here, paused on purpose) |" in md
    assert "| 0x100 | Boom | 3 |" in md
    assert views.lab_sent_messages(profile) == {"EStop", "Arm", "LabHeartbeat", "GainSet"}


def test_stride_table_says_why_a_stride_is_invalid():
    df = pd.DataFrame(
        {
            "stride": [41, 42],
            "t_td": [95.02, 95.25],
            "apex_z": [0.131, 0.128],
            "kappa": [1.01, 0.35],
            "valid": [True, False],
            "reason": ["", "long_flight+slip"],
        }
    )
    md = views.stride_table_markdown(df)
    lines = md.splitlines()
    assert lines[0] == "| stride | TD at (s) | apex z (m) | κ | valid |"
    assert lines[2] == "| 41 | 95.02 | 0.131 | 1.010 | yes |"
    assert lines[3] == "| 42 | 95.25 | 0.128 | 0.350 | no: flight too long, toe slipped |"
    assert views.reason_text("gap+fall") == "data gap, fall (long stance, hip low or pitched over)"
    assert views.reason_text("new_code") == "new code"  # an unknown code, still readable


def test_clock_shows_time_of_day_and_session_time_not_unix_seconds():
    import html
    import re

    unix = 1_766_523_602.125
    line = views.clock_text(unix, 12.345, 7, 23.4)
    visible, hidden = line.split("<span", 1)
    local = time.strftime("%H:%M:%S", time.localtime(unix))
    assert html.unescape(visible) == (
        f"Newest frame {local}.125 (t = 12.35 s) · page update 7 · 23 ms old when sent"
    )
    assert "1766523602" not in visible
    # the machine-readable line the benchmarks and browser tests parse, visually hidden
    assert 'aria-hidden="true"' in hidden and "clip-path:inset(50%)" in hidden
    assert re.search(
        r"newest frame: (\d+\.\d+) \(unix s\) · page update (\d+) · (\d+) ms old", hidden
    ).groups() == ("1766523602.125", "7", "23")
