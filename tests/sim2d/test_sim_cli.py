"""``jerboa-lab sim``: files python-can and our MCAP reader read back, ground truth beside frames."""

from __future__ import annotations

import json

import can
import numpy as np
import pandas as pd
import pytest

from jerboa_lab.cli import main
from jerboa_lab.model.convert import frames_to_telemetry
from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import load_profile
from jerboa_lab.model.strides import STRIDE_COLUMNS

T0 = 1_765_000_000.0


@pytest.fixture(scope="module")
def profile():
    return load_profile()


@pytest.fixture(scope="module")
def mcap_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "run.mcap"
    rc = main(
        ["sim", "--body", "vertical", "--duration", "3", "--noise", "0", "--seed", "5",
         "--gain", "k_t=9.5", "--start-time", str(T0), "-o", str(out)]
    )  # fmt: skip
    assert rc == 0
    return out


def test_mcap_is_readable_and_frames_match_the_ground_truth(mcap_run, profile):
    from jerboa_lab.ingest.mcap import read_recording

    rec = read_recording(mcap_run)
    assert not rec.problems
    s = rec.session
    assert s["body"] == "vertical" and s["seed"] == "5"
    assert json.loads(s["gains"])["k_t"] == pytest.approx(9.5)
    assert json.loads(s["sim_params"])["tail_mass_kg"] == pytest.approx(0.150)
    assert len(rec.frames) == pytest.approx(3.0 * 5112, rel=0.01)
    assert T0 < rec.frames.t[0] < T0 + 0.001
    strides = rec.tables["sim/strides"]
    assert set(STRIDE_COLUMNS) <= set(strides.columns)
    assert len(strides) >= 5 and (strides["t_lo"] > strides["t_td"]).all()
    state = rec.tables["sim/state"]
    # the robot's own frames, decoded the way every source is, agree with the true state
    tel = frames_to_telemetry(rec.frames, profile)
    t = tel.columns["t_s"]
    z_true = np.interp(t, state["t_s"], state["z"])
    ok = np.isfinite(tel.columns["z_m"])
    assert ok.mean() > 0.99
    # elevation quantum 2*pi/16384 at R = 1.2 m is 0.46 mm; plus 2 ms interpolation of a hop
    assert np.max(np.abs(tel.columns["z_m"][ok] - z_true[ok])) < 1.5e-3
    assert np.median(np.abs(tel.columns["z_m"][ok] - z_true[ok])) < 0.3e-3
    # mirrored tail motors (direction -1 on tail_b) read back as one tail angle, not cancelled,
    # and late by the bus: a tail status frame ends ~0.5 ms after its sample (after the Boom
    # frame and the motors before it at 1 Mbit/s), which is the lag that fits best
    ok2 = np.isfinite(tel.columns["phi2_rad"])
    assert np.ptp(state["phi2"]) > 0.05
    lags = np.arange(0, 1.01e-3, 0.05e-3)
    errs = [
        np.median(np.abs(tel.columns["phi2_rad"][ok2] - np.interp(t[ok2] - lag, state["t_s"],
                                                                  state["phi2"])))
        for lag in lags
    ]  # fmt: skip
    best = lags[int(np.argmin(errs))]
    assert 0.3e-3 <= best <= 0.7e-3
    assert min(errs) < 1e-4  # then only quantisation (1e-4 rad steps) and interpolation remain
    # the gain in force is reported on the bus
    gr = profile.codec.split(rec.frames).by_name["GainReport"][1]
    dec = profile.codec.decode("GainReport", gr)
    kt = dec["value"][dec["param"] == profile.gains["k_t"].id]
    assert len(kt) and np.allclose(kt, 9.5)
    events = rec.tables["sim/events"]
    td = events["t_s"][events["kind"] == "td"].to_numpy()
    np.testing.assert_allclose(strides["t_td"].to_numpy(), td[: len(strides)])


