"""Batch ingest benchmark: one hour of the profile's bus, recorded in our MCAP layout -> telemetry.

Measured side by side in one run (see docs/benchmarks.md for the targets):

1. write: a synthetic hour (every DBC message at its cycle time, plausible hopping signals,
   receive-time jitter), encoded with ``profile.codec.encode`` on arrays, through RecordingWriter;
2. read: ``read_recording`` (CRC-validated) -> FrameBatch; then ``frames_to_telemetry``;
3. mcap's own reader iterating every message of the same file (``validate_crcs=True``);
4. the naive path on a slice: one MCAP message per frame, mcap iteration + cantools decode per
   frame, scaled to the hour;
5. third-party frames, one message per frame (ROS 2 can_msgs/Frame, JSON, protobuf) on a slice:
   read_mcap (frames out) vs mcap's raw iteration of that file;
6. peak traced memory (tracemalloc) of read + telemetry, against the telemetry table's size.

    python bench/bench_ingest_batch.py                 # the full hour (~18M frames)
    python bench/bench_ingest_batch.py --minutes 2     # a quick look

``run(repeats, minutes=60)`` is the entry point of bench/run.py: the synthetic recording is
generated once and cached (under the temp directory, keyed by length, DBC hash and format
version), so repeats and later runs only read it; repeats of the slow steps stop at a time budget.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Result  # noqa: E402

from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import load_profile

T0 = 1_765_000_000.0


def synthetic_bus(profile, seconds: float, seed: int = 0) -> FrameBatch:
    """Every DBC message with a cycle time, for ``seconds``, time-sorted (receive order)."""
    rng = np.random.default_rng(seed)
    codec = profile.codec
    w = 2 * np.pi * 2.5  # hop frequency
    parts = []
    for name, lay in codec.messages.items():
        if not lay.cycle_time_s:
            continue
        n = int(seconds / lay.cycle_time_s)
        k = np.arange(n)
        t = T0 + k * lay.cycle_time_s + rng.uniform(0, 80e-6, n)  # receive jitter
        s = t - T0
        phys: dict[str, np.ndarray | float] = {}
        if name == "Boom":
            phys = {
                "yaw": 0.4 * s,
                "elevation": 0.1 + 0.03 * np.sin(w * s),
                "pitch": 0.05 * np.sin(w * s + 1),
            }
        elif name.startswith("MotorStatus"):
            phase = hash(name) % 7
            phys = {
                "position": 0.5 * np.sin(w * s + phase),
                "velocity": 0.5 * w * np.cos(w * s + phase),
                "current": 8 * np.sin(w * s) + rng.normal(0, 0.3, n),
                "temperature": 40.0,
            }
        elif name.startswith("MotorCommand"):
            phys = {"torque": 0.8 * np.sin(w * s), "mode": 1}
        elif name == "ControllerState":
            phys = {
                "mode": np.where(np.sin(w * s) > 0, 1, 2),
                "body": 3,
                "stride": (s * 2.5).astype(int) % 65536,
                "armed": 1,
            }
        elif name == "ControllerTargets":
            phys = {"td_angle": 0.2, "pump_accel": 8.0, "target_speed": 0.5}
        elif name == "Health":
            phys = {"battery": 24.5 - 0.0001 * s}
        elif name == "GainReport":
            phys = {"param": k % 8, "value": 1.0 + (k % 8)}
        if "counter" in lay.signals:
            phys["counter"] = k % 256
        parts.append(codec.batch(name, t, codec.encode(name, n, **phys)))
    fb = FrameBatch.concat(parts)
    return fb.take(np.argsort(fb.t, kind="stable"))


CPU: dict[str, float] = {}


def timed(fn, *a, **kw):
    """Result and wall seconds; the process CPU seconds go to CPU[fn name] (the machine is shared)."""
    c = time.process_time()
    t = time.perf_counter()
    out = fn(*a, **kw)
    CPU[getattr(fn, "__name__", "?")] = time.process_time() - c
    return out, time.perf_counter() - t


def mcap_raw_iteration(path: Path) -> tuple[int, float]:
    from mcap.reader import make_reader

    t = time.perf_counter()
    n = 0
    with path.open("rb") as f:
        for _ in make_reader(f, validate_crcs=True).iter_messages():
            n += 1
    return n, time.perf_counter() - t


def naive_slice(profile, fb: FrameBatch, path: Path) -> float:
    """One MCAP message per frame; mcap iteration + cantools decode per frame. CPU s per frame."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        cid = w.register_channel("/can", "x-raw-can", 0)
        ids = fb.arb_id.tolist()
        for i, t in enumerate(fb.t.tolist()):
            ns = int(t * 1e9)
            w.add_message(cid, ns, ids[i].to_bytes(4, "little") + bytes(fb.data[i]), ns)
        w.finish()
    db = profile.db
    t0 = time.process_time()
    out: dict[int, list] = {}
    with path.open("rb") as f:
        for _, _, m in make_reader(f, validate_crcs=True).iter_messages():
            fid = int.from_bytes(m.data[:4], "little")
            out.setdefault(fid, []).append(db.decode_message(fid, m.data[4:], decode_choices=False))
    return (time.process_time() - t0) / len(fb)


