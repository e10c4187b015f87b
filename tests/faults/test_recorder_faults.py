"""The recorder under the faults a lab meets: a bus that goes silent before a crash, a full disk.

- kill -9 of a real recording process some seconds after its bus went silent must lose nothing
  of what it received (the wall-clock chunk close runs on a timer, not on the next frame);
- a full filesystem (a real small tmpfs when we may mount one, else the process's file-size
  limit, which makes the same writes fail) must stop the recorder loudly: ``Recorder.error``
  names the failure and the file, ``demo`` exits non-zero, and what was written stays readable.
"""

from __future__ import annotations

import errno
import os
import resource
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.ingest.mcap import RecordingWriter, read_recording
from jerboa_lab.ingest.recorder import Recorder
from jerboa_lab.model.frames import FrameBatch

T0 = 1_765_000_000.0


DISK_KIB = 256
"""The full disk's size: room for the recording's header and attachments (about 26 KB) and a few
frame chunks, filled by the demo within a few seconds."""


def counted(n: int, start: int = 0, t0: float = T0, dt: float = 1e-4) -> FrameBatch:
    """Frames whose first 4 data bytes count up, the rest random (so they barely compress)."""
    rng = np.random.default_rng(start)
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    data[:, :4] = np.arange(start, start + n, dtype="<u4").view(np.uint8).reshape(n, 4)
    return FrameBatch(
        t0 + np.arange(n) * dt,
        np.full(n, 0x120, np.uint32),
        np.full(n, 8, np.uint8),
        data,
        np.zeros(n, np.uint8),
    )


def counters(fb: FrameBatch) -> np.ndarray:
    return fb.data[:, :4].copy().view("<u4")[:, 0]


@pytest.fixture
def full_fs(tmp_path: Path) -> Iterator[Path | None]:
    """A DISK_KIB tmpfs (a disk that fills within seconds), or None where mounting is not allowed."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={DISK_KIB}k", "tmpfs", str(mnt)], capture_output=True
    )
    if r.returncode != 0:
        yield None
        return
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def _fsize_limit(limit: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))

    return apply


# ------------------------------------------------------------------- silent bus, then kill -9

SILENT_CHILD = textwrap.dedent(
    """
    import sys, time
    import can
    from jerboa_lab.ingest.livebus import LiveBusSource

    path, chan = sys.argv[1], sys.argv[2]
    src = LiveBusSource(f"virtual:{chan}", record_path=path, telemetry=False).start()
    tx = can.Bus(interface="virtual", channel=chan)
    n = 600
    for i in range(n):
        tx.send(can.Message(arbitration_id=0x120, data=i.to_bytes(4, "little") + bytes(4),
                            is_extended_id=False))
        if i % 100 == 99:
            time.sleep(0.1)
    while src.stats().received < n:
        time.sleep(0.01)
    print(n, flush=True)  # the bus is silent from here on
    time.sleep(3600)
    """
)


@pytest.mark.slow
def test_a_silent_bus_loses_nothing_when_killed_seconds_later(tmp_path):
    path = tmp_path / "silent.mcap"
    script = tmp_path / "child.py"
    script.write_text(SILENT_CHILD)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(path), f"silent-{os.getpid()}"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.strip() == "600", "child did not receive its frames"
        time.sleep(3.0)  # > chunk_s (1 s) of silence: the timer must have closed the chunk
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    rec = read_recording(path)
    assert rec.truncated  # killed: no summary, yet every received frame is there
    assert counters(rec.frames).tolist() == list(range(600))


def test_flush_if_due_closes_a_silent_chunk_by_wall_clock(tmp_path, profile):
    """The writer's side of the timer, with an injected clock: no frame needed to close."""
    now = [100.0]
    path = tmp_path / "w.mcap"
    w = RecordingWriter(path, profile, chunk_s=1.0, decoded=False, clock=lambda: now[0])
    w.write_frames(counted(10))
    size = path.stat().st_size
    assert not w.flush_if_due()  # opened just now
    now[0] += 0.999
    assert not w.flush_if_due() and path.stat().st_size == size
    now[0] += 0.002
    assert w.flush_if_due()
    assert path.stat().st_size > size  # the chunk is on disk, no further frame arrived
    assert counters(read_recording(path).frames).tolist() == list(range(10))
    w.close()


# ------------------------------------------------------------------- full disk


def test_a_full_disk_stops_the_recorder_loudly_and_the_file_stays_readable(
    full_fs, tmp_path, profile, monkeypatch
):
    if full_fs is None:  # no tmpfs: the same ENOSPC from a write hook after DISK_KIB
        full_fs = tmp_path
        real = RecordingWriter._write

        def limited(self, data: bytes) -> None:
            if self.bytes_written + len(data) > DISK_KIB * 1024:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            real(self, data)

        monkeypatch.setattr(RecordingWriter, "_write", limited)
    path = full_fs / "run.mcap"
    rec = Recorder(path, profile, chunk_s=0.1, flush_interval_s=0.01).start()
    assert rec.error is None
    sent = 0
    deadline = time.monotonic() + 60
    while rec.error is None and time.monotonic() < deadline:
        rec.submit(counted(500, sent, t0=T0 + sent * 2e-4, dt=2e-4))  # 0.1 s of frames each
        sent += 500
        time.sleep(0.02)
    assert rec.error == f"recording stopped: No space left on device writing {path}"
    assert sent * 22 < 10 * DISK_KIB * 1024  # it stopped when the disk filled, not long after
    rec.submit(counted(10, sent))
    assert rec.lost_after_error == 10  # nothing queues up behind a dead recorder
    rec.close()
    assert rec.error.startswith("recording stopped: No space left on device")
    back = read_recording(path)
    assert back.truncated
    n = len(back.frames)
    assert n > 0 and counters(back.frames).tolist() == list(range(n))  # a gapless prefix
    assert not [p for p in back.problems if not p.startswith("truncated")]  # clean cut, no junk
    assert back.profile().name == profile.name


@pytest.mark.slow
def test_demo_on_a_full_disk_says_so_and_exits_non_zero(full_fs, tmp_path):
    from jerboa_lab.webui.server import free_port

    where = full_fs if full_fs is not None else tmp_path
    path = where / "demo.mcap"
    preexec = None if full_fs is not None else _fsize_limit(DISK_KIB * 1024)
    cmd = [sys.executable, "-m", "jerboa_lab", "demo", "--record", str(path), "--duration", "8"]
    cmd += ["--port", str(free_port())]
    r = subprocess.run(cmd, capture_output=True, text=True, preexec_fn=preexec, timeout=240)
    why = "No space left on device" if full_fs is not None else "File too large"
    assert r.returncode == 1, r.stderr[-2000:]
    assert f"recording stopped: {why} writing {path}" in r.stderr
    back = read_recording(path)
    assert back.truncated and len(back.frames) > 0
