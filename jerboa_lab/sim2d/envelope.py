"""Stability envelope: the simulated robot hopping from rest over a grid of gains and parameters.

Each grid point is one headless run (physics + emulated firmware, no recording) from the default
start (at rest 40 mm above touchdown, moving at ``xdot_star`` where x is free) for ``duration_s``
or until a fall. Per point it reports, from the ground-truth touchdowns:

- ``strides``: complete strides hopped; ``fell`` and ``fell_at_s``; ``strides_to_failure`` (the
  strides before the fall, NaN when the robot did not fall);
- ``speed_mps``: the converged forward speed, mean stride speed of the last ``TAIL_STRIDES``;
- ``spectral_radius``: of the stride-to-stride speed map, estimated from the run itself: the
  least-squares slope of (v[n+1] - v_end) on (v[n] - v_end) over the strides after the first,
  v = the hip's forward speed at touchdown, v_end its final mean (NaN on the vertical body,
  whose speed is identically zero, and where the deviations never leave the quantisation);
- ``spectral_radius_vertical``: the same for the touchdown vertical speed (every body);
- ``pitch_td_last_rad`` and ``pitch_drift_rad_per_stride``: body pitch at the last touchdown and
  the slope of the touchdown pitch over the strides (what ends a planar robot whose CoM is aft);
- ``cpu_s``: the CPU seconds the point took (its worker's process time).

Varied quantities (``--vary NAME=START:STOP:STEP`` or ``NAME=V1,V2,...``): every controller gain
of the profile, ``tail_mass_kg`` and ``com_x_m``: the whole robot's CoM relative to the hip,
forward positive, with the tail level (0 = the counterbalanced robot; -0.01 = 1 cm aft).

Grids run in parallel in worker processes (``jobs``); ``run_grid`` returns a pandas table.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jerboa_lab.errors import ConfigError
from jerboa_lab.model.frames import Body
from jerboa_lab.model.profile import Profile, load_profile

PARAM_NAMES: tuple[str, ...] = ("tail_mass_kg", "com_x_m")
"""Physical quantities a grid may vary besides the gains."""
TAIL_STRIDES = 5
"""Strides averaged for the converged speed."""
MIN_DEVIATION_MPS = 2e-3
"""Below this spread of touchdown speeds the speed map's slope is noise, not dynamics."""

COLUMNS: tuple[str, ...] = (
    "body", "duration_s", "seed", "strides", "fell", "fell_at_s", "strides_to_failure",
    "speed_mps", "spectral_radius", "spectral_radius_vertical", "apex_z_m", "pitch_td_last_rad",
    "pitch_drift_rad_per_stride", "cpu_s",
)  # fmt: skip
"""Result columns after the varied ones."""


@dataclass(frozen=True)
class Axis:
    """One varied quantity and its values."""

    name: str
    values: tuple[float, ...]


@dataclass(frozen=True)
class Point:
    """One grid point: body, gains (only those varied), physical overrides, duration and seed."""

    body: str
    values: Mapping[str, float]
    duration_s: float
    seed: int = 0
    profile_path: str | None = None
    gains: Mapping[str, float] = field(default_factory=dict)


def parse_axis(text: str, profile: Profile | None = None) -> Axis:
    """``k_p=0:0.5:0.05`` (start:stop:step, stop included) or ``k_p=0.1,0.2`` -> an :class:`Axis`."""
    prof = load_profile(profile)
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or not spec.strip():
        raise ConfigError(f"--vary {text!r}: write NAME=START:STOP:STEP or NAME=V1,V2,...")
    known = (*prof.gains, *PARAM_NAMES)
    if name not in known:
        raise ConfigError(f"--vary {name!r}: unknown; known: {', '.join(known)}")
    try:
        if ":" in spec:
            parts = [float(v) for v in spec.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if step <= 0 or stop < start:
                raise ConfigError(f"--vary {text!r}: needs START <= STOP and STEP > 0")
            n = int(math.floor((stop - start) / step + 1e-9)) + 1
            values = tuple(round(start + i * step, 12) for i in range(n))
        else:
            values = tuple(float(v) for v in spec.split(","))
    except ValueError:
        raise ConfigError(f"--vary {text!r}: the values must be numbers") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"--vary {text!r}: the values must be finite")
    if len(values) > 1000:
        raise ConfigError(f"--vary {text!r}: {len(values)} values; at most 1000 an axis")
    return Axis(name, values)


