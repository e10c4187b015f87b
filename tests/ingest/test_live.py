"""Live bus: spec syntax, the lossless receive path, sending, listeners, recording, socketcand."""

from __future__ import annotations

import socket
import threading
import time
import uuid

import numpy as np
import pytest

from jerboa_lab.errors import ConfigError, SafetyError
from jerboa_lab.ingest.livebus import FrameRing, LiveBusSource, parse_bus_spec

FAST = (
    "Boom",
    "MotorStatusHipLeft",
    "MotorStatusHipRight",
    "MotorStatusTailA",
    "MotorStatusTailB",
    "MotorCommandHipLeft",
    "MotorCommandHipRight",
    "MotorCommandTailA",
    "MotorCommandTailB",
    "ControllerState",
)


def channel() -> str:
    return f"test-{uuid.uuid4().hex[:8]}"


def tick_frames(profile, ticks: int, t0: float = 0.0):
    """Messages of ``ticks`` 2 ms cycles of the profile's 500 Hz messages, counters rolling.

    Timestamped as a robot's interface would (t0 + 2 ms per cycle); a sending virtual bus opened
    with ``preserve_timestamps=True`` keeps them, so a stalled sender thread does not look like a
    gap of hundreds of frames to the counter accounting.
    """
    import can

    codec = profile.codec
    out = []
    k = np.arange(ticks)
    for name in FAST:
        lay = codec.messages[name]
        kw = {"counter": k % 256}
        if name == "Boom":
            kw["yaw"] = 1e-3 * k
        data = codec.encode(name, ticks, **kw)
        out.append([(lay.frame_id, bytes(d[: lay.length])) for d in data])
    msgs = []
    for i in range(ticks):
        for j, per_msg in enumerate(out):
            arb, payload = per_msg[i]
            msgs.append(
                can.Message(
                    timestamp=t0 + 0.002 * i + 1e-5 * j,
                    arbitration_id=arb,
                    data=payload,
                    is_extended_id=False,
                )
            )
    return msgs


def wait_for_peer(ch: str, n: int = 2, timeout: float = 5.0) -> None:
    from can.interfaces import virtual

    t0 = time.monotonic()
    while len(virtual.channels.get(ch, [])) < n:
        if time.monotonic() - t0 > timeout:
            raise TimeoutError(f"no receiver on virtual channel {ch}")
        time.sleep(0.01)


# ------------------------------------------------------------------------------------- spec


@pytest.mark.parametrize(
    ("spec", "iface", "chan", "opts"),
    [
        ("socketcan:can0", "socketcan", "can0", {}),
        ("pcan:PCAN_USBBUS1,bitrate=500000", "pcan", "PCAN_USBBUS1", {"bitrate": 500000}),
        ("virtual:jerboa", "virtual", "jerboa", {}),
        ("virtual", "virtual", "jerboa", {}),
        ("kvaser:0,bitrate=1000000,fd=false", "kvaser", 0, {"bitrate": 1000000, "fd": False}),
        ("socketcand:127.0.0.1:29536", "socketcand", "can0", {"host": "127.0.0.1", "port": 29536}),
        (
            "socketcand:10.0.0.2:29536:vcan1",
            "socketcand",
            "vcan1",
            {"host": "10.0.0.2", "port": 29536},
        ),
        ("socketcand:[::1]:29536", "socketcand", "can0", {"host": "::1", "port": 29536}),
    ],
)
def test_bus_spec_syntax(spec, iface, chan, opts):
    s = parse_bus_spec(spec)
    assert (s.interface, s.channel) == (iface, chan)
    assert dict(s.options) == opts


@pytest.mark.parametrize(
    ("spec", "msg"),
    [
        ("cann:can0", "unknown CAN interface"),
        ("socketcan", "missing channel"),
        ("socketcand:127.0.0.1", "socketcand:HOST:PORT"),
        ("socketcand:127.0.0.1:http", "not a number"),
        ("socketcand:127.0.0.1:70000", "out of range"),
        ("pcan:PCAN_USBBUS1,500000", "key=value"),
        ("pcan:PCAN_USBBUS1,bitrate=fast", "bitrate"),
    ],
)
def test_bad_specs_explain_the_syntax(spec, msg):
    with pytest.raises(ConfigError, match=msg):
        parse_bus_spec(spec)


def test_bitrate_option_overrides_spec():
    assert parse_bus_spec("pcan:PCAN_USBBUS1,bitrate=250000", bitrate=500000).bitrate == 500000


# ------------------------------------------------------------------------------------- ring


