"""``jerboa-lab experiment NAME``: one of the paper's experiments on the sim, or on the lab's logs.

The orchestration lives here (the only layer that may run the simulator): each experiment's
conditions are simulated in worker processes, each to an MCAP file as ``jerboa-lab sim -o``
writes it, and every file then goes through the per-file job of the lab's stride pipeline
(:func:`jerboa_lab.analysis.experiments.analyze_recording`) in the same worker. ``--logs DIR``
skips the simulator and runs that same job on the lab's recordings. The analysis and the figure
are :mod:`jerboa_lab.analysis.experiments`.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jerboa_lab.cli._common import add_force, add_no_progress

HELP = "the paper's experiments, one command each, on the sim or on --logs -> figure, table"

NAMES = (
    "composition",
    "mbhop-contour",
    "vertical-field",
    "tail-mass",
    "leap",
    "speed-control",
    "planar-failure",
    "hanging",
)

DESCRIPTION = """\
Run one of the paper's experiments on the simulated robot (pymunk physics + the emulated
controller, in parallel worker processes, a progress bar on stderr), analyse every run with the
same stride pipeline the lab's logs go through, and write into --out DIR:
NAME.png (at --dpi), NAME.pdf, NAME.html (figure, table, notes), NAME.csv and NAME.md (the
paper's statement beside the measured one) and NAME.json (the numbers the figure draws).
docs/experiments.md shows every figure with the paper's claim and what the sim gives.

  composition     3 bodies x 4 templates, the last 5 strides averaged at touchdown (the figure
                  'jerboa-lab report' draws)
  mbhop-contour   the change of forward speed over a stride over TD speed and angle, and the
                  zero-crossing line against the template's neutral angle (point-mass runs whose
                  target speed jumps every 0.7 s)
  vertical-field  the vertical template's stance vector field with the sim's stances (vertical
                  body dropped from below and from above the limit cycle)
  tail-mass       150 g against 100 g tail: tail swing and hop height
  leap            a one-shot leap (the 'leap' gain) in mid-stance: apex, TD angle, speed
  speed-control   point-mass body at three target speeds: 20+ strides at the commanded speed
  planar-failure  planar body with the CoM 1 cm aft of the hip, over --seeds seeds: strides to
                  failure; the point-mass body with the same CoM as the contrast
  hanging         suspended at the hip, a sinusoidal tail torque: i_b/i_t against the sim's truth
  all             every experiment above, one after the other, into the same DIR, then
                  DIR/index.html and DIR/index.md: every figure with its claim table,
                  whether it agrees, each experiment's wall time and size

Sizes: --duration S sets every run's length (default per experiment, each experiment under 2
minutes on 2 cores), --seeds N the runs per condition. --keep-runs keeps the simulated MCAPs in
DIR/runs/NAME/ (analyse them again with --logs).

--logs DIR runs the same analysis on a folder of recordings instead of the sim, grouped by what
they declare: body, tail mass (session metadata), gains (their gain reports). An existing output
is replaced only with --force.

examples:
  jerboa-lab experiment planar-failure --seeds 2 --duration 3 -o exp
  jerboa-lab experiment hanging --duration 3 -o exp --no-progress
  jerboa-lab experiment composition --logs logs/ -o from-logs
"""

DEFAULTS: dict[str, tuple[float, int]] = {
    "composition": (8.0, 1),
    "mbhop-contour": (10.0, 6),
    "vertical-field": (6.0, 2),
    "tail-mass": (6.0, 1),
    "leap": (8.0, 2),
    "speed-control": (10.0, 1),
    "planar-failure": (8.0, 10),
    "hanging": (8.0, 2),
}
"""Per experiment: (seconds a run, runs per condition) at the default size."""
PLANAR_COM_X_M = -0.01
"""The planar failure's whole-robot CoM relative to the hip (1 cm aft, tail level)."""


@dataclass(frozen=True)
class Condition:
    """One simulated run: body, gains, physical overrides, length, seed and its scheduled events."""

    stem: str
    body: str
    duration_s: float
    seed: int = 0
    gains: Mapping[str, float] = field(default_factory=dict)
    overrides: Mapping[str, Any] = field(default_factory=dict)  # SimParams fields
    kind: str = "hop"  # "hop" or "hang"
    leap_after_s: float | None = None  # a leap in mid-stance of the first stride after this
    leap_rad: float = 0.05
    gain_schedule: tuple[tuple[float, str, float], ...] = ()
    drop_m: float | None = None  # start this far above touchdown (default: the sim's 40 mm)
    hang_torque_nm: float = 0.25
    hang_hz: float = 1.5


