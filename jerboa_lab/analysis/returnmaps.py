"""Return maps x[n+1] = f(x[n]) from the stride table: fitted Jacobian, fixed point, eigenvalues
with bootstrap confidence intervals, the templates' predictions (from :mod:`jerboa_lab.templates`)
and a verdict: stable / unstable / inconclusive / not enough strides.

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
]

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
    predicted_eigenvalues: np.ndarray | None = None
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
            "verdict": self.verdict,
        }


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
    if not (sd > 0).all():
        rm.verdict = "not enough strides"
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
    """Eigenvalues the 1-DOF templates predict for each map, at the measured operating point.

    kappa: the vertical template's kappa-map slope; apex: minus its stance-map slope; w and
    speed: MBHop's {1 + 2 k_p v2*, 1} (v2* the median TD vertical velocity); pitch and shape: HIR's
    zeta for k and the measured median stance and flight times.
    """
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab import templates as tp

    prof = load_profile(profile)
    v = table[table["valid"]] if len(table) else table
    gains = {g: _median(v, f"gain_{g}", d) for g, d in prof.default_gains().items()}
    out: dict[str, np.ndarray] = {}
    try:
        vt = tp.VerticalTemplate.from_profile(prof, gains)
        out["kappa"] = np.array([vt.kappa_map_slope()])
        out["apex"] = np.array([-vt.stance_map_slope()])
    except (tp.TemplateError, ValueError, ArithmeticError):
        out["kappa"] = out["apex"] = np.array([np.nan])
    fa = tp.ForeAftTemplate.from_profile(prof, gains)
    v2 = _median(v, "zdot_td", np.nan)
    e1, e2 = fa.eigenvalues_at_fixed_point(v2)
    out["w"] = np.array([e2, e1])
    out["speed"] = np.array([e2])
    ts, tf = _median(v, "stance_s", np.nan), _median(v, "flight_s", np.nan)
    zp, zs = tp.hir_zeta_unequal(gains["k"], ts, tf)
    out["pitch"], out["shape"] = np.array([float(zp)]), np.array([float(zs)])
    return out


_PREDICTION_COLUMNS = ("valid", "zdot_td", "stance_s", "flight_s")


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
) -> dict[str, dict[str, ReturnMap]]:
    """Every template's return map per group (``group_by`` column, or one group ``all``).

    The templates' predictions come from ``predictions`` (:func:`submit_predictions`), else run
    on ``executor`` while the bootstraps run here, else in this process.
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
        for name, rm in out[gname].items():
            rm.predicted_eigenvalues = pred.get(name)
    return out


def _fmt_eigs(e: np.ndarray | None) -> str:
    if e is None:
        return "-"
    e = np.atleast_1d(e)
    parts = []
    for v in e:
        if np.iscomplexobj(v) and abs(np.imag(v)) > 1e-12:
            parts.append(f"{np.real(v):.3f}{np.imag(v):+.3f}j")
        else:
            parts.append(f"{np.real(v):.3f}")
    return ", ".join(parts)


def format_verdicts(maps: Mapping[str, Mapping[str, ReturnMap]]) -> str:
    """A plain-text verdict table: one line per group and template."""
    lines = [
        f"{'group':<12} {'template':<8} {'pairs':>5}  {'eigenvalues':<22} {'|eig| 95% CI':<16} "
        f"{'predicted':<16} verdict"
    ]
    for gname, res in maps.items():
        for name, rm in res.items():
            ci = (
                "-"
                if not np.isfinite(rm.radius_ci[0])
                else f"[{rm.radius_ci[0]:.2f}, {rm.radius_ci[1]:.2f}]"
            )
            eig = "-" if rm.verdict == "not enough strides" else _fmt_eigs(rm.eigenvalues)
            lines.append(
                f"{gname:<12} {name:<8} {rm.n_pairs:>5}  {eig:<22} {ci:<16} "
                f"{_fmt_eigs(rm.predicted_eigenvalues):<16} {rm.verdict}"
            )
    return "\n".join(lines)
