"""``demo --foxglove`` spoken to as a Foxglove WebSocket client: server info, channel
advertisements, subscribe, receive, decode with the advertised schema, and a refused publish.

foxglove-sdk's server speaks the Foxglove WebSocket protocol under the subprotocol name
``foxglove.sdk.v1`` (the same messages as ``foxglove.websocket.v1``, renamed; the SDK's server
refuses the old name with HTTP 400), so that is the name a client offers.
"""

from __future__ import annotations

import base64
import json
import os
import re
import struct
import subprocess
import sys
import time

import pytest

from jerboa_lab.exports import foxglove as fx
from jerboa_lab.webui.headless_browser import stop_process
from jerboa_lab.webui.server import free_port

SUBPROTOCOL = "foxglove.sdk.v1"


def _start_demo(tmp_path, fox_port: int, extra: tuple[str, ...] = ()):
    log_path = tmp_path / "demo.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "jerboa_lab", "demo", "--foxglove", "--foxglove-port",
             str(fox_port), "--port", str(free_port()), "--no-record", "--body", "planar",
             "--no-arm", "--duration", "120", *extra],
            stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
    end = time.monotonic() + 60
    while time.monotonic() < end:
        text = log_path.read_text(errors="replace")
        m = re.search(r"Foxglove \(read-only\):\s+ws://([\d.]+):(\d+)", text)
        if m:
            return proc, log_path, m.group(1), int(m.group(2))
        if proc.poll() is not None:
            raise AssertionError(f"demo exited early:\n{text}")
        time.sleep(0.2)
    stop_process(proc)
    raise AssertionError(f"demo never announced its Foxglove server:\n{log_path.read_text()}")


def _decoder(ch: dict):
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory

    assert ch["encoding"] == "protobuf" and ch["schemaEncoding"] == "protobuf"
    schema = Schema(
        id=1, name=ch["schemaName"], encoding="protobuf", data=base64.b64decode(ch["schema"])
    )
    return DecoderFactory().decoder_for("protobuf", schema)


@pytest.mark.slow
def test_demo_serves_the_channels_read_only_over_the_foxglove_websocket(tmp_path, profile):
    from websockets.sync.client import connect

    port = free_port()
    proc, log_path, host, announced = _start_demo(tmp_path, port)
    try:
        assert (host, announced) == ("127.0.0.1", port)  # loopback unless told otherwise
        with connect(f"ws://{host}:{port}", subprotocols=[SUBPROTOCOL], open_timeout=20) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            info, channels = None, {}
            end = time.monotonic() + 30
            while (
                info is None or len(channels) < len(fx.channel_specs())
            ) and time.monotonic() < end:
                msg = ws.recv(timeout=10)
                if isinstance(msg, str):
                    d = json.loads(msg)
                    if d["op"] == "serverInfo":
                        info = d
                    elif d["op"] == "advertise":
                        channels.update({c["topic"]: c for c in d["channels"]})
            assert info is not None
            # read-only: nothing a client could publish, call or set
            for cap in ("clientPublish", "services", "parameters", "parametersSubscribe"):
                assert cap not in info.get("capabilities", []), cap
            assert set(channels) == set(fx.channel_specs())
            assert channels[fx.LOG_TOPIC]["schemaName"] == "foxglove.Log"
            assert channels[fx.TF_TOPIC]["schemaName"] == "foxglove.FrameTransforms"

            tel_ch, tf_ch = channels[fx.TELEMETRY_TOPIC], channels[fx.TF_TOPIC]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 1, "channelId": tel_ch["id"]}, {"id": 2, "channelId": tf_ch["id"]}]}))  # fmt: skip
            decode = {1: _decoder(tel_ch), 2: _decoder(tf_ch)}
            got: dict[int, list] = {1: [], 2: []}
            end = time.monotonic() + 60
            while (len(got[1]) < 200 or len(got[2]) < 10) and time.monotonic() < end:
                msg = ws.recv(timeout=20)
                if isinstance(msg, bytes) and msg[0] == 0x01:  # MessageData
                    sub, t_ns = struct.unpack_from("<IQ", msg, 1)
                    got[sub].append((t_ns, decode[sub](msg[13:])))
            assert len(got[1]) >= 200 and len(got[2]) >= 10, {k: len(v) for k, v in got.items()}
            rows = [m for _, m in got[1]]
            t_unix = [m.t_unix_s for m in rows]
            assert t_unix == sorted(t_unix)
            assert all(t == round(m.t_unix_s * 1e9) for t, m in got[1])  # log time = sample time
            steps = {round((b - a) * 500) for a, b in zip(t_unix, t_unix[1:], strict=False)}
            assert steps == {1}  # every 2 ms row, none skipped or repeated
            ok = [m for m in rows if m.valid]
            assert len(ok) > 100
            rho_l = profile.robot.leg_length_m
            for m in ok:  # SI and self-consistent (the disarmed robot rests on its boom)
                assert 0.0 < m.z_m < 0.5 and 0.0 < m.leg_length_m <= rho_l
                assert m.theta_s_rad == m.theta1_rad + m.phi1_rad
            chain = {
                (tr.parent_frame_id, tr.child_frame_id) for _, m in got[2] for tr in m.transforms
            }
            assert chain == {("world", "boom"), ("boom", "body"), ("body", "leg"), ("leg", "toe"),
                             ("body", "tail")}  # fmt: skip
            # across channels: each transform's hip height is its telemetry row's z_m
            by_time = {t: m for t, m in got[1]}
            both = [(by_time[t], m) for t, m in got[2] if t in by_time]
            assert len(both) >= 5
            for row, tfm in both:
                tr = {x.child_frame_id: x.translation for x in tfm.transforms}
                assert tr["boom"].z + tr["body"].z == pytest.approx(row.z_m, abs=1e-12)
                assert tr["toe"].z == -row.leg_length_m
            ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [1, 2]}))
            # a client trying to publish is refused (no clientPublish capability)
            ws.send(json.dumps({"op": "advertise", "channels": [
                {"id": 1, "topic": "/jerboa/foxglove/log", "encoding": "json", "schemaName": "x"}]}))  # fmt: skip
            end = time.monotonic() + 20
            status = None
            while status is None and time.monotonic() < end:
                msg = ws.recv(timeout=20)
                if isinstance(msg, str) and json.loads(msg)["op"] == "status":
                    status = json.loads(msg)
            assert (
                status is not None and status["level"] == 2 and "clientPublish" in status["message"]
            )
    finally:
        stop_process(proc)  # SIGTERM: the CLI shuts down cleanly and says "interrupted"
    out = log_path.read_text()
    assert proc.returncode == 130 and "interrupted" in out, out  # docs/cli.md: 130 interrupted
    assert "Traceback" not in out and "internal error" not in out, out
