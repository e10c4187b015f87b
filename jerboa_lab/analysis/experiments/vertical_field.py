"""The vertical template's vector field in the stance phase plane, with the measured stances.

The field is the paper's closed-loop stance flow (spring, damper and tail pump,
:meth:`jerboa_lab.templates.VerticalTemplate.flow`) in x = (χ, χ̇/ω), drawn about the static sag
g/ω² (gravity, which the paper neglects, offsets the cycle). Over it: every stance of every
recording (from rest below the cycle and from a high drop above it), coloured by stride, and the
loaded template's cycle (:class:`jerboa_lab.templates.composition.LoadedVertical`) dashed.
The claim checked: one attracting limit cycle, so runs from inside and outside converge to the
same touchdown compression rate, the loaded template's fixed point.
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

NAME = "vertical-field"
TAIL = 5
"""Last strides of a run whose touchdown rate is its converged value."""


def converged_rate(rec: Recording, tail: int = TAIL) -> float:
    """Mean touchdown compression rate |w_rad| of the last ``tail`` valid strides (m/s)."""
    t = rec.table
    if t is None or not len(t):
        return float("nan")
    v = t[t["valid"]]["w_rad"].to_numpy(float)
    return float(np.mean(np.abs(v[-tail:]))) if v.size else float("nan")


def analyze(recordings: Sequence[Recording], profile: Any = None) -> ExperimentResult:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from jerboa_lab.analysis.style import TEMPLATE_STYLE, group_colour
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.templates import VerticalTemplate
    from jerboa_lab.templates.composition import LoadedVertical

    prof = load_profile(profile)
    recs = [r for r in recordings if r.samples is not None and len(r.samples.table)]
    if not recs:
        raise ConfigError("vertical-field: no valid strides in any recording")
    gains = prof.default_gains() | {
        g: recs[0].gain(g, prof.default_gains()[g]) for g in ("k_t", "eps")
    }
    vt = VerticalTemplate.from_profile(prof, gains)
    lv = LoadedVertical.from_profile(prof, gains)
    w = lv.omega_radps
    sag = lv.g_eff_mps2 / (lv.mass_ratio * w**2)
    cyc = lv.cycle_stance
    rates = [converged_rate(r) for r in recs]
    first = [float(abs(r.table["w_rad"].to_numpy(float)[0])) for r in recs]
    with plt.rc_context(figure_style()):
        fig, ax = plt.subplots(figsize=(4.6, 4.0), constrained_layout=True)
        lim = 1.15 * max(
            max(float(np.nanmax(np.abs(r.samples.data["x2_m"]))) for r in recs),
            float(np.max(np.abs(cyc.chidot_mps / w))),
        )
        g1 = np.linspace(-0.2 * lim, 1.2 * lim, 25)
        g2 = np.linspace(-lim, lim, 25)
        x1, x2 = np.meshgrid(g1, g2)
        f = vt.flow(np.stack([x1 - sag, x2], -1))
        ax.streamplot(
            1e3 * x1,
            1e3 * x2,
            f[..., 0],
            f[..., 1],
            color="0.75",
            density=1.1,
            linewidth=0.6,
            arrowsize=0.7,
        )
        cmaps = ("Oranges", "Blues", "Greens", "Purples")
        for i, r in enumerate(recs):
            chi, xx2 = r.samples.data["chi_m"], r.samples.data["x2_m"]
            n = len(chi)
            cmap = plt.get_cmap(cmaps[i % len(cmaps)])
            for k in range(n):
                ax.plot(
                    1e3 * chi[k],
                    1e3 * xx2[k],
                    color=cmap(0.35 + 0.65 * k / max(n - 1, 1)),
                    linewidth=0.8,
                )
            ax.plot([], [], color=cmap(0.8), label=f"{r.body}, start |χ̇|={first[i]:.2f} m/s")
        ax.plot(
            1e3 * cyc.chi_m,
            1e3 * cyc.chidot_mps / w,
            **TEMPLATE_STYLE["template"],
            label="loaded template cycle",
        )
        ax.axvline(1e3 * sag, color=group_colour("unknown"), linestyle=":", linewidth=0.7)
        ax.set_xlabel("leg compression χ (mm)")
        ax.set_ylabel("χ̇/ω (mm)")
        ax.set_title(f"vertical template field, k_t = {gains['k_t']:g} m/s², sag g/ω² dotted")
        ax.legend(loc="lower left", frameon=False, fontsize=6)
    target = lv.fixed_point()
    spread = float(np.ptp(rates) / np.mean(rates)) if len(rates) > 1 else float("nan")
    rows = [
        ClaimRow(
            NAME,
            "limit cycle",
            "unique and attracting: every run reaches the same cycle",
            "converged TD rate "
            + ", ".join(f"{v:.3f}" for v in rates)
            + " m/s from starts "
            + ", ".join(f"{v:.2f}" for v in first)
            + " m/s",
            ("yes" if spread < 0.05 else "no") if len(rates) > 1 else "n/a",
            f"spread {100 * spread:.1f} %" if len(rates) > 1 else "one run only",
        ),
        ClaimRow(
            NAME,
            "cycle size",
            f"paper: |x|* = k_t/(2β̄ω²) − ε = {1e3 * vt.radius_m:.1f} mm (no gravity); loaded "
            f"template: χ̇* = {target:.3f} m/s",
            f"{float(np.nanmean(rates)):.3f} m/s = {1e3 * float(np.nanmean(rates)) / w:.1f} mm",
            "yes" if abs(np.nanmean(rates) - target) < 0.1 * target else "no",
            "the paper neglects gravity and lifts off at χ = 0; the loaded template does not",
        ),
    ]
    data = {
        "converged_rate_mps": rates,
        "start_rate_mps": first,
        "template_rate_mps": target,
        "paper_radius_m": vt.radius_m,
        "sag_m": sag,
    }
    return ExperimentResult(
        NAME,
        "Vertical template: stance vector field and the measured stances",
        fig,
        rows,
        data,
        caption="The closed-loop stance field of the vertical template (grey streamlines, about "
        "the static sag), the measured stances of each run (light = first strides, dark = last) "
        "and the loaded template's cycle (dashed).",
        sources=[r.path for r in recordings],
    )
