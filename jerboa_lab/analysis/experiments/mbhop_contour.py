"""The MBHop contour: the change of forward speed over a stride, ẋ⁺ − ẋ, over touchdown speed
and touchdown angle, with the zero-crossing line where the speed is kept.

Data: every pair of consecutive strides of a recording (stride n valid) gives ẋ = ẋ_TD[n],
β = β_TD[n] and ẋ⁺ − ẋ = ẋ_TD[n+1] − ẋ_TD[n]. A plane fitted to them gives the measured zero
line β₀(ẋ). Template: the modified BHop return map F(v) = R(γ − β) diag(1, κ) R(−β) v with
κ = 1 (speed conserved), the measured mean stance time and vertical touchdown speed; its zero
line is the neutral angle β* = ẋ T_s / (2 ρ_l) (:class:`jerboa_lab.templates.ForeAftTemplate`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from jerboa_lab.analysis.experiments.core import (
    ClaimRow,
    ExperimentResult,
    Recording,
    figure_style,
)

NAME = "mbhop-contour"
AGREE_RAD = 0.03
"""The measured and the template's zero lines agree when they are this close at the mean speed."""


def stride_pairs(recordings: Sequence[Recording]) -> dict[str, np.ndarray]:
    """(ẋ, β, ẋ⁺ − ẋ, T_s, ż_TD) of every valid stride followed by the next one in its recording."""
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("v", "beta", "dv", "stance", "zdot")}
    for r in recordings:
        t = r.table
        if t is None or len(t) < 2:
            continue
        t = t.sort_values("stride")
        s = t["stride"].to_numpy(int)
        v = t["xdot_td"].to_numpy(float)
        nxt = np.flatnonzero((np.diff(s) == 1) & t["valid"].to_numpy(bool)[:-1])
        cols["v"].append(v[nxt])
        cols["beta"].append(t["beta_td"].to_numpy(float)[nxt])
        cols["dv"].append(v[nxt + 1] - v[nxt])
        cols["stance"].append(t["stance_s"].to_numpy(float)[nxt])
        cols["zdot"].append(t["zdot_td"].to_numpy(float)[nxt])
    out = {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in cols.items()}
    ok = np.all([np.isfinite(a) for a in out.values()], axis=0) if out["v"].size else []
    return {k: a[ok] for k, a in out.items()}


def zero_line_fit(v: np.ndarray, beta: np.ndarray, dv: np.ndarray) -> tuple[float, float, float]:
    """Least-squares plane dv = c0 + c1 v + c2 beta -> (c0, c1, c2)."""
    a = np.column_stack([np.ones_like(v), v, beta])
    c, *_ = np.linalg.lstsq(a, dv, rcond=None)
    return float(c[0]), float(c[1]), float(c[2])