def test_candump_log_is_read_by_python_can_with_sidecars(tmp_path, profile):
    out = tmp_path / "run.log"
    rc = main(["sim", "--body", "vertical", "--duration", "2", "--drop-fraction", "0.05",
               "--start-time", str(T0), "-o", str(out)])  # fmt: skip
    assert rc == 0
    msgs = list(can.LogReader(str(out)))
    assert len(msgs) == pytest.approx(2.0 * 5112 * 0.95, rel=0.02)
    fb = FrameBatch.from_messages(msgs)
    assert np.all(np.diff(fb.t) > 0) and fb.t[0] > T0
    side = json.loads((tmp_path / "run.log.truth.json").read_text())
    meta = side["metadata"]
    assert meta["body"] == "vertical" and meta["drop_fraction"] == 0.05
    sent, dropped = int(meta["frames_sent"]), int(meta["frames_dropped"])
    assert sent - dropped == len(msgs)
    assert dropped / sent == pytest.approx(0.05, abs=0.01)
    strides = pd.read_parquet(tmp_path / "run.log.truth.parquet")
    assert set(STRIDE_COLUMNS) <= set(strides.columns) and len(strides) >= 3
    state = pd.read_parquet(tmp_path / "run.log.truth_state.parquet")
    assert {"t_s", "x", "z", "phi1", "phi2", "theta1", "theta2"} <= set(state.columns)
    # drops show as counter gaps that the telemetry conversion counts
    tel = frames_to_telemetry(fb, profile)
    assert sum(tel.meta.dropped_frames.values()) == pytest.approx(dropped, rel=0.05)


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_asc_and_blf_are_read_by_python_can(tmp_path, suffix):
    out = tmp_path / f"run{suffix}"
    assert main(["sim", "--body", "vertical", "--duration", "1", "-o", str(out)]) == 0
    msgs = list(can.LogReader(str(out)))
    assert len(msgs) == pytest.approx(5112, rel=0.01)
    ids = {m.arbitration_id for m in msgs}
    assert {0x100, 0x110, 0x123, 0x130, 0x131, 0x150} <= ids
    assert (tmp_path / f"run{suffix}.truth.json").exists()


