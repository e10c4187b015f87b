"""Third-party MCAP: ROS 2 can_msgs/Frame (CDR), JSON and protobuf frames, mapped decoded signals.

Files are written with the official ``mcap`` writer (an independent implementation), payloads by
the tiny CDR / protobuf encoders below (byte layouts written out from the specifications).
"""

from __future__ import annotations

import base64
import importlib.util
import json
import struct
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.errors import ConfigError
from jerboa_lab.ingest.mapping import load_mapping, parse_field_path
from jerboa_lab.ingest.mcap import read_mcap
from jerboa_lab.ingest.mcap.decoders.cdr import ROS2_FRAME_MSGDEF, Ros2Schema, encode_ros2_frame
from jerboa_lab.ingest.mcap.decoders.protobuf import ProtoSchema
from jerboa_lab.model.frames import FrameFlags

ROOT = Path(__file__).resolve().parents[2]
T0 = 1_765_000_000.0


def write_mcap(path, channels, *, compression="zstd", chunked=True):
    """channels: list of (topic, msg_encoding, (schema name, schema encoding, data) | None, [(t_ns, bytes)])."""
    from mcap.writer import CompressionType, Writer

    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}[
        compression
    ]
    with open(path, "wb") as f:
        w = Writer(f, compression=comp, use_chunking=chunked, chunk_size=64 * 1024)
        w.start("ros2", "test")
        ids = []
        for topic, enc, schema, _ in channels:
            sid = w.register_schema(*schema) if schema else 0
            ids.append(w.register_channel(topic, enc, sid))
        events = sorted((t, k, data) for k, (*_, msgs) in enumerate(channels) for t, data in msgs)
        for t, k, data in events:
            w.add_message(ids[k], t, data, t)
        w.finish()


def random_can(n, seed=0):
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n) * 2e-4
    ids = rng.integers(0, 0x800, n)
    data = rng.integers(0, 256, (n, 8)).astype(np.uint8)
    return t, ids, data


# ------------------------------------------------------------------------------ ROS 2


def test_cdr_frame_layout_matches_the_spec():
    # can_msgs/msg/Frame, CDR little-endian, written out by hand: encapsulation 00 01 00 00;
    # stamp.sec int32, stamp.nanosec uint32; frame_id "can0" = uint32 5 + "can0\0";
    # pad to 4 (3 bytes); id uint32; is_rtr, is_extended, is_error, dlc; data[8].
    want = (
        b"\x00\x01\x00\x00"
        + struct.pack("<iI", 1_765_000_000, 250_000_000)
        + struct.pack("<I", 5)
        + b"can0\x00"
        + b"\x00\x00\x00"
        + struct.pack("<I", 0x1ABCDE)
        + bytes([0, 1, 0, 3])
        + bytes([1, 2, 3, 0, 0, 0, 0, 0])
    )
    got = encode_ros2_frame(1_765_000_000.25, 0x1ABCDE, b"\x01\x02\x03", flags=FrameFlags.EXTENDED)
    assert got == want
    # The generic CDR decoder (used for mapped ROS 2 signals) agrees on the same bytes
    d = Ros2Schema("can_msgs/msg/Frame", ROS2_FRAME_MSGDEF).decode(want)
    assert d["header"]["stamp"] == {"sec": 1_765_000_000, "nanosec": 250_000_000}
    assert d["header"]["frame_id"] == "can0" and d["id"] == 0x1ABCDE and d["dlc"] == 3
    assert d["is_extended"] is True and d["data"] == [1, 2, 3, 0, 0, 0, 0, 0]


@pytest.mark.parametrize("compression,chunked", [("zstd", True), ("lz4", True), ("", False)])
def test_ros2_frames_one_message_per_frame(tmp_path, compression, chunked):
    n = 5000
    t, ids, data = random_can(n)
    flags = np.zeros(n, np.uint8)
    flags[::7] |= np.uint8(FrameFlags.EXTENDED)
    flags[::11] |= np.uint8(FrameFlags.REMOTE)
    flags[5] = FrameFlags.ERROR
    msgs = []
    for i in range(n):
        fid = "can0" if i % 3 else "can_bus_long_name"  # frame_id lengths differ: several layouts
        ts = 0.0 if i == 9 else t[i]  # a zero header stamp falls back to the log time
        msgs.append(
            (
                int(round(t[i] * 1e9)),
                encode_ros2_frame(
                    ts, int(ids[i]), data[i].tobytes(), flags=int(flags[i]), frame_id=fid
                ),
            )
        )
    schema = ("can_msgs/msg/Frame", "ros2msg", ROS2_FRAME_MSGDEF.encode())
    p = tmp_path / "ros2.mcap"
    write_mcap(p, [("/can/rx", "cdr", schema, msgs)], compression=compression, chunked=chunked)
    res = read_mcap(p)
    assert res.kind == "can-frames" and res.problems == []
    fb = res.frames
    assert len(fb) == n
    assert np.array_equal(fb.arb_id, ids) and np.array_equal(fb.data, data)
    assert np.array_equal(fb.flags, flags) and np.all(fb.dlc == 8)
    assert np.max(np.abs(fb.t - t)) < 1e-6  # ns stamps -> float seconds
    assert res.channels[0].role == "ros2-frame" and res.channels[0].messages == n