def grid(
    body: Body | str,
    axes: Sequence[Axis],
    *,
    duration_s: float = 60.0,
    seed: int = 0,
    profile: Profile | str | None = None,
    gains: Mapping[str, float] | None = None,
) -> list[Point]:
    """Every combination of the axes' values as grid points (the first axis varies slowest)."""
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise ConfigError(f"an axis is given twice: {names}")
    if not duration_s > 0:
        raise ConfigError("duration_s must be > 0")
    label = Body.parse(body).label
    prof = None if profile is None else load_profile(profile)
    path = None if prof is None else str(prof.path)
    if prof is not None and not prof.overrides:  # what run_point would parse from the path:
        _PROFILES.setdefault(path, prof)  # workers forked after this need not parse it again
    combos = itertools.product(*(a.values for a in axes)) if axes else [()]
    return [
        Point(label, dict(zip(names, c, strict=True)), duration_s, seed, path, dict(gains or {}))
        for c in combos
    ]


def _overrides(prof: Profile, values: Mapping[str, float]) -> tuple[dict[str, float], dict]:
    """Split a point's values into gains and SimParams overrides."""
    from jerboa_lab.sim2d.params import SimParams

    gains = {k: float(v) for k, v in values.items() if k in prof.gains}
    over: dict[str, Any] = {}
    if "tail_mass_kg" in values:
        over["tail_mass_kg"] = float(values["tail_mass_kg"])
    if "com_x_m" in values:
        p = SimParams.from_profile(prof, Body.PLANAR, **over)
        # whole-robot CoM x = (m_c d - m_t rho_t) / m, tail level: solve for the body's d
        d = (values["com_x_m"] * p.total_mass_kg + p.tail_mass_kg * p.tail_length_m) / (
            p.chassis_mass_kg
        )
        over["com_offset_m"] = (d, float(p.com_offset_m[1]))
    return gains, over


def _slope(v: np.ndarray) -> float:
    """|slope| of v[n+1] - v_end on v[n] - v_end (v_end: the last strides' mean), or NaN."""
    if len(v) < 6:
        return math.nan
    end = float(np.mean(v[-TAIL_STRIDES:]))
    d0, d1 = v[:-1] - end, v[1:] - end
    if float(np.max(np.abs(d0))) < MIN_DEVIATION_MPS:
        return math.nan
    return abs(float(np.dot(d0, d1) / np.dot(d0, d0)))


_PROFILES: dict[str | None, Profile] = {}
"""Parsed profiles by path, at most 4 (see :func:`_profile`)."""


def _profile(path: str | None) -> Profile:
    """The point's profile, parsed once per process (TOML + DBC take ~20-150 ms); workers
    forked after :func:`grid` find the grid's own profile here already."""
    prof = _PROFILES.get(path)
    if prof is None:
        if len(_PROFILES) >= 4:
            del _PROFILES[next(iter(_PROFILES))]
        prof = _PROFILES[path] = load_profile(path)
    return prof


