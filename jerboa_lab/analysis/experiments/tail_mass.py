"""Tail mass: the 150 g tail against the 100 g one.

The paper: the lighter tail swings further (the pump needs the same force on the leg, so a
lighter tail must move more), and hop height is largely unchanged. Recordings are grouped by the
tail mass their metadata declares (the profile's when they declare none); per group, after the
first strides (the start transient), the tail's swing over a stride and the apex height of the
hip, above the ground and above its touchdown height.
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

NAME = "tail-mass"
SKIP = 5
"""Strides of the start transient left out of the means."""


def groups(recordings: Sequence[Recording], default_kg: float) -> dict[float, list[Recording]]:
    """Recordings with strides by declared tail mass (kg, rounded to the gram)."""
    out: dict[float, list[Recording]] = {}
    for r in recordings:
        if r.table is not None and len(r.table):
            out.setdefault(round(r.tail_mass_kg(default_kg), 3), []).append(r)
    return dict(sorted(out.items(), reverse=True))


def analyze(recordings: Sequence[Recording], profile: Any = None) -> ExperimentResult:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from jerboa_lab.analysis.style import group_colours
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.model.profile import load_profile

    prof = load_profile(profile)
    by = groups(recordings, prof.robot.tail_mass_kg)
    if len(by) < 2:
        raise ConfigError(
            f"tail-mass: recordings of {len(by)} tail mass(es); needs two (e.g. 0.150 and 0.100 kg"
            " in the recordings' metadata)"
        )
    labels = {m: f"{1e3 * m:.0f} g tail" for m in by}
    colours = group_colours(labels.values())
    per: dict[float, dict[str, float]] = {}
    with plt.rc_context(figure_style()):
        fig, axs = plt.subplots(1, 3, figsize=(7.2, 2.4), constrained_layout=True)
        for m, recs in by.items():
            c = colours[labels[m]]
            sw, ap, rise, bodies = [], [], [], set()
            for r in recs:
                t = r.table[r.table["valid"]].iloc[SKIP:]
                bodies.add(r.body)
                n = t["stride"].to_numpy(int)
                axs[0].plot(n, t["tail_swing_rad"], color=c, linewidth=0.9)
                axs[1].plot(n, 1e3 * t["apex_z"], color=c, linewidth=0.9)
                axs[2].plot(n, 1e3 * (t["apex_z"] - t["z_td_m"]), color=c, linewidth=0.9)
                sw.append(t["tail_swing_rad"].to_numpy(float))
                ap.append(t["apex_z"].to_numpy(float))
                rise.append((t["apex_z"] - t["z_td_m"]).to_numpy(float))
            per[m] = {
                "tail_swing_rad": float(np.nanmean(np.concatenate(sw))),
                "apex_z_m": float(np.nanmean(np.concatenate(ap))),
                "apex_above_td_m": float(np.nanmean(np.concatenate(rise))),
                "n_strides": int(sum(len(a) for a in sw)),
            }
            axs[0].plot([], [], color=c, label=f"{labels[m]} ({', '.join(sorted(bodies))})")
        axs[0].set_ylabel("tail swing over a stride (rad)")
        axs[1].set_ylabel("apex height of the hip (mm)")
        axs[2].set_ylabel("apex above touchdown height (mm)")
        for a in axs:
            a.set_xlabel("stride")
        axs[0].legend(loc="best", frameon=False)
    heavy, light = max(per), min(per)
    h, li = per[heavy], per[light]
    swing_ratio = li["tail_swing_rad"] / h["tail_swing_rad"]
    apex_change = (li["apex_z_m"] - h["apex_z_m"]) / h["apex_z_m"]
    rise_change = (li["apex_above_td_m"] - h["apex_above_td_m"]) / h["apex_above_td_m"]
    rows = [
        ClaimRow(
            NAME,
            "tail swing",
            "the lighter tail swings further",
            f"{labels[light]}: {li['tail_swing_rad']:.3f} rad, {labels[heavy]}: "
            f"{h['tail_swing_rad']:.3f} rad (x{swing_ratio:.2f})",
            "yes" if swing_ratio > 1.0 else "no",
        ),
        ClaimRow(
            NAME,
            "hop height",
            "largely unchanged",
            f"apex {1e3 * li['apex_z_m']:.1f} vs {1e3 * h['apex_z_m']:.1f} mm "
            f"({100 * apex_change:+.1f} %); above TD {1e3 * li['apex_above_td_m']:.1f} vs "
            f"{1e3 * h['apex_above_td_m']:.1f} mm ({100 * rise_change:+.1f} %)",
            "yes" if abs(rise_change) < 0.1 else "no",
            "within 10 % above touchdown counts as unchanged",
        ),
    ]
    data = {
        "groups": {f"{m:.3f}": v for m, v in per.items()},
        "swing_ratio": swing_ratio,
        "apex_change": apex_change,
        "apex_above_td_change": rise_change,
    }
    return ExperimentResult(
        NAME,
        "Tail mass: 150 g against 100 g",
        fig,
        rows,
        data,
        caption=f"Per stride (the first {SKIP} left out): the tail's swing, the hip's apex "
        "height and the apex above the touchdown height, one colour per tail mass.",
        sources=[r.path for r in recordings],
    )
