"""The Foxglove-native channels, read back with the ``mcap`` package's decoders (protobuf through
mcap-protobuf-support's DecoderFactory, JSON through ``json``) and checked against the app's own
telemetry table, stride analysis and the dashboard's drawing geometry.

The log under test is a simulated planar run with lab control frames added (a GainSet, an
E-STOP, an Arm), written as a candump log and converted with ``convert --foxglove``: the path an
existing CAN log takes.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.exports import foxglove as fx

T_GAIN, T_ESTOP, T_ARM = 1.0, 2.2, 0.5  # s after the first frame


def _read_all(path: Path) -> dict[str, list[tuple[int, object]]]:
    """topic -> [(log_time_ns, decoded message)] of every Foxglove channel, via the mcap package."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out: dict[str, list[tuple[int, object]]] = defaultdict(list)
    factory = DecoderFactory()
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            if not channel.topic.startswith(fx.PREFIX):
                continue
            if channel.message_encoding == "json":
                out[channel.topic].append((message.log_time, json.loads(message.data)))
            else:
                dec = factory.decoder_for(channel.message_encoding, schema)
                assert dec is not None, channel.topic
                out[channel.topic].append((message.log_time, dec(message.data)))
    return out


@pytest.fixture(scope="module")
def converted(tmp_path_factory, profile):
    """(CAN log path, converted MCAP path, decoded Foxglove channels, telemetry, analysis)."""
    from jerboa_lab.analysis.strides import analyze
    from jerboa_lab.cli import main
    from jerboa_lab.ingest import load
    from jerboa_lab.ingest.canlog import write_log
    from jerboa_lab.model.frames import ESTOP_MAGIC, FrameBatch
    from jerboa_lab.sim2d.canbus import BusOptions, FrameGenerator, SensorNoise, TickBlock
    from jerboa_lab.sim2d.headless import simulate

    tmp = tmp_path_factory.mktemp("foxglove")
    run = simulate(profile, "planar", duration_s=3.0, seed=3)
    frames = FrameGenerator(
        profile, "planar", options=BusOptions(noise=SensorNoise(), seed=3)
    ).frames(TickBlock.from_simrun(run), gains=run.gains)
    t0 = float(frames.t.min())
    c = profile.codec
    k_p = profile.gains["k_p"]
    extra = [
        c.batch("GainSet", [t0 + T_GAIN], c.encode("GainSet", 1, param=k_p.id, seq=1, value=0.3)),
        c.batch("EStop", [t0 + T_ESTOP], c.encode("EStop", 1, magic=ESTOP_MAGIC, reason=2)),
        c.batch("Arm", [t0 + T_ARM], c.encode("Arm", 1, arm=1, seq=2)),
    ]
    frames = FrameBatch.concat([frames, *extra]).sorted_by_time()
    log_path = tmp / "run.log"
    write_log(log_path, frames)
    out = tmp / "run.mcap"
    assert main(["convert", str(log_path), "--foxglove", "-o", str(out), "--no-progress"]) == 0
    tel = load(log_path)
    return log_path, out, _read_all(out), tel, analyze(tel, profile), t0


def _col(msgs: list, name: str) -> np.ndarray:
    return np.array([getattr(m, name) for _, m in msgs], dtype=float)


def test_every_channel_is_in_the_file_with_its_official_schema(converted):
    from mcap.reader import make_reader

    _, out, ch, tel, an, _ = converted
    assert set(ch) == set(fx.channel_specs())
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {
        summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id]
        for c in summary.channels
    }
    assert schemas[fx.LOG_TOPIC].name == "foxglove.Log"
    assert schemas[fx.TF_TOPIC].name == "foxglove.FrameTransforms"
    assert schemas[fx.SCENE_TOPIC].name == "foxglove.SceneUpdate"
    assert schemas[fx.EVENTS_TOPIC].name == "foxglove.Event"
    assert len(ch[fx.TELEMETRY_TOPIC]) == len(tel)
    assert len(ch[fx.STRIDES_TOPIC]) == len(an.table) > 5