def run_point(point: Point) -> dict[str, Any]:
    """Run one grid point headless; the result row (varied values first, then COLUMNS)."""
    from jerboa_lab.sim2d.headless import SimLoop
    from jerboa_lab.sim2d.model import TRUE_FIELDS, default_start
    from jerboa_lab.sim2d.params import SimParams

    cpu0 = time.process_time()
    prof = _profile(point.profile_path)
    gains, over = _overrides(prof, point.values)
    gains = {**point.gains, **gains}
    body = Body.parse(point.body)
    params = SimParams.from_profile(prof, body, **over)
    start = default_start(params, point.seed)
    if "x" not in params.locks:
        start.xdot = float(gains.get("xdot_star", prof.gains["xdot_star"].default))
    loop = SimLoop(
        prof, body, gains=gains, seed=point.seed, initial=start, clamp_gains=False, **over
    )
    sim = loop.sim
    events = sim.events
    n_ticks = int(math.ceil(point.duration_s * loop.params.control_hz - 1e-9))
    td: list[tuple] = []  # state at each touchdown (TRUE_FIELDS order)
    apex: list[float] = []
    z_max = -math.inf
    n_ev = 0
    advance = loop.advance
    for _ in range(n_ticks):
        advance()
        z = loop._last[2]
        if z > z_max:
            z_max = z
        if len(events) != n_ev:
            for kind, _t in events[n_ev:]:
                if kind == "td":
                    td.append(sim._read())
                    apex.append(z_max)
                    z_max = -math.inf
            n_ev = len(events)
            if sim.fallen:
                break
    fell_at = next((t for k, t in events if k == "fall"), None)
    # the width given: a run without a touchdown (too short, or lying) is a row of 0 strides
    arr = np.array(td, dtype=np.float64).reshape(len(td), len(TRUE_FIELDS))
    strides = max(len(td) - 1, 0)
    row: dict[str, Any] = dict(point.values)
    speed = pitch_last = drift = math.nan
    rho = rho_v = math.nan
    if len(td) >= 2:
        t, x = arr[:, 0], arr[:, 1]
        v_stride = np.diff(x) / np.diff(t)
        speed = float(np.mean(v_stride[-TAIL_STRIDES:]))
        if "x" not in params.locks:
            rho = _slope(arr[1:, 3])
        rho_v = _slope(arr[1:, 4])
        phi1 = arr[:, 5]
        if "phi1" not in params.locks:  # pitch locked: no pitch to drift
            pitch_last = float(phi1[-1])
            if len(phi1) >= 3:
                drift = float(np.polyfit(np.arange(len(phi1)), phi1, 1)[0])
    row.update(
        body=body.label,
        duration_s=point.duration_s,
        seed=point.seed,
        strides=strides,
        fell=fell_at is not None,
        fell_at_s=math.nan if fell_at is None else float(fell_at),
        strides_to_failure=float(strides) if fell_at is not None else math.nan,
        speed_mps=speed,
        spectral_radius=rho,
        spectral_radius_vertical=rho_v,
        apex_z_m=float(np.mean(apex[-TAIL_STRIDES:])) if len(apex) > 1 else math.nan,
        pitch_td_last_rad=pitch_last,
        pitch_drift_rad_per_stride=drift,
        cpu_s=time.process_time() - cpu0,
    )
    return row


def run_grid(
    points: Sequence[Point],
    *,
    jobs: int | None = None,
    progress: bool = False,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> Any:
    """Run every point (``jobs`` worker processes, default all cores); a pandas DataFrame in
    grid order. ``progress`` draws a bar on stderr."""
    n_jobs = max(1, min(jobs or os.cpu_count() or 1, len(points) or 1))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(points), unit="run", desc="envelope", file=sys.stderr, leave=False)
    rows: list[dict[str, Any] | None] = [None] * len(points)
    try:
        if n_jobs == 1:
            for i, p in enumerate(points):
                rows[i] = run_point(p)
                if on_result:
                    on_result(rows[i])  # type: ignore[arg-type]
                if bar is not None:
                    bar.update(1)
        else:
            if multiprocessing.get_start_method() == "fork":
                # imported before the pool forks its workers: they inherit the modules instead
                # of importing them each (~0.1 s a worker)
                from jerboa_lab.sim2d import headless  # noqa: F401
            ex = ProcessPoolExecutor(max_workers=n_jobs)
            try:
                results = ex.map(run_point, points, chunksize=1)  # submits all: workers start
                import pandas  # noqa: F401 - for the table below: while the workers run (~0.3 s)

                for i, row in enumerate(results):
                    rows[i] = row
                    if on_result:
                        on_result(row)
                    if bar is not None:
                        bar.update(1)
            except BaseException:  # Ctrl-C / SIGTERM / a point's error: drop the queued points
                # the workers first: shutdown sets _processes to None (its AttributeError here
                # hid the point's own error)
                procs = list((getattr(ex, "_processes", None) or {}).values())
                ex.shutdown(wait=False, cancel_futures=True)
                for proc in procs:  # do not wait for the running points
                    proc.terminate()
                raise
            ex.shutdown()
    finally:
        if bar is not None:
            bar.close()
    import pandas as pd

    varied = list(dict.fromkeys(k for p in points for k in p.values))  # every axis, in order
    return pd.DataFrame(rows, columns=[*varied, *COLUMNS])


# ---------------------------------------------------------------------------------- the figure

PANELS: tuple[tuple[str, str], ...] = (
    ("strides", "strides hopped (x: fell)"),
    ("speed_mps", "converged speed (m/s)"),
    ("spectral_radius", "spectral radius, speed map"),
    ("pitch_drift_rad_per_stride", "TD pitch drift (rad/stride)"),
)
"""The figure's panels: result column and title."""