def test_same_seed_and_start_time_give_identical_frames(tmp_path):
    from jerboa_lab.ingest.mcap import read_recording

    outs = []
    for name, seed in (("a.mcap", 3), ("b.mcap", 3), ("c.mcap", 4)):
        out = tmp_path / name
        assert main(["sim", "--body", "vertical", "--duration", "1", "--seed", str(seed),
                     "--start-time", str(T0), "-o", str(out)]) == 0  # fmt: skip
        outs.append(read_recording(out).frames)
    np.testing.assert_array_equal(outs[0].data, outs[1].data)
    np.testing.assert_array_equal(outs[0].t, outs[1].t)
    assert not np.array_equal(outs[0].data, outs[2].data)


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--gain", "k_q=1", "-o", "x.mcap"], "unknown gain"),
        (["--gain", "k_t", "-o", "x.mcap"], "NAME=VALUE"),
        (["--drop-fraction", "1.5", "-o", "x.mcap"], "drop-fraction"),
        (["--duration", "-1", "-o", "x.mcap"], "duration"),
        (["-o", "x.txt"], "unknown output type"),
        ([], "nothing to do"),
        (["--can", "socketcan:can0"], "refusing"),
        (["--serve", "0.0.0.0:29999"], "refusing"),
    ],
)
def test_bad_options_give_one_line_errors(argv, words, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(["sim", *argv])
    err = capsys.readouterr().err
    assert rc != 0
    assert words in err and "Traceback" not in err


def test_help_has_examples(capsys):
    with pytest.raises(SystemExit):
        main(["sim", "--help"])
    out = capsys.readouterr().out
    for text in ("--can virtual:jerboa", "--serve 127.0.0.1:29536", "-o run.mcap", "truth.parquet"):
        assert text in out


def test_live_sim_on_a_virtual_bus_runs_and_stops(capsys):
    rc = main(["sim", "--body", "vertical", "--can", "virtual:cli-test", "--duration", "1"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "frames sent" in err
    sim_s = float(err.split("stopped after ")[1].split(" s:")[0])
    n = int(err.split("s: ")[1].split(" frames")[0])
    assert sim_s > 0.1  # however busy the machine, the robot ran
    # 5,112 frames per simulated second (frames go out in 10 ms blocks: up to 5 ticks pending)
    assert abs(n - 5112 * sim_s) <= 60 + 0.01 * 5112 * sim_s


def test_sim_serve_reaches_another_process(profile):
    """``jerboa-lab sim --serve`` in its own process; python-can's socketcand client here."""
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "jerboa_lab", "sim", "--body", "vertical", "--serve", "127.0.0.1:0",
         "--armed", "--no-heartbeat", "--duration", "20"],
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        line = proc.stderr.readline()
        assert "socketcand 127.0.0.1:" in line, line
        port = int(line.split("socketcand 127.0.0.1:")[1].split()[0])
        bus = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="can0")
        try:
            spec = profile.gains["xdot_star"]
            data = profile.db.encode_message("GainSet", {"param": spec.id, "seq": 7, "value": 0.3})
            bus.send(can.Message(arbitration_id=profile.frame_id("GainSet"), data=data,
                                 is_extended_id=False))  # fmt: skip
            ids, ack = set(), None
            end = time.monotonic() + 10
            while time.monotonic() < end and ack is None:
                m = bus.recv(0.2)
                if m is None:
                    continue
                ids.add(m.arbitration_id)
                if m.arbitration_id == profile.frame_id("GainAck"):
                    ack = profile.db.decode_message(m.arbitration_id, m.data, decode_choices=False)
            assert ack is not None and ack["seq"] == 7 and ack["status"] == 0
            assert ack["value"] == pytest.approx(0.3)
            assert {profile.frame_id("Boom"), profile.frame_id("ControllerState")} <= ids
        finally:
            bus.shutdown()
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_ground_truth_loads_the_same_from_mcap_and_from_sidecars(tmp_path):
    from jerboa_lab.sim2d.tofile import load_ground_truth

    tables = {}
    for name in ("t.mcap", "t.asc"):
        out = tmp_path / name
        assert main(["sim", "--body", "vertical", "--duration", "1.5", "--seed", "2",
                     "--start-time", str(T0), "-o", str(out)]) == 0  # fmt: skip
        tables[name] = load_ground_truth(out)
    a, b = tables["t.mcap"], tables["t.asc"]
    assert a["metadata"]["body"] == b["metadata"]["body"] == "vertical"
    assert a["metadata"]["gains"] == b["metadata"]["gains"]
    cols = ["stride", "t_td", "t_lo", "w_rad", "kappa", "a2_td"]
    pd.testing.assert_frame_equal(
        a["strides"][cols].reset_index(drop=True), b["strides"][cols].reset_index(drop=True)
    )
    np.testing.assert_allclose(a["state"]["z"], b["state"]["z"])
    assert list(a["events"]["kind"]) == list(b["events"]["kind"])


def test_body_options_reach_the_physics_and_the_file(tmp_path):
    from jerboa_lab.sim2d.tofile import load_ground_truth

    out = tmp_path / "light.log"
    assert main(["sim", "--body", "planar", "--duration", "0.5", "--tail-mass", "0.1",
                 "--com-offset", "-0.01", "--gain", "k_g=14", "-o", str(out)]) == 0  # fmt: skip
    meta = load_ground_truth(out)["metadata"]
    assert meta["body"] == "planar"
    assert meta["sim_params"]["tail_mass_kg"] == pytest.approx(0.1)
    assert meta["sim_params"]["com_offset_m"] == pytest.approx([-0.01, 0.0])
    assert meta["gains"]["k_g"] == pytest.approx(14.0)
