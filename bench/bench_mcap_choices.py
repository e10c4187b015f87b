"""Which MCAP pieces are ours and which are the ecosystem's: the figures behind those choices.

Three comparisons, CPU time of this process (the machine is shared), one run each:

1. writing: :class:`RecordingWriter` end to end on a minute of the profile's bus handed over in
   20 ms batches (as the live recorder drains its queue: frame blocks, decoded JSON at 50 Hz,
   chunks closed every second), against ``mcap.writer.Writer`` only *writing* the very same
   messages (already encoded, taken from our file; zstd; chunk size one second of data), so
   the reference leaves out the frame-block and JSON encoding our figure includes;
2. ROS 2 CDR ``can_msgs/msg/Frame`` (and ``FdFrame``): our block decoder against
   mcap-ros2-support's ``DecoderFactory`` and rosbags' ``deserialize_cdr``, per message;
3. protobuf frames: our block decoder against mcap-protobuf-support's ``DecoderFactory``
   (decoding alone, and decoding plus pulling each frame's fields into columns).

Comparison 1 also reads both files back with ``read_recording``: the ``mcap`` Writer mixes the
decoded channels into the frame chunks, which the reader must then decompress.

    python bench/bench_mcap_choices.py              # 60 s of bus, 30 s of third-party frames
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_ingest_batch import synthetic_bus  # noqa: E402

from jerboa_lab.model.profile import load_profile  # noqa: E402


def cpu(fn, *a, **kw) -> tuple[object, float]:
    t0 = time.process_time()
    out = fn(*a, **kw)
    return out, time.process_time() - t0


def writing(seconds: float) -> None:
    from mcap.writer import CompressionType, Writer

    from jerboa_lab.ingest.mcap import FOXGLOVE_PREFIX, RecordingWriter, read_recording, scan_mcap

    prof = load_profile()
    fb = synthetic_bus(prof, seconds)
    path = Path(tempfile.mkdtemp(prefix="jerboa-bench-")) / "ours.mcap"
    step = max(1, int(len(fb) / seconds * 0.02))
    batches = [fb.take(slice(i, i + step)) for i in range(0, len(fb), step)]

    def ours() -> None:
        with RecordingWriter(path, prof, metadata={"body": "planar"}) as w:
            for b in batches:
                w.write_frames(b)

    _, c_ours = cpu(ours)
    scan = scan_mcap(path)
    msgs = []
    for blk in scan.blocks():
        for i in range(len(blk)):
            msgs.append((int(blk.channel_id[i]), int(blk.log_time[i]), bytes(blk.payload(i))))
    chans = {c.id: c for c in scan.channels.values()}
    schemas = dict(scan.schemas)
    size = path.stat().st_size
    scan.close()

    theirs_path = path.with_name("theirs.mcap")

    def theirs() -> None:
        w = Writer(
            str(theirs_path), chunk_size=size // int(seconds), compression=CompressionType.ZSTD
        )
        w.start("", "bench")
        sid = {k: w.register_schema(s.name, s.encoding, s.data) for k, s in schemas.items()}
        cid = {
            k: w.register_channel(c.topic, c.message_encoding, sid.get(c.schema_id, 0))
            for k, c in chans.items()
        }
        for c, t, data in msgs:
            w.add_message(cid[c], t, data, t)
        w.finish()

    _, c_mcap = cpu(theirs)

    def ours_raw() -> None:  # the same pre-encoded messages through our record writing
        with RecordingWriter(path.with_name("raw.mcap"), prof) as w:
            for c, t, data in msgs:
                ch = chans[c]
                sch = schemas.get(ch.schema_id)
                w.write_message(
                    FOXGLOVE_PREFIX + ch.topic.lstrip("/"),
                    t,
                    data,
                    schema_name=sch.name if sch else "",
                    schema_encoding=sch.encoding if sch else "",
                    schema_data=sch.data if sch else b"",
                    message_encoding=ch.message_encoding,
                )

    _, c_raw = cpu(ours_raw)
    read_recording(path, profile=prof)  # warm: the profile's decoders, the page cache
    _, r_ours = cpu(read_recording, path, profile=prof)
    back, r_mcap = cpu(read_recording, theirs_path, profile=prof)
    assert len(back.frames) == len(fb)
    print(
        f"write {seconds:.0f} s of bus ({len(fb):,} frames, {len(msgs):,} MCAP messages): "
        f"RecordingWriter end to end {c_ours:.3f} CPU s; the same pre-encoded messages: "
        f"RecordingWriter.write_message {c_raw:.3f} CPU s, mcap Writer {c_mcap:.3f} CPU s "
        f"= {c_mcap / c_raw:.2f}x ours; read_recording of our file {r_ours:.3f} CPU s, of the "
        f"mcap Writer's (decoded channels mixed into the frame chunks) {r_mcap:.3f} CPU s "
        f"= {r_mcap / r_ours:.2f}x"
    )


def _as_dict(x: object) -> object:
    """An mcap-ros2-support message as the plain dicts our mapping reads."""
    slots = getattr(type(x), "__slots__", None)
    if slots is not None and not isinstance(x, bytes | str):
        return {k: _as_dict(getattr(x, k)) for k in slots}
    if isinstance(x, list):
        return [_as_dict(v) for v in x]
    return x


def cdr(seconds: float) -> None:
    from mcap.reader import make_reader
    from mcap.writer import Writer
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from jerboa_lab.ingest.mcap import scan_mcap
    from jerboa_lab.ingest.mcap.decoders.cdr import (
        ROS2_FRAME_MSGDEF,
        Ros2Schema,
        decode_ros2_frames,
        encode_ros2_frame,
    )

    prof = load_profile()
    fb = synthetic_bus(prof, seconds)
    buf = io.BytesIO()
    w = Writer(buf)
    w.start("ros2", "bench")
    sid = w.register_schema("can_msgs/msg/Frame", "ros2msg", ROS2_FRAME_MSGDEF.encode())
    cid = w.register_channel("/can/rx", "cdr", sid)
    ids, dl = fb.arb_id.tolist(), fb.dlc.tolist()
    payloads = [
        encode_ros2_frame(t, ids[i], bytes(fb.data[i, : dl[i]]))
        for i, t in enumerate(fb.t.tolist())
    ]
    for i, p in enumerate(payloads):
        w.add_message(cid, i, p, i)
    w.finish()
    data = buf.getvalue()
    n = len(payloads)

    def ours() -> int:
        scan = scan_mcap(data)
        k = sum(len(decode_ros2_frames(b)[0]) for b in scan.blocks())
        scan.close()
        return k

    k, c_ours = cpu(ours)
    assert k == n
    schema = next(iter(make_reader(io.BytesIO(data)).get_summary().schemas.values()))
    dec = DecoderFactory().decoder_for("cdr", schema)
    assert dec is not None
    _, c_mros = cpu(lambda: [dec(p) for p in payloads])
    _, c_mros_d = cpu(lambda: [_as_dict(dec(p)) for p in payloads])
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(ROS2_FRAME_MSGDEF.split("\n====")[0], "can_msgs/msg/Frame"))
    _, c_rb = cpu(lambda: [store.deserialize_cdr(p, "can_msgs/msg/Frame") for p in payloads])
    ros = Ros2Schema("can_msgs/msg/Frame", ROS2_FRAME_MSGDEF)
    _, c_one = cpu(lambda: [ros.decode(p) for p in payloads])
    us = 1e6 / n
    print(
        f"CDR can_msgs/msg/Frame, {n:,} messages: ours (block, vectorised) {c_ours * us:.2f} us/msg; "
        f"mcap-ros2-support {c_mros * us:.2f} us/msg ({c_mros_d * us:.2f} with the conversion to "
        f"dicts the mapping reads); rosbags deserialize_cdr {c_rb * us:.2f} "
        f"us/msg; ours per message (Ros2Schema, the FdFrame/mapped path) {c_one * us:.2f} us/msg"
    )


def protobuf(seconds: float) -> None:
    from mcap.reader import make_reader
    from mcap.writer import Writer
    from mcap_protobuf.decoder import DecoderFactory

    from jerboa_lab.ingest.mcap import scan_mcap
    from jerboa_lab.ingest.mcap.decoders.protobuf import (
        PROTO_FRAME_FDS,
        PROTO_FRAME_NAME,
        ProtoSchema,
        encode_protobuf_frame,
        pb_frames_fast,
    )

    prof = load_profile()
    fb = synthetic_bus(prof, seconds)
    buf = io.BytesIO()
    w = Writer(buf)
    w.start("", "bench")
    sid = w.register_schema(PROTO_FRAME_NAME, "protobuf", PROTO_FRAME_FDS)
    cid = w.register_channel("/can/rx", "protobuf", sid)
    ids, dl = fb.arb_id.tolist(), fb.dlc.tolist()
    payloads = [
        encode_protobuf_frame(t, ids[i], bytes(fb.data[i, : dl[i]]))
        for i, t in enumerate(fb.t.tolist())
    ]
    for i, p in enumerate(payloads):
        w.add_message(cid, i, p, i)
    w.finish()
    data = buf.getvalue()
    n = len(payloads)
    ps = ProtoSchema(PROTO_FRAME_FDS)
    tname = ps.resolve(PROTO_FRAME_NAME)

    def ours() -> int:
        scan = scan_mcap(data)
        k = 0
        for b in scan.blocks():
            parts, _, rest = pb_frames_fast(ps, tname, b)
            k += sum(len(p) for p in parts)
        scan.close()
        return k

    k, c_ours = cpu(ours)
    schema = next(iter(make_reader(io.BytesIO(data)).get_summary().schemas.values()))
    dec = DecoderFactory().decoder_for("protobuf", schema)
    assert dec is not None
    _, c_pb = cpu(lambda: [dec(p) for p in payloads])

    def columns() -> None:  # the maintained decoder's messages into frame columns
        ms = [dec(p) for p in payloads]
        np.fromiter((m.id for m in ms), np.uint32, n)
        np.fromiter((m.timestamp.seconds + m.timestamp.nanos * 1e-9 for m in ms), np.float64, n)
        np.fromiter((m.dlc for m in ms), np.uint8, n)
        np.frombuffer(b"".join(m.data.ljust(8, b"\0")[:8] for m in ms), np.uint8).reshape(n, 8)
        np.fromiter((m.is_extended | m.is_error << 1 | m.is_rtr << 2 for m in ms), np.uint8, n)

    _, c_pb_cols = cpu(columns)
    us = 1e6 / n
    print(
        f"protobuf frames, {n:,} messages ({k:,} on the vectorised path): ours {c_ours * us:.2f} "
        f"us/msg (scan included); mcap-protobuf-support {c_pb * us:.2f} us/msg decoding alone, "
        f"{c_pb_cols * us:.2f} us/msg into frame columns"
    )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seconds", type=float, default=60.0, help="bus written (comparison 1)")
    ap.add_argument("--frames-seconds", type=float, default=30.0, help="third-party frames (2, 3)")
    args = ap.parse_args()
    np.seterr(all="ignore")
    writing(args.seconds)
    cdr(args.frames_seconds)
    protobuf(args.frames_seconds)


if __name__ == "__main__":
    main()