def test_telemetry_channel_is_the_telemetry_table_bit_for_bit(converted, profile):
    from jerboa_lab.model.telemetry import COLUMNS
    from jerboa_lab.webui.views import leg_length

    _, _, ch, tel, _, _ = converted
    msgs = ch[fx.TELEMETRY_TOPIC]
    t_ns = np.array([t for t, _ in msgs])
    want_ns = np.round((tel.meta.t0_unix + tel.t) * 1e9).astype(np.int64)
    assert np.array_equal(t_ns, want_ns)  # one message per row, at the row's absolute time
    for c in COLUMNS:
        got = _col(msgs, c.name)
        assert np.array_equal(got, tel[c.name].astype(float), equal_nan=True), c.name
    theta_s = _col(msgs, "theta_s_rad")
    assert np.array_equal(theta_s, tel["theta1_rad"] + tel["phi1_rad"], equal_nan=True)
    L = _col(msgs, "leg_length_m")
    rho_l = profile.robot.leg_length_m
    known = np.isfinite(tel["z_m"]) & np.isfinite(theta_s)
    assert known.mean() > 0.95 and np.isnan(L[~known]).all()  # unknown stays unknown
    want = [
        leg_length(z, th, rho_l) for z, th in zip(tel["z_m"][known], theta_s[known], strict=True)
    ]
    np.testing.assert_allclose(L[known], want, rtol=0, atol=1e-15)
    assert (rho_l - L[known] > 0.005).any() and np.isclose(L, rho_l).any()  # shorter in stance
    assert np.array_equal(_col(msgs, "t_unix_s"), tel.meta.t0_unix + tel.t)


def test_template_channel_is_the_analysis_series(converted, profile):
    from jerboa_lab.analysis.coords import attitude, leg_frame

    _, _, ch, tel, an, _ = converted
    msgs = ch[fx.TEMPLATE_TOPIC]
    assert len(msgs) == len(tel)
    s = an.series
    for name in ("chi_m", "x1_m", "x2_m", "phase_rad"):
        assert np.array_equal(_col(msgs, name), s[name], equal_nan=True), name
    assert np.array_equal(_col(msgs, "stance").astype(bool), s["stance"])
    w_tan, w_rad = leg_frame(tel["xdot_mps"], tel["zdot_mps"], tel["theta1_rad"] + tel["phi1_rad"])
    assert np.array_equal(_col(msgs, "w_tan_mps"), w_tan, equal_nan=True)
    assert np.array_equal(_col(msgs, "w_rad_mps"), w_rad, equal_nan=True)
    a1, a2 = attitude(tel["phi1_rad"], tel["phi2_rad"], an.m2)
    assert np.array_equal(_col(msgs, "a1_kgm2rad"), a1, equal_nan=True)
    # in stance the leg shortens then lengthens: chi > 0 somewhere, and chi is NaN in flight
    chi = _col(msgs, "chi_m")
    assert np.nanmax(chi) > 0.005 and np.isnan(chi[~s["stance"]]).all()


def test_strides_channel_is_the_stride_table(converted):
    _, _, ch, tel, an, _ = converted
    table = an.table
    msgs = ch[fx.STRIDES_TOPIC]
    t0 = tel.meta.t0_unix
    for (t_ns, d), (_, row) in zip(msgs, table.iterrows(), strict=True):
        # sent when the stride is complete; the last one, cut by the end of the log (no next
        # touchdown), at its liftoff
        t_sent = next(row[k] for k in ("t_next_td", "t_lo", "t_td") if np.isfinite(row[k]))
        assert t_ns == round((t0 + t_sent) * 1e9)
        assert d["stride"] == row["stride"]
        assert d["valid"] == bool(row["valid"]) and d["reason"] == row["reason"]
        for k in (
            "t_td",
            "t_lo",
            "w_tan",
            "w_rad",
            "kappa",
            "a1_td",
            "a2_td",
            "apex_z",
            "gain_k_p",
        ):
            v = row[k]
            assert (d[k] is None and not np.isfinite(v)) or d[k] == float(v), k
        assert d["t_td_unix_s"] == t0 + row["t_td"]
    kappa = np.array([d["kappa"] for _, d in msgs if d["valid"]])
    assert kappa.size > 5 and np.all((kappa > 0.5) & (kappa < 2.5))  # a hopping robot's gain


