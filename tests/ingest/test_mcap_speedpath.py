"""The batch read path: recordings read back bit-exactly whatever the thread, and the frames
grouped from a recording equal those grouped from the frames that were written."""

from __future__ import annotations

import threading

import numpy as np

from jerboa_lab.ingest.mcap import RecordingWriter, read_recording
from jerboa_lab.model.convert import frames_to_telemetry
from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import MOTORS, motor_message


def _bus(profile, seconds: float, seed: int) -> FrameBatch:
    """Boom and motor status frames at 500 Hz with receive jitter, in receive order."""
    c = profile.codec
    rng = np.random.default_rng(seed)
    n = int(seconds * 500)
    parts = []
    for name in ("Boom", *(motor_message("MotorStatus", m) for m in MOTORS)):
        t = 1_765_000_000.0 + np.arange(n) * 0.002 + rng.uniform(0, 8e-5, n)
        data = rng.integers(0, 256, (n, 8)).astype(np.uint8)
        data[:, 0] = np.arange(n) % 256 if name == "Boom" else data[:, 0]
        parts.append(c.batch(name, t, data))
    fb = FrameBatch.concat(parts)
    return fb.take(np.argsort(fb.t, kind="stable"))


def test_parallel_reads_are_bit_exact(tmp_path, profile):
    """Each thread decompresses with its own zstd context: simultaneous reads all agree."""
    fb = _bus(profile, 6.0, seed=1)
    path = tmp_path / "run.mcap"
    with RecordingWriter(path, profile, chunk_s=0.25) as w:
        w.write_frames(fb)
    results: list[FrameBatch] = []
    errors: list[BaseException] = []

    def read() -> None:
        try:
            for _ in range(3):
                results.append(read_recording(path).frames)
        except BaseException as e:  # reported below: a thread cannot fail the test itself
            errors.append(e)

    threads = [threading.Thread(target=read) for _ in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors and len(results) == 9
    for got in results:
        assert np.array_equal(got.t.view(np.uint64), fb.t.view(np.uint64))
        assert np.array_equal(got.arb_id, fb.arb_id) and np.array_equal(got.data, fb.data)


def test_recording_groups_and_converts_like_the_written_frames(tmp_path, profile):
    fb = _bus(profile, 4.0, seed=2)
    path = tmp_path / "run.mcap"
    with RecordingWriter(path, profile) as w:
        for i in range(0, len(fb), 777):  # odd batch sizes across chunk boundaries
            w.write_frames(fb.take(slice(i, i + 777)))
    rec = read_recording(path)
    a, b = profile.codec.split(fb), profile.codec.split(rec.frames)
    assert a.by_name.keys() == b.by_name.keys()
    for name, (t, d) in a.by_name.items():
        assert np.array_equal(t, b.by_name[name][0]) and np.array_equal(d, b.by_name[name][1])
    ta, tb = frames_to_telemetry(a, profile), frames_to_telemetry(rec.frames, profile)
    for k, v in ta.columns.items():
        assert np.array_equal(v, tb.columns[k], equal_nan=True), k
    assert ta.meta.frame_counts == tb.meta.frame_counts
    assert tb.meta.frame_counts["Boom"] == 2000
