"""A Jerboa Lab session as a ROS 2 bag (one MCAP file, ``ros2msg`` schemas, CDR messages).

What a ROS 2 lab expects to find in a bag of this robot:

================================  ===================================  ============================
topic                             type                                 one message per
================================  ===================================  ============================
``/jerboa/can/frames``            ``can_msgs/msg/Frame``               CAN frame (every one, lossless)
``/jerboa/joint_states``          ``sensor_msgs/msg/JointState``       telemetry row (SI, radians)
``/jerboa/hip_pose``              ``geometry_msgs/msg/PoseStamped``    telemetry row
================================  ===================================  ============================

The frames are the lossless source (``jerboa-lab convert bag.mcap -o x.mcap`` rebuilds the
recording from them); the other topics are the calibrated telemetry of
:mod:`jerboa_lab.model.telemetry` in standard message types, so PlotJuggler, Foxglove and
``ros2 bag`` show them without any Jerboa message package.

Serialisation and the message definitions come from ``rosbags`` (a maintained pure-Python CDR
and rosbag2 library): the schemas are ``typestore.generate_msgdef`` of its ROS 2 Humble store,
the messages ``typestore.serialize_cdr``. ``can_msgs/msg/Frame`` (ros-industrial ros_canopen) and
``can_msgs/msg/FdFrame`` (ros2_socketcan's FD layout) are registered from their ``.msg`` text.
The MCAP container is written by the ``mcap`` package's ``Writer``.

Frames (REP 103: x forward, y left, z up): ``hip_pose`` is the hip in the ``sagittal`` frame,
the boom's path unrolled (position ``(x_m, 0, z_m)``); its orientation is the body pitch phi1, a
rotation about -y (docs/conventions.md: angles are CCW seen from the robot's right side, phi1 > 0
nose up). Joint names and what they carry are in :data:`JOINTS`. A value that is unknown at a
row (a gap in its frames) is NaN in the message, as ROS does for unknown joint values.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.ingest.mcap.decoders.cdr import FRAME_MSG
from jerboa_lab.model.frames import FrameBatch, FrameFlags

FRAMES_TOPIC = "/jerboa/can/frames"
JOINTS_TOPIC = "/jerboa/joint_states"
POSE_TOPIC = "/jerboa/hip_pose"
POSE_FRAME = "sagittal"

FRAME_TYPE = "can_msgs/msg/Frame"
FDFRAME_TYPE = "can_msgs/msg/FdFrame"

FDFRAME_MSG = """\
std_msgs/Header header
uint32 id
bool is_extended
bool is_error
uint8 len
uint8[] data
"""
"""The CAN FD frame of ros2_socketcan (``ros2_socketcan_msgs/msg/FdFrame``): ``len`` data bytes."""

JOINTS: tuple[tuple[str, str, str | None, str | None], ...] = (
    # joint name, position column, velocity column, effort column (None: NaN)
    ("boom_yaw", "yaw_rad", None, None),
    ("boom_elevation", "elevation_rad", None, None),
    ("body_pitch", "phi1_rad", "phi1dot_radps", None),
    ("leg", "theta1_rad", "theta1dot_radps", "tau_hip_nm"),
    ("tail", "phi2_rad", "phi2dot_radps", "tau_tail_nm"),
    ("tail_yaw", "tail_yaw_rad", None, None),
    ("hip_left", "pos_hip_left_rad", "vel_hip_left_radps", None),
    ("hip_right", "pos_hip_right_rad", "vel_hip_right_radps", None),
    ("tail_a", "pos_tail_a_rad", "vel_tail_a_radps", None),
    ("tail_b", "pos_tail_b_rad", "vel_tail_b_radps", None),
)
"""``/jerboa/joint_states``: names and the telemetry columns behind position (rad), velocity
(rad/s) and effort (N*m, the measured joint torque where the telemetry has one)."""


@lru_cache(maxsize=1)
def typestore() -> Any:
    """rosbags' ROS 2 Humble type store plus the two CAN frame types."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(FRAME_MSG, FRAME_TYPE))
    types.update(get_types_from_msg(FDFRAME_MSG, FDFRAME_TYPE))
    ts.register(types)
    return ts


def _stamp(ts: Any, t: float) -> Any:
    sec = int(np.floor(t))
    nsec = min(int(round((t - sec) * 1e9)), 999_999_999)
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def _ns(t: float) -> int:
    sec = int(np.floor(t))
    return sec * 1_000_000_000 + min(int(round((t - sec) * 1e9)), 999_999_999)