def figure(table: Any, axes: Sequence[str], title: str = "") -> Any:
    """The envelope over one or two varied quantities, four panels (PANELS); a matplotlib Figure.

    Two axes: heat maps (first axis across, second up), fallen points crossed. One axis: lines,
    fallen points crossed. The vertical body's speed map is degenerate: its panel shows the
    vertical (TD vertical speed) map's spectral radius instead.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if not 1 <= len(axes) <= 2:
        raise ConfigError("the envelope figure draws one or two varied quantities")
    vertical = bool(len(table)) and (table["body"] == Body.VERTICAL.label).all()
    no_pitch = not np.isfinite(table["pitch_drift_rad_per_stride"].to_numpy(float)).any()
    panels = [
        ("spectral_radius_vertical", "spectral radius, vertical map")
        if vertical and col == "spectral_radius"
        else ("apex_z_m", "apex height of the hip (m)")
        if no_pitch and col == "pitch_drift_rad_per_stride"  # pitch locked: nothing to drift
        else (col, label)
        for col, label in PANELS
    ]
    fig, axs = plt.subplots(1, 4, figsize=(17, 4.2), constrained_layout=True)
    fell = table["fell"].to_numpy(bool)
    for ax, (col, label) in zip(axs, panels, strict=True):
        vals = table[col].to_numpy(float)
        if len(axes) == 1:
            x = table[axes[0]].to_numpy(float)
            ax.plot(x, vals, "o-", ms=3)
            ax.plot(x[fell], vals[fell], "rx", ms=7, label="fell")
            ax.set_xlabel(axes[0])
            if col == "spectral_radius" or col == "spectral_radius_vertical":
                ax.axhline(1.0, color="0.5", lw=0.8, ls="--")
        else:
            xs = np.unique(table[axes[0]].to_numpy(float))
            ys = np.unique(table[axes[1]].to_numpy(float))
            grid_v = np.full((len(ys), len(xs)), np.nan)
            ix = np.searchsorted(xs, table[axes[0]].to_numpy(float))
            iy = np.searchsorted(ys, table[axes[1]].to_numpy(float))
            grid_v[iy, ix] = vals
            cmap = "RdBu" if col in ("speed_mps", "pitch_drift_rad_per_stride") else "viridis"
            kw: dict[str, Any] = {}
            if cmap == "RdBu":
                lim = float(np.nanmax(np.abs(grid_v))) if np.isfinite(grid_v).any() else 1.0
                kw = dict(vmin=-lim, vmax=lim)
            if col.startswith("spectral"):
                kw = dict(vmin=0.0, vmax=1.2)
            mesh = ax.pcolormesh(_edges(xs), _edges(ys), grid_v, cmap=cmap, shading="flat", **kw)
            fig.colorbar(mesh, ax=ax, shrink=0.85)
            ax.plot(xs[ix[fell]], ys[iy[fell]], "kx", ms=5)
            ax.set_xlabel(axes[0])
            ax.set_ylabel(axes[1])
        ax.set_title(label, fontsize=10)
    fig.suptitle(title or "stability envelope", fontsize=11)
    return fig


def _edges(c: np.ndarray) -> np.ndarray:
    """Cell edges around sorted cell centres."""
    if len(c) == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate(([2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]))


def safe_intervals(table: Any, axes: Sequence[str], defaults: Mapping[str, float]) -> dict:
    """Per varied quantity, the interval of grid values around its default where every run
    (over the other axes' values) hopped without a fall: ``{name: [lo, hi]}`` (None if even the
    value nearest the default fell)."""
    out: dict[str, list[float] | None] = {}
    for name in axes:
        by = table.groupby(name)["fell"].any()
        vals = by.index.to_numpy(float)
        ok = ~by.to_numpy(bool)
        i0 = int(np.argmin(np.abs(vals - float(defaults.get(name, vals[len(vals) // 2])))))
        if not ok[i0]:
            out[name] = None
            continue
        lo = hi = i0
        while lo > 0 and ok[lo - 1]:
            lo -= 1
        while hi < len(vals) - 1 and ok[hi + 1]:
            hi += 1
        out[name] = [float(vals[lo]), float(vals[hi])]
    return out
