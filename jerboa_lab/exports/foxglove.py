"""The Foxglove-native channels of a Jerboa Lab session: telemetry, template coordinates, strides,
the experiment log, and the robot as transforms and 3D primitives.

Why these encodings: Foxglove plots any field of a protobuf or JSON message. The 500 Hz channels
(telemetry, template coordinates) are protobuf whose schema is generated from the app's own
column contract (units in the field names, as everywhere in Jerboa Lab) with fixed-width fields,
so a block of rows encodes as one numpy structured array, exactly (NaN stays NaN): formatting
JSON text for 85 floats x 500 rows/s cost a tenth of a core. The one-per-stride channel is JSON
with a jsonschema (readable, nullable). What Foxglove's panels interpret (the Log panel, the 3D
panel, events) uses the official Foxglove schemas from the maintained ``foxglove-sdk``, which
also serialises those messages: nothing here copies a Foxglove schema by hand. The raw frame blocks stay the lossless source of truth; these
channels are a view of them, rebuilt at any time by ``jerboa-lab convert IN --foxglove``.

Channels (all under :data:`PREFIX`, which the recording reader skips without decompressing):

==========================  ======================  ==========================================
topic                       schema                  one message per
==========================  ======================  ==========================================
``telemetry``               ``jerboa.Telemetry``    telemetry row (``rate_hz``, default full)
``template``                ``jerboa.Template``     telemetry row: w (leg frame), chi, x, a
``strides``                 ``jerboa.Stride``       stride, at its next touchdown: its table row
``log``                     ``foxglove.Log``        gain set/ack, arm/disarm, e-stop, fault, trial
``events``                  ``foxglove.Event``      the same entries, as Foxglove events
``tf``                      ``foxglove.FrameTransforms``  scene tick (30 Hz): world>boom>body>leg>toe, tail
``scene``                   ``foxglove.SceneUpdate``  scene tick: ground, post, boom, body, leg, tail
==========================  ======================  ==========================================

Frames (x forward, y left, z up; every joint angle of docs/conventions.md, CCW seen from the
robot's right side, is a rotation about -y): ``world`` has its origin on the ground under the boom
pivot; ``boom`` turns with the boom yaw about z at the pivot height, its x axis along the boom arm;
``body`` sits at the hip (``R cos(elev), 0, z - h_pivot`` in ``boom``), facing along the boom's
+y (the direction of increasing yaw, i.e. +x of the telemetry), pitched by phi1; ``leg`` is
rotated by theta1 from ``body`` (so its -z axis points along the absolute leg angle theta_s);
``toe`` is the leg length down ``leg``'s -z; ``tail`` is rotated by phi2 from ``body``, the tail
pointing along its -x.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from jerboa_lab.model.frames import AckStatus, Fault, Mode
from jerboa_lab.model.telemetry import COLUMNS, Telemetry

PREFIX = "/jerboa/foxglove/"
TELEMETRY_TOPIC = PREFIX + "telemetry"
TEMPLATE_TOPIC = PREFIX + "template"
STRIDES_TOPIC = PREFIX + "strides"
LOG_TOPIC = PREFIX + "log"
EVENTS_TOPIC = PREFIX + "events"
TF_TOPIC = PREFIX + "tf"
SCENE_TOPIC = PREFIX + "scene"

DEFAULT_SCENE_RATE_HZ = (
    30.0  # video rate is plenty for the 3D panel; the telemetry keeps the full rate
)
FRAMES = ("world", "boom", "body", "leg", "toe", "tail")

# Fields of the telemetry channel beyond the telemetry table's columns (derived, SI).
DERIVED_TELEMETRY: tuple[tuple[str, str, str], ...] = (
    ("t_unix_s", "s", "absolute time of the sample (Unix seconds)"),
    ("theta_s_rad", "rad", "absolute leg angle theta1 + phi1 (0 straight down, + toe ahead)"),
    ("leg_length_m", "m", "hip-to-toe length: rest length in flight, z / cos(theta_s) when "
     "the toe would be below ground (as the dashboard draws it); NaN when unknown"),
    ("tail_abs_rad", "rad", "absolute tail angle phi1 + phi2 (0 straight aft)"),
)  # fmt: skip

TEMPLATE_FIELDS: tuple[tuple[str, str, str, str], ...] = (
    ("t_s", "s", "number", "time from session start"),
    ("w_tan_mps", "m/s", "number", "hip velocity in the leg frame, tangential: v . (cos b, sin b)"),
    ("w_rad_mps", "m/s", "number", "hip velocity in the leg frame, radial (rate of leg length)"),
    ("chi_m", "m", "number", "leg compression rho_l - z / cos(theta_s) in stance, null in flight"),
    ("x1_m", "m", "number", "vertical template state x1 = chi (stance)"),
    ("x2_m", "m", "number", "vertical template state x2 = chidot / omega (stance)"),
    ("phase_rad", "rad", "number", "vertical phase atan2(x1, x2) (stance)"),
    ("a1_kgm2rad", "kg*m^2*rad", "number", "attitude a1 = (i_b + i_t) phi1 + i_t phi2 (pitch)"),
    ("a2_kgm2rad", "kg*m^2*rad", "number", "attitude a2 = i_t (phi1 + phi2) (shape)"),
    ("stance", "", "boolean", "the toe is on the ground (segmentation)"),
)


class ChannelSpec(NamedTuple):
    """One MCAP / Foxglove WebSocket channel: topic, schema and message encoding."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str


