"""The full model's own return maps: stride-to-stride Jacobians of the pymunk sim by perturbation.

At the given body, gains and operating point the robot hops from rest until settled, then it is
kicked in mid-flight along one free flight coordinate (xdot, zdot, phi1dot, phi2, phi2dot) by +-h
for several sizes h, a few strides apart; the firmware runs on throughout (a cold restart from a
touchdown state disturbs the next strides, on the planar body badly). Every map of the stride
table (kappa, w, pitch, shape, speed, apex: the columns the analysis fits) is fitted as
x[n+1] = A x[n] + b by least squares over the pairs of consecutive strides neither of which
holds a kick. The eigenvalues' uncertainty is the 95 % spread of a bootstrap over the kicks; the fit
at each size is kept too (a map that is not linear at the sizes used shows it there). The sim's
own stride-to-stride jitter (events fall on 500 Hz control ticks) limits the precision:
docs/fidelity.md gives the intervals this reaches.

Maps of a locked DOF come back ``degenerate`` (speed and w on the vertical body, pitch where phi1
is locked: a1 = a2 there), with the reason, instead of a number.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jerboa_lab.errors import JerboaError
from jerboa_lab.model.frames import Body
from jerboa_lab.model.profile import Profile, load_profile

__all__ = [
    "FULL_MODEL_MAPS",
    "FullModelError",
    "FullModelMap",
    "KickRun",
    "degenerate_reason",
    "fit_kicked_map",
    "full_model_return_maps",
    "kick_pairs",
    "kick_runs",
]

FULL_MODEL_MAPS: dict[str, tuple[str, ...]] = {
    "kappa": ("kappa",),
    "w": ("w_tan", "w_rad"),
    "pitch": ("a1_td",),
    "shape": ("a2_td",),
    "speed": ("speed_mean",),
    "apex": ("apex_z",),
    "w_rad": ("w_rad",),
    "pitch2": ("a1_td", "a1dot_td"),
    "shape2": ("a2_td", "a2dot_td"),
}
"""Map name -> stride-table columns: the analysis' TEMPLATE_MAPS, and the attitude maps in their
whole state (a_i, a_i dot) at touchdown, which the HIR template's exact stride map acts on, and
the radial touchdown rate alone (its fixed point is the vertical cycle's size on every body)."""

PERTURBATION_SCALES: dict[str, float] = {
    "xdot": 0.06,  # m/s
    "zdot": 0.08,  # m/s
    "phi1dot": 0.3,  # rad/s
    "phi2": 0.08,  # rad
    "phi2dot": 0.8,  # rad/s
}
"""Size of a unit perturbation of each flight coordinate (multiplied by ``steps``)."""


class FullModelError(JerboaError, RuntimeError):
    """The sim did not give a settled operating point to linearise about (it fell, or no strides)."""


@dataclass
class FullModelMap:
    """One map of the full model at one operating point."""

    name: str
    columns: tuple[str, ...]
    body: str
    jacobian: np.ndarray = field(default_factory=lambda: np.full((1, 1), np.nan))
    eigenvalues: np.ndarray = field(default_factory=lambda: np.full(1, np.nan))
    eigenvalues_ci: np.ndarray | None = None  # (2, d) of the |eig| sorted descending
    spectral_radius: float = math.nan
    radius_ci: tuple[float, float] = (math.nan, math.nan)
    fixed_point: np.ndarray = field(default_factory=lambda: np.full(1, np.nan))
    by_step: dict[float, np.ndarray] = field(default_factory=dict)  # eigenvalues per size
    n_runs: int = 0
    n_pairs: int = 0
    degenerate: str | None = None

    @property
    def ok(self) -> bool:
        return self.degenerate is None and bool(np.isfinite(self.spectral_radius))

    def to_dict(self) -> dict[str, Any]:
        def arr(a: Any) -> Any:
            if a is None:
                return None
            a = np.asarray(a)
            return (np.abs(a) if np.iscomplexobj(a) else a).tolist()

        return {
            "name": self.name,
            "eigenvalues": arr(self.eigenvalues),
            "spectral_radius": self.spectral_radius,
            "radius_ci": list(self.radius_ci),
            "degenerate": self.degenerate,
            "n_runs": self.n_runs,
            "n_pairs": self.n_pairs,
        }


def degenerate_reason(name: str, locks: Sequence[str]) -> str | None:
    """Why a map has no meaning on a body with these locked DOFs (None: it has one)."""
    if "x" in locks and name in ("speed", "w"):
        return "x locked: no forward motion"
    if "phi1" in locks and name in ("pitch", "pitch2"):
        return "phi1 locked: a1 = a2, no pitch DOF"
    return None


def _sorted_eig(a: np.ndarray) -> np.ndarray:
    e = np.linalg.eigvals(a)
    e = e[np.argsort(-np.abs(e))]
    return e.real if np.all(np.abs(e.imag) < 1e-12) else e


def _fit(x_n: np.ndarray, x_n1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares x[n+1] = A x[n] + b; returns (A, b)."""
    x = np.concatenate([x_n, np.ones((len(x_n), 1))], axis=1)
    coef, *_ = np.linalg.lstsq(x, x_n1, rcond=None)
    return coef[:-1].T, coef[-1]


@dataclass
class KickRun:
    """One kick experiment: the whole headless run, its stride table (plus attitude rates) and
    the kicks applied, as (time, size h)."""

    table: Any
    kicks: list[tuple[float, float]]
    fell: bool
    run: Any = None  # the SimRun: sensors and commands too, so it can be put on a bus


class _Kicker:
    """``simulate``'s ``on_tick`` hook: settle, then kick one flight coordinate by each
    (size, sign) in turn, in mid-flight, ``strides_per_kick`` strides apart; end the run once the
    last kick's strides are in.

    A kick changes the true state (a velocity, or the tail's angle) while the firmware runs on:
    it sees what its sensors see, as it would after a push, with no cold restart.
    """

    def __init__(self, coord: str, deltas: Sequence[tuple[float, float]], strides_per_kick: int,
                 settle_s: float) -> None:  # fmt: skip
        self.coord, self.pending, self.per_kick = coord, list(deltas), strides_per_kick
        self.t_next_kick = settle_s
        self.kicks: list[tuple[float, float]] = []
        self.n_td = self.n_seen = self.n_td_at_kick = 0

    def __call__(self, loop: Any) -> bool:
        ev = loop.events
        while self.n_seen < len(ev):  # touchdowns counted as they come, not re-summed per tick
            self.n_td += ev[self.n_seen][0] == "td"
            self.n_seen += 1
        t = loop.t
        in_flight = bool(ev) and ev[-1][0] == "lo" and t - ev[-1][1] > 0.03
        due = not self.kicks or self.n_td - self.n_td_at_kick >= self.per_kick
        if self.pending and t >= self.t_next_kick and in_flight and due:
            h, d = self.pending.pop(0)
            st = loop.sim.state
            loop.sim.reset(dataclasses.replace(st, t=loop.sim.t,
                                               **{self.coord: getattr(st, self.coord) + d}))  # fmt: skip
            self.kicks.append((loop.sim.t, h))
            self.n_td_at_kick = self.n_td
        return not self.pending and self.n_td - self.n_td_at_kick > self.per_kick


def _kick_run(args: tuple) -> KickRun:
    """One kick experiment (module level: it goes to a process pool)."""
    from jerboa_lab.sim2d.headless import simulate

    profile, body, gains, seed, settle_s, coord, deltas, strides_per_kick, overrides = args
    kicker = _Kicker(coord, deltas, strides_per_kick, settle_s)
    limit = settle_s + (len(deltas) + 1) * (strides_per_kick + 1) * 0.4
    run = simulate(profile, body, duration_s=limit, gains=gains, seed=seed, on_tick=kicker,
                   label=f"kick:{coord}", **overrides)  # fmt: skip
    return KickRun(_with_attitude_rates(run), kicker.kicks, run.fell_at is not None, run)


def _with_attitude_rates(run: Any) -> Any:
    """The stride table plus a1dot_td, a2dot_td (M2 times the attitude rates at touchdown): the
    attitude maps' second coordinate, which the telemetry's stride table does not carry."""
    tab = run.strides
    if tab is None or not len(tab):
        return tab
    t = tab["t_td"].to_numpy(float)
    rates = np.stack([np.interp(t, run.t, run.truth["phi1dot"]),
                      np.interp(t, run.t, run.truth["phi2dot"])], -1)  # fmt: skip
    a_dot = rates @ np.asarray(run.params.m2).T
    tab = tab.copy()
    tab["a1dot_td"], tab["a2dot_td"] = a_dot[:, 0], a_dot[:, 1]
    return tab


def kick_pairs(kr: KickRun, cols: Sequence[str], settle_s: float, table: Any = None) -> list[tuple]:
    """Per kick (and the settled strides before the first), the pairs of consecutive valid
    strides neither of which holds a kick: blocks (h, x_n, x_n+1) for the bootstrap.

    ``table`` replaces the run's ground-truth stride table (e.g. the one the analysis measures
    from the run's own bus frames); it needs t_td, t_next_td, stride, valid and ``cols``.
    """
    tab = kr.table if table is None else table
    d = len(cols)
    if tab is None or len(tab) < 2:
        return []
    t0 = tab["t_td"].to_numpy(float)
    t1 = tab["t_next_td"].to_numpy(float)
    kt = np.array([k[0] for k in kr.kicks]) if kr.kicks else np.zeros(0)
    hs = [k[1] for k in kr.kicks]
    s = tab["stride"].to_numpy()
    v = tab["valid"].to_numpy().astype(bool)
    x = tab[list(cols)].to_numpy(dtype=float)
    fin = np.isfinite(x).all(axis=1)
    blocks = []
    edges = np.concatenate([[settle_s - 1.0], kt, [np.inf]])
    # a kicked stride's own averages (speed_mean, apex_z) span the kick: neither stride of a
    # pair may hold one
    kicked = ((kt[:, None] >= t0[None, :]) & (kt[:, None] <= t1[None, :])).any(0) \
        if kt.size else np.zeros(len(tab), bool)  # fmt: skip
    for b in range(len(edges) - 1):
        ok = ((s[1:] == s[:-1] + 1) & v[1:] & v[:-1] & fin[1:] & fin[:-1] & ~kicked[:-1]
              & ~kicked[1:] & (t0[:-1] >= edges[b]) & (t0[:-1] < edges[b + 1]))  # fmt: skip
        i = np.flatnonzero(ok)
        if len(i):
            blocks.append((0.0 if b == 0 else hs[b - 1], x[i].reshape(-1, d),
                           x[i + 1].reshape(-1, d)))  # fmt: skip
    return blocks


def kick_runs(
    profile: Profile | str | None,
    body: Body | str,
    gains: Mapping[str, float] | None = None,
    *,
    steps: Sequence[float] = (1.0, 2.0),
    strides_per_kick: int = 4,
    settle_s: float = 3.0,
    seed: int = 0,
    mapper: Callable[[Callable[[tuple], Any], list[tuple]], Any] | None = None,
    **param_overrides: Any,
) -> list[KickRun]:
    """One kick experiment per free flight coordinate (xdot, zdot, phi1dot, phi2, phi2dot;
    locked ones left out): settle for ``settle_s``, then kick it by +-h * PERTURBATION_SCALES
    for each h in ``steps`` (central differences; repeat sizes for more data),
    ``strides_per_kick`` strides apart. ``mapper`` (e.g. a process pool's ``map``) runs them,
    default in-process. Raises :class:`FullModelError` when every run fell."""
    prof = load_profile(profile)
    bod = Body.parse(body)
    locks = _locks(prof, bod, param_overrides)
    coords = [c for c in PERTURBATION_SCALES
              if not (c == "xdot" and "x" in locks)
              and not (c.startswith("phi1") and "phi1" in locks)]  # fmt: skip
    jobs = []
    for c in coords:
        deltas = [(float(h), sign * h * PERTURBATION_SCALES[c]) for h in steps
                  for sign in (1.0, -1.0)]  # fmt: skip
        jobs.append((prof, bod, dict(gains or {}), seed, settle_s, c, deltas, strides_per_kick,
                     dict(param_overrides)))  # fmt: skip
    runs = list((mapper or map)(_kick_run, jobs))
    if all(r.fell for r in runs):
        raise FullModelError(f"{bod.label}: the sim fell in every kick run at these gains")
    return runs


def _locks(prof: Profile, bod: Body, overrides: Mapping[str, Any]) -> tuple[str, ...]:
    from jerboa_lab.sim2d.params import SimParams

    return tuple(SimParams.from_profile(prof, bod, **overrides).locks)


def fit_kicked_map(
    name: str,
    cols: Sequence[str],
    body: Body | str,
    runs: Sequence[KickRun],
    *,
    settle_s: float = 3.0,
    locks: Sequence[str] = (),
    tables: Sequence[Any] | None = None,
    steps: Sequence[float] = (),
    n_boot: int = 300,
    rng: np.random.Generator | None = None,
) -> FullModelMap:
    """The linear map x[n+1] = A x[n] + b of ``cols`` fitted on the unkicked stride pairs of the
    kick ``runs``, with a bootstrap over the kicks for the eigenvalues' 95 % interval.

    ``tables`` (one per run) fits stride tables measured some other way, e.g. by the analysis
    from each run's bus frames, instead of the runs' ground truth.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    bod = Body.parse(body)
    fm = FullModelMap(name, tuple(cols), bod.label)
    fm.degenerate = degenerate_reason(name, locks)
    if fm.degenerate is not None:
        return fm
    tabs = list(tables) if tables is not None else [None] * len(runs)
    blocks = [b for r, t in zip(runs, tabs, strict=True) if not r.fell
              for b in kick_pairs(r, cols, settle_s, table=t)]  # fmt: skip
    d = len(cols)
    xn = np.concatenate([b[1] for b in blocks]) if blocks else np.zeros((0, d))
    xn1 = np.concatenate([b[2] for b in blocks]) if blocks else np.zeros((0, d))
    fm.n_runs, fm.n_pairs = len(blocks), len(xn)
    if len(xn) < d + 2 or not (np.ptp(xn, axis=0) > 1e-9).all():
        fm.degenerate = "no spread in the kicked strides" if len(xn) else "no strides"
        return fm
    a, b = _fit(xn, xn1)
    fm.jacobian = a
    fm.eigenvalues = _sorted_eig(a)
    fm.spectral_radius = float(np.max(np.abs(fm.eigenvalues)))
    with contextlib.suppress(np.linalg.LinAlgError):
        fm.fixed_point = np.linalg.solve(np.eye(d) - a, b)
    for h in dict.fromkeys(float(h) for h in steps):
        sel = [bl for bl in blocks if bl[0] in (0.0, h)]
        xs = np.concatenate([bl[1] for bl in sel]) if sel else np.zeros((0, d))
        ys = np.concatenate([bl[2] for bl in sel]) if sel else np.zeros((0, d))
        if len(xs) >= d + 2:
            fm.by_step[h] = _sorted_eig(_fit(xs, ys)[0])
    boot_abs, boot_rad = [], []
    for _ in range(n_boot):
        pick = rng.integers(0, len(blocks), len(blocks))
        xs = np.concatenate([blocks[i][1] for i in pick])
        ys = np.concatenate([blocks[i][2] for i in pick])
        if len(xs) < d + 2 or not (np.ptp(xs, axis=0) > 1e-9).all():
            continue
        e = np.abs(_sorted_eig(_fit(xs, ys)[0]))
        boot_abs.append(e)
        boot_rad.append(e.max())
    if boot_rad:
        fm.eigenvalues_ci = np.percentile(np.array(boot_abs), [2.5, 97.5], axis=0)
        fm.radius_ci = tuple(float(v) for v in np.percentile(boot_rad, [2.5, 97.5]))
    return fm


def full_model_return_maps(
    profile: Profile | str | None,
    body: Body | str,
    gains: Mapping[str, float] | None = None,
    *,
    maps: Mapping[str, tuple[str, ...]] = FULL_MODEL_MAPS,
    steps: Sequence[float] = (1.0, 2.0),
    strides_per_kick: int = 4,
    settle_s: float = 3.0,
    seed: int = 0,
    n_boot: int = 300,
    mapper: Callable[[Callable[[tuple], Any], list[tuple]], Any] | None = None,
    **param_overrides: Any,
) -> dict[str, FullModelMap]:
    """Every map's Jacobian and eigenvalues from kick experiments on the sim (:func:`kick_runs`
    then :func:`fit_kicked_map` on the runs' ground-truth stride tables)."""
    prof = load_profile(profile)
    bod = Body.parse(body)
    runs = kick_runs(prof, bod, gains, steps=steps, strides_per_kick=strides_per_kick,
                     settle_s=settle_s, seed=seed, mapper=mapper, **param_overrides)  # fmt: skip
    locks = _locks(prof, bod, param_overrides)
    rng = np.random.default_rng(seed)
    return {name: fit_kicked_map(name, cols, bod, runs, settle_s=settle_s, locks=locks,
                                 steps=steps, n_boot=n_boot, rng=rng)
            for name, cols in maps.items()}  # fmt: skip


def full_model_for_table(
    table: Any,
    profile: Profile | str | None = None,
    *,
    mapper: Callable[[Callable[[tuple], Any], list[tuple]], Any] | None = None,
) -> dict[str, dict[str, FullModelMap]]:
    """The full model at each body of a stride table, at the gains its valid strides ran with
    (medians of the ``gain_*`` columns): body label -> map name -> :class:`FullModelMap`, for
    ``analysis.returnmaps.template_return_maps(full_model=...)``. A body the sim cannot hop at
    those gains gets every map ``degenerate`` with the reason."""
    prof = load_profile(profile)
    out: dict[str, dict[str, FullModelMap]] = {}
    if table is None or not len(table) or "body" not in table:
        return out
    for label, g in table.groupby("body", sort=True):
        try:
            body = Body.parse(str(label))
        except ValueError:
            continue
        if body is Body.UNKNOWN:
            continue
        v = g[g["valid"]] if "valid" in g else g
        gains = {}
        for name in prof.default_gains():
            col = f"gain_{name}"
            if col in v and np.isfinite(v[col].to_numpy(float)).any():
                gains[name] = float(np.nanmedian(v[col].to_numpy(float)))
        try:
            out[str(label)] = full_model_return_maps(prof, body, gains, mapper=mapper)
        except FullModelError as e:
            out[str(label)] = {n: FullModelMap(n, c, body.label, degenerate=str(e))
                               for n, c in FULL_MODEL_MAPS.items()}  # fmt: skip
    return out