def analyze(recordings: Sequence[Recording], profile: Any = None) -> ExperimentResult:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from jerboa_lab.analysis.style import TEMPLATE_STYLE
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.templates import ForeAftTemplate

    prof = load_profile(profile)
    p = stride_pairs(recordings)
    if p["v"].size < 8:
        raise ConfigError(
            f"mbhop-contour: {p['v'].size} consecutive stride pairs; needs at least 8 "
            "(hopping with x free: point-mass or planar)"
        )
    c0, c1, c2 = zero_line_fit(p["v"], p["beta"], p["dv"])
    ts, zd = float(np.mean(p["stance"])), float(np.mean(p["zdot"]))
    fa = ForeAftTemplate(ts, prof.robot.leg_length_m, 0.0, 0.0)
    v_mean = float(np.mean(p["v"]))
    beta0_data = -(c0 + c1 * v_mean) / c2 if c2 != 0 else np.nan
    beta0_tmpl = float(fa.neutral_angle(v_mean))
    slope_data = -c1 / c2 if c2 != 0 else np.nan
    slope_tmpl = ts / (2 * prof.robot.leg_length_m)
    vs = np.linspace(p["v"].min(), p["v"].max(), 60)
    bs = np.linspace(p["beta"].min(), p["beta"].max(), 60)
    vv, bb = np.meshgrid(vs, bs)
    vel = np.stack([vv, np.full_like(vv, zd)], -1)
    dv_tmpl = fa.return_map(vel, 1.0, beta=bb)[..., 0] - vv
    with plt.rc_context(figure_style()):
        fig, axs = plt.subplots(
            1, 2, figsize=(7.2, 3.0), sharex=True, sharey=True, constrained_layout=True
        )
        lim = float(np.nanmax(np.abs(np.concatenate([p["dv"], dv_tmpl.ravel()]))))
        levels = np.linspace(-lim, lim, 17)
        ax = axs[0]
        cs = ax.tricontourf(p["v"], p["beta"], p["dv"], levels=levels, cmap="RdBu_r")
        ax.plot(p["v"], p["beta"], ".", color="0.3", ms=1.5)
        ax.plot(
            vs,
            -(c0 + c1 * vs) / c2,
            color="k",
            linestyle="-",
            linewidth=1.3,
            label="data: ẋ⁺ − ẋ = 0 (plane fit)",
        )
        ax.plot(
            vs,
            fa.neutral_angle(vs),
            **TEMPLATE_STYLE["template"],
            label="template: β* = ẋ T_s / 2ρ_l",
        )
        ax.set_title(f"measured ({p['v'].size} strides)")
        ax = axs[1]
        ax.contourf(vv, bb, dv_tmpl, levels=levels, cmap="RdBu_r")
        ax.contour(vv, bb, dv_tmpl, levels=[0.0], colors="k", linestyles="--", linewidths=1.0)
        ax.set_title(f"template (κ = 1, T_s = {1e3 * ts:.0f} ms, ż_TD = {zd:.2f} m/s)")
        for a in axs:
            a.set_xlabel("touchdown speed ẋ (m/s)")
        axs[0].set_ylabel("touchdown angle β_TD (rad)")
        axs[0].set_ylim(bs[0], bs[-1])
        fig.colorbar(cs, ax=axs, shrink=0.9, label="ẋ⁺ − ẋ (m/s)")
        axs[0].legend(loc="upper left", frameon=False, fontsize=6)
    agree = abs(beta0_data - beta0_tmpl) < AGREE_RAD
    rows = [
        ClaimRow(
            NAME,
            "zero crossing of ẋ⁺ − ẋ",
            "at the neutral angle β* = ẋ T_s / (2 ρ_l)",
            f"at ẋ = {v_mean:.2f} m/s: β₀ = {beta0_data:.3f} rad measured, "
            f"{beta0_tmpl:.3f} rad template",
            "yes" if agree else "no",
            f"agreement within {AGREE_RAD} rad",
        ),
        ClaimRow(
            NAME,
            "slope of the zero line dβ₀/dẋ",
            f"T_s / (2 ρ_l) = {slope_tmpl:.3f} rad·s/m",
            f"{slope_data:.3f} rad·s/m",
            "yes" if abs(slope_data - slope_tmpl) < 0.5 * slope_tmpl else "no",
            "the strides span a narrow band of speeds: the slope is the weaker check",
        ),
    ]
    data = {
        "n_pairs": int(p["v"].size),
        "v_mean_mps": v_mean,
        "beta0_data_rad": beta0_data,
        "beta0_template_rad": beta0_tmpl,
        "slope_data": slope_data,
        "slope_template": slope_tmpl,
        "plane": [c0, c1, c2],
        "stance_s": ts,
    }
    return ExperimentResult(
        NAME,
        "MBHop: change of forward speed over a stride",
        fig,
        rows,
        data,
        caption="ẋ⁺ − ẋ over touchdown speed and angle: the measured strides (left, with the "
        "zero line of a plane fitted to them, solid) and the modified BHop template (right; its "
        "zero line dashed on both).",
        sources=[r.path for r in recordings],
    )
