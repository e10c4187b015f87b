"""The simulated robot to a file: its CAN frames as a recorder sees them, and the ground truth.

:func:`simulate_to_file` runs the headless simulator, makes the robot's frames (quantised, with
the bus options' noise and drops) and writes them as MCAP or a CAN log, with the ground truth
kept apart from the frames: the configuration, the true touchdown/liftoff events, the true state
at every tick and the true per-stride table. :func:`load_ground_truth` reads it back. The
``jerboa-lab sim -o`` command is a thin wrapper over these.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

__all__ = ["simulate_to_file", "ground_truth", "load_ground_truth", "truth_paths", "STILL_SETTLE_S"]

STILL_SETTLE_S = 3.0
"""Seconds a disarmed robot is given to come to rest before a ``still`` file starts."""


def truth_paths(out: str | Path) -> list[Path]:
    """Every file :func:`simulate_to_file` writes for ``out`` (the sidecars of a CAN log)."""
    p = Path(out)
    if p.suffix.lower() == ".mcap":
        return [p]
    return [p] + [
        Path(str(p) + s) for s in (".truth.json", ".truth.parquet", ".truth_state.parquet")
    ]


def simulate_to_file(
    out: Path,
    profile: Any,
    body: str,
    *,
    duration_s: float,
    gains: dict[str, float],
    seed: int,
    options: Any,
    overrides: dict[str, Any],
    t0_unix: float,
    stop_on_fall: bool = True,
    progress: bool = False,
    still: bool = False,
    settle_s: float = STILL_SETTLE_S,
    leap_at: tuple[float, ...] = (),
    leap_rad: float = 0.05,
) -> dict[str, Any]:
    """Run headless, make the frames, write them and the ground truth. Returns a summary.

    ``still``: the robot disarmed (no torque), left ``settle_s`` to come to rest on the ground
    at the end of its boom; the file holds the ``duration_s`` after that, a pose to calibrate
    from (``jerboa-lab calibrate --from``). ``leap_at``: times (s, file time) at which a GainSet
    of ``leap`` = ``leap_rad`` goes to the firmware, which spends it at the next touchdown.
    """
    import numpy as np

    from jerboa_lab.model.profile import GAIN_NAMES
    from jerboa_lab.sim2d.canbus import FrameGenerator, TickBlock, simulated_body
    from jerboa_lab.sim2d.headless import simulate

    wall0 = time.perf_counter()
    skip_s = settle_s if still else 0.0
    run = simulate(
        simulated_body(profile),  # any profile: its frames are made through it below
        body,
        duration_s=duration_s + skip_s,
        gains=gains,
        seed=seed,
        noise=options.noise,  # the firmware reads the same noisy samples the frames carry
        stop_on_fall=stop_on_fall and not still,  # lying on the ground is the point of --still
        progress=progress,
        label=out.name,
        armed=not still,
        leap_at=[t + skip_s for t in leap_at],
        leap_rad=leap_rad,
        **overrides,
    )
    keep = np.asarray(run.t) >= skip_s - 1e-9
    gen = FrameGenerator(profile, body, options=options, t0_unix=t0_unix)
    gain_arrays = {
        g: np.asarray(run.firmware[f"gain_{g}"])[keep]
        for g in GAIN_NAMES
        if f"gain_{g}" in run.firmware
    }
    frames = gen.frames(_tail(TickBlock.from_simrun(run), keep), gains=gain_arrays)
    log_start = float(frames.t[0]) if len(frames) else t0_unix
    shift = log_start - t0_unix  # truth times count from the first frame, like telemetry
    truth = ground_truth(run, shift, keep)
    sim_duration = float(np.count_nonzero(keep) / run.params.control_hz)
    meta = {
        "source": "jerboa-lab sim",
        "still": "true" if still else "false",
        "body": run.params.body.label,
        "seed": str(seed),
        "tail_mass_kg": repr(run.params.tail_mass_kg),
        "com_offset_m": json.dumps(list(run.params.com_offset_m)),
        "gains": json.dumps(run.gains),
        "sim_params": json.dumps(run.params.to_dict()),
        "duration_s": repr(sim_duration),
        "noise": json.dumps(options.noise.__dict__),
        "drop_fraction": repr(options.drop_fraction),
        "t0_unix": repr(t0_unix),
        "truth_time_origin_unix": repr(log_start),
        "fell_at_s": "" if run.fell_at is None else repr(run.fell_at - shift),
        "n_strides": str(run.n_strides),
        "frames_sent": str(sum(gen.sent_per_id.values())),
        "frames_dropped": str(sum(gen.dropped_per_id.values())),
    }
    if out.suffix.lower() == ".mcap":
        _write_mcap(out, profile, frames, meta, truth, progress)
    else:
        _write_canlog(out, frames, meta, truth, progress)
    elapsed = time.perf_counter() - wall0
    return {
        "frames": len(frames),
        "strides": run.n_strides,
        "duration_s": sim_duration,
        "fell_at_s": None if run.fell_at is None else run.fell_at - shift,
        "rtf": sim_duration / elapsed if elapsed > 0 else float("inf"),
        "elapsed_s": elapsed,
        "events": np.array([t for _, t in run.events]),
    }


def _tail(block: Any, keep: Any) -> Any:
    """The ticks of ``block`` where ``keep`` (a boolean mask over its ticks)."""
    import dataclasses

    import numpy as np

    if bool(np.all(keep)):
        return block
    cut = {
        f.name: getattr(block, f.name)[keep]
        for f in dataclasses.fields(block)
        if isinstance(getattr(block, f.name), np.ndarray)
    }
    return dataclasses.replace(block, **cut)


def ground_truth(run: Any, shift: float, keep: Any = None) -> dict[str, Any]:
    """Truth tables (pandas) with times counted from the file's first frame; ``keep`` (a mask
    over the ticks) leaves out the ticks not in the file."""
    import numpy as np
    import pandas as pd

    state = pd.DataFrame({"t_s": run.t - shift, **{k: v for k, v in run.truth.items()}})
    if keep is not None and not bool(np.all(keep)):
        state = state[np.asarray(keep)].reset_index(drop=True)
    events = pd.DataFrame(
        {"kind": [k for k, _ in run.events], "t_s": [t - shift for _, t in run.events]}
    )
    strides = run.strides.copy() if run.strides is not None else pd.DataFrame()
    for col in ("t_td", "t_lo", "t_next_td"):
        if col in strides:
            strides[col] = strides[col] - shift
    return {"state": state, "events": events, "strides": strides}


def _write_mcap(
    out: Path, profile: Any, frames: Any, meta: dict, truth: dict, progress: bool
) -> None:
    from jerboa_lab.ingest.mcap import RecordingWriter

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=len(frames),
            unit="frame",
            unit_scale=True,
            desc=f"writing {out.name}",
            leave=False,
        )
    with RecordingWriter(out, profile, metadata=meta) as w:
        step = 100_000
        for i in range(0, len(frames), step):
            w.write_frames(frames.take(slice(i, i + step)))
            if bar is not None:
                bar.update(min(step, len(frames) - i))
        t0 = float(frames.t[0]) if len(frames) else 0.0
        w.write_json("/sim/config", t0, {k: _maybe_json(v) for k, v in meta.items()})
        w.write_table("sim/strides", truth["strides"])
        w.write_table("sim/state", truth["state"])
        w.write_table("sim/events", truth["events"])
    if bar is not None:
        bar.close()


def _write_canlog(out: Path, frames: Any, meta: dict, truth: dict, progress: bool) -> None:
    from jerboa_lab.ingest.canlog import write_log

    write_log(out, frames, progress=progress)
    side = {
        "format": "jerboa-lab sim ground truth v1",
        "frames_file": out.name,
        "metadata": {k: _maybe_json(v) for k, v in meta.items()},
        "events": [
            {"kind": k, "t_s": float(t)}
            for k, t in zip(truth["events"]["kind"], truth["events"]["t_s"], strict=True)
        ],
        "strides_file": out.name + ".truth.parquet",
        "state_file": out.name + ".truth_state.parquet",
    }
    Path(str(out) + ".truth.json").write_text(json.dumps(side, indent=1), encoding="utf-8")
    truth["strides"].to_parquet(str(out) + ".truth.parquet", index=False)
    truth["state"].to_parquet(str(out) + ".truth_state.parquet", index=False)


def _maybe_json(v: str) -> Any:
    try:
        return json.loads(v)
    except (TypeError, ValueError):
        return v


def load_ground_truth(path: str | Path) -> dict[str, Any]:
    """The ground truth ``jerboa-lab sim -o PATH`` wrote, from an MCAP or a CAN log's sidecars.

    Returns ``{"strides", "state", "events"}`` (pandas DataFrames; times in s from the file's
    first frame) and ``"metadata"`` (body, seed, gains, sim_params, ... decoded from JSON).
    """
    import pandas as pd

    from jerboa_lab.errors import InputFormatError

    p = Path(path)
    if p.suffix.lower() == ".mcap":
        from jerboa_lab.ingest.mcap import read_recording

        rec = read_recording(p)
        missing = [k for k in ("sim/strides", "sim/state", "sim/events") if k not in rec.tables]
        if missing:
            raise InputFormatError(f"{p}: no simulator ground truth ({', '.join(missing)} missing)")
        return {
            "strides": rec.tables["sim/strides"],
            "state": rec.tables["sim/state"],
            "events": rec.tables["sim/events"],
            "metadata": {k: _maybe_json(v) for k, v in rec.session.items()},
        }
    side = Path(str(p) + ".truth.json")
    if not side.exists():
        raise InputFormatError(f"{p}: no ground-truth sidecar {side.name} beside it")
    doc = json.loads(side.read_text(encoding="utf-8"))
    events = pd.DataFrame(doc.get("events", []), columns=["kind", "t_s"])
    return {
        "strides": pd.read_parquet(p.parent / doc["strides_file"]),
        "state": pd.read_parquet(p.parent / doc["state_file"]),
        "events": events,
        "metadata": doc.get("metadata", {}),
    }
