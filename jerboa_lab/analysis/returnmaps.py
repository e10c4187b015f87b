"""Return maps x[n+1] = f(x[n]) from the stride table: fitted Jacobian, fixed point, eigenvalues
with bootstrap confidence intervals, the templates' predictions (from :mod:`jerboa_lab.templates`),
the full model's (the simulator's perturbation Jacobian, computed by the CLI and passed in as
data) and a verdict: stable / unstable / inconclusive / not enough strides / n/a (a map of a
locked or constant coordinate). Each prediction is checked against the measured interval of the
spectral radius; where it falls outside, the verdict table names the assumption docs/fidelity.md
gives as the reason.

The map is fitted as an affine map ``x[n+1] = A x[n] + b`` by least squares over pairs of
consecutive valid strides of one file with the same gains; ``x* = (I - A)^-1 b``. The bootstrap
resamples pairs (vectorised over all resamples at once).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from concurrent.futures import Executor, Future

__all__ = [
    "TEMPLATE_MAPS",
    "ReturnMap",
    "consecutive_pairs",
    "fit_affine_map",
    "bootstrap_map",
    "bootstrap_maps",
    "template_predictions",
    "submit_predictions",
    "template_return_maps",
    "format_verdicts",
    "BODY_LOCKS",
    "ASSUMPTIONS",
    "degenerate_reason",
]

BODY_LOCKS: dict[str, tuple[str, ...]] = {
    "vertical": ("theta1", "x", "phi1"),
    "point-mass": ("phi1",),
    "planar": (),
}
"""The DOFs each body (stride-table ``body`` label) locks (docs/sim2d.md)."""

ASSUMPTIONS: dict[str, str] = {
    "kappa": "1-DOF vertical: the stance also depends on the tail's phase (fidelity.md#vertical)",
    "apex": "1-DOF vertical: light tail, ballistic flight (fidelity.md#vertical)",
    "w": "pendular stance: constant T_s, no gravity in stance (fidelity.md#fore-aft-prop-6)",
    "speed": "pendular stance: constant T_s, no gravity in stance (fidelity.md#fore-aft-prop-6)",
    "pitch": "HIR: exogenous clock, 1-D fit of a 2-D map (fidelity.md#attitude-hir)",
    "shape": "HIR: exogenous clock, 1-D fit of a 2-D map (fidelity.md#attitude-hir)",
}
"""Map name -> the assumption docs/fidelity.md names when a prediction misses the measurement."""


def degenerate_reason(name: str, group: str) -> str | None:
    """Why map ``name`` means nothing on body ``group`` (a locked DOF), or None."""
    locks = BODY_LOCKS.get(str(group), ())
    if "x" in locks and name in ("speed", "w"):
        return "x locked"
    if "phi1" in locks and name == "pitch":
        return "phi1 locked"
    return None


TEMPLATE_MAPS: dict[str, tuple[str, ...]] = {
    "kappa": ("kappa",),
    "w": ("w_tan", "w_rad"),
    "pitch": ("a1_td",),
    "shape": ("a2_td",),
    "speed": ("speed_mean",),
    "apex": ("apex_z",),
}
"""Template name -> stride-table columns forming its state."""


@dataclass
class ReturnMap:
    """A fitted return map with bootstrap intervals (``ci_level`` two-sided)."""

    name: str
    columns: tuple[str, ...]
    n_pairs: int
    jacobian: np.ndarray = field(default_factory=lambda: np.full((1, 1), np.nan))
    offset: np.ndarray = field(default_factory=lambda: np.full(1, np.nan))
    fixed_point: np.ndarray = field(default_factory=lambda: np.full(1, np.nan))
    eigenvalues: np.ndarray = field(default_factory=lambda: np.full(1, np.nan))
    spectral_radius: float = np.nan
    radius_ci: tuple[float, float] = (np.nan, np.nan)
    jacobian_ci: np.ndarray | None = None  # (2, d, d): low, high
    fixed_point_ci: np.ndarray | None = None  # (2, d)
    eigenvalues_ci: np.ndarray | None = None  # (2, d), of the sorted |eig|
    predicted_eigenvalues: np.ndarray | None = None  # the template's (corrected) prediction
    full_model_eigenvalues: np.ndarray | None = None  # the simulator's perturbation Jacobian
    full_model_radius_ci: tuple[float, float] | None = None
    degenerate: str | None = None  # why the map is n/a (a locked or constant coordinate)
    events: str = ""  # the event source(s) of the strides: kinematic / robot
    verdict: str = "not enough strides"
    ci_level: float = 0.95
    x_n: np.ndarray | None = None
    x_n1: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        def arr(a: Any) -> Any:
            return None if a is None else np.asarray(a).tolist()

        return {
            "name": self.name,
            "columns": list(self.columns),
            "n_pairs": self.n_pairs,
            "jacobian": arr(self.jacobian),
            "fixed_point": arr(self.fixed_point),
            "eigenvalues": arr(self.eigenvalues),
            "spectral_radius": self.spectral_radius,
            "radius_ci": list(self.radius_ci),
            "predicted_eigenvalues": arr(self.predicted_eigenvalues),
            "full_model_eigenvalues": arr(self.full_model_eigenvalues),
            "agrees_template": self.agrees(self.predicted_eigenvalues),
            "agrees_full_model": self.agrees(self.full_model_eigenvalues),
            "degenerate": self.degenerate,
            "events": self.events,
            "verdict": self.verdict,
        }

    def agrees(self, eig: np.ndarray | None) -> bool | None:
        """Whether a prediction's spectral radius lies in the measured interval (None: no test)."""
        if eig is None or self.degenerate is not None or not np.isfinite(self.radius_ci[0]):
            return None
        e = np.atleast_1d(np.asarray(eig))
        if not np.isfinite(np.abs(e)).all():
            return None
        r = float(np.max(np.abs(e)))
        return bool(self.radius_ci[0] <= r <= self.radius_ci[1])