def test_log_and_events_carry_gains_estop_arm_and_robot_state(converted, profile):
    from foxglove import messages as fm

    from jerboa_lab.ingest import read_frames

    log_path, _, ch, tel, _, _ = converted
    frames, _ = read_frames(log_path)  # the log's own times (candump keeps microseconds)

    def sent_at(name: str) -> int:
        (i,) = np.flatnonzero(frames.arb_id == profile.frame_id(name))
        return round(float(frames.t[i]) * 1e9)

    logs = ch[fx.LOG_TOPIC]
    by_text = {m.message: (t, m) for t, m in logs}
    t, m = by_text["GainSet k_p = 0.3"]
    assert t == sent_at("GainSet") and m.level == fm.LogLevel.Info.value and m.name == "gains"
    t, m = by_text["E-STOP (reason 2)"]
    assert t == sent_at("EStop") and m.level == fm.LogLevel.Error.value
    t, m = by_text["Arm command"]
    assert t == sent_at("Arm") and m.name == "arm"
    # the robot's own state: armed from the start (ControllerState.armed), reported once
    armed = [(t, m) for t, m in logs if m.message == "robot reports armed"]
    i0 = int(np.flatnonzero(tel["armed"] >= 0)[0])
    assert [t for t, _ in armed] == [round((tel.meta.t0_unix + tel.t[i0]) * 1e9)]
    assert all(m.timestamp.seconds * 10**9 + m.timestamp.nanos == t for t, m in logs)
    events = ch[fx.EVENTS_TOPIC]
    assert [t for t, _ in events] == [t for t, _ in logs]
    kv = {
        p.key: p.value
        for p in events[[m.message for _, m in logs].index("GainSet k_p = 0.3")][1].metadata
    }
    assert (
        kv["kind"] == "GainSet" and kv["gain"] == "k_p" and float(kv["value"]) == pytest.approx(0.3)
    )


