"""Return maps x[n+1] = f(x[n]) from the stride table: fitted Jacobian, fixed point, eigenvalues
with bootstrap confidence intervals, the templates' predictions (from :mod:`jerboa_lab.sim2d.templates`)
and a verdict: stable / unstable / inconclusive / not enough strides.

The map is fitted as an affine map ``x[n+1] = A x[n] + b`` by least squares over pairs of
consecutive valid strides of one file with the same gains; ``x* = (I - A)^-1 b``. The bootstrap
resamples pairs (vectorised over all resamples at once).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "TEMPLATE_MAPS",
    "ReturnMap",
    "consecutive_pairs",
    "fit_affine_map",
    "bootstrap_map",
    "template_predictions",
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


def fit_affine_map(x_n: np.ndarray, x_n1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ``x[n+1] = A x[n] + b`` for ``(..., m, d)`` stacks: returns ``(A, b)``.

    Vectorised over leading dimensions through the normal equations.
    """
    x = np.concatenate([x_n, np.ones(x_n.shape[:-1] + (1,))], axis=-1)
    xtx = np.swapaxes(x, -1, -2) @ x
    xty = np.swapaxes(x, -1, -2) @ x_n1
    coef = np.linalg.pinv(xtx) @ xty  # pinv: a degenerate bootstrap resample must not raise
    a = np.swapaxes(coef[..., :-1, :], -1, -2)
    b = coef[..., -1, :]
    return a, b


def _fixed_point(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = a.shape[-1]
    eye = np.broadcast_to(np.eye(d), a.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        try:
            return np.linalg.solve(eye - a, b[..., None])[..., 0]
        except np.linalg.LinAlgError:
            return np.full(b.shape, np.nan)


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
    """Fit the map, bootstrap it, and give the verdict.

    stable: the whole CI of the spectral radius is below 1; unstable: above 1; otherwise
    inconclusive. Fewer than ``min_pairs`` pairs (or no spread in x[n]): not enough strides.
    """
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
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, m, size=(n_boot, m))
    abz, bbz = fit_affine_map(zn[idx], zn1[idx])

    def unscale(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # x' = mu + sd z' ; z' = A z + b with z = (x - mu)/sd
        a_x = a * sd[..., :, None] / sd[..., None, :]
        b_x = mu + sd * b - a_x @ mu
        return a_x, b_x

    a, b = unscale(az, bz)
    ab, bb = unscale(abz, bbz)
    eig = np.linalg.eigvals(a)
    eigb = np.linalg.eigvals(ab)
    lo_q, hi_q = (1 - ci_level) / 2 * 100, (1 + ci_level) / 2 * 100
    rad = float(np.max(np.abs(eig)))
    radb = np.max(np.abs(eigb), axis=-1)
    rm.jacobian, rm.offset = a, b
    rm.fixed_point = _fixed_point(a, b)
    rm.eigenvalues = eig if np.iscomplexobj(eig) and np.any(eig.imag != 0) else eig.real
    rm.spectral_radius = rad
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
    from jerboa_lab.sim2d import templates as tp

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


def template_return_maps(
    table: Any,
    *,
    group_by: str | None = "body",
    profile: Any = None,
    n_boot: int = 1000,
    min_pairs: int = 8,
    maps: Mapping[str, tuple[str, ...]] = TEMPLATE_MAPS,
) -> dict[str, dict[str, ReturnMap]]:
    """Every template's return map per group (``group_by`` column, or one group ``all``)."""
    groups: list[tuple[str, Any]]
    if group_by and group_by in table and len(table):
        groups = [(str(k), g) for k, g in table.groupby(group_by, sort=True)]
    else:
        groups = [("all", table)]
    out: dict[str, dict[str, ReturnMap]] = {}
    for gname, g in groups:
        try:
            pred = template_predictions(g, profile)
        except Exception:  # predictions are advisory: never block the measured verdict
            pred = {}
        res: dict[str, ReturnMap] = {}
        for name, cols in maps.items():
            if not all(c in g for c in cols):
                continue
            i0, i1 = consecutive_pairs(g, cols)
            x = g[list(cols)].to_numpy(dtype=float)
            rm = bootstrap_map(
                x[i0], x[i1], name=name, columns=cols, n_boot=n_boot, min_pairs=min_pairs
            )
            rm.predicted_eigenvalues = pred.get(name)
            res[name] = rm
        out[gname] = res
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
