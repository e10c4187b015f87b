"""The ingest CLIs end to end: info, convert, record, calibrate; errors are one line, no traceback."""

from __future__ import annotations

import json
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.cli import main
from jerboa_lab.ingest import load, read_frames
from jerboa_lab.ingest.canlog import read_log, write_log
from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import MOTORS, load_profile, motor_message


def _send_when_listening(ch: str, msgs: list) -> None:
    """A bus peer: wait until the CLI under test opens virtual channel ``ch``, then send ``msgs``."""
    import can
    from can.interfaces import virtual

    t0 = time.monotonic()
    while len(virtual.channels.get(ch, [])) < 1 and time.monotonic() - t0 < 10:
        time.sleep(0.01)
    bus = can.Bus(interface="virtual", channel=ch)
    for m in msgs:
        bus.send(m)
    bus.shutdown()


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def robot_frames(
    profile, seconds: float = 2.0, positions=None, yaw=0.0, noise=0.0, seed=0
) -> FrameBatch:
    """All 500 Hz status messages of a robot holding still at raw encoder ``positions``."""
    codec = profile.codec
    rng = np.random.default_rng(seed)
    n = int(seconds * 500)
    t = 1.75e9 + np.arange(n) * 0.002
    k = np.arange(n) % 256
    positions = positions or {}
    parts = [
        codec.batch(
            "Boom",
            t,
            codec.encode(
                "Boom", n, yaw=yaw + rng.normal(0, noise, n), elevation=0.1, pitch=0.02, counter=k
            ),
        )
    ]
    for i, m in enumerate(MOTORS):
        name = motor_message("MotorStatus", m)
        pos = positions.get(m, 0.0) + rng.normal(0, noise, n)
        data = codec.encode(name, n, position=pos, counter=k, temperature=30)
        parts.append(codec.batch(name, t + 1e-4 * (i + 1), data))
    return FrameBatch.concat(parts).sorted_by_time()


def test_info_on_an_asc_sample(capsys, testdata):
    import can

    path = testdata / "can_samples" / "python-can" / "issue_1256.asc"
    code, out, _ = run_cli(capsys, "info", path, "--json")
    assert code == 0
    d = json.loads(out)
    ref = list(can.LogReader(str(path)))
    assert d["frames"] == len(ref) == 1457
    per = {v["arb_id"]: v["frames"] for v in d["bus"]["per_id"].values()}
    want: dict[int, int] = {}
    for m in ref:
        want[m.arbitration_id] = want.get(m.arbitration_id, 0) + 1
    assert per == want
    assert d["duration_s"] == pytest.approx(ref[-1].timestamp - ref[0].timestamp, abs=1e-6)
    code, text, _ = run_cli(capsys, "info", path)
    assert code == 0 and "bus load" in text and "0x064 (unknown)" in text


def test_info_reports_drops_of_a_jerboa_log(capsys, profile, tmp_path):
    fb = robot_frames(profile, 2.0)
    keep = np.ones(len(fb), bool)
    boom = np.flatnonzero(fb.arb_id == profile.frame_id("Boom"))
    keep[boom[100:400]] = False  # 300 Boom frames (0.6 s: more than a counter wrap)
    write_log(tmp_path / "drops.log", fb.take(keep))
    code, out, _ = run_cli(capsys, "info", tmp_path / "drops.log", "--json")
    assert code == 0
    d = json.loads(out)
    assert d["bus"]["per_id"]["0x100 Boom"]["dropped"] == 300
    assert d["bus"]["dropped"] == 300
    assert d["bus"]["unknown_ids"] == {}


def test_screen_format_error_is_one_line(capsys, testdata):
    path = testdata / "can_samples" / "open3e-fork" / "candump_screenformat.log"
    code, out, err = run_cli(capsys, "info", path)
    assert code == 1
    assert err.startswith("jerboa-lab: error: ") and "line 1" in err and "screen format" in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_bad_profile_is_a_clean_error(capsys, testdata, tmp_path):
    from jerboa_lab.model.profile import DATA_DIR

    bad = testdata / "can_samples" / "cantools" / "bad_message_length.dbc"
    toml = tmp_path / "bad.toml"
    toml.write_text(
        (DATA_DIR / "jerboa-boom-v1.toml").read_text().replace("jerboa-boom-v1.dbc", str(bad))
    )
    log = testdata / "can_samples" / "derived" / "issue_1256_from_asc.log"
    code, _, err = run_cli(capsys, "info", log, "--profile", toml)
    assert code == 1 and "invalid DBC" in err and "Traceback" not in err


