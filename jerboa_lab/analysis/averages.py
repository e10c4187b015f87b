"""Stride averages: every stride resampled onto one grid, then mean +- std per group.

``align="phase"``: stance mapped to [0, 1) and flight to [1, 2), ``n`` samples each;
``align="time"``: seconds from TD on ``n`` samples up to ``t_max`` (NaN past a stride's next TD),
as in the paper's composition figure. Resampling is one ``np.interp`` per series over all strides
at once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "AVERAGE_SERIES",
    "StrideSamples",
    "GroupAverage",
    "resample_strides",
    "stride_samples",
    "group_averages",
]

AVERAGE_SERIES: tuple[str, ...] = (
    "chi_m", "x2_m", "theta1_rad", "theta_s_rad", "a1", "a2", "a1dot", "a2dot", "z_m",
)  # fmt: skip
"""Series resampled for the averages (see :func:`jerboa_lab.analysis.coords.template_series`)."""


def resample_strides(
    t: np.ndarray,
    values: Mapping[str, np.ndarray],
    t_td: np.ndarray,
    t_lo: np.ndarray,
    t_next: np.ndarray,
    *,
    align: str = "phase",
    n: int = 100,
    t_max: float | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Each stride of each series on a common grid: returns ``(grid, {name: (m, len(grid))})``.

    Samples falling in a NaN region (e.g. ``chi`` in flight) stay NaN.
    """
    t_td, t_lo, t_next = (np.asarray(a, float)[:, None] for a in (t_td, t_lo, t_next))
    if align == "phase":
        u = np.arange(n) / n
        grid = np.concatenate([u, 1.0 + u])
        q = np.concatenate([t_td + u * (t_lo - t_td), t_lo + u * (t_next - t_lo)], axis=1)
        beyond = np.zeros(q.shape, bool)
    elif align == "time":
        if t_max is None:
            t_max = float(np.nanmedian(t_next - t_td)) if t_td.size else 0.5
        grid = np.linspace(0.0, t_max, n)
        q = t_td + grid[None, :]
        beyond = q > t_next
    else:
        from jerboa_lab.errors import ConfigError

        raise ConfigError(f"align must be 'phase' or 'time', not {align!r}")
    flat = q.ravel()
    out: dict[str, np.ndarray] = {}
    for name, v in values.items():
        # np.interp would bridge NaNs; interpolate value and a NaN mask separately
        bad = ~np.isfinite(v)
        r = np.interp(flat, t, np.where(bad, 0.0, v)).reshape(q.shape)
        nanfrac = np.interp(flat, t, bad.astype(float)).reshape(q.shape)
        r[(nanfrac > 0) | beyond | ~np.isfinite(q)] = np.nan
        out[name] = r
    return grid, out


@dataclass
class StrideSamples:
    """Resampled strides of one file, with their stride-table rows."""

    grid: np.ndarray
    align: str
    data: dict[str, np.ndarray]  # name -> (m, len(grid))
    table: Any  # pandas DataFrame, the m strides
    file: str = ""


def stride_samples(
    analysis: Any,
    *,
    align: str = "time",
    n: int = 100,
    t_max: float | None = None,
    valid_only: bool = True,
    series: Sequence[str] = AVERAGE_SERIES,
) -> StrideSamples:
    """Resample the strides of one :class:`~jerboa_lab.analysis.strides.StrideAnalysis`."""
    tab = analysis.table
    if valid_only:
        tab = tab[tab["valid"]]
    tab = tab[np.isfinite(tab["t_lo"]) & np.isfinite(tab["t_next_td"])].reset_index(drop=True)
    ser = dict(analysis.series)
    c = analysis.tel.columns
    m2 = analysis.m2 if getattr(analysis, "m2", None) is not None else analysis.profile.robot.m2
    p1d, p2d = np.nan_to_num(c["phi1dot_radps"]), np.nan_to_num(c["phi2dot_radps"])
    ser["a1dot"] = m2[0, 0] * p1d + m2[0, 1] * p2d
    ser["a2dot"] = m2[1, 0] * p1d + m2[1, 1] * p2d
    ser["theta1_rad"] = c["theta1_rad"]
    ser["z_m"] = c["z_m"]
    values = {k: ser[k] for k in series if k in ser}
    grid, data = resample_strides(
        c["t_s"],
        values,
        tab["t_td"].to_numpy(),
        tab["t_lo"].to_numpy(),
        tab["t_next_td"].to_numpy(),
        align=align,
        n=n,
        t_max=t_max,
    )
    return StrideSamples(grid, align, data, tab, analysis.file)


@dataclass
class GroupAverage:
    """Mean and std of a group's strides on the common grid."""

    group: str
    grid: np.ndarray
    align: str
    mean: dict[str, np.ndarray]
    std: dict[str, np.ndarray]
    count: dict[str, np.ndarray]  # strides contributing at each grid point
    n_strides: int
    table: Any  # the strides averaged
    stance_s: float = np.nan
    flight_s: float = np.nan
    extra: dict[str, Any] = field(default_factory=dict)


def group_averages(
    samples: Sequence[StrideSamples],
    group_by: str | None = "body",
    *,
    max_strides: int | None = None,
) -> dict[str, GroupAverage]:
    """Mean +- std per value of the stride-table column ``group_by`` (``file`` works too).

    ``max_strides`` keeps only the last N strides of each group (the steady state; the paper's
    figure averages 5).
    """
    import pandas as pd

    samples = [s for s in samples if len(s.table)]
    if not samples:
        return {}
    grid, align = samples[0].grid, samples[0].align
    for s in samples[1:]:
        if s.align != align or s.grid.shape != grid.shape or not np.allclose(s.grid, grid):
            from jerboa_lab.errors import ConfigError

            raise ConfigError("stride samples on different grids cannot be averaged together")
    table = pd.concat([s.table for s in samples], ignore_index=True)
    names = list(samples[0].data)
    data = {k: np.concatenate([s.data[k] for s in samples], axis=0) for k in names}
    if group_by and group_by in table:
        labels = table[group_by].astype(str).to_numpy()
    else:
        labels = np.full(len(table), "all", dtype=object)
    out: dict[str, GroupAverage] = {}
    for g in sorted(set(labels)):
        idx = np.flatnonzero(labels == g)
        if max_strides:
            idx = idx[-max_strides:]
        mean, std, cnt = {}, {}, {}
        for k in names:
            a = data[k][idx]
            cnt[k] = np.isfinite(a).sum(axis=0)
            with np.errstate(invalid="ignore"), _quiet():
                mean[k] = np.nanmean(a, axis=0)
                std[k] = np.nanstd(a, axis=0)
        sub = table.iloc[idx].reset_index(drop=True)
        out[g] = GroupAverage(
            g, grid, align, mean, std, cnt, idx.size, sub,
            float(np.nanmean(sub["stance_s"])), float(np.nanmean(sub["flight_s"])),
        )  # fmt: skip
    return out


class _quiet:
    """Silence numpy's 'mean of empty slice' for all-NaN columns (they are NaN on purpose)."""

    def __enter__(self) -> None:
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", category=RuntimeWarning)

    def __exit__(self, *exc: object) -> None:
        self._w.__exit__(*exc)