def test_ring_never_blocks_counts_overflow_and_keeps_order():
    r = FrameRing(100)
    for i in range(150):
        r.put(float(i), i, 8, 0, bytes([i % 256] * 8))
    assert r.overflow == 50 and r.written == 100
    a = r.drain()
    assert a["t"].tolist() == list(range(100))
    for i in range(150, 230):  # wraps around the end of the buffer
        r.put(float(i), i, 3, 1, bytes([i % 256] * 3))
    b = r.drain()
    assert b["id"].tolist() == list(range(150, 230))
    assert b["data"][:, :3].tolist() == [[i % 256] * 3 for i in range(150, 230)]
    assert not b["data"][:, 3:].any() and (b["dlc"] == 3).all()
    assert len(r.drain()) == 0


# ------------------------------------------------------------------------------------- live


@pytest.mark.slow
def test_live_loss_test_sent_received_recorded_decoded(profile, tmp_path):
    """20k frames through a virtual bus with recording on: every one received, recorded, decoded."""
    import can

    from jerboa_lab.ingest import load
    from jerboa_lab.ingest.mcap import read_recording

    ch = channel()
    msgs = tick_frames(profile, 2000, t0=time.time())  # 20 000 frames
    out = tmp_path / "live.mcap"
    src = LiveBusSource(f"virtual:{ch}", profile, record_path=out, metadata={"body": "planar"})
    src.start()
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    try:
        for m in msgs:
            tx.send(m)
        deadline = time.monotonic() + 60  # generous: CI machines are shared
        while src.stats().frames < len(msgs) and time.monotonic() < deadline:
            time.sleep(0.05)
        tel = src.telemetry_window(2.0)
    finally:
        src.stop()
        tx.shutdown()
    st = src.stats()
    assert st.received == st.frames == st.recorded_frames == len(msgs)
    assert st.overflow == 0 and st.dropped == 0
    assert st.decodable_frames == len(msgs)
    assert len(tel) > 0 and np.isfinite(tel["yaw_rad"]).any()
    rec = read_recording(out)
    assert len(rec.frames) == len(msgs)
    assert rec.session["body"] == "planar"
    sent_ids = np.array([m.arbitration_id for m in msgs])
    assert np.array_equal(rec.frames.arb_id, sent_ids)  # and in order
    np.testing.assert_allclose(rec.frames.t, [m.timestamp for m in msgs], rtol=0, atol=1e-6)
    offline = load(out)
    assert sum(offline.meta.frame_counts.values()) == len(msgs)


def test_send_encodes_and_only_lab_messages_go_out(profile):
    import can

    ch = channel()
    rx = can.Bus(interface="virtual", channel=ch)
    with LiveBusSource(f"virtual:{ch}", profile) as src:
        src.send("GainSet", {"param": profile.gains["k_t"].id, "seq": 7, "value": 7.25})
        src.send("EStop", {"magic": 0xA5, "reason": 3})
        with pytest.raises(SafetyError, match="MotorCommandHipLeft"):
            src.send("MotorCommandHipLeft", {"torque": 1.0})
        with pytest.raises(ConfigError, match="finite"):
            src.send("GainSet", {"param": 0, "seq": 8, "value": float("nan")})
        with pytest.raises(ConfigError, match="no signal"):
            src.send("GainSet", {"gain": 1.0})
        with pytest.raises(ConfigError, match="no message"):
            src.send("Nope", {})
        got = [rx.recv(1.0), rx.recv(1.0)]
        assert rx.recv(0.2) is None  # nothing else was sent
    rx.shutdown()
    db = profile.db
    gs = db.decode_message(got[0].arbitration_id, got[0].data)
    assert got[0].arbitration_id == db.get_message_by_name("GainSet").frame_id
    assert gs["param"] == 0 and gs["seq"] == 7 and gs["value"] == pytest.approx(7.25)
    es = db.decode_message(got[1].arbitration_id, got[1].data)
    assert es["magic"] == 0xA5 and es["reason"] == 3
    assert src.sent == 2