def test_ros2_big_endian_cdr(tmp_path):
    body = struct.pack(">iII", 1_765_000_001, 500_000_000, 1) + b"\x00" + b"\x00" * 3
    body += struct.pack(">I", 0x123) + bytes([0, 0, 0, 2]) + bytes([0xAB, 0xCD, 0, 0, 0, 0, 0, 0])
    msg = b"\x00\x00\x00\x00" + body
    schema = ("can_msgs/msg/Frame", "ros2msg", ROS2_FRAME_MSGDEF.encode())
    p = tmp_path / "be.mcap"
    write_mcap(p, [("/can", "cdr", schema, [(1, msg)])])
    fb = read_mcap(p).frames
    assert fb.arb_id.tolist() == [0x123] and fb.dlc.tolist() == [2]
    assert fb.data[0, :2].tolist() == [0xAB, 0xCD] and fb.t[0] == pytest.approx(1_765_000_001.5)


def test_ros2_frames_become_telemetry(tmp_path, profile):
    codec = profile.codec
    tt = T0 + np.arange(1000) * 0.002
    elev = 0.1 * np.sin(tt - T0)
    d = codec.encode(
        "Boom", len(tt), yaw=0.0, elevation=elev, pitch=0.0, counter=np.arange(1000) % 256
    )
    fid = profile.frame_id("Boom")
    msgs = [
        (int(round(x * 1e9)), encode_ros2_frame(x, fid, d[i].tobytes())) for i, x in enumerate(tt)
    ]
    p = tmp_path / "boom.mcap"
    write_mcap(
        p, [("/can/rx", "cdr", ("can_msgs/msg/Frame", "ros2msg", ROS2_FRAME_MSGDEF.encode()), msgs)]
    )
    tel = read_mcap(p).to_telemetry(profile)
    ok = tel["valid_boom"]
    z_truth = profile.boom.pivot_height_m + profile.boom.radius_m * np.sin(
        np.interp(tel.meta.t0_unix + tel["t_s"], tt, elev)
    )
    assert ok.sum() > 900
    assert np.max(np.abs(tel["z_m"][ok] - z_truth[ok])) < 2 * profile.boom.radius_m * 0.00039


# ------------------------------------------------------------------------------ JSON frames


def test_json_frames_in_their_common_spellings(tmp_path):
    n = 300
    t, ids, data = random_can(n, seed=3)
    msgs = []
    for i in range(n):
        spell = i % 4
        if spell == 0:
            o = {"timestamp": float(t[i]), "id": int(ids[i]), "data": data[i].tolist()}
        elif spell == 1:
            o = {
                "t": float(t[i]),
                "arbitration_id": int(ids[i]),
                "data": data[i].tobytes().hex(),
                "is_extended_id": True,
            }
        elif spell == 2:
            sec = int(t[i])
            o = {
                "stamp": {"sec": sec, "nanosec": int(round((t[i] - sec) * 1e9))},
                "can_id": int(ids[i]),
                "data": base64.b64encode(data[i].tobytes()).decode(),
            }
        elif i % 8 == 3:
            o = {"timestamp": int(round(t[i] * 1e9)), "id": int(ids[i]), "data": data[i].tolist()}
        else:
            o = {
                "id": int(ids[i]),
                "data": data[i, :3].tolist(),
                "is_rtr": True,
            }  # no time: log time
        msgs.append((int(round(t[i] * 1e9)), json.dumps(o).encode()))
    p = tmp_path / "json.mcap"
    write_mcap(
        p, [("/can/frames", "json", None, msgs), ("/other", "json", None, [(1, b'{"a": 1}')])]
    )
    res = read_mcap(p)
    fb = res.frames
    assert len(fb) == n and res.kind == "can-frames"
    assert np.array_equal(fb.arb_id, ids)
    assert np.max(np.abs(fb.t - t)) < 1e-6
    full = (np.arange(n) % 4 != 3) | (np.arange(n) % 8 == 3)  # ns integer stamps at i % 8 == 3
    assert np.array_equal(fb.data[full], data[full])
    assert np.array_equal(fb.data[~full, :3], data[~full, :3]) and np.all(fb.dlc[~full] == 3)
    assert np.all(fb.flags[1::4] == FrameFlags.EXTENDED)
    assert np.all(fb.flags[7::8] == FrameFlags.REMOTE) and np.all(fb.flags[3::8] == 0)
    roles = {c.topic: c.role for c in res.channels}
    assert roles == {"/can/frames": "json-frame", "/other": "ignored"}


