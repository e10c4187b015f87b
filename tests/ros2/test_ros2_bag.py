"""``convert --ros2``: a ROS 2 bag that rosbags and mcap-ros2-support read, equal to the source.

Frames must come back bit-exact (id, dlc, data, flags; time to the nanosecond), the telemetry
topics must carry jerboa_lab's own calibrated values, and the bag must read back through
``jerboa_lab.load`` to the same telemetry. An FdFrame bag (ros2_socketcan's CAN FD layout) is
read through ``jerboa_lab.load`` too.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import jerboa_lab
from jerboa_lab.cli import main
from jerboa_lab.exports import ros2
from jerboa_lab.ingest import read_frames
from jerboa_lab.model.frames import FrameBatch, FrameFlags

pytestmark = pytest.mark.slow
T0 = 1_765_000_000.0


@pytest.fixture(scope="module")
def rec(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("ros2")
    run = d / "run.mcap"
    argv = ["sim", "--body", "planar", "--duration", "2", "--seed", "3", "--start-time", str(T0)]
    assert main([*argv, "--no-progress", "-o", str(run)]) == 0
    bag = d / "bag.mcap"
    assert main(["convert", str(run), "--ros2", "--no-progress", "-o", str(bag)]) == 0
    return {"run": run, "bag": bag, "dir": d}


def _stamp(h) -> float:
    return h.stamp.sec + 1e-9 * h.stamp.nanosec


def test_rosbags_reads_frames_and_telemetry_equal_to_the_source(rec) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    frames, _ = read_frames(rec["run"])
    frames = frames.sorted_by_time()
    tel = jerboa_lab.load(rec["run"])
    got: dict[str, list] = {}
    # a plain Humble store: can_msgs/msg/Frame is known only from the bag's own schema
    with AnyReader([rec["bag"]], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        for c, _t, raw in r.messages():
            got.setdefault(c.topic, []).append(r.deserialize(raw, c.msgtype))
    assert types == {
        ros2.FRAMES_TOPIC: "can_msgs/msg/Frame",
        ros2.JOINTS_TOPIC: "sensor_msgs/msg/JointState",
        ros2.POSE_TOPIC: "geometry_msgs/msg/PoseStamped",
    }
    fm = got[ros2.FRAMES_TOPIC]
    assert len(fm) == len(frames)
    np.testing.assert_array_equal([m.id for m in fm], frames.arb_id)
    np.testing.assert_array_equal([m.dlc for m in fm], frames.dlc)
    np.testing.assert_array_equal(np.stack([m.data for m in fm]), frames.data)
    fl = np.array(
        [
            (FrameFlags.EXTENDED if m.is_extended else 0)
            | (FrameFlags.ERROR if m.is_error else 0)
            | (FrameFlags.REMOTE if m.is_rtr else 0)
            for m in fm
        ]
    )
    np.testing.assert_array_equal(fl, frames.flags)
    assert np.max(np.abs(np.array([_stamp(m.header) for m in fm]) - frames.t)) < 1e-6

    js, ps = got[ros2.JOINTS_TOPIC], got[ros2.POSE_TOPIC]
    assert len(js) == len(ps) == len(tel)
    assert list(js[0].name) == [j[0] for j in ros2.JOINTS]
    t = np.array([_stamp(m.header) for m in js])
    assert np.max(np.abs(t - (tel.meta.t0_unix + tel.t))) < 1e-6
    pos = np.stack([m.position for m in js])
    vel = np.stack([m.velocity for m in js])
    eff = np.stack([m.effort for m in js])
    for k, (_name, p, v, e) in enumerate(ros2.JOINTS):
        np.testing.assert_array_equal(pos[:, k], tel[p])
        np.testing.assert_array_equal(vel[:, k], tel[v] if v else np.full(len(tel), np.nan))
        np.testing.assert_array_equal(eff[:, k], tel[e] if e else np.full(len(tel), np.nan))
    assert np.isfinite(pos[:, 3]).mean() > 0.9  # the leg angle is mostly known
    np.testing.assert_array_equal([m.pose.position.x for m in ps], tel["x_m"])
    np.testing.assert_array_equal([m.pose.position.z for m in ps], tel["z_m"])
    phi1 = np.array([-2.0 * math.atan2(m.pose.orientation.y, m.pose.orientation.w) for m in ps])
    np.testing.assert_allclose(phi1, tel["phi1_rad"], atol=1e-12, equal_nan=True)
    assert {m.header.frame_id for m in ps} == {ros2.POSE_FRAME}


def test_mcap_ros2_decoder_reads_the_bag(rec) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    frames, _ = read_frames(rec["run"])
    frames = frames.sorted_by_time()
    tel = jerboa_lab.load(rec["run"])
    ids, data, leg, x = [], [], [], []
    with rec["bag"].open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, ch, _msg, m in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and ch.message_encoding == "cdr"
            if ch.topic == ros2.FRAMES_TOPIC:
                ids.append(m.id)
                data.append(bytes(m.data))
            elif ch.topic == ros2.JOINTS_TOPIC:
                leg.append(m.position[3])
            else:
                x.append(m.pose.position.x)
    np.testing.assert_array_equal(ids, frames.arb_id)
    assert data == [bytes(r) for r in frames.data]
    np.testing.assert_array_equal(leg, tel["theta1_rad"])
    np.testing.assert_array_equal(x, tel["x_m"])


def _same_telemetry(a, b) -> None:
    assert len(a) == len(b) > 0
    for k in ("x_m", "z_m", "phi1_rad", "theta1_rad", "phi2_rad", "mode", "valid", "gain_k_p"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_bag_reads_back_through_load_and_from_a_can_log(rec) -> None:
    tel = jerboa_lab.load(rec["run"])
    _same_telemetry(jerboa_lab.load(rec["bag"]), tel)
    log, bag2 = rec["dir"] / "run.log", rec["dir"] / "from_log.mcap"
    assert main(["convert", str(rec["run"]), "--no-progress", "-o", str(log)]) == 0
    assert main(["convert", str(log), "--ros2", "--no-progress", "-o", str(bag2)]) == 0
    # a candump log carries no session metadata: compare with the log's own telemetry
    t_log = jerboa_lab.load(log)
    t_bag = jerboa_lab.load(bag2)
    _same_telemetry(t_bag, t_log)
    # candump keeps microseconds: the same robot states, timed to 1 us
    np.testing.assert_allclose(t_bag["x_m"], tel["x_m"], atol=1e-6, equal_nan=True)


def test_convert_ros2_keeps_the_overwrite_rule(rec, capsys) -> None:
    assert main(["convert", str(rec["run"]), "--ros2", "-o", str(rec["bag"])]) == 1
    assert "--force" in capsys.readouterr().err
    assert main(["convert", str(rec["run"]), "--ros2", "-o", str(rec["dir"] / "x.csv")]) == 1


def test_fdframe_bag_reads_through_load(rec) -> None:
    frames, _ = read_frames(rec["run"])
    frames = frames.sorted_by_time()
    bag = rec["dir"] / "fd.mcap"
    with ros2.Ros2McapWriter(bag) as w:
        w.topic("/from_can_bus_fd", ros2.FDFRAME_TYPE)
        for t, m in zip(frames.t.tolist(), ros2.frame_msgs(w.ts, frames, fd=True), strict=True):
            w.write("/from_can_bus_fd", m, t)
        Fd = w.ts.types[ros2.FDFRAME_TYPE]
        hdr = w.ts.types["std_msgs/msg/Header"]
        big = Fd(
            header=hdr(stamp=ros2._stamp(w.ts, float(frames.t[-1])), frame_id="can0"),
            id=0x7FF, is_extended=False, is_error=False, len=12,
            data=np.arange(12, dtype=np.uint8),
        )  # fmt: skip
        w.write("/from_can_bus_fd", big, float(frames.t[-1]))
    back, info = read_frames(bag)
    assert len(back) == len(frames)
    np.testing.assert_array_equal(back.arb_id, frames.arb_id)
    np.testing.assert_array_equal(back.data, frames.data)
    np.testing.assert_array_equal(back.dlc, frames.dlc)
    assert any("more than 8 data bytes" in p for p in info.problems)
    tel = jerboa_lab.load(bag)
    ref = jerboa_lab.load(rec["run"])
    for k in ("x_m", "z_m", "theta1_rad", "phi2_rad", "mode", "valid"):
        np.testing.assert_array_equal(tel[k], ref[k], err_msg=k)
    assert isinstance(back, FrameBatch)