def test_convert_round_trips_frames_through_mcap(capsys, testdata, tmp_path):
    src = testdata / "can_samples" / "python-can" / "issue_1256.asc"
    mcap, log, blf = tmp_path / "a.mcap", tmp_path / "b.log", tmp_path / "c.blf"
    assert run_cli(capsys, "convert", src, "-o", mcap)[0] == 0
    assert run_cli(capsys, "convert", mcap, "-o", log)[0] == 0
    assert run_cli(capsys, "convert", log, "-o", blf)[0] == 0
    a, _ = read_log(src)
    m, info = read_frames(mcap)
    assert info.metadata["jerboa.session.converted_from"] == str(src)
    for other in (m, read_log(log)[0], read_log(blf)[0]):
        assert np.array_equal(other.arb_id, a.arb_id)
        assert np.array_equal(other.data, a.data) and np.array_equal(other.dlc, a.dlc)
        np.testing.assert_allclose(other.t, a.t, atol=2e-6, rtol=0)
    code, _, err = run_cli(capsys, "convert", src, "-o", mcap)
    assert code == 1 and "--force" in err


def test_info_on_a_truncated_recording(capsys, profile, tmp_path):
    from jerboa_lab.ingest.mcap import RecordingWriter, read_recording

    fb = robot_frames(profile, 4.0)
    path = tmp_path / "full.mcap"
    w = RecordingWriter(path, profile, metadata={"body": "vertical"})
    for i in range(0, len(fb), 2500):  # 1 s of frames per write: one chunk each
        w.write_frames(fb.take(slice(i, i + 2500)))
    w.close()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])  # the recorder died: no summary, no footer
    want = len(read_recording(cut).frames)
    assert 0 < want < len(fb)
    code, out, err = run_cli(capsys, "info", cut, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["truncated"] is True and d["frames"] == want
    got, _, total = d["recovered"].split()[:3]
    assert int(total) == int(len(data) * 0.7) and 0 < int(got) <= int(total)
    code, text, _ = run_cli(capsys, "info", cut)
    assert "truncated   YES: recovered" in text and f"{want} frames read" in text


def test_convert_telemetry_tables(capsys, profile, tmp_path):
    import pandas as pd
    from scipy.io import loadmat

    write_log(tmp_path / "robot.log", robot_frames(profile, 1.0, positions={"hip_left": 0.3}))
    tel = load(tmp_path / "robot.log")
    for sfx in (".csv", ".parquet", ".mat"):
        out = tmp_path / f"robot{sfx}"
        code, text, _ = run_cli(capsys, "convert", tmp_path / "robot.log", "-o", out)
        assert code == 0 and f"{len(tel)} rows" in text
    pq = pd.read_parquet(tmp_path / "robot.parquet")
    csv = pd.read_csv(tmp_path / "robot.csv")
    mat = loadmat(tmp_path / "robot.mat")
    for col in ("t_s", "pos_hip_left_rad", "yaw_rad", "valid"):
        want = tel[col].astype(float)
        np.testing.assert_allclose(pq[col].to_numpy(float), want, rtol=1e-12, equal_nan=True)
        np.testing.assert_allclose(csv[col].to_numpy(float), want, rtol=1e-8, equal_nan=True)
        np.testing.assert_allclose(mat[col].ravel().astype(float), want, rtol=1e-12, equal_nan=True)
    assert np.nanmean(tel["pos_hip_left_rad"]) == pytest.approx(0.3, abs=1e-4)
    assert json.loads(str(mat["meta_json"][0]))["profile_name"] == "jerboa-boom-v1"


def test_record_from_a_virtual_bus(capsys, profile, tmp_path):

    from jerboa_lab.ingest.mcap import read_recording

    ch = f"rec-{uuid.uuid4().hex[:8]}"
    fb = robot_frames(profile, 1.0)
    msgs = fb.to_messages()
    out = tmp_path / "rec.mcap"

    th = threading.Thread(target=_send_when_listening, args=(ch, msgs))
    th.start()
    code, _, err = run_cli(
        capsys,
        "record",
        "--can",
        f"virtual:{ch}",
        "-o",
        out,
        "--duration",
        "1.5",
        "--body",
        "point mass",
        "--tail-mass",
        "0.1",
        "--note",
        "first",
        "--note",
        "second",
    )
    th.join()
    assert code == 0, err
    rec = read_recording(out)
    assert len(rec.frames) == len(msgs)
    assert np.array_equal(rec.frames.data, fb.data)
    s = rec.session
    assert s["body"] == "point-mass" and float(s["tail_mass_kg"]) == 0.1
    assert s["notes"] == "first\nsecond" and s["source"] == f"virtual:{ch}"
    code, _, err = run_cli(capsys, "record", "--can", "virtual:x", "-o", out, "--body", "flying")
    assert code == 1 and "exists" in err
    code, _, err = run_cli(
        capsys, "record", "--can", "virtual:x", "-o", tmp_path / "n.mcap", "--body", "flying"
    )
    assert code == 1 and "--body" in err


def test_calibrate_makes_the_fixture_read_its_known_angles(capsys, profile, tmp_path):
    raw = {"hip_left": 0.31, "hip_right": -0.22, "tail_a": 1.05, "tail_b": -2.9}
    known = {"hip_left": 0.1, "hip_right": 0.1, "tail_a": -0.5, "tail_b": -0.5}
    fb = robot_frames(profile, 2.0, positions=raw, yaw=3.0, noise=2e-4)
    write_log(tmp_path / "fixture.log", fb)
    out = tmp_path / "cal" / "lab.toml"
    args = ["calibrate", "--from", tmp_path / "fixture.log", "-o", out, "--angle", "yaw=0.5"]
    for m, a in known.items():
        args += ["--angle", f"{m}={a}"]
    code, text, err = run_cli(capsys, *args)
    assert code == 0, err
    cal = load_profile(out)
    for m in MOTORS:  # zero = encoder - direction * known
        d = profile.motors[m].direction
        assert cal.motors[m].zero_rad == pytest.approx(raw[m] - d * known[m], abs=2e-4)
        assert cal.motors[m].direction == d
    assert cal.boom.yaw_zero_rad == pytest.approx(3.0 - 0.5, abs=2e-4)
    assert cal.boom.elevation_zero_rad == pytest.approx(0.1, abs=2e-4)
    assert cal.robot == profile.robot and cal.gains == profile.gains
    # ground truth: with the new calibration the fixture pose reads the known angles
    tel = load(tmp_path / "fixture.log", profile=cal)
    assert np.nanmean(tel["theta1_rad"]) == pytest.approx(0.1, abs=5e-4)
    assert np.nanmean(tel["phi2_rad"]) == pytest.approx(-0.5, abs=5e-4)
    assert np.nanmean(tel["yaw_rad"]) == pytest.approx(0.5, abs=5e-4)
    assert np.nanmean(tel["elevation_rad"]) == pytest.approx(0.0, abs=5e-4)
    assert "# Calibrated by 'jerboa-lab calibrate'" in out.read_text()


def test_calibrate_refuses_a_moving_robot(capsys, profile, tmp_path):
    fb = robot_frames(profile, 2.0)
    hip = np.flatnonzero(fb.arb_id == profile.frame_id("MotorStatusHipLeft"))
    pos = np.linspace(0, 0.2, len(hip))
    fb.data[hip] = profile.codec.encode("MotorStatusHipLeft", len(hip), position=pos)
    write_log(tmp_path / "moving.log", fb)
    code, _, err = run_cli(
        capsys, "calibrate", "--from", tmp_path / "moving.log", "-o", tmp_path / "x.toml"
    )
    assert code == 1 and "hip_left moved 0.2" in err
    assert not Path(tmp_path / "x.toml").exists()


class StreamingSocketcand(threading.Thread):
    """A socketcand server streaming Boom frames (counter rolling) at ``rate`` until disconnected."""

    def __init__(self, profile, rate: float = 2000.0):
        super().__init__(daemon=True)
        import socket

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(1)
        self.port = self.sock.getsockname()[1]
        self.rate = rate
        self.sent = 0
        self.connected = threading.Event()
        self.stop = threading.Event()
        lay = profile.codec.messages["Boom"]
        data = profile.codec.encode("Boom", 256, counter=np.arange(256), yaw=0.5)
        self.hex = [bytes(d).hex().upper() for d in data]
        self.arb = lay.frame_id

    def run(self) -> None:
        self.sock.settimeout(30)
        conn, _ = self.sock.accept()
        with conn:
            conn.sendall(b"< hi >")
            for _ in range(2):
                conn.recv(256)
                conn.sendall(b"< ok >")
            self.connected.set()
            t0 = time.time()
            try:
                while not self.stop.is_set():
                    due = int((time.time() - t0) * self.rate)
                    msgs = [
                        f"< frame {self.arb:03X} {t0 + i / self.rate:.6f} {self.hex[i % 256]} >"
                        for i in range(self.sent, due)
                    ]
                    if msgs:
                        conn.sendall("".join(msgs).encode())
                        self.sent = due
                    time.sleep(0.01)
            except OSError:  # the recorder was killed
                pass


@pytest.mark.slow
def test_kill_9_of_the_recorder_keeps_every_complete_chunk(profile, tmp_path):
    import subprocess
    import sys

    from jerboa_lab.ingest.mcap import read_recording

    server = StreamingSocketcand(profile)
    server.start()
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "jerboa_lab",
            "record",
            "--can",
            f"socketcand:127.0.0.1:{server.port}",
            "-o",
            str(out),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        assert server.connected.wait(60), "recorder never connected"
        time.sleep(3.5)
        sent_at_kill = server.sent
        proc.kill()  # SIGKILL: no cleanup, no summary, no footer
        proc.wait(10)
    finally:
        server.stop.set()
        if proc.poll() is None:
            proc.kill()
    rec = read_recording(out)
    n = len(rec.frames)
    assert rec.truncated
    # chunks close at most every second: all but the last ~second (plus TCP in flight) survive
    assert n >= sent_at_kill - int(1.6 * server.rate), (n, sent_at_kill)
    assert n <= sent_at_kill
    # and what survived is exactly the first n frames sent, in order
    counters = profile.codec.decode_raw("Boom", rec.frames.data)["counter"]
    assert np.array_equal(counters, np.arange(n) % 256)
    assert (rec.frames.arb_id == server.arb).all()
    np.testing.assert_allclose(np.diff(rec.frames.t), 1 / server.rate, atol=2e-6)


def test_calibrate_from_a_live_bus(capsys, profile, tmp_path):

    ch = f"cal-{uuid.uuid4().hex[:8]}"
    raw = {"hip_left": 0.2, "hip_right": 0.4, "tail_a": -0.3, "tail_b": 0.6}
    msgs = robot_frames(profile, 1.0, positions=raw).to_messages()

    th = threading.Thread(target=_send_when_listening, args=(ch, msgs))
    th.start()
    out = tmp_path / "live.toml"
    code, _, err = run_cli(
        capsys, "calibrate", "--can", f"virtual:{ch}", "--seconds", "2", "-o", out
    )
    th.join()
    assert code == 0, err
    cal = load_profile(out)
    for m, r in raw.items():  # all known angles 0: the zero is the encoder reading itself
        assert cal.motors[m].zero_rad == pytest.approx(r, abs=1e-4)


def test_load_carries_recorded_events_and_trials_label_strides(tmp_path):
    """Trial markers written during a session reach the telemetry and label strides."""
    import numpy as np

    import jerboa_lab
    from jerboa_lab.analysis.strides import session_markers
    from jerboa_lab.ingest.mcap import RecordingWriter
    from jerboa_lab.model.frames import FrameBatch
    from jerboa_lab.model.profile import load_profile

    prof = load_profile()
    c = prof.codec
    t0 = 1_700_000_000.0
    t = t0 + np.arange(1000) * 0.002
    fb = c.batch("Boom", t, c.encode_raw("Boom", 1000, counter=np.arange(1000) % 256))
    path = tmp_path / "trial.mcap"
    with RecordingWriter(path, prof, decoded=False) as w:
        w.write_frames(FrameBatch.concat([fb]))
        w.write_event(t0 + 0.5, "trial_start", {"label": "k_t sweep"})
        w.write_event(t0 + 1.5, "trial_stop", {"label": "k_t sweep"})
    tel = jerboa_lab.load(path)
    kinds = [e.kind for e in tel.meta.extra["events"]]
    assert kinds == ["trial_start", "trial_stop"]
    marks = session_markers(tel.meta)
    assert [(round(m[0], 6), m[1], m[2]) for m in marks] == [
        (0.5, "start", "k_t sweep"),
        (1.5, "stop", "k_t sweep"),
    ]