def third_party_slice(kind: str, fb: FrameBatch, path: Path) -> tuple[float, float, int]:
    """A one-message-per-frame file (ros2 / json / protobuf); (read_mcap CPU s, mcap CPU s, n)."""
    import json

    from mcap.writer import Writer

    from jerboa_lab.ingest.mcap import read_mcap
    from jerboa_lab.ingest.mcap.decoders import cdr, protobuf

    ids, dl, data = fb.arb_id.tolist(), fb.dlc.tolist(), fb.data
    if kind == "ros2":
        schema = ("can_msgs/msg/Frame", "ros2msg", cdr.ROS2_FRAME_MSGDEF.encode())
        enc = "cdr"

        def payload(i: int, t: float) -> bytes:
            return cdr.encode_ros2_frame(t, ids[i], bytes(data[i, : dl[i]]))
    elif kind == "json":
        schema, enc = None, "json"

        def payload(i: int, t: float) -> bytes:
            return json.dumps(
                {"timestamp": t, "id": ids[i], "data": data[i, : dl[i]].tolist()}
            ).encode()
    else:
        schema, enc = (protobuf.PROTO_FRAME_NAME, "protobuf", protobuf.PROTO_FRAME_FDS), "protobuf"

        def payload(i: int, t: float) -> bytes:
            return protobuf.encode_protobuf_frame(t, ids[i], bytes(data[i, : dl[i]]))

    with path.open("wb") as f:
        w = Writer(f)
        w.start("ros2" if kind == "ros2" else "", "bench")
        sid = w.register_schema(*schema) if schema else 0
        cid = w.register_channel("/can/rx", enc, sid)
        for i, t in enumerate(fb.t.tolist()):
            ns = int(t * 1e9)
            w.add_message(cid, ns, payload(i, t), ns)
        w.finish()
    (n_raw, _), _ = timed(mcap_raw_iteration, path)
    t_raw = CPU["mcap_raw_iteration"]
    res, _ = timed(read_mcap, path)
    t_ours = CPU["read_mcap"]
    assert len(res.frames) == len(fb) == n_raw, (len(res.frames), len(fb), n_raw)
    assert np.array_equal(res.frames.data, fb.data) and np.array_equal(res.frames.arb_id, fb.arb_id)
    return t_ours, t_raw, n_raw


SYNTH_VERSION = 1  # bump when synthetic_bus changes: the cached recordings are then rebuilt


def cache_dir() -> Path:
    d = Path(tempfile.gettempdir()) / "jerboa-bench-cache"
    d.mkdir(parents=True, exist_ok=True)
    return d


def write_recording(path: Path, profile, fb: FrameBatch) -> None:
    """The frames through RecordingWriter in 10 s batches, as a converter hands them over."""
    from jerboa_lab.ingest.mcap import RecordingWriter

    tmp = path.with_suffix(".partial")
    with RecordingWriter(tmp, profile, metadata={"body": "planar", "notes": "benchmark"}) as w:
        step = 5122 * 10
        for i in range(0, len(fb), step):
            w.write_frames(fb.take(slice(i, i + step)))
    tmp.replace(path)