def add_arguments(p: argparse.ArgumentParser) -> None:
    from jerboa_lab.analysis.style import DPI

    p.add_argument(
        "name",
        choices=(*NAMES, "all"),
        metavar="NAME",
        help="experiment: " + ", ".join(NAMES) + " or all",
    )
    p.add_argument(
        "-o",
        "--out",
        default="experiments",
        metavar="DIR",
        help="output folder (default ./experiments)",
    )
    p.add_argument(
        "--logs",
        default=None,
        metavar="DIR",
        help="analyse the recordings in DIR instead of simulating",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="seconds simulated a run (default per experiment)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        metavar="N",
        help="runs per condition (default per experiment)",
    )
    p.add_argument(
        "--jobs", "-j", type=int, default=2, metavar="N", help="worker processes (default 2)"
    )
    p.add_argument("--dpi", type=int, default=DPI, help=f"PNG resolution (default {DPI})")
    p.add_argument(
        "--keep-runs", action="store_true", help="keep the simulated MCAPs in DIR/runs/NAME/"
    )
    p.add_argument("--profile", default=None, help="robot profile: built-in name or TOML path")
    add_no_progress(p)
    add_force(p, "the outputs")


# ----------------------------------------------------------------------------------- plans


def plan(name: str, duration_s: float | None, seeds: int | None, profile: Any) -> list[Condition]:
    """The simulated conditions of experiment ``name`` at the given (or default) size."""
    d0, n0 = DEFAULTS[name]
    dur = float(duration_s) if duration_s is not None else d0
    n = int(seeds) if seeds is not None else n0
    if name == "composition":
        return [
            Condition(f"{b}-seed{s}", b, dur, s)
            for b in ("vertical", "point-mass", "planar")
            for s in range(n)
        ]
    if name == "mbhop-contour":
        import numpy as np

        out = []
        for s in range(n):
            rng = np.random.default_rng([s, 0xB40])
            times = np.arange(0.7, dur, 0.7)
            targets = rng.uniform(-0.3, 0.3, size=len(times))
            sched = tuple(
                (float(t), "xdot_star", float(v)) for t, v in zip(times, targets, strict=True)
            )
            start = float(rng.uniform(-0.3, 0.3))
            out.append(
                Condition(
                    f"point-mass-seed{s}",
                    "point-mass",
                    dur,
                    s,
                    {"xdot_star": start},
                    gain_schedule=sched,
                )
            )
        return out
    if name == "vertical-field":
        # the cycle's apex is ~27 mm above touchdown: start from 5 mm (inside) to 60 mm (outside;
        # much higher drops bottom the leg out on the first touchdown)
        drops = [0.005 + (0.055 * i / max(n - 1, 1)) for i in range(n)] if n > 1 else [0.04]
        return [
            Condition(f"vertical-drop{1e3 * h:.0f}mm", "vertical", dur, 0, drop_m=h) for h in drops
        ]
    if name == "tail-mass":
        return [
            Condition(
                f"vertical-tail{1e3 * m:.0f}g-seed{s}",
                "vertical",
                dur,
                s,
                overrides={"tail_mass_kg": m},
            )
            for m in (0.150, 0.100)
            for s in range(n)
        ]
    if name == "leap":
        after = max(0.6 * dur, min(3.0, dur - 1.5))
        # the default k_t, and k_t = 8 (below the profile's bounds, run unclamped): the paper's
        # lower hop, where the same capped extra angle adds more in proportion
        return [
            Condition(
                f"point-mass-leap-kt{'default' if kt is None else f'{kt:g}'}-seed{s}",
                "point-mass",
                dur,
                s,
                {} if kt is None else {"k_t": kt},
                overrides={} if kt is None else {"clamp_gains": False},
                leap_after_s=after,
            )
            for kt in (None, 8.0)
            for s in range(n)
        ]
    if name == "speed-control":
        return [
            Condition(f"point-mass-xdot{v:+.2f}-seed{s}", "point-mass", dur, s, {"xdot_star": v})
            for v in (0.3, 0.15, -0.2)
            for s in range(n)
        ]
    if name == "planar-failure":
        from jerboa_lab.sim2d.envelope import _overrides

        over = _overrides(profile, {"com_x_m": PLANAR_COM_X_M})[1]
        planar = [
            Condition(f"planar-aft-seed{s}", "planar", dur, s, overrides=over) for s in range(n)
        ]
        pm = [
            Condition(f"point-mass-aft-seed{s}", "point-mass", dur, s, overrides=over)
            for s in range(max(1, min(2, n)))
        ]
        return planar + pm
    if name == "hanging":
        # no gravity: pinned at the hip the sim's robot is a pendulum once the tail leaves
        # level (its CoM moves with the tail) and the tail drops to hang down; hung at the
        # moving CoM, as the paper's robot was, gravity has no moment about the pivot
        return [
            Condition(
                f"hanging-seed{s}",
                "planar",
                dur,
                s,
                kind="hang",
                overrides={"gravity_mps2": 0.0},
                hang_torque_nm=0.12 + 0.03 * (s % 3),
                hang_hz=1.2 + 0.3 * (s % 4),
            )
            for s in range(n)
        ]
    raise KeyError(name)


