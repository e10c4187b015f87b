"""The template panel: vertical phase plane with the predicted limit cycle, attitude against stride
phase, w and κ per stride with their return maps. Computed by the analysis code, drawn with
matplotlib (Agg) into an image once a second: uPlot only draws x-sorted series, and a phase
plane is not one.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from jerboa_lab.model.profile import GAIN_NAMES, Profile

FIG_SIZE_IN = (6.4, 4.8)
FIG_DPI = 75
MAX_POINTS = 1500


@dataclass
class TemplateResult:
    """What the panel shows, from one analysis of the newest telemetry."""

    table: Any  # stride table (pandas)
    series: dict[str, np.ndarray]
    t: np.ndarray
    td_t: np.ndarray
    gains: dict[str, float]
    radius_m: float  # predicted limit-cycle radius |x|*
    sag_m: float  # static sag g / omega^2 (the measured cycle's offset)


def gains_in_force(tel: Any, profile: Profile) -> dict[str, float]:
    """Newest reported gains (telemetry gain_* columns), defaults where never reported."""
    out = profile.default_gains()
    for g in GAIN_NAMES:
        col = tel.columns.get(f"gain_{g}")
        if col is not None and len(col):
            ok = np.flatnonzero(np.isfinite(col))
            if ok.size:
                out[g] = float(col[ok[-1]])
    return out


def analyse(tel: Any, profile: Profile) -> TemplateResult:
    """Run the analysis on a telemetry window (robot events when the mode column has them)."""
    from jerboa_lab.analysis.strides import analyze

    mode = tel.columns.get("mode")
    events = "robot" if mode is not None and np.any(mode == 1) else "kinematic"
    sa = analyze(tel, profile, events=events)
    gains = gains_in_force(tel, profile)
    omega = profile.leg.omega_radps
    beta = profile.leg.damping_ratio
    radius = gains["k_t"] / (2 * beta * omega**2) - gains["eps"]
    sag = profile.robot.gravity_mps2 / omega**2
    return TemplateResult(
        sa.table, sa.series, tel.t, np.asarray(sa.events.td["t"]), gains, radius, sag
    )


def stride_phase(t: np.ndarray, td_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stride index and phase in [0, 1) of each sample (NaN outside complete strides)."""
    k = np.searchsorted(td_t, t, side="right") - 1
    phase = np.full(t.shape, np.nan)
    ok = (k >= 0) & (k < len(td_t) - 1)
    kk = k[ok]
    phase[ok] = (t[ok] - td_t[kk]) / (td_t[kk + 1] - td_t[kk])
    return np.where(ok, k, -1), phase


def figure(r: TemplateResult) -> np.ndarray:
    """The 2x2 template figure as an RGB image."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    # Fixed margins, not layout="constrained": the layout solver measures every tick label and
    # draws the figure twice, which took 300 of the 600 ms of a figure (a CPU burst every
    # analysis period that the page updates felt on a 2-core machine).
    fig = Figure(figsize=FIG_SIZE_IN, dpi=FIG_DPI)
    fig.subplots_adjust(left=0.1, right=0.92, bottom=0.09, top=0.95, wspace=0.32, hspace=0.42)
    ax = fig.subplots(2, 2)
    s = r.series
    # phase plane (thinned: a figure per second must stay cheap)
    a = ax[0, 0]
    st = np.flatnonzero(s["stance"])[:: max(1, int(s["stance"].sum()) // MAX_POINTS)]
    a.plot(s["x1_m"][st] * 1e3, s["x2_m"][st] * 1e3, ",", color="#1f77b4")
    if r.radius_m > 0:
        th = np.linspace(0, 2 * math.pi, 200)
        a.plot(r.radius_m * 1e3 * np.sin(th), r.radius_m * 1e3 * np.cos(th), "k-", lw=1)
        a.plot(
            (r.radius_m * np.sin(th) + r.sag_m) * 1e3, r.radius_m * 1e3 * np.cos(th), "k:", lw=0.8
        )
    a.set_xlabel("χ (mm)")
    a.set_ylabel("χ̇/ω (mm)")
    a.set_title("vertical: |x|* (black), + sag (dotted)", fontsize=8)
    a.set_aspect("equal", adjustable="datalim")
    # attitude vs stride phase
    a = ax[0, 1]
    k, ph = stride_phase(r.t, r.td_t)
    ok = np.flatnonzero(np.isfinite(ph))
    ok = ok[:: max(1, ok.size // MAX_POINTS)]
    a.plot(ph[ok], s["a1"][ok], ",", color="#2ca02c", label="a1 pitch")
    a.plot(ph[ok], s["a2"][ok], ",", color="#9467bd", label="a2 shape")
    a.set_xlabel("stride phase")
    a.set_title("attitude a = M2 φ", fontsize=8)
    a.legend(fontsize=6, loc="upper right")
    tab = r.table
    # w and kappa per stride
    a = ax[1, 0]
    if tab is not None and len(tab):
        n = tab["stride"].to_numpy(float)
        a.plot(n, tab["w_tan"], "o-", ms=3, label="w_tan (m/s)")
        a.plot(n, tab["w_rad"], "s-", ms=3, label="w_rad (m/s)")
        a.plot(n, tab["kappa"], "^-", ms=3, color="k", label="κ")
        a.axhline(1.0, color="k", lw=0.5, ls=":")
        a.legend(fontsize=6)
    a.set_xlabel("stride")
    a.set_title("w and κ per stride", fontsize=8)
    # return maps
    a = ax[1, 1]
    if tab is not None and len(tab) > 1:
        kap = tab["kappa"].to_numpy(float)
        wr = tab["w_rad"].to_numpy(float)
        a.plot(kap[:-1], kap[1:], "o", ms=3, color="k", label="κ")
        lo = np.nanmin(np.r_[kap, 0.5]) if np.isfinite(kap).any() else 0.5
        hi = np.nanmax(np.r_[kap, 1.5]) if np.isfinite(kap).any() else 1.5
        a.plot([lo, hi], [lo, hi], "k:", lw=0.5)
        a2 = a.twinx()
        a2.plot(wr[:-1], wr[1:], "s", ms=3, color="#ff7f0e")
        a2.tick_params(labelsize=6)
    a.set_xlabel("n")
    a.set_ylabel("n+1")
    a.set_title("return maps: κ (black), w_rad (orange)", fontsize=8)
    for row in ax:
        for a in row:
            a.tick_params(labelsize=6)
            a.xaxis.label.set_size(7)
            a.yaxis.label.set_size(7)
    buf = io.BytesIO()
    fig.savefig(buf, format="raw", dpi=FIG_DPI)
    w, h = fig.canvas.get_width_height()
    img = np.frombuffer(buf.getvalue(), np.uint8).reshape(h, w, 4)
    return np.ascontiguousarray(img[:, :, :3])