def bus_key(profile) -> str:
    """What the synthetic bus depends on: the DBC (not gain defaults or calibration, which
    change often and would force an hour-long recording to be rebuilt for nothing)."""
    import hashlib

    return hashlib.sha256(Path(profile.dbc_path).read_bytes()).hexdigest()[:12]


def recording(profile, minutes: float) -> tuple[Path, int]:
    """A cached synthetic recording of ``minutes`` of the bus, and its frame count."""
    from jerboa_lab.ingest.mcap import FORMAT_VERSION

    key = f"{bus_key(profile)}-v{FORMAT_VERSION}-s{SYNTH_VERSION}"
    path = cache_dir() / f"bus-{minutes:g}min-{key}.mcap"
    count = path.with_suffix(".frames")
    if path.exists() and count.exists():
        return path, int(count.read_text())
    for old in cache_dir().glob("bus-*"):  # recordings of another profile or format: stale
        if key not in old.name:
            old.unlink(missing_ok=True)
    fb = synthetic_bus(profile, minutes * 60.0)
    write_recording(path, profile, fb)
    count.write_text(str(len(fb)))
    return path, len(fb)


def cpu_repeats(fn, repeats: int, budget_s: float) -> list[float]:
    """Process-CPU seconds of up to ``repeats`` calls (at least one), stopping at ``budget_s``."""
    times: list[float] = []
    t_end = time.perf_counter() + budget_s
    for _ in range(max(1, repeats)):
        c = time.process_time()
        fn()
        times.append(time.process_time() - c)
        if time.perf_counter() > t_end:
            break
    return times


def batch_ingest(path: Path, profile, n: int) -> None:
    """The batch path measured: CRC-validated read of the recording, then the telemetry table."""
    from jerboa_lab.ingest.mcap import read_recording
    from jerboa_lab.model.convert import frames_to_telemetry

    rec = read_recording(path)
    assert len(rec.frames) == n and not rec.problems, rec.problems
    frames_to_telemetry(rec.frames, profile, source=str(path))


def _spread(times: list[float], unit: str = "CPU s") -> str:
    return f"min {min(times):.3g} / max {max(times):.3g} {unit} over {len(times)} runs"