# ------------------------------------------------------------------------------ protobuf


def _vi(v: int) -> bytes:
    v &= (1 << 64) - 1
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        out.append(b | (0x80 if v else 0))
        if not v:
            return bytes(out)


def pb_int(no: int, v: int) -> bytes:
    return _vi(no << 3) + _vi(v)


def pb_len(no: int, b: bytes) -> bytes:
    return _vi(no << 3 | 2) + _vi(len(b)) + b


def pb_fixed64(no: int, b: bytes) -> bytes:
    return _vi(no << 3 | 1) + b


def pb_fieldspec(name, number, typ, label=1, type_name=None) -> bytes:
    b = pb_len(1, name.encode()) + pb_int(3, number) + pb_int(4, label) + pb_int(5, typ)
    return b + (pb_len(6, type_name.encode()) if type_name else b"")


def pb_file(name, package, messages) -> bytes:
    b = pb_len(1, name.encode()) + pb_len(2, package.encode())
    for mname, fields in messages:
        b += pb_len(4, pb_len(1, mname.encode()) + b"".join(pb_len(2, f) for f in fields))
    return b


TIMESTAMP_FILE = pb_file(
    "google/protobuf/timestamp.proto",
    "google.protobuf",
    [("Timestamp", [pb_fieldspec("seconds", 1, 3), pb_fieldspec("nanos", 2, 5)])],
)
FRAME_FDS = pb_len(1, TIMESTAMP_FILE) + pb_len(
    1,
    pb_file(
        "can.proto",
        "lab",
        [
            (
                "CanFrame",
                [
                    pb_fieldspec("timestamp", 1, 11, type_name=".google.protobuf.Timestamp"),
                    pb_fieldspec("id", 2, 13),
                    pb_fieldspec("data", 3, 12),
                    pb_fieldspec("is_extended", 5, 8),
                ],
            )
        ],
    ),
)


def test_protobuf_frames_without_a_protobuf_package(tmp_path):
    n = 400
    t, ids, data = random_can(n, seed=4)
    msgs = []
    for i in range(n):
        sec = int(t[i])
        ts = pb_int(1, sec) + pb_int(2, int(round((t[i] - sec) * 1e9)))
        m = pb_len(1, ts) + pb_int(2, int(ids[i])) + pb_len(3, data[i].tobytes())
        if i % 2:
            m += pb_int(5, 1)
        m += pb_int(9, 77)  # an unknown field must be skipped
        msgs.append((int(round(t[i] * 1e9)), m))
    p = tmp_path / "pb.mcap"
    write_mcap(p, [("/can", "protobuf", ("lab.CanFrame", "protobuf", FRAME_FDS), msgs)])
    res = read_mcap(p)
    fb = res.frames
    assert res.kind == "can-frames" and len(fb) == n and res.problems == []
    assert np.array_equal(fb.arb_id, ids) and np.array_equal(fb.data, data)
    assert np.max(np.abs(fb.t - t)) < 1e-6
    assert np.array_equal(fb.flags, np.where(np.arange(n) % 2, FrameFlags.EXTENDED, 0))