def test_listeners_get_control_frames_and_state_changes(profile, tmp_path):
    import can

    from jerboa_lab.ingest.mcap import read_recording

    codec = profile.codec
    ch = channel()
    calls: list = []
    out = tmp_path / "gains.mcap"
    src = LiveBusSource(f"virtual:{ch}", profile, record_path=out)
    src.add_listener(["GainAck", "ControllerState"], lambda n, t, s: calls.append((n, t, s)))
    src.start()
    tx = can.Bus(interface="virtual", channel=ch)
    try:
        lay = codec.messages["ControllerState"]
        # 300 ControllerState frames; mode changes twice, counter every frame
        modes = np.r_[np.zeros(100), np.ones(100), 2 * np.ones(100)]
        data = codec.encode("ControllerState", 300, mode=modes, counter=np.arange(300) % 256)
        for d in data:
            tx.send(
                can.Message(arbitration_id=lay.frame_id, data=bytes(d[:8]), is_extended_id=False)
            )
        src.send("GainSet", {"param": 1, "seq": 9, "value": 0.2})
        ack = codec.encode("GainAck", 1, param=1, seq=9, status=1, value=0.2)[0]
        tx.send(
            can.Message(
                arbitration_id=codec.messages["GainAck"].frame_id,
                data=bytes(ack),
                is_extended_id=False,
            )
        )
        deadline = time.monotonic() + 5
        while len(calls) < 4 and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        src.stop()
        tx.shutdown()
    states = [c for c in calls if c[0] == "ControllerState"]
    assert [s[2]["mode"] for s in states] == [0.0, 1.0, 2.0]
    acks = [c for c in calls if c[0] == "GainAck"]
    assert (
        len(acks) == 1 and acks[0][2]["status"] == 1 and acks[0][2]["value"] == pytest.approx(0.2)
    )
    ev = read_recording(out).events
    kinds = [(e.kind, e.data.get("sent_by_host")) for e in ev]
    assert ("GainSet", True) in kinds and ("GainAck", False) in kinds
    gainset = next(e for e in ev if e.kind == "GainSet")
    assert gainset.data["gain"] == "k_p" and gainset.data["value"] == pytest.approx(0.2)
    ackev = next(e for e in ev if e.kind == "GainAck")
    assert ackev.data["status_name"] == "clamped"


# ------------------------------------------------------------------------------------- socketcand


class FakeSocketcand:
    """The server side of socketcand's raw mode, enough for python-can's client."""

    def __init__(self, frames: list[str]):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(1)
        self.port = self.sock.getsockname()[1]
        self.frames = frames
        self.received: list[str] = []
        self.thread = threading.Thread(target=self.serve, daemon=True)
        self.thread.start()

    def serve(self) -> None:
        conn, _ = self.sock.accept()
        with conn:
            conn.sendall(b"< hi >")
            for _ in range(2):  # < open can0 >, < rawmode >
                self.received.append(conn.recv(256).decode())
                conn.sendall(b"< ok >")
            conn.sendall("".join(self.frames).encode())
            conn.settimeout(2.0)
            try:
                while True:
                    b = conn.recv(4096)
                    if not b:
                        break
                    self.received.append(b.decode())
            except OSError:
                pass


def test_socketcand_source_receives_over_tcp(profile):
    codec = profile.codec
    lay = codec.messages["Boom"]
    n = 500
    data = codec.encode("Boom", n, counter=np.arange(n) % 256, yaw=0.25)
    t0 = time.time()
    frames = [
        f"< frame {lay.frame_id:03X} {t0 + 0.002 * i:.6f} {bytes(d).hex().upper()} >"
        for i, d in enumerate(data)
    ]
    server = FakeSocketcand(frames)
    src = LiveBusSource(f"socketcand:127.0.0.1:{server.port}", profile)
    with src:
        deadline = time.monotonic() + 5
        while src.stats().frames < n and time.monotonic() < deadline:
            time.sleep(0.02)
        src.send("LabHeartbeat", {"counter": 5})
        time.sleep(0.1)
    st = src.stats()
    assert server.received[0] == "< open can0 >" and server.received[1] == "< rawmode >"
    assert st.per_id[lay.frame_id].frames == n and st.per_id[lay.frame_id].dropped == 0
    assert st.per_id[lay.frame_id].rate_hz == pytest.approx(500.0, rel=1e-3)
    assert any("< send 012 1 5 >" in r for r in server.received)
    tel = src.telemetry_window()
    assert np.nanmax(np.abs(tel["yaw_rad"] - 0.25)) < 1e-3


# ------------------------------------------------------------------------------------- sources


