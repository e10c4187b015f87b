"""The shape of ``jerboa_lab.ingest.mcap``: decoders looked up by encoding name, no import cycles,
no private names shared between its modules."""

from __future__ import annotations

import ast
import io
import struct
from pathlib import Path

import numpy as np
from mcap.writer import Writer

from jerboa_lab.ingest.mcap import read_mcap
from jerboa_lab.ingest.mcap.decoders import FRAME_DECODERS, MESSAGE_DECODERS, frame_decoder
from jerboa_lab.ingest.mcap.scan import ChannelRec, SchemaRec
from jerboa_lab.model.frames import FrameBatch

PKG = Path(__file__).resolve().parents[2] / "jerboa_lab" / "ingest" / "mcap"
ENC = "x-test-frame"  # a made-up encoding: 4-byte id + 8 data bytes, log time = receive time
T0_NS = 1_765_000_000 * 10**9


def _file(ids: list[int]) -> bytes:
    buf = io.BytesIO()
    w = Writer(buf)
    w.start("", "test")
    cid = w.register_channel("/can", ENC, 0)
    for i, a in enumerate(ids):
        w.add_message(cid, T0_NS + i * 10**6, struct.pack("<I8s", a, bytes([i] * 8)), T0_NS)
    w.finish()
    return buf.getvalue()


class _TestDecoder:
    role = "test-frame"

    def __call__(self, blk, problems):
        m = blk.matrix(12)
        n = len(m)
        ids = np.ascontiguousarray(m[:, :4]).view("<u4")[:, 0]
        t = blk.log_time.astype(np.float64) * 1e-9
        return FrameBatch(t, ids, np.full(n, 8, np.uint8), m[:, 4:].copy(), np.zeros(n, np.uint8))


def test_the_registered_encodings():
    assert set(FRAME_DECODERS) == {"jerboa-frame-block-v1", "cdr", "json", "protobuf"}
    assert set(MESSAGE_DECODERS) == {"cdr", "json", "protobuf"}


def test_a_factory_returns_none_for_a_channel_without_frames():
    frame = SchemaRec(2, "can_msgs/msg/Frame", "ros2msg", b"")
    assert frame_decoder(ChannelRec(4, 2, "/can", "cdr", {}), frame, b"").role == "ros2-frame"
    ch = ChannelRec(1, 1, "/chatter", "cdr", {})
    s = SchemaRec(1, "std_msgs/msg/String", "ros2msg", b"string data\n")
    assert frame_decoder(ch, s, b"") is None
    assert frame_decoder(ChannelRec(2, 0, "/j", "json", {}), None, b'{"x": 1}') is None
    assert frame_decoder(ChannelRec(3, 0, "/u", "no-such-encoding", {}), None, b"") is None


def test_read_mcap_decodes_through_the_table(monkeypatch):
    ids = [0x100, 0x1FF, 0x7, 0x123]
    data = _file(ids)
    assert read_mcap(data).kind == "no-frames"  # not registered: nothing to read
    monkeypatch.setitem(FRAME_DECODERS, ENC, lambda ch, schema, sample: _TestDecoder())
    res = read_mcap(data)
    assert res.kind == "can-frames" and res.channels[0].role == "test-frame"
    assert res.frames.arb_id.tolist() == ids
    assert res.frames.data[:, 0].tolist() == [0, 1, 2, 3]
    # 1 ms apart, read back to float64's resolution at 1.8e9 s (2.4e-7 s)
    assert np.allclose(res.frames.t - 1_765_000_000, np.arange(4) * 1e-3, rtol=0, atol=5e-7)


def _imports(path: Path) -> list[tuple[str, str]]:
    out = []
    for n in ast.walk(ast.parse(path.read_text())):
        if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("jerboa_lab.ingest.mcap"):
            out += [(n.module or "", a.name) for a in n.names]
    return out


def test_no_cycles_and_no_private_names_across_modules():
    mods = {
        ".".join(p.relative_to(PKG.parents[2]).with_suffix("").parts).removesuffix(".__init__"): p
        for p in PKG.rglob("*.py")
    }
    graph: dict[str, set[str]] = {}
    for m, p in mods.items():
        imps = _imports(p)
        assert not [x for x in imps if x[1].startswith("_")], f"{m} imports a private name"
        deps = {f"{mod}.{name}" if f"{mod}.{name}" in mods else mod for mod, name in imps}
        graph[m] = {d for d in deps if d != m and not m.startswith(d + ".")}
    done: set[str] = set()

    def visit(m: str, path: tuple[str, ...]) -> None:
        assert m not in path, f"import cycle: {' -> '.join((*path, m))}"
        if m in done:
            return
        for d in graph.get(m, ()):
            visit(d, (*path, m))
        done.add(m)

    for m in mods:
        visit(m, ())
    assert len(mods) >= 10


def test_the_old_modules_are_gone():
    ingest = PKG.parent
    assert not [
        n for n in ("mcapfmt.py", "mcap_recover.py", "mcap_thirdparty.py") if (ingest / n).exists()
    ]


def test_frame_blocks_on_another_topic_go_through_the_table():
    """A frame-block channel that is not a recording's (another topic) is read by its decoder;
    a damaged block costs that block only."""
    from jerboa_lab.ingest.mcap.decoders.frameblock import FRAME_BLOCK_ENCODING, encode_frame_block

    rng = np.random.default_rng(3)
    n = 50
    fb = FrameBatch(
        1_765_000_000.0 + np.arange(n) * 1e-3,
        rng.integers(0, 0x7FF, n).astype(np.uint32),
        np.full(n, 8, np.uint8),
        rng.integers(0, 256, (n, 8)).astype(np.uint8),
        np.zeros(n, np.uint8),
    )
    buf = io.BytesIO()
    w = Writer(buf)
    w.start("", "test")
    cid = w.register_channel("/robot2/frames", FRAME_BLOCK_ENCODING, 0)
    w.add_message(cid, T0_NS, encode_frame_block(fb.take(slice(0, 30))), T0_NS)
    w.add_message(cid, T0_NS + 1, encode_frame_block(fb.take(slice(30, 40)))[:-5], T0_NS)
    w.add_message(cid, T0_NS + 2, encode_frame_block(fb.take(slice(40, n))), T0_NS)
    w.finish()
    res = read_mcap(buf.getvalue())
    assert res.kind == "can-frames" and res.channels[0].role == "jerboa-frames"
    keep = np.r_[0:30, 40:n]
    assert np.array_equal(res.frames.t, fb.t[keep])  # bit-exact: the times are delta-coded bits
    assert np.array_equal(res.frames.arb_id, fb.arb_id[keep])
    assert np.array_equal(res.frames.data, fb.data[keep])
    assert sum("frame block skipped" in p for p in res.problems) == 1