def test_protobuf_decoder_types():
    fds = pb_len(
        1,
        pb_file(
            "x.proto",
            "x",
            [
                (
                    "M",
                    [
                        pb_fieldspec("d", 1, 1),
                        pb_fieldspec("s", 2, 17),
                        pb_fieldspec("neg", 3, 5),
                        pb_fieldspec("f", 4, 2, label=3),
                        pb_fieldspec("name", 5, 9),
                    ],
                )
            ],
        ),
    )
    ps = ProtoSchema(fds)
    f32 = struct.pack("<3f", 1.5, -2.0, 0.25)
    msg = (
        pb_fixed64(1, struct.pack("<d", -3.25))
        + pb_int(2, 2 * 41 + 1)
        + pb_int(3, -7)
        + pb_len(4, f32)
        + pb_len(5, "hé".encode())
    )
    d = ps.decode(msg, ps.resolve("x.M"))
    assert d == {"d": -3.25, "s": -42, "neg": -7, "f": [1.5, -2.0, 0.25], "name": "hé"}
    assert ps.decode(b"", ".x.M") == {"d": 0.0, "s": 0, "neg": 0, "f": [], "name": ""}


# ------------------------------------------------------------------------------ mapped signals


def test_mapped_json_signals_match_the_analytic_truth(tmp_path, profile):
    spec = importlib.util.spec_from_file_location(
        "make_example_mcap", ROOT / "examples" / "make_example_mcap.py"
    )
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    p = tmp_path / "ex.mcap"
    mod.write(p)
    assert (
        p.read_bytes() == (ROOT / "examples" / "decoded-signals.mcap").read_bytes()
    )  # shipped file is current
    res = read_mcap(p, profile=profile, mapping=ROOT / "examples" / "mapping-decoded.toml")
    assert res.kind == "signals" and res.problems == []
    tel = res.telemetry
    tel.validate()
    assert tel.meta.t0_unix == pytest.approx(mod.T0, abs=1e-6)  # sample stamps, not log times
    truth = mod.truth(tel["t_s"])
    dt = 1.0 / mod.RATE_HZ
    w = 2 * np.pi * mod.HOP_HZ
    for col, amp in (("z_m", 0.04), ("phi1_rad", 0.05), ("theta1_rad", 0.2), ("phi2_rad", 0.6)):
        interp_err = amp * w**2 * dt**2 / 8  # linear interpolation bound
        assert np.nanmax(np.abs(tel[col] - truth[col])) <= interp_err + 1e-9, col
    # x is linear in t: exact up to the float64 resolution of Unix time (2.4e-7 s) x 0.5 m/s
    assert np.nanmax(np.abs(tel["x_m"] - truth["x_m"])) < 1e-6
    # xdot is differentiated by the converter: 0.5 m/s
    assert np.nanmedian(tel["xdot_mps"]) == pytest.approx(0.5, abs=1e-3)
    assert tel["valid"].all()
    m = tel["mode"]
    sample = np.floor(tel["t_s"] * 10 + 1e-9) / 10  # mode held from 10 Hz samples
    known = m >= 0  # after the last 10 Hz sample the converter does not extrapolate
    assert np.all(known[tel["t_s"] <= 3.9 + 1e-9])
    assert np.array_equal(m[known], mod.truth(sample)["mode"].astype(np.int8)[known])


def _cdr(fields):
    """Tiny CDR little-endian encoder: fields are (struct format, value) or ('str', text)."""
    out = bytearray()
    for fmt, v in fields:
        if fmt == "str":
            b = v.encode() + b"\0"
            out += b"\0" * ((-len(out)) % 4) + struct.pack("<I", len(b)) + b
        elif fmt == "seq_f":
            out += b"\0" * ((-len(out)) % 4) + struct.pack("<I", len(v))
            for x in v:
                out += struct.pack("<f", x)
        else:
            size = struct.calcsize(fmt)
            out += b"\0" * ((-len(out)) % size) + struct.pack("<" + fmt, v)
    return b"\x00\x01\x00\x00" + bytes(out)


