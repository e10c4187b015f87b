"""ROS 2 bag export benchmark: what writing ``convert --ros2`` costs, and where.

A simulated planar run (default 10 s: about 51k CAN frames and 5,000 telemetry rows) is written
with :func:`jerboa_lab.exports.ros2.write_ros2`; beside it, per message type, the cost of
building the rosbags message objects and of ``typestore.serialize_cdr`` alone, and the same
frames serialised by ``mcap_ros2``'s own serializer (``mcap_ros2.writer``, dict messages) as
the reference among the maintained libraries. Figures are CPU seconds per second of recording
(how much slower or faster than real time the export runs).

    python bench/bench_ros2.py
    python bench/bench_ros2.py --seconds 30
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Result, machine, sim_recording  # noqa: E402


def run(seconds: float = 10.0) -> list[Result]:
    import jerboa_lab
    from jerboa_lab.exports import ros2
    from jerboa_lab.ingest import read_frames

    src = sim_recording("planar", seconds, "ros2")
    frames, _ = read_frames(src)
    frames = frames.sorted_by_time()
    tel = jerboa_lab.load(src)
    ts = ros2.typestore()
    out = Path(tempfile.mkdtemp()) / "bag.mcap"

    t = time.process_time()
    ros2.write_ros2(out, frames, tel)
    total = time.process_time() - t

    t = time.process_time()
    msgs = list(ros2.frame_msgs(ts, frames))
    build_f = time.process_time() - t
    t = time.process_time()
    for m in msgs:
        ts.serialize_cdr(m, ros2.FRAME_TYPE)
    ser_f = time.process_time() - t
    t = time.process_time()
    rows = list(ros2.telemetry_msgs(ts, tel))
    build_t = time.process_time() - t
    t = time.process_time()
    for _, js, ps in rows:
        ts.serialize_cdr(js, "sensor_msgs/msg/JointState")
        ts.serialize_cdr(ps, "geometry_msgs/msg/PoseStamped")
    ser_t = time.process_time() - t

    from mcap_ros2.writer import Writer as Ros2Writer

    text, _ = ts.generate_msgdef(ros2.FRAME_TYPE, ros_version=2)
    w = Ros2Writer(io.BytesIO())
    schema = w.register_msgdef(ros2.FRAME_TYPE, text)
    t = time.process_time()
    for i in range(len(frames)):
        sec = int(frames.t[i])
        w.write_message(
            "/f",
            schema,
            {"header": {"stamp": {"sec": sec, "nanosec": int((frames.t[i] - sec) * 1e9)},
                        "frame_id": "can0"},
             "id": int(frames.arb_id[i]), "is_rtr": False, "is_extended": False,
             "is_error": False, "dlc": int(frames.dlc[i]), "data": bytes(frames.data[i])},
            log_time=0,
        )  # fmt: skip
    ref_f = time.process_time() - t
    w.finish()
    n_f, n_t = len(frames), len(tel)
    note = f"{n_f} frames + {n_t} rows x 2 messages, {seconds:.0f} s of recording"
    per = 1e6
    return [
        Result(
            "ros2 bag: write_ros2, CPU s per s of recording",
            total / seconds,
            "s/s",
            note=note,
            target="< 1 (faster than real time)",
            passed=total / seconds < 1.0,
        ),  # fmt: skip
        Result("ros2: can_msgs/Frame build objects", build_f / n_f * per, "us/msg"),
        Result(
            "ros2: can_msgs/Frame rosbags serialize_cdr",
            ser_f / n_f * per,
            "us/msg",
            reference=ref_f / n_f * per,
            reference_name="mcap_ros2 Writer.write_message: serialise + write, dict messages",
        ),  # fmt: skip
        Result("ros2: JointState+PoseStamped build", build_t / n_t * per, "us/row"),
        Result("ros2: JointState+PoseStamped serialize_cdr", ser_t / n_t * per, "us/row"),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    print(machine())
    for r in run(a.seconds):
        ref = f"  (reference {r.reference:.4g}: {r.reference_name})" if r.reference else ""
        print(f"{r.name}: {r.ours:.4g} {r.unit}{ref}  {r.note}")


if __name__ == "__main__":
    main()