def _rotate(q, v) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    u = np.array([x, y, z])
    v = np.asarray(v, float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


class _Pose:
    """A frame's pose in the parent: rotation (quaternion) then translation."""

    def __init__(self, q=None, t=(0.0, 0.0, 0.0), parent=None):
        self.q, self.t, self.parent = q, np.asarray(t, float), parent

    def to_world(self, p) -> np.ndarray:
        p = np.asarray(p, float)
        p = (_rotate(self.q, p) if self.q is not None else p) + self.t
        return self.parent.to_world(p) if self.parent else p


def test_transforms_put_the_robot_where_the_telemetry_and_dashboard_say(converted, profile):
    """Compose world > boom > body > leg > toe and body > tail; compare with the telemetry's
    hip position (x as arc length, z) and the dashboard's sagittal drawing of toe and tail."""
    from jerboa_lab.webui.views import robot_drawing

    _, _, ch, tel, _, _ = converted
    tfs = ch[fx.TF_TOPIC]
    assert len(tfs) == pytest.approx(tel.duration_s * fx.DEFAULT_SCENE_RATE_HZ, abs=2)
    R = profile.boom.radius_m
    t_abs = tel.meta.t0_unix + tel.t
    checked = 0
    for t_ns, msg in tfs[::5]:
        i = int(np.argmin(np.abs(t_abs * 1e9 - t_ns)))
        frames: dict[str, _Pose] = {"world": _Pose()}
        for tr in msg.transforms:
            v = tr.translation
            frames[tr.child_frame_id] = _Pose(
                tr.rotation, (v.x, v.y, v.z), frames[tr.parent_frame_id]
            )
        assert set(frames) == set(fx.FRAMES)
        hip = frames["body"].to_world((0, 0, 0))
        assert hip[2] == pytest.approx(tel["z_m"][i], abs=1e-9)
        r = math.hypot(hip[0], hip[1])
        # x_m is the per-frame arc length R cos(elev) yaw, interpolated; the transforms use the
        # interpolated yaw and elevation: the two differ by second-order interpolation terms
        # (nanometres), 1e-6 m is still 400x finer than one count of the yaw encoder
        assert r * math.atan2(hip[1], hip[0]) == pytest.approx(tel["x_m"][i], abs=1e-6)
        assert r == pytest.approx(R * math.cos(tel["elevation_rad"][i]), abs=1e-12)
        fwd = frames["body"].to_world((1, 0, 0)) - hip  # the body's nose, pitched by phi1
        heading = np.array([-hip[1], hip[0], 0.0]) / r  # direction of increasing yaw (+x)
        assert math.atan2(fwd[2], fwd @ heading) == pytest.approx(tel["phi1_rad"][i], abs=1e-9)
        row = {k: float(tel[k][i]) for k in ("z_m", "theta1_rad", "phi1_rad", "phi2_rad")}
        d = robot_drawing(row, profile)
        toe = frames["toe"].to_world((0, 0, 0)) - hip
        assert toe @ heading == pytest.approx(d.toe[0], abs=1e-9)
        assert hip[2] + toe[2] == pytest.approx(d.toe[1], abs=1e-9)
        tip = frames["tail"].to_world((-profile.robot.tail_length_m, 0, 0)) - hip
        assert tip @ heading == pytest.approx(d.tail_tip[0], abs=1e-9)
        assert hip[2] + tip[2] == pytest.approx(d.tail_tip[1], abs=1e-9)
        checked += 1
    assert checked > 15


def test_scene_draws_the_leg_at_its_length_and_the_static_parts_once_a_second(converted, profile):
    _, _, ch, tel, _, _ = converted
    tfs = {t: m for t, m in ch[fx.TF_TOPIC]}
    full = 0
    for t_ns, upd in ch[fx.SCENE_TOPIC]:
        ents = {e.id: e for e in upd.entities}
        leg = ents["leg"].lines[0].points[1]
        toe_tf = next(tr for tr in tfs[t_ns].transforms if tr.child_frame_id == "toe")
        assert leg.z == toe_tf.translation.z < 0  # the line ends at the toe frame
        assert {e.frame_id for e in upd.entities} <= set(fx.FRAMES)
        if "body" in ents:
            full += 1
            assert {"ground", "post", "tail"} <= set(ents)
            assert ents["tail"].spheres[0].pose.position.x == -profile.robot.tail_length_m
    assert full == pytest.approx(tel.duration_s, abs=1.01)


def test_recording_reads_back_unchanged_and_skips_the_view_channels(converted):
    from jerboa_lab.ingest import load
    from jerboa_lab.ingest.mcap import read_recording

    log_path, out, _, tel, _, _ = converted
    again = load(out)
    for k, v in tel.columns.items():
        assert np.array_equal(again[k], v, equal_nan=True), k
    rec = read_recording(out)
    assert not any(t.startswith(fx.PREFIX) for t in rec.json_topics)
    assert not rec.problems


def test_live_feed_sends_what_the_export_writes(converted, profile):
    """The live feed, seeing the table grow 0.25 s at a time, sends the same telemetry,
    transforms and scene bytes as the whole-file export, and the same strides once settled."""
    from jerboa_lab.exports.foxglove_live import FoxgloveLive

    _, _, _, tel, _, _ = converted

    class Growing:
        n = 0

        def telemetry_window(self, seconds):
            return tel.slice(max(0, self.n - int(round(seconds * tel.meta.rate_hz))), self.n)

    src = Growing()
    live = FoxgloveLive(profile, src)
    sent: list = []
    live.add_sink(sent.extend)
    for n in range(125, len(tel) + 125, 125):
        src.n = min(n, len(tel))
        live.poll()
    live.stop()  # the session ends: a last poll sends everything that is final
    exp = fx.RecordingExport(tel, profile)
    written: list = []
    exp.write_until(written.append)

    def by(msgs, topic):
        return {m.log_time_ns: m.data for m in msgs if m.channel.topic == topic}

    for topic in (fx.TELEMETRY_TOPIC, fx.TF_TOPIC, fx.SCENE_TOPIC):
        assert by(sent, topic) == by(written, topic), topic
    tmpl_live, tmpl_all = by(sent, fx.TEMPLATE_TOPIC), by(written, fx.TEMPLATE_TOPIC)
    t = tel.t  # all rows but the first window's lead-in
    assert len(tmpl_live) == np.count_nonzero(t > t[0] + live.settle_s)
    assert all(tmpl_all[t] == d for t, d in tmpl_live.items())
    rows = {
        round(json.loads(d)["t_td"], 9): json.loads(d)
        for d in by(written, fx.STRIDES_TOPIC).values()
    }
    live_rows = [json.loads(d) for d in by(sent, fx.STRIDES_TOPIC).values()]
    assert len(live_rows) >= len(rows) - 4  # the first and last strides of a window never settle
    assert [r["stride"] for r in live_rows] == list(range(len(live_rows)))
    for r in live_rows:
        ref = rows[round(r["t_td"], 9)]
        for k in ("t_lo", "t_next_td", "kappa", "w_rad", "w_tan", "apex_z"):
            assert r[k] == pytest.approx(ref[k], rel=1e-9, abs=1e-12), k


def test_recorder_writes_view_messages_into_the_recording(tmp_path, profile, converted):
    from mcap.reader import make_reader

    from jerboa_lab.ingest import read_frames
    from jerboa_lab.ingest.recorder import Recorder

    log_path, _, _, tel, _, _ = converted
    frames, _ = read_frames(log_path)
    build = fx.FoxgloveChannels(profile)
    msgs = build.telemetry(tel, np.arange(0, 50)) + build.robot(tel, 0, 100)
    path = tmp_path / "live.mcap"
    rec = Recorder(path, profile).start()
    rec.submit(frames.take(slice(0, 5000)))
    rec.submit_messages(msgs)
    rec.close()
    assert rec.error is None and rec.messages_written == len(msgs)
    with open(path, "rb") as f:
        got = [
            (c.topic, m.log_time, m.data)
            for _, c, m in make_reader(f).iter_messages(topics=list(build.specs))
        ]
    assert sorted(got) == sorted((m.channel.topic, m.log_time_ns, m.data) for m in msgs)


def test_layout_file_is_the_generated_one_and_plots_existing_fields():
    from google.protobuf import descriptor_pb2

    from jerboa_lab.exports.foxglove_layout import app_layout, layout_json, plotted_paths

    root = Path(__file__).resolve().parents[2]
    assert (root / "docs" / "foxglove-layout.json").read_text() == layout_json()
    specs = fx.channel_specs()

    def fields(topic: str) -> set[str]:
        s = specs[topic]
        if s.schema_encoding == "jsonschema":
            return set(json.loads(s.schema_data)["properties"])
        fds = descriptor_pb2.FileDescriptorSet.FromString(s.schema_data)
        return {f.name for f in fds.file[-1].message_type[0].field}

    for topic, name in plotted_paths():
        assert name in fields(topic), (topic, name)
    cfg = app_layout()["configById"]
    kinds = {k.split("!")[0] for k in cfg}
    assert {"3D", "Plot", "RosOut", "RawMessages", "Tab"} <= kinds
    plot_values = [p["value"] for k, c in cfg.items() if k.startswith("Plot!") for p in c["paths"]]
    assert plot_values == [f"{t}.{f}" for t, f in plotted_paths()]
    log_cfg = next(c for k, c in cfg.items() if k.startswith("RosOut!"))
    assert log_cfg["topicToRender"] == fx.LOG_TOPIC


def test_convert_foxglove_needs_an_mcap_output(converted, tmp_path, capsys):
    from jerboa_lab.cli import main

    log_path = converted[0]
    assert main(["convert", str(log_path), "--foxglove", "-o", str(tmp_path / "x.csv")]) == 1
    assert "--foxglove" in capsys.readouterr().err


def test_live_feed_loses_nothing_on_late_polls_or_a_drifting_time_origin(converted, profile):
    """A stalled feed (2.2 s of data between polls, more than the 1 s it reads by default... or
    a fast replay) still sends every row once; a source whose ``t0_unix`` moves at each read
    (a replay at speed != 1) does not move the channels' times."""
    import copy

    from jerboa_lab.exports.foxglove_live import FoxgloveLive

    _, _, _, tel, _, _ = converted

    class Stalling:
        n = 0
        reads = 0

        def telemetry_window(self, seconds):
            self.reads += 1
            part = tel.slice(max(0, self.n - int(round(seconds * tel.meta.rate_hz))), self.n)
            part.meta = copy.copy(tel.meta)
            part.meta.t0_unix = tel.meta.t0_unix + 0.37 * self.reads  # re-anchored every read
            return part

    src = Stalling()
    live = FoxgloveLive(profile, src, analysis_window_s=1.0)  # reads 1 s: each poll is late
    sent: list = []
    live.add_sink(sent.extend)
    for n in range(1100, len(tel) + 1100, 1100):
        src.n = min(n, len(tel))
        live.poll()
    live.stop()
    ref = tel.slice(0)  # the table on the origin of the feed's first read
    ref.meta = copy.copy(tel.meta)
    ref.meta.t0_unix = tel.meta.t0_unix + 0.37
    written: list = []
    fx.RecordingExport(ref, profile).write_until(written.append)
    got = [m for m in sent if m.channel.topic == fx.TELEMETRY_TOPIC]
    want = [m for m in written if m.channel.topic == fx.TELEMETRY_TOPIC]
    assert got == want  # every row once, in order, bytes and times on the first origin
    tmpl = [m for m in sent if m.channel.topic == fx.TEMPLATE_TOPIC]
    assert len(tmpl) == np.count_nonzero(tel.t > tel.t[0] + live.settle_s)