# ----------------------------------------------------------------------------------- workers


def _bus(seed: int) -> Any:
    from jerboa_lab.sim2d.canbus import BusOptions, SensorNoise

    return BusOptions(noise=SensorNoise(), drop_fraction=0.0, seed=seed)  # sim's default noise


def _leap_time(prof: Any, cond: Condition, sim_kw: dict[str, Any], options: Any) -> float | None:
    """Mid-stance of the first stride after ``cond.leap_after_s`` in the same run without the
    leap (the run is deterministic up to it): a leap sent there has the whole next flight to
    reach its angle (one sent just before a touchdown is spent with the leg on its way)."""
    from jerboa_lab.sim2d.headless import simulate

    run = simulate(
        prof,
        cond.body,
        duration_s=float(cond.leap_after_s) + 0.6,
        gains=cond.gains,
        seed=cond.seed,
        noise=options.noise,
        **sim_kw,
    )
    st = run.strides
    st = st[st["t_td"] > float(cond.leap_after_s)]
    if not len(st) or not math.isfinite(float(st["t_lo"].iloc[0])):
        return None
    return 0.5 * float(st["t_td"].iloc[0] + st["t_lo"].iloc[0])


def simulate_condition(path: Path, cond: Condition, profile: str | None) -> None:
    """Write the run of ``cond`` to ``path`` (MCAP) as ``jerboa-lab sim -o`` would."""
    import inspect

    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.sim2d.tofile import simulate_to_file

    prof = load_profile(profile)
    if cond.kind == "hang":
        simulate_hanging(path, prof, cond)
        return
    options = _bus(cond.seed)
    sim_kw: dict[str, Any] = dict(cond.overrides)
    if cond.gain_schedule:
        sim_kw["gain_schedule"] = list(cond.gain_schedule)
    if cond.drop_m is not None:
        from jerboa_lab.sim2d.model import TrueState

        sim_kw["initial"] = TrueState(z=prof.robot.leg_length_m + float(cond.drop_m))
    extra: dict[str, Any] = {}
    if cond.leap_after_s is not None:
        t_leap = _leap_time(prof, cond, sim_kw, options)
        if t_leap is not None:
            params = inspect.signature(simulate_to_file).parameters
            if "leap_at" in params:  # sim --leap-at's own path, when tofile has it
                extra = {"leap_at": [t_leap], "leap_rad": cond.leap_rad}
            else:  # otherwise straight to headless.simulate, which simulate_to_file calls
                sim_kw.update(leap_at=[t_leap], leap_rad=cond.leap_rad)
    simulate_to_file(
        path,
        prof,
        cond.body,
        duration_s=cond.duration_s,
        gains=dict(cond.gains),
        seed=cond.seed,
        options=options,
        overrides=sim_kw,
        t0_unix=1.7e9,
        **extra,
    )


