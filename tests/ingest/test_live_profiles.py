"""The live path on a read-only robot (odrive-hopper-v1): recorded losslessly, strides come out.

The simulated ODrive hopper's candump is replayed onto a python-can virtual bus; the live source
records it with the ODrive profile (no lab messages, no counters). The recording must hold every
frame, bit for bit and in order, and give the same strides as the candump itself.
"""

from __future__ import annotations

import time
import uuid

import numpy as np
import pytest

from jerboa_lab.model.profile import DATA_DIR, load_profile


@pytest.fixture(scope="module")
def hop_log(tmp_path_factory):
    from jerboa_lab.cli import main

    log = tmp_path_factory.mktemp("odrive") / "hop.log"
    toml = str(DATA_DIR / "odrive-hopper-v1.toml")
    args = ["sim", "--profile", toml, "--body", "point-mass", "--duration", "2", "-o", str(log)]
    assert main([*args, "--no-progress"]) == 0
    return log, load_profile(toml)


def test_read_only_robot_is_recorded_losslessly_and_gives_its_strides(hop_log, tmp_path):
    import can

    import jerboa_lab
    from jerboa_lab.analysis.strides import analyze
    from jerboa_lab.ingest import read_frames
    from jerboa_lab.ingest.livebus import LiveBusSource
    from jerboa_lab.ingest.mcap import read_recording

    log, prof = hop_log
    assert prof.read_only
    frames, _ = read_frames(log, profile=prof)
    t0 = time.time()
    msgs = [
        can.Message(
            timestamp=t0 + float(frames.t[i] - frames.t[0]),
            arbitration_id=int(frames.arb_id[i]),
            data=bytes(frames.data[i, : frames.dlc[i]]),
            is_extended_id=False,
        )
        for i in range(len(frames))
    ]
    ch = f"test-{uuid.uuid4().hex[:8]}"
    out = tmp_path / "live.mcap"
    src = LiveBusSource(f"virtual:{ch}", prof, record_path=out)
    src.start()
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    try:
        for m in msgs:
            tx.send(m)
        deadline = time.monotonic() + 60  # generous: CI machines are shared
        while src.stats().frames < len(msgs) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        src.stop()
        tx.shutdown()
    st = src.stats()
    assert st.received == st.recorded_frames == len(msgs) and st.overflow == 0
    rec = read_recording(out)
    assert rec.events == [] or all(e.kind not in ("GainSet", "Arm", "EStop") for e in rec.events)
    assert np.array_equal(rec.frames.arb_id, frames.arb_id)
    assert np.array_equal(rec.frames.dlc, frames.dlc)
    for i in range(len(frames)):  # payload bytes up to each frame's length
        n = int(frames.dlc[i])
        assert bytes(rec.frames.data[i, :n]) == bytes(frames.data[i, :n])
    np.testing.assert_allclose(
        rec.frames.t - rec.frames.t[0], frames.t - frames.t[0], rtol=0, atol=1e-6
    )
    from_log = analyze(jerboa_lab.load(log, profile=prof)).table
    from_rec = analyze(jerboa_lab.load(out, profile=prof)).table
    assert len(from_log) >= 4 and len(from_rec) == len(from_log)
    # the same strides: touchdown times (from the recording's start) and what is derived
    np.testing.assert_allclose(from_rec["t_td"], from_log["t_td"], rtol=0, atol=1e-5)
    for col in ("stance_s", "flight_s", "beta_td", "xdot_td", "kappa", "apex_z"):
        np.testing.assert_allclose(from_rec[col], from_log[col], rtol=1e-4, atol=1e-6, err_msg=col)