def run(
    repeats: int = 5,
    minutes: float = 60.0,
    slice_s: float = 10.0,
    budget_s: float = 60.0,
) -> list[Result]:
    """Batch ingest figures beside their references, measured in this run on the same data."""
    from jerboa_lab.ingest.mcap import read_recording
    from jerboa_lab.model.convert import frames_to_telemetry

    prof = load_profile()
    path, n = recording(prof, minutes)
    size = path.stat().st_size
    label = f"{minutes:g} min recording ({n / 1e6:.1f}M frames, {size / 1e6:.0f} MB)"
    out: list[Result] = []

    # 1. batch: read + telemetry, against the naive one-message-per-frame path on a slice
    rec = read_recording(path)
    cut = int(np.searchsorted(rec.frames.t, rec.frames.t[0] + slice_s))
    sl = rec.frames.take(slice(0, cut))
    del rec
    frames_to_telemetry(sl, prof)  # warm-up: imports and first-call costs are not the figure
    batch = cpu_repeats(lambda: batch_ingest(path, prof, n), repeats, budget_s)
    reads = cpu_repeats(lambda: read_recording(path), repeats, budget_s / 4)
    c_batch, c_read = statistics.median(batch), statistics.median(reads)
    fps = n / c_batch
    work = Path(tempfile.mkdtemp(prefix="jerboa-bench-"))
    naive_fps = 1.0 / naive_slice(prof, sl, work / "naive.mcap")
    out.append(
        Result(
            name=f"batch ingest: read_recording + frames_to_telemetry, {label}",
            ours=fps,
            unit="frames/CPU-s",
            reference=naive_fps,
            reference_name=f"naive: 1 MCAP msg/frame, mcap iteration + cantools decode ({slice_s:g} s slice)",
            target=">= 4.5e6 frames/s and >= 10x naive",
            passed=fps >= 4.5e6 and fps >= 10 * naive_fps,
            spread=_spread(batch),
            note=(
                f"read_recording alone {n / c_read / 1e6:.1f}M frames/CPU-s; the rest is "
                f"frames_to_telemetry; {size / n:.2f} B/frame on disk. CPU time of this process "
                "(the machine is shared)."
            ),
        )
    )

    # 1b. the public path notebooks use: jerboa_lab.load (read, group, convert, metadata)
    import jerboa_lab

    loads = cpu_repeats(lambda: jerboa_lab.load(path, profile=prof), repeats, budget_s)
    c_load = statistics.median(loads)
    out.append(
        Result(
            name=f"jerboa_lab.load, {label}",
            ours=c_load,
            unit="CPU s",
            target="<= 4 s (>= 4.5M frames/CPU-s)",
            passed=c_load <= 4.0,
            spread=_spread(loads),
            note=f"{n / c_load / 1e6:.2f}M frames/CPU-s; median of the runs",
        )
    )

    # 2. our reader vs mcap's raw iteration of the same file
    def raw_iter() -> None:
        mcap_raw_iteration(path)

    raw = cpu_repeats(raw_iter, max(1, repeats // 2), budget_s / 2)
    out.append(
        Result(
            name=f"read_recording (frames out) vs mcap raw iteration, same {minutes:g} min file",
            ours=c_read,
            unit="CPU s",
            reference=statistics.median(raw),
            reference_name="mcap make_reader(validate_crcs=True).iter_messages()",
            target="<= 1x (faster than mcap only iterating)",
            passed=c_read <= statistics.median(raw),
            spread=_spread(reads),
        )
    )

    # 3. third-party frame files, one message per frame: read_mcap vs mcap's raw iteration
    for kind in ("ros2", "json", "protobuf"):
        t_ours, t_raw, n_raw = third_party_slice(kind, sl, work / f"{kind}.mcap")
        out.append(
            Result(
                name=f"third-party {kind} frames, 1 msg/frame ({n_raw:,} msgs): read_mcap",
                ours=t_ours,
                unit="CPU s",
                reference=t_raw,
                reference_name="mcap raw iteration of the same file",
                target="<= 1.5x",
                passed=t_ours <= 1.5 * t_raw,
                note="one run each (the files are small)" if kind == "ros2" else "",
            )
        )

    # 4. peak memory of the public batch path (jerboa_lab.load) against the telemetry table
    from jerboa_lab.ingest import load

    del sl
    gc.collect()
    tracemalloc.start()
    tel = load(path, profile=prof)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    out.append(
        Result(
            name=f"peak traced memory of jerboa_lab.load (read + telemetry), {minutes:g} min",
            ours=peak / 1e6,
            unit="MB",
            reference=tel.nbytes / 1e6,
            reference_name="the telemetry table",
            target="<= 2x",
            passed=peak <= 2 * tel.nbytes,
            note="tracemalloc (numpy buffers included), one run",
        )
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--minutes", type=float, default=None, help="recording length (default 60)")
    ap.add_argument("--seconds", type=float, default=3600.0, help="recording length in seconds")
    ap.add_argument("--naive-seconds", type=float, default=10.0, help="slice for the naive path")
    ap.add_argument("--ros2-seconds", type=float, default=30.0, help="slice for third-party files")
    ap.add_argument("--dir", type=Path, default=None, help="where to write (default: a temp dir)")
    ap.add_argument(
        "--results", action="store_true", help="print run()'s Result rows (cached file, repeats)"
    )
    ap.add_argument("--repeats", type=int, default=5, help="with --results")
    args = ap.parse_args()
    if args.minutes is not None:
        args.seconds = args.minutes * 60.0
    if args.results:
        for r in run(args.repeats, minutes=args.seconds / 60.0, slice_s=args.naive_seconds):
            print(
                f"{r.name}: {r.ours:,.4g} {r.unit}; ref {r.reference} ({r.reference_name}); "
                f"{r.target}: {r.passed}; {r.spread} {r.note}"
            )
        return

    from jerboa_lab.ingest.mcap import RecordingWriter, read_recording
    from jerboa_lab.model.convert import frames_to_telemetry

    prof = load_profile()
    work = args.dir or Path(tempfile.mkdtemp(prefix="jerboa-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    rec_path = work / "recording.mcap"
    print("times: wall s [process CPU s]; the machine is shared, CPU time is the one-core figure")

    fb, t_gen = timed(synthetic_bus, prof, args.seconds)
    n = len(fb)
    print(f"synthetic bus: {n:,} frames, {args.seconds:.0f} s, {n / args.seconds:,.0f} frames/s")

    def write(fb: FrameBatch) -> None:
        meta = {"body": "planar", "notes": "benchmark"}
        with RecordingWriter(rec_path, prof, metadata=meta) as w:
            step = 5122 * 10  # 10 s batches, as a converter would hand them over
            for i in range(0, n, step):
                w.write_frames(fb.take(slice(i, i + step)))

    _, t_write = timed(write, fb)
    size = rec_path.stat().st_size
    print(
        f"write (zstd, 1 s chunks, decoded JSON 50 Hz): {t_write:.1f} [{CPU['write']:.1f}] s, "
        f"{size / 1e6:.1f} MB = {size / n:.2f} B/frame"
    )
    naive_fb = fb.take(slice(0, int(args.naive_seconds * 5122)))
    ros_fb = fb.take(slice(0, int(args.ros2_seconds * 5122)))
    del fb
    gc.collect()

    rec, t_read = timed(read_recording, rec_path)
    assert len(rec.frames) == n and not rec.problems, rec.problems
    tel, t_conv = timed(frames_to_telemetry, rec.frames, prof, source=str(rec_path))
    c_read, c_conv = CPU["read_recording"], CPU["frames_to_telemetry"]
    tel_mb = tel.nbytes / 1e6
    print(f"read_recording: {t_read:.2f} [{c_read:.2f}] s = {n / c_read / 1e6:.1f} M frames/CPU-s")
    print(
        f"frames_to_telemetry: {t_conv:.2f} [{c_conv:.2f}] s -> {len(tel):,} rows x "
        f"{len(tel.columns)} columns = {tel_mb:.0f} MB"
    )
    c_batch = c_read + c_conv
    print(
        f"BATCH read + telemetry: {t_read + t_conv:.2f} [{c_batch:.2f}] s = "
        f"{n / c_batch / 1e6:.2f} M frames/CPU-s (target <= 4 s for 18M, >= 4.5 M frames/s)"
    )
    del rec, tel
    gc.collect()

    (n_msgs, _), t_mcap = timed(mcap_raw_iteration, rec_path)
    c_mcap = CPU["mcap_raw_iteration"]
    print(
        f"mcap raw iteration, same file: {t_mcap:.2f} [{c_mcap:.2f}] s for {n_msgs:,} messages "
        f"({n_msgs / c_mcap:,.0f} msg/CPU-s)"
    )

    per_frame, _ = timed(naive_slice, prof, naive_fb, work / "naive.mcap")
    c_naive = per_frame * n
    print(
        f"naive (1 msg/frame, mcap + cantools), {len(naive_fb):,}-frame slice: "
        f"{1 / per_frame:,.0f} frames/CPU-s -> {c_naive:.0f} s for the recording; "
        f"ours is {c_naive / c_batch:.0f}x faster (target >= 10x)"
    )

    for kind in ("ros2", "json", "protobuf"):
        t_ours, t_raw, n_raw = third_party_slice(kind, ros_fb, work / f"{kind}.mcap")
        print(
            f"third-party {kind} frames, 1 msg/frame, {n_raw:,} messages: read_mcap {t_ours:.3f} "
            f"CPU-s vs mcap raw iteration {t_raw:.2f} CPU-s = {t_ours / t_raw:.3f}x (target <= 1.5x)"
        )

    gc.collect()
    tracemalloc.start()
    rec = read_recording(rec_path)
    _, peak_read = tracemalloc.get_traced_memory()
    tel = frames_to_telemetry(rec.frames, prof)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    fr = rec.frames
    frames_mb = sum(a.nbytes for a in (fr.t, fr.arb_id, fr.dlc, fr.data, fr.flags)) / 1e6
    print(
        f"peak traced memory: read {peak_read / 1e6:.0f} MB (frames {frames_mb:.0f} MB); "
        f"read + telemetry {peak / 1e6:.0f} MB = {peak / tel.nbytes:.2f}x the telemetry table "
        f"({tel.nbytes / 1e6:.0f} MB) (target <= 2x)"
    )


if __name__ == "__main__":
    main()