def consecutive_pairs(
    table: Any, columns: Sequence[str], *, same_gains: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Row positions ``(n, n + 1)`` of consecutive strides, both valid, same file, finite state,
    and (``same_gains``) the same gains in force."""
    if len(table) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    f = table["file"].to_numpy() if "file" in table else np.zeros(len(table))
    s = table["stride"].to_numpy()
    v = table["valid"].to_numpy().astype(bool)
    x = table[list(columns)].to_numpy(dtype=float)
    fin = np.isfinite(x).all(axis=1)
    ok = (f[1:] == f[:-1]) & (s[1:] == s[:-1] + 1) & v[1:] & v[:-1] & fin[1:] & fin[:-1]
    if same_gains:
        for g in [c for c in table.columns if str(c).startswith("gain_")]:
            a = table[g].to_numpy(dtype=float)
            ok &= (a[1:] == a[:-1]) | (np.isnan(a[1:]) & np.isnan(a[:-1]))
    i = np.flatnonzero(ok)
    return i, i + 1


def _normal_equations(x_n: np.ndarray, x_n1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(X^T X, X^T Y)`` of the affine least-squares problem, X = [x_n, 1], Y = x_n1."""
    x = np.concatenate([x_n, np.ones(x_n.shape[:-1] + (1,))], axis=-1)
    xt = np.swapaxes(x, -1, -2)
    return xt @ x, xt @ x_n1


def _solve_normal(xtx: np.ndarray, xty: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(A, b)`` from stacks of normal equations (pinv: a degenerate resample must not raise)."""
    coef = np.linalg.pinv(xtx) @ xty
    return np.swapaxes(coef[..., :-1, :], -1, -2), coef[..., -1, :]


def fit_affine_map(x_n: np.ndarray, x_n1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ``x[n+1] = A x[n] + b`` for ``(..., m, d)`` stacks: returns ``(A, b)``.

    Vectorised over leading dimensions through the normal equations.
    """
    return _solve_normal(*_normal_equations(x_n, x_n1))


def _row_products(z_n: np.ndarray, z_n1: np.ndarray) -> np.ndarray:
    """Per pair, the terms of the normal equations: a resample's ``X^T X`` and ``X^T Y`` (X =
    [z_n, 1], Y = z_n1) are these rows summed with the resample's counts as weights. Only the
    upper triangle of ``X^T X`` is kept, less its corner (1 * 1 sums to the number of pairs)."""
    m, d = z_n.shape
    x = np.concatenate([z_n, np.ones((m, 1))], axis=1)
    iu, ju = np.triu_indices(d + 1)
    xx = x[:, iu[:-1]] * x[:, ju[:-1]]
    xy = (x[:, :, None] * z_n1[:, None, :]).reshape(m, -1)
    return np.concatenate([xx, xy], axis=1)


def _normal_from_sums(sums: np.ndarray, m: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """``(X^T X, X^T Y)`` stacks from summed :func:`_row_products` of ``m`` pairs."""
    iu, ju = np.triu_indices(d + 1)
    nxx = len(iu) - 1
    xtx = np.empty((len(sums), d + 1, d + 1))
    xtx[:, iu[:-1], ju[:-1]] = sums[:, :nxx]
    xtx[:, ju[:-1], iu[:-1]] = sums[:, :nxx]
    xtx[:, d, d] = m
    return xtx, sums[:, nxx:].reshape(-1, d + 1, d)


def _resampled_sums(rows: np.ndarray, n_boot: int, seed: int, block: int = 1 << 22) -> np.ndarray:
    """``(n_boot, k)``: for each bootstrap resample of the ``m`` rows, the sum of its rows.

    The resamples are exactly ``default_rng(seed).integers(0, m, size=(n_boot, m))`` (drawn a
    block of resamples at a time: the same stream), but each is summed through its counts
    (``bincount``) and one matrix product instead of gathering ``n_boot * m`` rows: memory
    ``O(block)`` instead of ``O(n_boot m d^2)``, and a few times faster.
    """
    m, k = rows.shape
    rng = np.random.default_rng(seed)
    out = np.empty((n_boot, k))
    step = max(1, min(n_boot, block // max(m, 1)))
    for b0 in range(0, n_boot, step):
        nb = min(step, n_boot - b0)
        idx = rng.integers(0, m, size=(nb, m))
        idx += (np.arange(nb) * m)[:, None]
        counts = np.bincount(idx.ravel(), minlength=nb * m).reshape(nb, m)
        out[b0 : b0 + nb] = counts.astype(np.float64) @ rows
    return out


def _fixed_point(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = a.shape[-1]
    eye = np.broadcast_to(np.eye(d), a.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        try:
            return np.linalg.solve(eye - a, b[..., None])[..., 0]
        except np.linalg.LinAlgError:
            return np.full(b.shape, np.nan)


@dataclass
class _Prepared:
    """One map's pairs, standardised, before its bootstrap (see :func:`bootstrap_maps`)."""

    rm: ReturnMap
    mu: np.ndarray
    sd: np.ndarray
    rows: np.ndarray  # _row_products of the standardised pairs


def _prepare(
    x_n: np.ndarray,
    x_n1: np.ndarray,
    name: str,
    columns: tuple[str, ...],
    ci_level: float,
    min_pairs: int,
) -> _Prepared | ReturnMap:
    """The point fit of one map, or its final ReturnMap when there is too little to fit."""
    x_n, x_n1 = np.asarray(x_n, float), np.asarray(x_n1, float)
    d = x_n.shape[1] if x_n.ndim == 2 else 1
    x_n, x_n1 = x_n.reshape(len(x_n), d), x_n1.reshape(len(x_n1), d)
    m, d = x_n.shape
    rm = ReturnMap(name, columns, m, ci_level=ci_level, x_n=x_n, x_n1=x_n1)
    if m < max(min_pairs, d + 2):
        return rm
    # scale each coordinate so the normal equations are well conditioned
    mu, sd = x_n.mean(axis=0), x_n.std(axis=0)
    if not (sd > 1e-9 * np.maximum(1.0, np.abs(mu))).all():  # e.g. speed on the vertical body
        rm.verdict = "n/a"
        rm.degenerate = "constant"
        return rm
    zn, zn1 = (x_n - mu) / sd, (x_n1 - mu) / sd
    az, bz = fit_affine_map(zn, zn1)
    a, b = _unscale(az, bz, mu, sd)
    eig = np.linalg.eigvals(a)
    rm.jacobian, rm.offset = a, b
    rm.fixed_point = _fixed_point(a, b)
    rm.eigenvalues = eig if np.iscomplexobj(eig) and np.any(eig.imag != 0) else eig.real
    rm.spectral_radius = float(np.max(np.abs(eig)))
    return _Prepared(rm, mu, sd, _row_products(zn, zn1))


def _unscale(
    a: np.ndarray, b: np.ndarray, mu: np.ndarray, sd: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The map in x from the map in z = (x - mu) / sd: x' = mu + sd z', z' = A z + b."""
    a_x = a * sd[..., :, None] / sd[..., None, :]
    b_x = mu + sd * b - a_x @ mu
    return a_x, b_x


def _finish(p: _Prepared, sums: np.ndarray) -> ReturnMap:
    """Intervals and verdict of one map from its resamples' summed normal equations."""
    rm = p.rm
    xtx, xty = _normal_from_sums(sums, rm.n_pairs, p.mu.size)
    ab, bb = _unscale(*_solve_normal(xtx, xty), p.mu, p.sd)
    eigb = np.linalg.eigvals(ab)
    lo_q, hi_q = (1 - rm.ci_level) / 2 * 100, (1 + rm.ci_level) / 2 * 100
    radb = np.max(np.abs(eigb), axis=-1)
    rm.radius_ci = (float(np.nanpercentile(radb, lo_q)), float(np.nanpercentile(radb, hi_q)))
    rm.jacobian_ci = np.nanpercentile(ab, [lo_q, hi_q], axis=0)
    rm.fixed_point_ci = np.nanpercentile(_fixed_point(ab, bb), [lo_q, hi_q], axis=0)
    rm.eigenvalues_ci = np.nanpercentile(np.sort(np.abs(eigb), axis=-1), [lo_q, hi_q], axis=0)
    if rm.radius_ci[1] < 1.0:
        rm.verdict = "stable"
    elif rm.radius_ci[0] > 1.0:
        rm.verdict = "unstable"
    else:
        rm.verdict = "inconclusive"
    return rm


def bootstrap_maps(
    pairs: Mapping[str, tuple[np.ndarray, np.ndarray, tuple[str, ...]]],
    *,
    n_boot: int = 1000,
    ci_level: float = 0.95,
    min_pairs: int = 8,
    seed: int = 0,
) -> dict[str, ReturnMap]:
    """:func:`bootstrap_map` of several maps at once: ``name -> (x_n, x_n1, columns)``.

    Each map gets the resamples ``bootstrap_map`` would draw for it (they depend only on the
    number of pairs and the seed), so maps with as many pairs share one pass over the draws.
    """
    out: dict[str, ReturnMap] = {}
    by_m: dict[int, list[tuple[str, _Prepared]]] = {}
    for name, (x_n, x_n1, cols) in pairs.items():
        p = _prepare(x_n, x_n1, name, tuple(cols), ci_level, min_pairs)
        if isinstance(p, ReturnMap):
            out[name] = p
        else:
            by_m.setdefault(p.rm.n_pairs, []).append((name, p))
    for group in by_m.values():
        rows = np.concatenate([p.rows for _, p in group], axis=1)
        sums = _resampled_sums(rows, n_boot, seed)
        k0 = 0
        for name, p in group:
            k = p.rows.shape[1]
            out[name] = _finish(p, sums[:, k0 : k0 + k])
            k0 += k
    return {name: out[name] for name in pairs}


def bootstrap_map(
    x_n: np.ndarray,
    x_n1: np.ndarray,
    *,
    name: str = "",
    columns: tuple[str, ...] = (),
    n_boot: int = 1000,
    ci_level: float = 0.95,
    min_pairs: int = 8,
    seed: int = 0,
) -> ReturnMap:
    """Fit the map, bootstrap it (``n_boot`` resamples of the pairs), and give the verdict.

    stable: the whole CI of the spectral radius is below 1; unstable: above 1; otherwise
    inconclusive. Fewer than ``min_pairs`` pairs (or no spread in x[n]): not enough strides.
    """
    return bootstrap_maps(
        {name: (x_n, x_n1, columns)},
        n_boot=n_boot,
        ci_level=ci_level,
        min_pairs=min_pairs,
        seed=seed,
    )[name]


def _median(table: Any, col: str, default: float) -> float:
    if col in table and np.isfinite(table[col].to_numpy(dtype=float)).any():
        return float(np.nanmedian(table[col].to_numpy(dtype=float)))
    return default


def template_predictions(table: Any, profile: Any = None) -> dict[str, np.ndarray]:
    """Eigenvalues the templates predict for each map, at the measured operating point.

    Derivations in docs/fidelity.md. kappa and apex: the slope of the loaded vertical template's
    stride map (gravity, damper, force-zero liftoff; conjugate to both maps). w: Prop. 6's
    composed map diag(1, s_v) + p q^T at the median TD velocity; speed: its fore-aft factor
    1 + 2 k_p v2* (isolated MBHop). pitch and shape: the exact HIR
    stride map at the gains' finite k_g for the median stance and flight times.
    """
    from jerboa_lab import templates as tp
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.templates.composition import LoadedVertical, hir_contraction, slip_w_jacobian

    prof = load_profile(profile)
    v = table[table["valid"]] if len(table) else table
    gains = {g: _median(v, f"gain_{g}", d) for g, d in prof.default_gains().items()}
    out: dict[str, np.ndarray] = {}
    s_v = np.nan
    try:
        s_v = LoadedVertical.from_profile(prof, gains).stride_map_slope()
        out["kappa"] = out["apex"] = np.array([s_v])
    except (tp.TemplateError, ValueError, ArithmeticError):
        out["kappa"] = out["apex"] = np.array([np.nan])
    fa = tp.ForeAftTemplate.from_profile(prof, gains)
    xd, zd = _median(v, "xdot_td", np.nan), _median(v, "zdot_td", np.nan)
    if np.isfinite(zd):
        out["speed"] = np.array([fa.eigenvalues_at_fixed_point(zd)[1]])
    if np.isfinite([xd, zd, s_v]).all():
        out["w"] = slip_w_jacobian(fa, np.array([xd, zd]), s_v).eigenvalues
    ts, tf = _median(v, "stance_s", np.nan), _median(v, "flight_s", np.nan)
    if np.isfinite([ts, tf]).all():
        hir = hir_contraction(gains["k"], gains["k_g"], ts, tf)
        out["pitch"], out["shape"] = hir["pitch"].eigenvalues, hir["shape"].eigenvalues
    return out


_PREDICTION_COLUMNS = ("valid", "xdot_td", "zdot_td", "stance_s", "flight_s")


def _prediction_input(g: Any) -> Any:
    """The columns :func:`template_predictions` reads (a small table to send to a worker)."""
    keep = [c for c in g.columns if c in _PREDICTION_COLUMNS or str(c).startswith("gain_")]
    return g[keep]


def _safe_predictions(table: Any, profile: Any) -> dict[str, np.ndarray]:
    try:
        return template_predictions(table, profile)
    except Exception:  # predictions are advisory: never block the measured verdict
        return {}


def _groups(table: Any, group_by: str | None) -> list[tuple[str, Any]]:
    if group_by and group_by in table and len(table):
        return [(str(k), g) for k, g in table.groupby(group_by, sort=True)]
    return [("all", table)]


def submit_predictions(
    table: Any, executor: Executor, *, group_by: str | None = "body", profile: Any = None
) -> dict[str, Future[dict[str, np.ndarray]]]:
    """Start every group's :func:`template_predictions` on ``executor`` (e.g. the batch's
    process pool): they integrate the vertical template's stances, and can run while this
    process writes the table and bootstraps. Pass the result to :func:`template_return_maps`."""
    return {
        gname: executor.submit(_safe_predictions, _prediction_input(g), profile)
        for gname, g in _groups(table, group_by)
    }


def template_return_maps(
    table: Any,
    *,
    group_by: str | None = "body",
    profile: Any = None,
    n_boot: int = 1000,
    min_pairs: int = 8,
    maps: Mapping[str, tuple[str, ...]] = TEMPLATE_MAPS,
    executor: Executor | None = None,
    predictions: Mapping[str, Future[dict[str, np.ndarray]]] | None = None,
    full_model: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, dict[str, ReturnMap]]:
    """Every template's return map per group (``group_by`` column, or one group ``all``).

    The templates' predictions come from ``predictions`` (:func:`submit_predictions`), else run
    on ``executor`` while the bootstraps run here, else in this process. ``full_model`` maps
    group -> map name -> the simulator's prediction (a ``FullModelMap`` or its ``to_dict()``:
    ``eigenvalues``, ``radius_ci``, ``degenerate``), computed by the caller.
    """
    groups = _groups(table, group_by)
    pending = dict(predictions or {})
    if executor is not None and not pending:
        pending = submit_predictions(table, executor, group_by=group_by, profile=profile)
    out: dict[str, dict[str, ReturnMap]] = {}
    for gname, g in groups:
        pairs: dict[str, tuple[np.ndarray, np.ndarray, tuple[str, ...]]] = {}
        for name, cols in maps.items():
            if not all(c in g for c in cols):
                continue
            i0, i1 = consecutive_pairs(g, cols)
            x = g[list(cols)].to_numpy(dtype=float)
            pairs[name] = (x[i0], x[i1], cols)
        out[gname] = bootstrap_maps(pairs, n_boot=n_boot, min_pairs=min_pairs)
    for gname, g in groups:
        fut = pending.get(gname)
        pred = fut.result() if fut is not None else _safe_predictions(g, profile)
        fm_group = (full_model or {}).get(gname, {})
        src = sorted(set(g["events"].astype(str))) if "events" in g and len(g) else []
        bodies = set(g["body"].astype(str)) if "body" in g and len(g) else {gname}
        for name, rm in out[gname].items():
            rm.predicted_eigenvalues = pred.get(name)
            rm.events = "+".join(src)
            whys = {degenerate_reason(name, b) for b in bodies}
            why = whys.pop() if len(whys) == 1 else None  # n/a only when n/a on every body
            if why is not None:
                rm.degenerate, rm.verdict = why, "n/a"
            fm = fm_group.get(name)
            if fm is not None:
                d = fm.to_dict() if hasattr(fm, "to_dict") else dict(fm)
                if not d.get("degenerate") and d.get("eigenvalues") is not None:
                    e = getattr(fm, "eigenvalues", None)
                    rm.full_model_eigenvalues = np.asarray(e if e is not None else
                                                           d["eigenvalues"])  # fmt: skip
                    ci = d.get("radius_ci")
                    rm.full_model_radius_ci = tuple(ci) if ci is not None else None
    return out


def format_eigenvalues(e: np.ndarray | None) -> str:
    """Eigenvalues as the verdict tables print them ("-" for none)."""
    if e is None:
        return "-"
    e = np.atleast_1d(e)
    parts = []
    skip = False
    for i, v in enumerate(e):
        if skip:
            skip = False
            continue
        if np.iscomplexobj(v) and abs(np.imag(v)) > 1e-12:
            pair = i + 1 < len(e) and np.isclose(e[i + 1], np.conj(v))
            sign = "±" if pair else ("+" if np.imag(v) > 0 else "-")
            parts.append(f"{np.real(v):.3f}{sign}{abs(np.imag(v)):.3f}j")
            skip = bool(pair)
        else:
            parts.append(f"{np.real(v):.3f}")
    return ", ".join(parts)


def _agree_text(rm: ReturnMap) -> tuple[str, str]:
    """(template/full model agreement, the reason when a prediction misses)."""
    t, f = rm.agrees(rm.predicted_eigenvalues), rm.agrees(rm.full_model_eigenvalues)

    def yn(v: bool | None) -> str:
        return "-" if v is None else ("yes" if v else "NO")

    why = ASSUMPTIONS.get(rm.name, "") if t is False else ""
    if f is False:
        why = (why + "; " if why else "") + "full model: sim differs from the data"
    return f"{yn(t)}/{yn(f)}", why


def verdict_cells(rm: ReturnMap) -> tuple[str, tuple[float, float] | None, str, str, str, str]:
    """One verdict row's texts, for every table that shows it (CLI, report, dashboard): measured
    eigenvalues, the spectral radius's 95 % CI (None where there is none), template, full model,
    agrees, and why not. A degenerate map reads "n/a"."""
    if rm.degenerate is not None:
        return f"n/a ({rm.degenerate})", None, "n/a", "n/a", "-", ""
    lo, hi = rm.radius_ci
    ci = (float(lo), float(hi)) if np.isfinite(lo) else None
    eig = "-" if rm.verdict == "not enough strides" else format_eigenvalues(rm.eigenvalues)
    agree, why = _agree_text(rm)
    template = format_eigenvalues(rm.predicted_eigenvalues)
    full = format_eigenvalues(rm.full_model_eigenvalues)
    return eig, ci, template, full, agree, why


def format_verdicts(maps: Mapping[str, Mapping[str, ReturnMap]]) -> str:
    """A plain-text verdict table: one line per group and template.

    measured: the fitted eigenvalues and the 95 % interval of the spectral radius; template and
    full model: their predicted eigenvalues; agrees: whether each prediction's spectral radius
    lies inside the measured interval (template/full model), with the reason when not.
    """
    srcs = sorted({rm.events for res in maps.values() for rm in res.values() if rm.events})
    lines = [f"events: {', '.join(srcs) if srcs else 'unknown'} (what defines touchdown/liftoff)"]
    lines.append(
        f"{'group':<12} {'template':<8} {'pairs':>5}  {'measured':<22} {'|eig| 95% CI':<14} "
        f"{'template':<22} {'full model':<22} {'agrees':<8} {'verdict':<12} why not"
    )
    for gname, res in maps.items():
        for name, rm in res.items():
            eig, ci_v, tmpl, full, agree, why = verdict_cells(rm)
            ci = "-" if ci_v is None else f"[{ci_v[0]:.2f}, {ci_v[1]:.2f}]"
            lines.append(
                f"{gname:<12} {name:<8} {rm.n_pairs:>5}  {eig:<22} {ci:<14} "
                f"{tmpl:<22} {full:<22} {agree:<8} {rm.verdict:<12} {why}".rstrip()
            )
    return "\n".join(lines)