class Ros2McapWriter:
    """An MCAP file with ``ros2`` profile: register a topic by ROS type, write messages."""

    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None):
        from mcap.writer import CompressionType, Writer

        from jerboa_lab import __version__

        self.ts = typestore()
        self._fh = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._w = Writer(self._fh, compression=CompressionType.ZSTD)
        self._w.start(profile="ros2", library=f"jerboa-lab {__version__} (rosbags CDR)")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        if metadata:
            self._w.add_metadata("jerboa", {str(k): str(v) for k, v in metadata.items()})

    def topic(self, topic: str, msgtype: str) -> None:
        """Register ``topic`` carrying ``msgtype`` (its schema: rosbags' generated msgdef)."""
        sid = self._schemas.get(msgtype)
        if sid is None:
            text, _ = self.ts.generate_msgdef(msgtype, ros_version=2)
            sid = self._w.register_schema(msgtype, "ros2msg", text.encode())
            self._schemas[msgtype] = sid
        cid = self._w.register_channel(topic, "cdr", sid)
        self._channels[topic] = (cid, msgtype)

    def write(self, topic: str, msg: Any, t: float) -> None:
        """One message, log and publish time ``t`` (unix s)."""
        cid, msgtype = self._channels[topic]
        ns = _ns(t)
        self._w.add_message(cid, ns, bytes(self.ts.serialize_cdr(msg, msgtype)), ns)

    def close(self) -> None:
        self._w.finish()
        self._fh.close()

    def __enter__(self) -> Ros2McapWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def frame_msgs(
    ts: Any, frames: FrameBatch, frame_id: str = "can0", fd: bool = False
) -> Iterator[Any]:
    """``can_msgs/msg/Frame`` (or ``FdFrame``) objects of ``frames``, in order."""
    T = ts.types
    Header, Msg = T["std_msgs/msg/Header"], T[FDFRAME_TYPE if fd else FRAME_TYPE]
    fl = frames.flags
    for i in range(len(frames)):
        f = int(fl[i])
        h = Header(stamp=_stamp(ts, float(frames.t[i])), frame_id=frame_id)
        dlc = int(frames.dlc[i])
        if fd:
            yield Msg(
                header=h,
                id=int(frames.arb_id[i]),
                is_extended=bool(f & FrameFlags.EXTENDED),
                is_error=bool(f & FrameFlags.ERROR),
                len=dlc,
                data=np.ascontiguousarray(frames.data[i, :dlc], dtype=np.uint8),
            )
            continue
        yield Msg(
            header=h,
            id=int(frames.arb_id[i]),
            is_rtr=bool(f & FrameFlags.REMOTE),
            is_extended=bool(f & FrameFlags.EXTENDED),
            is_error=bool(f & FrameFlags.ERROR),
            dlc=dlc,
            data=np.ascontiguousarray(frames.data[i], dtype=np.uint8),
        )


def _col(tel: Any, name: str | None, n: int) -> np.ndarray:
    if name is None or name not in tel.columns:
        return np.full(n, np.nan)
    return np.asarray(tel.columns[name], np.float64)


def telemetry_msgs(ts: Any, tel: Any) -> Iterator[tuple[float, Any, Any]]:
    """Per telemetry row: (unix time, JointState, PoseStamped)."""
    T = ts.types
    Header, JointState = T["std_msgs/msg/Header"], T["sensor_msgs/msg/JointState"]
    Pose, PoseStamped = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/PoseStamped"]
    Point, Quat = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    n = len(tel)
    names = [j[0] for j in JOINTS]
    pos = np.stack([_col(tel, j[1], n) for j in JOINTS], axis=1)
    vel = np.stack([_col(tel, j[2], n) for j in JOINTS], axis=1)
    eff = np.stack([_col(tel, j[3], n) for j in JOINTS], axis=1)
    x, z, phi1 = _col(tel, "x_m", n), _col(tel, "z_m", n), _col(tel, "phi1_rad", n)
    t = tel.meta.t0_unix + np.asarray(tel.t, np.float64)
    for i in range(n):
        stamp = _stamp(ts, float(t[i]))
        js = JointState(
            header=Header(stamp=stamp, frame_id=""),
            name=names,
            position=pos[i].copy(),
            velocity=vel[i].copy(),
            effort=eff[i].copy(),
        )
        half = 0.5 * float(phi1[i])
        ps = PoseStamped(
            header=Header(stamp=stamp, frame_id=POSE_FRAME),
            pose=Pose(
                position=Point(x=float(x[i]), y=0.0, z=float(z[i])),
                orientation=Quat(x=0.0, y=-np.sin(half), z=0.0, w=np.cos(half)),
            ),
        )
        yield float(t[i]), js, ps


@dataclass
class Ros2Written:
    frames: int
    rows: int


def write_ros2(
    out: str | Path,
    frames: FrameBatch,
    tel: Any | None,
    *,
    metadata: dict[str, str] | None = None,
    frame_id: str = "can0",
    progress: bool = False,
) -> Ros2Written:
    """Write the bag: every frame, then (if ``tel``) the telemetry topics, in time order.

    Messages are interleaved by time (frames and telemetry rows merged), as a recorder would
    have written them, so a player streams the file in order.
    """
    from tqdm import tqdm

    frames = frames.sorted_by_time()
    n_rows = len(tel) if tel is not None else 0
    with Ros2McapWriter(out, metadata) as w:
        ts = w.ts
        w.topic(FRAMES_TOPIC, FRAME_TYPE)
        rows: Iterator[tuple[float, Any, Any]] = iter(())
        if n_rows:
            w.topic(JOINTS_TOPIC, "sensor_msgs/msg/JointState")
            w.topic(POSE_TOPIC, "geometry_msgs/msg/PoseStamped")
            rows = telemetry_msgs(ts, tel)
        nxt = next(rows, None)
        with tqdm(
            total=len(frames) + n_rows,
            unit="msg",
            unit_scale=True,
            desc=f"writing {Path(out).name}",
            disable=not progress,
            file=sys.stderr,
            delay=1.0,
        ) as bar:
            for ft, msg in zip(frames.t.tolist(), frame_msgs(ts, frames, frame_id), strict=True):
                while nxt is not None and nxt[0] < ft:
                    w.write(JOINTS_TOPIC, nxt[1], nxt[0])
                    w.write(POSE_TOPIC, nxt[2], nxt[0])
                    nxt = next(rows, None)
                    bar.update()
                w.write(FRAMES_TOPIC, msg, ft)
                bar.update()
            while nxt is not None:
                w.write(JOINTS_TOPIC, nxt[1], nxt[0])
                w.write(POSE_TOPIC, nxt[2], nxt[0])
                nxt = next(rows, None)
                bar.update()
    return Ros2Written(len(frames), n_rows)