class Message(NamedTuple):
    """One message of a channel: what the recorder and the WebSocket server are handed."""

    channel: ChannelSpec
    log_time_ns: int
    data: bytes


@dataclass(frozen=True)
class LogEntry:
    """One experiment-log entry, written as a ``foxglove.Log`` and a ``foxglove.Event``."""

    t_unix: float
    level: str  # "info" | "warning" | "error"
    name: str  # gains, arm, estop, faults, mode, trial, note
    message: str
    data: Mapping[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------- schemas


def _jsonschema(title: str, desc: str, props: Mapping[str, dict[str, Any]]) -> bytes:
    return json.dumps(
        {"title": title, "description": desc, "type": "object", "properties": dict(props)}
    ).encode()


def _prop(kind: str, unit: str, doc: str) -> dict[str, Any]:
    types = {"number": ["number", "null"], "integer": ["integer", "null"], "boolean": "boolean"}
    d: dict[str, Any] = {"type": types.get(kind, kind), "description": doc}
    if unit:
        d["description"] = f"{doc} [{unit}]"
    return d


_KIND = {"float64": "number", "bool": "boolean"}


def telemetry_fields() -> list[tuple[str, str, str, str]]:
    """(name, unit, json kind, description) of every field of the telemetry channel."""
    out = [(c.name, c.unit, _KIND.get(c.dtype, "integer"), c.doc) for c in COLUMNS]
    out += [(n, u, "number", d) for n, u, d in DERIVED_TELEMETRY]
    return out


def _stride_props() -> dict[str, dict[str, Any]]:
    from jerboa_lab.analysis.strides import TABLE_ORDER

    text = {"file", "body", "reason", "events", "trial"}
    boolean = {"valid", "near_singular"}
    integer = {"stride", "trial_index"}
    props = {}
    for k in TABLE_ORDER:
        kind = (
            "string"
            if k in text
            else "boolean"
            if k in boolean
            else "integer"
            if k in integer
            else "number"
        )
        props[k] = _prop(kind, "", f"stride table column {k} (docs/strides.md)")
    props["t_td_unix_s"] = _prop("number", "s", "touchdown, absolute (Unix seconds)")
    return props


def channel_specs() -> dict[str, ChannelSpec]:
    """Every Foxglove-native channel, by topic, in a fixed order."""
    from foxglove import messages as fm

    def official(topic: str, cls: Any) -> ChannelSpec:
        s = cls.get_schema()
        return ChannelSpec(topic, s.name, s.encoding, bytes(s.data), "protobuf")

    tel = proto_schema("jerboa.Telemetry", [(n, k) for n, _, k, _ in telemetry_fields()])
    tmpl = proto_schema("jerboa.Template", [(n, k) for n, _, k, _ in TEMPLATE_FIELDS])
    strides = _jsonschema(
        "jerboa.Stride",
        "One row of the stride table (docs/strides.md), sent at the stride's next touchdown",
        _stride_props(),
    )
    specs = [
        ChannelSpec(TELEMETRY_TOPIC, "jerboa.Telemetry", "protobuf", tel, "protobuf"),
        ChannelSpec(TEMPLATE_TOPIC, "jerboa.Template", "protobuf", tmpl, "protobuf"),
        ChannelSpec(STRIDES_TOPIC, "jerboa.Stride", "jsonschema", strides, "json"),
        official(LOG_TOPIC, fm.Log),
        official(EVENTS_TOPIC, fm.Event),
        official(TF_TOPIC, fm.FrameTransforms),
        official(SCENE_TOPIC, fm.SceneUpdate),
    ]
    return {s.topic: s for s in specs}


# ------------------------------------------------------------------------------------- rows


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _json_value(v: Any) -> Any:
    """A plain JSON value: numpy scalars unwrapped, NaN/inf -> None."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def bin_rows(t_s: np.ndarray, rate_hz: float | None, step_s: float) -> np.ndarray:
    """Indices of the first row of each ``1/rate_hz`` bin of time (all rows if rate is None).

    Stateless in the row's own time (the previous row is ``step_s`` earlier), so a live feed that
    sees the table in pieces selects exactly the rows a whole-file export selects.
    """
    if rate_hz is None or rate_hz * step_s >= 1.0 - 1e-9:
        return np.arange(t_s.size)
    k = np.floor(t_s * rate_hz + 1e-6)
    k_prev = np.floor((t_s - step_s) * rate_hz + 1e-6)
    return np.flatnonzero(k != k_prev)


def leg_length(z: np.ndarray, theta_s: np.ndarray, rho_l: float) -> np.ndarray:
    """Vectorised :func:`jerboa_lab.webui.views.leg_length` (the dashboard's drawing rule: the
    rest length in flight, ``z / cos(theta_s)`` when the toe would be below ground), NaN where
    the height or the leg angle is unknown (a gap) instead of a made-up length."""
    c = np.cos(theta_s)
    with np.errstate(invalid="ignore", divide="ignore"):
        L = np.where(c > 1e-3, np.clip(z / c, 0.0, rho_l), rho_l)
    return np.where(np.isfinite(z) & np.isfinite(theta_s), L, np.nan)


_PB_TYPES = {  # json kind -> (protobuf field type, wire type, numpy value dtype)
    "number": ("TYPE_DOUBLE", 1, "<f8"),
    "integer": ("TYPE_SFIXED64", 1, "<i8"),
    "boolean": ("TYPE_BOOL", 0, "u1"),
}


def proto_schema(full_name: str, fields: Sequence[tuple[str, str]]) -> bytes:
    """A FileDescriptorSet of one flat proto3 message, generated from a column contract.

    Field ``i`` (1-based) is column ``i``: double for floats (NaN where unknown), sfixed64 for
    integers (-1 where unknown), bool. Fixed-width types, so rows encode without per-row code.
    """
    from google.protobuf import descriptor_pb2 as d

    package, name = full_name.rsplit(".", 1)
    fds = d.FileDescriptorSet()
    f = fds.file.add(name=f"{package}/{name}.proto", package=package, syntax="proto3")
    m = f.message_type.add(name=name)
    for i, (fname, kind) in enumerate(fields, 1):
        m.field.add(
            name=fname,
            number=i,
            json_name=fname,
            label=d.FieldDescriptorProto.LABEL_OPTIONAL,
            type=getattr(d.FieldDescriptorProto, _PB_TYPES[kind][0]),
        )
    return fds.SerializeToString()


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


class _ProtoRows:
    """Protobuf messages of :func:`proto_schema`'s message, one per row, vectorised.

    Every field is written (also zero values, which proto3 parsers accept), each as its tag and
    a fixed-width value, so a row is one record of a packed numpy structured array: encoding a
    block of rows is a few column copies and one ``tobytes``, exact to the bit.
    """

    def __init__(self, fields: Sequence[tuple[str, str]]):
        self.fields = list(fields)
        names, formats, tags = [], [], []
        for i, (_, kind) in enumerate(self.fields, 1):
            tag = _varint(i << 3 | _PB_TYPES[kind][1])
            names += [f"t{i}", f"v{i}"]
            formats += [f"V{len(tag)}", _PB_TYPES[kind][2]]
            tags.append(tag)
        self.dtype = np.dtype({"names": names, "formats": formats})
        self._blank = np.zeros(1, self.dtype)
        for i, tag in enumerate(tags, 1):
            self._blank[f"t{i}"] = np.void(tag)

    def encode(self, cols: Mapping[str, np.ndarray], rows: np.ndarray) -> list[bytes]:
        arr = np.repeat(self._blank, len(rows))
        for i, (name, _) in enumerate(self.fields, 1):
            arr[f"v{i}"] = cols[name][rows]
        buf = arr.tobytes()
        sz = self.dtype.itemsize
        return [buf[j : j + sz] for j in range(0, len(buf), sz)]


# ------------------------------------------------------------------------------------- geometry


def _q_about_minus_y(a: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x, y, z, w) of a rotation by ``a`` about -y (a CCW angle seen from the right side)."""
    h = 0.5 * a
    z = np.zeros_like(a)
    return z, -np.sin(h), z, np.cos(h)


def _qmul(p: tuple[np.ndarray, ...], q: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    px, py, pz, pw = p
    qx, qy, qz, qw = q
    return (
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
        pw * qw - px * qx - py * qy - pz * qz,
    )


def robot_pose(cols: Mapping[str, np.ndarray], profile: Any) -> dict[str, np.ndarray]:
    """Per-row frame transforms (translations and quaternions) and drawing sizes, vectorised."""
    R = profile.boom.radius_m
    yaw, elev = cols["yaw_rad"], cols["elevation_rad"]
    phi1, th1, phi2 = cols["phi1_rad"], cols["theta1_rad"], cols["phi2_rad"]
    z0 = np.zeros_like(yaw)
    h = 0.5 * yaw
    q_boom = (z0, z0, np.sin(h), np.cos(h))
    s = math.sqrt(0.5)
    face = (z0, z0, z0 + s, z0 + s)  # body x along the boom's +y
    q_body = _qmul(face, _q_about_minus_y(phi1))
    return {
        "boom_t": np.stack([z0, z0, z0 + profile.boom.pivot_height_m]),
        "boom_q": np.stack(q_boom),
        # the hip at the telemetry's own height (z_m, as the dashboard draws it) on the boom arm
        "body_t": np.stack([R * np.cos(elev), z0, cols["z_m"] - profile.boom.pivot_height_m]),
        "body_q": np.stack(q_body),
        "leg_q": np.stack(_q_about_minus_y(th1)),
        "tail_q": np.stack(_q_about_minus_y(phi2)),
        "leg_len": leg_length(cols["z_m"], th1 + phi1, profile.robot.leg_length_m),
        "elev": elev,
    }


# ------------------------------------------------------------------------------------- builder


class FoxgloveChannels:
    """Builds the messages of every Foxglove-native channel from telemetry rows and strides.

    ``rate_hz``: telemetry/template message rate (None: every row, the telemetry's own rate);
    ``scene_rate_hz``: transforms and 3D scene rate. ``m2``: the attitude inertia matrix used for
    a (the stride analysis's, which honours the session's tail mass; default the profile's).
    """

    def __init__(
        self,
        profile: Any,
        *,
        rate_hz: float | None = None,
        scene_rate_hz: float = DEFAULT_SCENE_RATE_HZ,
        m2: np.ndarray | None = None,
    ):
        if rate_hz is not None and not rate_hz > 0:
            raise ValueError("the Foxglove telemetry rate must be positive")
        if not scene_rate_hz > 0:
            raise ValueError("the Foxglove scene rate must be positive")
        self.profile = profile
        self.rate_hz = rate_hz
        self.scene_rate_hz = float(scene_rate_hz)
        self.m2 = np.asarray(profile.robot.m2 if m2 is None else m2, np.float64)
        self.specs = channel_specs()
        self._consts: dict[str, Any] | None = None
        self._tel = _ProtoRows([(n, k) for n, _, k, _ in telemetry_fields()])
        self._tmpl = _ProtoRows([(n, k) for n, _, k, _ in TEMPLATE_FIELDS])

    # ---------------------------------------------------------------- per-row channels
    def rows(self, tel: Telemetry, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Row indices in [start, stop) sent on the telemetry/template channels."""
        t = tel.t[start:stop]
        return start + bin_rows(t, self.rate_hz, 1.0 / tel.meta.rate_hz)

    def telemetry_columns(self, tel: Telemetry) -> dict[str, np.ndarray]:
        """The telemetry channel's columns: the table's plus the derived ones."""
        c = tel.columns
        out = dict(c)
        out["t_unix_s"] = tel.meta.t0_unix + c["t_s"]
        out["theta_s_rad"] = c["theta1_rad"] + c["phi1_rad"]
        out["leg_length_m"] = leg_length(
            c["z_m"], out["theta_s_rad"], self.profile.robot.leg_length_m
        )
        out["tail_abs_rad"] = c["phi1_rad"] + c["phi2_rad"]
        return out

    def template_columns(
        self, tel: Telemetry, series: Mapping[str, np.ndarray]
    ) -> dict[str, np.ndarray]:
        """The template channel's columns from the stride analysis's per-sample series."""
        from jerboa_lab.analysis.coords import attitude, leg_frame

        c = tel.columns
        theta_s = c["theta1_rad"] + c["phi1_rad"]
        w_tan, w_rad = leg_frame(c["xdot_mps"], c["zdot_mps"], theta_s)
        a1, a2 = attitude(c["phi1_rad"], c["phi2_rad"], self.m2)
        return {
            "t_s": c["t_s"],
            "w_tan_mps": w_tan,
            "w_rad_mps": w_rad,
            "chi_m": series["chi_m"],
            "x1_m": series["x1_m"],
            "x2_m": series["x2_m"],
            "phase_rad": series["phase_rad"],
            "a1_kgm2rad": a1,
            "a2_kgm2rad": a2,
            "stance": series["stance"],
        }

    def telemetry(
        self, tel: Telemetry, rows: np.ndarray, cols: Mapping[str, np.ndarray] | None = None
    ) -> list[Message]:
        cols = self.telemetry_columns(tel) if cols is None else cols
        spec = self.specs[TELEMETRY_TOPIC]
        t_ns = (cols["t_unix_s"][rows] * 1e9).round().astype(np.int64).tolist()
        return [
            Message(spec, t, d) for t, d in zip(t_ns, self._tel.encode(cols, rows), strict=True)
        ]

    def template(
        self, tel: Telemetry, rows: np.ndarray, cols: Mapping[str, np.ndarray]
    ) -> list[Message]:
        spec = self.specs[TEMPLATE_TOPIC]
        t_ns = ((tel.meta.t0_unix + tel.t[rows]) * 1e9).round().astype(np.int64).tolist()
        return [
            Message(spec, t, d) for t, d in zip(t_ns, self._tmpl.encode(cols, rows), strict=True)
        ]

    def robot(self, tel: Telemetry, start: int = 0, stop: int | None = None) -> list[Message]:
        """Transforms and the 3D scene at the scene rate, for rows whose kinematics are known."""
        from foxglove import messages as fm

        t = tel.t[start:stop]
        sel = start + bin_rows(t, self.scene_rate_hz, 1.0 / tel.meta.rate_hz)
        valid = tel.columns["valid"][sel].astype(bool)
        sel = sel[valid]
        if not sel.size:
            return []
        cols = {
            k: tel.columns[k][sel]
            for k in (
                "yaw_rad",
                "elevation_rad",
                "phi1_rad",
                "theta1_rad",
                "phi2_rad",
                "z_m",
                "mode",
            )
        }
        pose = robot_pose(cols, self.profile)
        t_abs = (tel.meta.t0_unix + tel.t[sel]).tolist()
        R = self.profile.boom.radius_m
        rho_t = self.profile.robot.tail_length_m
        tf_spec, sc_spec = self.specs[TF_TOPIC], self.specs[SCENE_TOPIC]
        V, Q = fm.Vector3, fm.Quaternion
        out: list[Message] = []
        bt, bq, ht, hq = (pose[k].T.tolist() for k in ("boom_t", "boom_q", "body_t", "body_q"))
        lq, tq = pose["leg_q"].T.tolist(), pose["tail_q"].T.tolist()
        L = pose["leg_len"].tolist()
        elev = pose["elev"].tolist()
        stance = (cols["mode"] == Mode.STANCE).tolist()
        full = np.isin(sel, start + bin_rows(t, 1.0, 1.0 / tel.meta.rate_hz)).tolist()
        for i, ta in enumerate(t_abs):
            ts = fm.Timestamp.from_epoch_secs(ta)

            def tf(
                parent: str, child: str, tr: Sequence[float], q: Sequence[float], ts: Any = ts
            ) -> Any:
                return fm.FrameTransform(
                    timestamp=ts,
                    parent_frame_id=parent,
                    child_frame_id=child,
                    translation=V(x=tr[0], y=tr[1], z=tr[2]),
                    rotation=Q(x=q[0], y=q[1], z=q[2], w=q[3]),
                )

            ident = (0.0, 0.0, 0.0, 1.0)
            tfs = fm.FrameTransforms(
                transforms=[
                    tf("world", "boom", bt[i], bq[i]),
                    tf("boom", "body", ht[i], hq[i]),
                    tf("body", "leg", (0.0, 0.0, 0.0), lq[i]),
                    tf("leg", "toe", (0.0, 0.0, -L[i]), ident),
                    tf("body", "tail", (0.0, 0.0, 0.0), tq[i]),
                ]
            )
            n = _ns(ta)
            out.append(Message(tf_spec, n, tfs.encode()))
            out.append(
                Message(
                    sc_spec,
                    n,
                    self._scene(fm, ts, R, elev[i], L[i], rho_t, stance[i], full[i]).encode(),
                )
            )
        return out

    def _scene(
        self,
        fm: Any,
        ts: Any,
        R: float,
        elev: float,
        L: float,
        rho_t: float,
        stance: bool,
        full: bool,
    ) -> Any:
        """The robot's primitives; the ones that never change only when ``full`` (once a second:
        entities persist until replaced, so a late viewer has them within a second)."""
        V, C, P = fm.Vector3, fm.Color, fm.Point3

        def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
            return fm.Pose(position=V(x=x, y=y, z=z), orientation=fm.Quaternion(w=1.0))

        def ent(frame: str, eid: str, **prims: Any) -> Any:
            return fm.SceneEntity(timestamp=ts, frame_id=frame, id=eid, frame_locked=True, **prims)

        def seg(b: tuple[float, float, float]) -> list[Any]:
            return [P(x=0.0, y=0.0, z=0.0), P(x=b[0], y=b[1], z=b[2])]

        k = self._consts
        if k is None:  # the immutable parts, built once (most of the cost is object creation)
            k = self._consts = {
                "pose0": pose(),
                "p0": P(x=0.0, y=0.0, z=0.0),
                "steel": C(r=0.3, g=0.35, b=0.4, a=1.0),
                "stance": C(r=0.85, g=0.1, b=0.1, a=1.0),
                "flight": C(r=0.2, g=0.2, b=0.2, a=1.0),
                "toe_size": V(x=0.02, y=0.02, z=0.02),
            }
        p0, steel = k["pose0"], k["steel"]
        hip = P(x=R * math.cos(elev), y=0.0, z=R * math.sin(elev))
        toe = P(x=0.0, y=0.0, z=-L)
        ents = [
            ent("boom", "boom", lines=[fm.LinePrimitive(pose=p0, thickness=0.01, points=[k["p0"], hip], color=steel)]),
            ent("leg", "leg", lines=[fm.LinePrimitive(pose=p0, thickness=0.012, points=[k["p0"], toe], color=steel)]),
            ent("toe", "toe", spheres=[fm.SpherePrimitive(pose=p0, size=k["toe_size"], color=k["stance" if stance else "flight"])]),
        ]  # fmt: skip
        if full:
            h = self.profile.boom.pivot_height_m
            grey, ground = C(r=0.55, g=0.55, b=0.55, a=1.0), C(r=0.85, g=0.85, b=0.8, a=1.0)
            body_c, tail_c = C(r=0.15, g=0.4, b=0.8, a=1.0), C(r=0.9, g=0.55, b=0.1, a=1.0)
            ents += [
                ent("world", "ground", cylinders=[fm.CylinderPrimitive(pose=pose(z=-0.001), size=V(x=2.4 * R, y=2.4 * R, z=0.002), bottom_scale=1.0, top_scale=1.0, color=ground)]),
                ent("world", "post", cylinders=[fm.CylinderPrimitive(pose=pose(z=h / 2), size=V(x=0.04, y=0.04, z=h), bottom_scale=1.0, top_scale=1.0, color=grey)]),
                ent("body", "body", cubes=[fm.CubePrimitive(pose=pose(z=0.03), size=V(x=0.21, y=0.08, z=0.10), color=body_c)]),
                ent("tail", "tail", lines=[fm.LinePrimitive(pose=pose(), thickness=0.008, points=seg((-rho_t, 0.0, 0.0)), color=tail_c)], spheres=[fm.SpherePrimitive(pose=pose(x=-rho_t), size=V(x=0.04, y=0.04, z=0.04), color=tail_c)]),
            ]  # fmt: skip
        return fm.SceneUpdate(entities=ents)

    # ---------------------------------------------------------------- strides and log
    def strides(
        self,
        arrays: Mapping[str, np.ndarray],
        t0_unix: float,
        *,
        file: str = "",
        rows: Iterable[int] | None = None,
        renumber_from: int | None = None,
    ) -> list[Message]:
        """One message per stride table row (``StrideAnalysis.arrays``, the columns of
        ``StrideAnalysis.table`` without pandas), at its next touchdown (else LO, else TD)."""
        from jerboa_lab.analysis.strides import TABLE_ORDER

        spec = self.specs[STRIDES_TOPIC]
        keys = [k for k in TABLE_ORDER if k in arrays]
        idx = range(len(arrays["stride"])) if rows is None else rows
        out = []
        for j, i in enumerate(idx):
            d = {k: _json_value(arrays[k][i]) for k in keys}
            d = {"file": file, **d} if "file" in TABLE_ORDER else d
            if renumber_from is not None:
                d["stride"] = renumber_from + j
            d["t_td_unix_s"] = None if d.get("t_td") is None else t0_unix + d["t_td"]
            t_rel = next((d[k] for k in ("t_next_td", "t_lo", "t_td") if d.get(k) is not None), 0.0)
            out.append(Message(spec, _ns(t0_unix + t_rel), json.dumps(d).encode()))
        return out

    def log(self, entries: Iterable[LogEntry]) -> list[Message]:
        """Each entry as a ``foxglove.Log`` and as a ``foxglove.Event`` (instantaneous)."""
        from foxglove import messages as fm

        levels = {
            "info": fm.LogLevel.Info,
            "warning": fm.LogLevel.Warning,
            "error": fm.LogLevel.Error,
        }
        log_spec, ev_spec = self.specs[LOG_TOPIC], self.specs[EVENTS_TOPIC]
        out = []
        for e in entries:
            ts = fm.Timestamp.from_epoch_secs(e.t_unix)
            n = _ns(e.t_unix)
            out.append(
                Message(
                    log_spec,
                    n,
                    fm.Log(
                        timestamp=ts, level=levels[e.level], message=e.message, name=e.name
                    ).encode(),
                )
            )
            meta = [
                fm.KeyValuePair(key="name", value=e.name),
                fm.KeyValuePair(key="message", value=e.message),
            ]
            meta += [fm.KeyValuePair(key=str(k), value=str(v)) for k, v in e.data.items()]
            out.append(
                Message(ev_spec, n, fm.Event(start_time=ts, end_time=ts, metadata=meta).encode())
            )
        return out


# ------------------------------------------------------------------------------------- log entries


def control_entries(events: Iterable[tuple[float, str, Mapping[str, Any]]]) -> list[LogEntry]:
    """Log entries of decoded control frames (``ingest.recorder.control_events``) and of recorded
    experiment events (trial markers, notes)."""
    out = []
    for t, kind, d in events:
        host = " (sent by this host)" if d.get("sent_by_host") else ""
        if kind == "GainSet":
            msg, level, name = (
                f"GainSet {d.get('gain')} = {d.get('value'):g}{host}",
                "info",
                "gains",
            )
        elif kind == "GainAck":
            st = str(d.get("status_name", "unknown"))
            level = (
                "info"
                if st in (AckStatus.APPLIED.name.lower(), AckStatus.CLAMPED.name.lower())
                else "warning"
            )
            msg, name = f"GainAck {d.get('gain')} = {d.get('value'):g}: {st}", "gains"
        elif kind == "Arm":
            what = "Arm" if int(d.get("arm", 0)) == 1 else "Disarm"
            msg, level, name = f"{what} command{host}", "info", "arm"
        elif kind == "EStop":
            msg, level, name = f"E-STOP (reason {int(d.get('reason', 0))}){host}", "error", "estop"
        else:
            text = d.get("text") or d.get("label") or d.get("name") or ""
            msg = f"{kind}: {text}" if text else f"{kind} {json.dumps(dict(d), default=str)}"
            level, name = "info", "trial" if kind.startswith("Trial") else "note"
        out.append(
            LogEntry(
                float(t),
                level,
                name,
                msg,
                {"kind": kind, **{k: v for k, v in d.items() if v is not None}},
            )
        )
    return out


@dataclass
class StateTracker:
    """Changes of the robot's reported state (armed, fault/e-stop mode, fault bits) as log entries.

    Keeps the last known values, so a live feed that sees the table in pieces reports each change
    once, exactly as an export of the whole table does.
    """

    armed: int | None = None
    mode_bad: int | None = None  # the mode when it is FAULT/ESTOPPED, 0 otherwise
    faults: int | None = None

    def update(self, tel: Telemetry, start: int = 0, stop: int | None = None) -> list[LogEntry]:
        c = tel.columns
        t_abs = tel.meta.t0_unix + tel.t[start:stop]
        out: list[LogEntry] = []
        armed = c["armed"][start:stop]
        mode = c["mode"][start:stop]
        bad = np.where(np.isin(mode, (Mode.FAULT, Mode.ESTOPPED)), mode, np.where(mode >= 0, 0, -1))
        faults = c["faults"][start:stop]
        for name, arr, attr in (
            ("arm", armed, "armed"),
            ("mode", bad, "mode_bad"),
            ("faults", faults, "faults"),
        ):
            known = np.flatnonzero(arr >= 0)
            if not known.size:
                continue
            vals = arr[known].astype(np.int64)
            prev = getattr(self, attr)
            before = np.empty_like(vals)
            before[1:] = vals[:-1]
            before[0] = -1 if prev is None else prev
            for j in np.flatnonzero(vals != before).tolist():
                v, p = int(vals[j]), int(before[j])
                if p < 0 and v == 0 and name != "arm":
                    continue  # a normal mode / no faults at the start is not news
                out.append(_state_entry(name, float(t_abs[known[j]]), v, None if p < 0 else p))
            setattr(self, attr, int(vals[-1]))
        out.sort(key=lambda e: e.t_unix)
        return out


def _state_entry(name: str, t: float, v: int, prev: int | None) -> LogEntry:
    if name == "arm":
        return LogEntry(
            t, "info", "arm", "robot reports armed" if v else "robot reports disarmed", {"armed": v}
        )
    if name == "mode":
        if v == Mode.ESTOPPED:
            return LogEntry(t, "error", "estop", "robot reports e-stopped", {"mode": v})
        if v == Mode.FAULT:
            return LogEntry(t, "error", "faults", "robot reports fault mode", {"mode": v})
        return LogEntry(
            t,
            "info",
            "mode",
            "robot left the fault/e-stop mode" if prev is not None else "robot mode normal",
            {"mode": v},
        )
    names = [f.name.lower() for f in Fault if v & f]
    if v:
        return LogEntry(t, "error", "faults", "faults: " + ", ".join(names), {"faults": v})
    return LogEntry(t, "info", "faults", "faults cleared" if prev else "no faults", {"faults": v})


# ------------------------------------------------------------------------------------- whole recordings


@dataclass
class RecordingExport:
    """The Foxglove channels of a whole telemetry table, produced in time order, window by window.

    ``events``: (t_unix, kind, data) of the control frames and recorded events (see
    :func:`control_entries`). ``write_until`` hands a writer every message up to a time, so a
    converter can interleave them with the frame chunks they describe.
    """

    tel: Telemetry
    profile: Any
    events: list[tuple[float, str, Mapping[str, Any]]] = field(default_factory=list)
    rate_hz: float | None = None
    scene_rate_hz: float = DEFAULT_SCENE_RATE_HZ
    window_s: float = 1.0
    counts: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from jerboa_lab.analysis.strides import analyze

        self.analysis = analyze(self.tel, self.profile)
        self.build = FoxgloveChannels(
            self.profile,
            rate_hz=self.rate_hz,
            scene_rate_hz=self.scene_rate_hz,
            m2=self.analysis.m2,
        )
        self._tcols = self.build.telemetry_columns(self.tel)
        self._mcols = self.build.template_columns(self.tel, self.analysis.series)
        t0 = self.tel.meta.t0_unix
        an = self.analysis
        extra = self.build.strides(an.arrays, t0, file=an.file)
        extra += self.build.log(control_entries(self.events) + StateTracker().update(self.tel))
        extra.sort(key=lambda m: m.log_time_ns)
        self._extra = extra
        self._iter = self._messages()
        self._held: Message | None = None

    def _messages(self) -> Iterator[Message]:
        tel, n = self.tel, len(self.tel)
        t = tel.t
        k = 0
        edges = (
            np.searchsorted(t, np.arange(t[0], t[-1] + self.window_s, self.window_s)[1:])
            if n
            else []
        )
        bounds = [0, *[int(e) for e in edges], n]
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            if b <= a:
                continue
            rows = self.build.rows(tel, a, b)
            msgs = (
                self.build.telemetry(tel, rows, self._tcols)
                + self.build.template(tel, rows, self._mcols)
                + self.build.robot(tel, a, b)
            )
            t_end = _ns(tel.meta.t0_unix + t[b - 1])
            while k < len(self._extra) and self._extra[k].log_time_ns <= t_end:
                msgs.append(self._extra[k])
                k += 1
            msgs.sort(key=lambda m: m.log_time_ns)
            yield from msgs
        yield from self._extra[k:]

    def write_until(self, write: Any, t_unix: float | None = None) -> int:
        """``write(message)`` for every message with log time <= ``t_unix`` (all if None)."""
        limit = None if t_unix is None else _ns(t_unix)
        n = 0
        while True:
            m = self._held if self._held is not None else next(self._iter, None)
            self._held = None
            if m is None:
                return n
            if limit is not None and m.log_time_ns > limit:
                self._held = m
                return n
            write(m)
            self.counts[m.channel.topic] = self.counts.get(m.channel.topic, 0) + 1
            n += 1


def writer_sink(writer: Any) -> Any:
    """A ``write(message)`` into a :class:`~jerboa_lab.ingest.mcap.RecordingWriter`."""

    return writer.write_view_message


def recording_events(
    frames: Any, profile: Any, recorded: Iterable[Any] = ()
) -> list[tuple[float, str, dict[str, Any]]]:
    """Control frames decoded from ``frames`` plus the recorded events that are not control
    frames (trial markers, notes; the recorder's copies of control frames are not doubled)."""
    from jerboa_lab.ingest.recorder import EVENT_MESSAGES, control_events

    out = list(control_events(frames, profile)) if frames is not None and len(frames) else []
    for e in recorded:
        t, kind, data = (e.t, e.kind, e.data) if hasattr(e, "kind") else e
        if kind not in EVENT_MESSAGES:
            out.append((float(t), str(kind), dict(data)))
    out.sort(key=lambda e: e[0])
    return out


def export_frames(
    frames: Any,
    profile: Any,
    *,
    info: Any = None,
    source: str = "",
    telemetry_rate_hz: float | None = None,
    rate_hz: float | None = None,
    scene_rate_hz: float = DEFAULT_SCENE_RATE_HZ,
) -> RecordingExport:
    """The :class:`RecordingExport` of a log's frames (as ``ingest.read_frames`` returns them,
    with its ``info``): the telemetry and stride table exactly as ``jerboa_lab.load`` and
    ``analyze`` compute them, the control frames and recorded events as the log."""
    from jerboa_lab.model.convert import frames_to_telemetry

    tel = frames_to_telemetry(
        profile.codec.split(frames), profile, source=source, rate_hz=telemetry_rate_hz
    )
    recorded: list[Any] = []
    if info is not None:
        if info.metadata:
            md = {k: str(v) for k, v in info.metadata.items()}
            tel.meta.extra.setdefault("recording_metadata", md)
        rec = getattr(info.raw, "recording", None) or info.raw
        recorded = list(getattr(rec, "events", None) or [])
    events = recording_events(frames, profile, recorded)
    return RecordingExport(
        tel, profile, events=events, rate_hz=rate_hz, scene_rate_hz=scene_rate_hz
    )