def test_open_source_picks_the_implementation(profile, tmp_path):
    from jerboa_lab.errors import InputFormatError
    from jerboa_lab.ingest import open_source
    from jerboa_lab.ingest.canlog import CanLogSource, read_log, write_log
    from jerboa_lab.ingest.sources import McapSource, source_kind
    from jerboa_lab.model.frames import FrameBatch

    codec = profile.codec
    fb = codec.batch("Boom", 1.7e9 + np.arange(1000) * 0.002, codec.encode("Boom", 1000))
    write_log(tmp_path / "a.log", fb)
    with open_source(tmp_path / "a.log", profile=profile, chunk=400) as src:
        assert isinstance(src, CanLogSource)
        parts = list(src.batches())
    assert [len(p) for p in parts] == [400, 400, 200]  # read in chunks, not all at once
    assert np.array_equal(FrameBatch.concat(parts).data, read_log(tmp_path / "a.log")[0].data)
    assert isinstance(open_source(tmp_path / "x.mcap"), McapSource)
    assert isinstance(open_source(f"virtual:{channel()}", profile=profile), LiveBusSource)
    assert source_kind("socketcand:127.0.0.1:29536") == "live"
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(InputFormatError, match="unknown file type"):
        open_source(tmp_path / "notes.txt")
    with pytest.raises(ConfigError, match="neither an existing file"):
        open_source("run_without_suffix")


def test_live_batches_iterator(profile):
    import can

    ch = channel()
    src = LiveBusSource(f"virtual:{ch}", profile, telemetry=False)
    got: list = []

    def consume() -> None:
        for b in src.batches():
            got.append(b)

    th = threading.Thread(target=consume)
    th.start()
    wait_for_peer(ch, 1)
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    msgs = tick_frames(profile, 100, t0=time.time())
    for m in msgs:
        tx.send(m)
    deadline = time.monotonic() + 20
    while sum(len(b) for b in got) < len(msgs) and time.monotonic() < deadline:
        time.sleep(0.02)
    src.stop()
    th.join(10)
    tx.shutdown()
    assert not th.is_alive()
    assert sum(len(b) for b in got) == len(msgs)


def test_frames_are_handed_on_when_they_arrive_not_at_the_next_interval(profile):
    """With a 2 s batch interval, a burst reaches the batch taps within a fraction of it: the
    pump runs when the receive thread has drained frames (the fixed-interval pump made the
    taps wait up to the whole interval, the latency the page showed)."""
    import can

    ch = channel()
    src = LiveBusSource(f"virtual:{ch}", profile, telemetry=False, batch_interval_s=2.0)
    arrived: list[float] = []
    src.add_batch_tap(lambda b: arrived.append(time.monotonic()))
    src.start()
    try:
        wait_for_peer(ch, 1)
        time.sleep(2.5)  # the pump is past its start; taps only see batches from here
        arrived.clear()
        tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
        delays = []
        for k in range(3):
            t_sent = time.monotonic()
            for m in tick_frames(profile, 5, t0=time.time()):
                tx.send(m)
            deadline = t_sent + 5.0
            while not arrived and time.monotonic() < deadline:
                time.sleep(0.002)
            assert arrived, f"burst {k}: not handed on within 5 s"
            delays.append(arrived[0] - t_sent)
            arrived.clear()
            time.sleep(0.3 + 0.5 * k)  # a different phase of the 2 s interval each time
        tx.shutdown()
    finally:
        src.stop()
    assert max(delays) < 1.0, delays  # the interval pump: up to 2 s, on average 1 s


def test_a_continuous_stream_is_pumped_at_most_every_min_interval(profile):
    """A bus that never goes quiet does not make the pump run per frame: at most one batch
    every ``batch_min_interval_s``, and every frame still arrives."""
    import can

    ch = channel()
    src = LiveBusSource(
        f"virtual:{ch}", profile, telemetry=False, batch_interval_s=0.5, batch_min_interval_s=0.1
    )
    batches: list[tuple[float, int]] = []
    src.add_batch_tap(lambda b: batches.append((time.monotonic(), len(b))))
    src.start()
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    try:
        wait_for_peer(ch, 2)
        msgs = tick_frames(profile, 750, t0=time.time())  # 7,500 frames
        t0 = time.monotonic()
        for i, m in enumerate(msgs):
            tx.send(m)
            if i % 10 == 9:
                time.sleep(0.0015)  # a frame burst every 1.5 ms for about 1.5 s
        span = time.monotonic() - t0
        deadline = time.monotonic() + 10
        while sum(n for _, n in batches) < len(msgs) and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        tx.shutdown()
        src.stop()
    assert sum(n for _, n in batches) == len(msgs)
    during = [t for t, _ in batches if t <= t0 + span]
    gaps = np.diff(during)
    # never much faster than 0.1 s (tap times also carry each batch's own processing time)
    assert len(during) >= 2 and gaps.min() >= 0.08, gaps
    assert len(during) <= span / 0.1 + 2
    # and driven by the arrivals, not by the 0.5 s interval
    assert np.median(gaps) < 0.25, gaps