def simulate_hanging(path: Path, prof: Any, cond: Condition) -> None:
    """The hanging test on the simulated robot: the planar body pinned at the hip (its CoM with
    the tail level: the counterbalanced robot), no hip torque, the tail driven by a sinusoidal
    feed-forward torque; its frames written to an MCAP with the true i_b/i_t in the metadata."""
    import json

    import numpy as np
    import pymunk

    from jerboa_lab.ingest.mcap import RecordingWriter
    from jerboa_lab.model.frames import Mode
    from jerboa_lab.sim2d.canbus import FrameGenerator, TickBlock
    from jerboa_lab.sim2d.model import HopperSim, TrueState
    from jerboa_lab.sim2d.params import SimParams

    params = SimParams.from_profile(prof, "planar", **dict(cond.overrides))
    z0 = 0.5  # well clear of the ground
    sim = HopperSim(params, seed=cond.seed, initial=TrueState(z=z0), profile=prof)
    sim.space.add(pymunk.PivotJoint(sim.space.static_body, sim.chassis, (0.0, z0), (0.0, 0.0)))
    dirs = [prof.motors[m].direction for m in ("tail_a", "tail_b")]
    hz = params.control_hz
    n = int(round(cond.duration_s * hz))
    rows: list[tuple] = []
    cmds = np.zeros((n, 4))
    t = np.arange(n) / hz
    # a cosine from rest: the torque's integral (the tail's momentum relative to the body),
    # sin(w t) / w, averages to zero, so the swing has no net spin about the pivot (a sine, or
    # any ramp, leaves a mean relative rate and the body turns round and round)
    tau = cond.hang_torque_nm * np.cos(2 * np.pi * cond.hang_hz * t)
    for k in range(n):
        s = sim.state
        rows.append(sim.sensor_values(s.x, s.z, s.phi1, s.theta1, s.theta1dot, s.phi2, s.phi2dot))
        cmd = (0.0, 0.0, 0.5 * tau[k] / dirs[0], 0.5 * tau[k] / dirs[1])
        cmds[k] = cmd
        sim.step(1.0 / hz, cmd)
    zeros = np.zeros(n)
    block = TickBlock(
        t=t,
        boom_yaw_rad=np.array([r[0] for r in rows]),
        boom_elevation_rad=np.array([r[1] for r in rows]),
        body_pitch_rad=np.array([r[2] for r in rows]),
        motor_pos_rad=np.array([r[3] for r in rows]),
        motor_vel_radps=np.array([r[4] for r in rows]),
        motor_current_a=np.array([r[5] for r in rows]),
        command_nm=cmds,
        mode=np.full(n, int(Mode.FLIGHT)),
        stride=np.zeros(n, np.int64),
        armed=np.ones(n, np.int64),
        td_angle_rad=zeros,
        pump_accel_mps2=zeros,
        target_speed_mps=zeros,
        faults=np.zeros(n, np.int64),
    )
    frames = FrameGenerator(prof, "planar", options=_bus(cond.seed), t0_unix=1.7e9).frames(block)
    i_t = params.tail_inertia_kgm2 + params.tail_own_inertia_kgm2
    meta = {
        "source": "jerboa-lab experiment hanging",
        "experiment": "hanging",
        "body": "planar",
        "seed": str(cond.seed),
        "tail_mass_kg": repr(params.tail_mass_kg),
        "com_offset_m": json.dumps(list(params.com_offset_m)),
        "true_inertia_ratio": repr(params.body_inertia_hip_kgm2 / i_t),
        "tail_torque_nm": repr(cond.hang_torque_nm),
        "tail_torque_hz": repr(cond.hang_hz),
        "duration_s": repr(cond.duration_s),
    }
    with RecordingWriter(path, prof, metadata=meta) as w:
        w.write_frames(frames)


def run_condition(
    conditions: Mapping[str, Condition], profile: str | None, path: str, job: Any
) -> Any:
    """The worker: simulate one condition to ``path``, then the per-file job on it."""
    from jerboa_lab.analysis.experiments import analyze_recording

    simulate_condition(Path(path), conditions[str(path)], profile)
    return analyze_recording(path, job)


# ----------------------------------------------------------------------------------- run