BOOM_MSG = """std_msgs/Header header
float64 height   # metres
float32[] joints
string note
uint8 MODE_STANCE=1
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""


def test_mapped_ros2_and_protobuf_signals(tmp_path, profile):
    n = 200
    t = T0 + np.arange(n) / 100.0
    z = 0.3 + 0.01 * np.arange(n) / n
    ros_msgs, pb_msgs = [], []
    for i in range(n):
        sec = int(t[i])
        ns = int(round((t[i] - sec) * 1e9))
        ros_msgs.append(
            (
                int(round(t[i] * 1e9)) + 5_000_000,
                _cdr(
                    [
                        ("i", sec),
                        ("I", ns),
                        ("str", "boom"),
                        ("d", z[i]),
                        ("seq_f", [0.1, -0.25 * i / n]),
                        ("str", "ok"),
                    ]
                ),
            )
        )
        pb_msgs.append(
            (
                int(round(t[i] * 1e9)),
                pb_fixed64(1, struct.pack("<d", 2.0 * i / n)) + pb_int(2, int(round(t[i] * 1e9))),
            )
        )
    imu_fds = pb_len(
        1,
        pb_file(
            "imu.proto",
            "lab",
            [("Imu", [pb_fieldspec("pitch_deg", 1, 1), pb_fieldspec("stamp_ns", 2, 4)])],
        ),
    )
    p = tmp_path / "sig.mcap"
    write_mcap(
        p,
        [
            ("/boom", "cdr", ("lab_msgs/msg/Boom", "ros2msg", BOOM_MSG.encode()), ros_msgs),
            ("/imu", "protobuf", ("lab.Imu", "protobuf", imu_fds), pb_msgs),
        ],
    )
    mapping = {
        "signal": [
            {"topic": "/boom", "field": "height", "column": "z_m", "time": "header.stamp"},
            {"topic": "/boom", "field": "joints[1]", "column": "phi2_rad", "time": "header.stamp"},
            {
                "topic": "/imu",
                "field": "pitch_deg",
                "column": "phi1_rad",
                "scale": np.pi / 180,
                "time": "stamp_ns",
                "time_scale": 1e-9,
            },
        ]
    }
    res = read_mcap(p, profile=profile, mapping=mapping)
    assert res.problems == []
    tel = res.telemetry
    tt = tel.meta.t0_unix + tel["t_s"]
    assert tel.meta.t0_unix == pytest.approx(T0, abs=1e-6)
    assert np.nanmax(np.abs(tel["z_m"] - np.interp(tt, t, z))) < 1e-9  # linear in t: exact
    assert (
        np.nanmax(np.abs(tel["phi2_rad"] - np.interp(tt, t, np.float32(-0.25 * np.arange(n) / n))))
        < 1e-6
    )
    assert (
        np.nanmax(np.abs(tel["phi1_rad"] - np.radians(np.interp(tt, t, 2.0 * np.arange(n) / n))))
        < 1e-7
    )


def test_mapping_errors_name_the_entry_and_key(tmp_path):
    bad = [
        ({"signal": [{"topic": "/a", "field": "x", "column": "z_mm"}]}, r"signal\[1\]\.column"),
        ({"signal": [{"topic": "/a", "field": "x..y", "column": "z_m"}]}, r"signal\[1\]\.field"),
        (
            {
                "signal": [
                    {"topic": "/a", "field": "x", "column": "z_m"},
                    {"topic": "/b", "field": "y", "column": "z_m"},
                ]
            },
            r"signal\[2\].*signal\[1\]",
        ),
        (
            {"signal": [{"topic": "/a", "field": "x", "column": "z_m", "scale": "2"}]},
            r"signal\[1\]\.scale",
        ),
        (
            {"signal": [{"topic": "/a", "field": "x", "column": "z_m", "unit": "mm"}]},
            r"unknown key",
        ),
        ({}, r"no \[\[signal\]\]"),
    ]
    for doc, pattern in bad:
        with pytest.raises(ConfigError, match=pattern):
            load_mapping(doc)
    p = tmp_path / "m.toml"
    p.write_text("[[signal]\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_mapping(p)
    assert parse_field_path("joints[2].angle_rad") == ("joints", 2, "angle_rad")


def test_mapping_with_missing_topic_or_field_is_reported(tmp_path, profile):
    p = tmp_path / "s.mcap"
    msgs = [
        (int((T0 + i / 100) * 1e9), json.dumps({"h": 0.3, "t": T0 + i / 100}).encode())
        for i in range(50)
    ]
    msgs[10] = (msgs[10][0], b'{"t": 5}')  # a message without the field
    write_mcap(p, [("/boom", "json", None, msgs)])
    mapping = {
        "signal": [
            {"topic": "/boom", "field": "h", "column": "z_m"},
            {"topic": "/nope", "field": "x", "column": "x_m"},
        ]
    }
    res = read_mcap(p, profile=profile, mapping=mapping)
    assert any("'/nope' is not in the file" in x for x in res.problems)
    assert any("1 message(s) on '/boom' without a usable 'h'" in x for x in res.problems)
    assert np.nanmax(np.abs(res.telemetry["z_m"] - 0.3)) < 1e-12
    with pytest.raises(ConfigError, match="no mapped field"):
        read_mcap(
            p,
            profile=profile,
            mapping={"signal": [{"topic": "/boom", "field": "zz", "column": "z_m"}]},
        )


def test_cdr_alignment_xcdr1_xcdr2_and_big_endian():
    s = Ros2Schema("lab/msg/Pair", "int32 a\nfloat64 b\nuint8[] c\nint16 FLAG=3\n")
    x1 = b"\x00\x01\x00\x00" + struct.pack("<i", -5) + b"\0" * 4 + struct.pack("<d", 2.5)
    x1 += struct.pack("<I", 2) + b"\x07\x08"
    x2 = b"\x00\x07\x00\x00" + struct.pack("<i", -5) + struct.pack("<d", 2.5)  # XCDR2: align 4
    x2 += struct.pack("<I", 2) + b"\x07\x08"
    be = b"\x00\x00\x00\x00" + struct.pack(">i", -5) + b"\0" * 4 + struct.pack(">d", 2.5)
    be += struct.pack(">I", 2) + b"\x07\x08"
    for msg in (x1, x2, be):
        assert s.decode(msg) == {"a": -5, "b": 2.5, "c": [7, 8]}


def test_protobuf_template_fast_path_equals_the_generic_decoder(tmp_path):
    from jerboa_lab.ingest.mcap import scan_mcap
    from jerboa_lab.ingest.mcap.decoders.protobuf import pb_frames_fast

    fds = pb_len(1, TIMESTAMP_FILE) + pb_len(
        1,
        pb_file(
            "can2.proto",
            "lab",
            [
                (
                    "Frame",
                    [
                        pb_fieldspec("timestamp", 1, 11, type_name=".google.protobuf.Timestamp"),
                        pb_fieldspec("arbitration_id", 2, 13),
                        pb_fieldspec("data", 3, 12),
                        pb_fieldspec("dlc", 4, 13),
                        pb_fieldspec("is_extended", 5, 8),
                        pb_fieldspec("is_rtr", 7, 8),
                    ],
                )
            ],
        ),
    )
    rng = np.random.default_rng(9)
    n = 3000
    t = T0 + np.arange(n) * 1e-3  # every 1000th has zero nanos: proto3 omits that field
    ids = rng.integers(0, 1 << 29, n)  # 1..5-byte varints
    ids[::3] = rng.integers(0, 100, n)[::3]
    k = rng.integers(0, 9, n)
    data = rng.integers(0, 256, (n, 8)).astype(np.uint8)
    ext = rng.random(n) < 0.3
    rtr = rng.random(n) < 0.1
    msgs = []
    for i in range(n):
        sec = int(t[i])
        ns = int(round((t[i] - sec) * 1e9))
        ts = pb_int(1, sec) + (pb_int(2, ns) if ns else b"")
        m = pb_len(1, ts) + pb_int(2, int(ids[i])) + pb_len(3, data[i, : k[i]].tobytes())
        if i % 97 == 0:  # fields in another order
            m = pb_int(2, int(ids[i])) + pb_len(1, ts) + pb_len(3, data[i, : k[i]].tobytes())
        if i % 2:
            m += pb_int(4, int(k[i]))
        if ext[i]:
            m += pb_int(5, 1)
        if rtr[i]:
            m += pb_int(7, 1)
        msgs.append((int(round(t[i] * 1e9)), m))
    p = tmp_path / "pb2.mcap"
    write_mcap(p, [("/can", "protobuf", ("lab.Frame", "protobuf", fds), msgs)])
    res = read_mcap(p)
    fb = res.frames
    assert res.problems == [] and len(fb) == n
    assert np.array_equal(fb.arb_id, ids) and np.array_equal(fb.dlc, k)
    assert np.max(np.abs(fb.t - t)) < 1e-6
    for i in range(n):
        assert np.array_equal(fb.data[i, : k[i]], data[i, : k[i]]) and not fb.data[i, k[i] :].any()
    want = np.where(ext, FrameFlags.EXTENDED, 0) | np.where(rtr, FrameFlags.REMOTE, 0)
    assert np.array_equal(fb.flags, want)
    # Most messages go through the vectorised templates, not the per-message decoder.
    scan = scan_mcap(p)
    ps = ProtoSchema(fds)
    handled = left = 0
    for blk in scan.blocks():
        _, rows, rest = pb_frames_fast(ps, ".lab.Frame", blk)
        handled += sum(len(r) for r in rows)
        left += len(rest)
    scan.close()
    assert handled + left == n and handled > 0.9 * n