def run(args: argparse.Namespace) -> int:
    import functools
    import shutil
    import tempfile
    import time

    from jerboa_lab.analysis.batch import expand_inputs, run_pool
    from jerboa_lab.analysis.experiments import analyze, analyze_recording, recording_job
    from jerboa_lab.analysis.experiments.core import markdown_table, output_paths, write_outputs
    from jerboa_lab.analysis.experiments.index import IndexEntry, index_paths, write_index
    from jerboa_lab.cli._common import EXIT_OK, EXIT_PARTIAL, refuse_existing
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.model.profile import load_profile

    if args.jobs < 1:
        raise ConfigError("--jobs must be at least 1")
    if args.duration is not None and not (
        math.isfinite(args.duration) and 0 < args.duration <= 600
    ):
        raise ConfigError("--duration must be in (0, 600] s")
    if args.seeds is not None and not 1 <= args.seeds <= 200:
        raise ConfigError("--seeds must be in 1..200")
    if not 30 <= args.dpi <= 1200:
        raise ConfigError("--dpi must be in 30..1200")
    prof = load_profile(args.profile)
    names = list(NAMES) if args.name == "all" else [args.name]
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: not a folder")
    for name in names:
        for p in output_paths(out, name):
            refuse_existing(p, args.force)
    if args.name == "all":
        for p in index_paths(out):
            refuse_existing(p, args.force)
    t_start = time.perf_counter()
    entries: list[IndexEntry] = []
    job = recording_job(args.profile)
    progress = not args.no_progress
    shared = None
    if args.logs:
        paths = expand_inputs([args.logs])
        if not paths:
            raise ConfigError(f"--logs {args.logs}: no recordings found")
        shared = run_pool(
            [str(p) for p in paths],
            job,
            jobs=args.jobs,
            progress=progress,
            worker=analyze_recording,
            desc="recordings",
        )
    status = EXIT_OK
    for name in names:
        t0 = time.perf_counter()
        size: dict[str, Any] = {}
        if shared is not None:
            recs = shared
        else:
            conds = plan(name, args.duration, args.seeds, prof)
            d0, n0 = DEFAULTS[name]
            size = {
                "duration_s": args.duration if args.duration is not None else d0,
                "seeds": args.seeds if args.seeds is not None else n0,
            }
            tmp = None
            if args.keep_runs:
                runs = out / "runs" / name
                runs.mkdir(parents=True, exist_ok=True)
            else:
                tmp = tempfile.mkdtemp(prefix=f"jerboa-{name}-")
                runs = Path(tmp)
            by_path = {str(runs / f"{c.stem}.mcap"): c for c in conds}
            for p in by_path:
                refuse_existing(p, args.force)
                Path(p).unlink(missing_ok=True)
            worker = functools.partial(run_condition, by_path, args.profile)
            try:
                recs = run_pool(
                    list(by_path), job, jobs=args.jobs, progress=progress, worker=worker, desc=name
                )
            finally:
                if tmp is not None:
                    shutil.rmtree(tmp, ignore_errors=True)
        bad = [r for r in recs if r.error]
        for r in bad:
            print(f"jerboa-lab: {r.path}: skipped: {r.error}", file=sys.stderr)
        ok = [r for r in recs if not r.error]
        try:
            result = analyze(name, ok, prof)
        except ConfigError as e:
            if len(names) == 1:
                raise
            print(f"jerboa-lab: {name}: {e}", file=sys.stderr)
            status = EXIT_PARTIAL
            wall = time.perf_counter() - t0
            entries.append(IndexEntry(name, wall, len(ok), len(bad), **size, error=str(e)))
            continue
        written = write_outputs(result, out, dpi=args.dpi)
        entries.append(IndexEntry(name, time.perf_counter() - t0, len(ok), len(bad), **size))
        print(f"## {result.title}\n")
        print(markdown_table(result.rows))
        print(f"jerboa-lab: wrote {', '.join(str(p) for p in written)}", file=sys.stderr)
        if bad:
            status = EXIT_PARTIAL
    if args.name == "all":
        source = f"the recordings in {args.logs}" if args.logs else "the simulator"
        total = time.perf_counter() - t_start
        written = write_index(out, entries, total_wall_s=total, source=source)
        print(f"jerboa-lab: wrote {', '.join(str(p) for p in written)}", file=sys.stderr)
    return status
