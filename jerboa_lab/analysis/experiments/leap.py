"""The one-shot leap: a touchdown angle larger than Raibert's for one stride.

The paper: about 50 % more apex height, at the cost of speed. A leap stride is one whose
``gain_leap`` (the one-shot extra touchdown angle in force at its touchdown, from the recording's
gain reports) is above zero; it is compared with the mean of the strides just before it: the
touchdown angle, the apex of the flight after it (above the ground and above the hip's
touchdown height) and the stride speed.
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
    mean_range,
)

NAME = "leap"
BEFORE = 3
"""Strides before a leap that make its baseline."""
WINDOW = 5
"""Strides drawn either side of a leap."""
PAPER_GAIN = 0.5


def leap_events(rec: Recording) -> list[dict[str, Any]]:
    """Every leap of one recording, with its baseline and the strides around it."""
    t = rec.table
    if t is None or len(t) < BEFORE + 2 or "gain_leap" not in t:
        return []
    t = t.sort_values("stride").reset_index(drop=True)
    lp = t["gain_leap"].to_numpy(float)
    out = []
    k_all = np.flatnonzero(np.nan_to_num(lp) > 0)
    runs = np.split(k_all, np.flatnonzero(np.diff(k_all) > 1) + 1) if k_all.size else []
    rise = (t["apex_z"] - t["z_td_m"]).to_numpy(float)
    for run in runs:
        k = int(run[np.argmax(t["beta_td"].to_numpy(float)[run])])  # the stride that leapt
        if k < BEFORE or k + 1 >= len(t):
            continue
        base = slice(k - BEFORE, k)
        lo, hi = max(0, k - WINDOW), min(len(t), k + WINDOW + 1)
        out.append(
            {
                "file": rec.path,
                "body": rec.body,
                "k_t": rec.gain("k_t"),
                "leap_rad": float(lp[k]),
                "beta_before": float(np.mean(t["beta_td"].to_numpy(float)[base])),
                "beta_leap": float(t["beta_td"].iloc[k]),
                "apex_before": float(np.mean(t["apex_z"].to_numpy(float)[base])),
                "apex_leap": float(t["apex_z"].iloc[k]),
                "rise_before": float(np.mean(rise[base])),
                "rise_leap": float(rise[k]),
                "speed_before": float(np.mean(t["speed_mean"].to_numpy(float)[base])),
                "speed_after": float(t["speed_mean"].iloc[k]),
                "rel": np.arange(lo, hi) - k,
                "rise": rise[lo:hi],
                "beta": t["beta_td"].to_numpy(float)[lo:hi],
                "speed": t["speed_mean"].to_numpy(float)[lo:hi],
            }
        )
    return out


def analyze(recordings: Sequence[Recording], profile: Any = None) -> ExperimentResult:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from jerboa_lab.analysis.style import TEMPLATE_STYLE, group_colours, shared_legend
    from jerboa_lab.errors import ConfigError

    events = [e for r in recordings for e in leap_events(r)]
    if not events:
        raise ConfigError(
            "leap: no leap stride in any recording (a stride with gain_leap > 0 and "
            f"{BEFORE} strides before it); schedule one with jerboa-lab sim --leap-at T"
        )
    labels = {e["k_t"]: f"{e['body']}, k_t = {e['k_t']:g} m/s²" for e in events}
    colours = group_colours(labels.values())
    with plt.rc_context(figure_style()):
        fig, axs = plt.subplots(1, 3, figsize=(7.2, 2.6), constrained_layout=True)
        for e in events:
            c = colours[labels[e["k_t"]]]
            axs[0].plot(e["rel"], 1e3 * e["rise"], "-o", color=c, ms=2, linewidth=0.9)
            axs[1].plot(e["rel"], e["beta"], "-o", color=c, ms=2, linewidth=0.9)
            axs[2].plot(e["rel"], e["speed"], "-o", color=c, ms=2, linewidth=0.9)
        for kt, lab in labels.items():
            base = float(np.mean([e["rise_before"] for e in events if e["k_t"] == kt]))
            axs[0].plot(
                [-0.5, 0.5],
                [1e3 * base * (1 + PAPER_GAIN)] * 2,
                **{**TEMPLATE_STYLE["template"], "color": colours[lab]},
            )
        axs[0].set_ylabel("apex above TD height (mm)")
        axs[0].set_title("dashes: the paper's +50 %", fontsize=7)
        axs[1].set_ylabel("touchdown angle β_TD (rad)")
        axs[2].set_ylabel("stride speed (m/s)")
        for a in axs:
            a.set_xlabel("stride from the leap")
            a.axvline(0, color="0.7", linewidth=0.6)
        shared_legend(fig, colours, template=False, y=1.12)
    gain_rise = np.array([e["rise_leap"] / e["rise_before"] - 1 for e in events])
    gain_apex = np.array([e["apex_leap"] / e["apex_before"] - 1 for e in events])
    d_beta = np.array([e["beta_leap"] - e["beta_before"] for e in events])
    d_speed = np.array([e["speed_after"] - e["speed_before"] for e in events])
    kts = np.array([e["k_t"] for e in events])
    rows = []
    for kt in sorted(labels, reverse=True):
        sel = kts == kt
        g = gain_rise[sel]
        ok = float(np.mean(g)) >= 0.4
        rise0 = float(np.mean([e["rise_before"] for e in events if e["k_t"] == kt]))
        rows.append(
            ClaimRow(
                NAME,
                f"apex after a leap, k_t = {kt:g} m/s² (hop {1e3 * rise0:.0f} mm above TD)",
                "about 50 % higher",
                "above TD height "
                + mean_range(100 * g, "%", 0)
                + "; above the ground "
                + mean_range(100 * gain_apex[sel], "%", 1),
                "yes" if ok else "partly" if np.mean(g) > 0 else "no",
                ""
                if ok
                else "the leap is capped at its gain bound "
                f"({max(e['leap_rad'] for e in events):.3f} rad extra): the same extra angle "
                "adds a few mm, less in proportion the higher the hop (docs/experiments.md)",
            )
        )
    rows += [
        ClaimRow(
            NAME,
            "touchdown angle",
            "larger than Raibert's",
            "+" + mean_range(d_beta, "rad", 3),
            "yes" if np.all(d_beta > 0) else "no",
        ),
        ClaimRow(
            NAME,
            "speed",
            "lost",
            mean_range(d_speed, "m/s", 3),
            "yes" if np.mean(d_speed) < 0 else "no",
        ),
    ]
    data = {
        "n_leaps": len(events),
        "apex_above_td_gain": gain_rise.tolist(),
        "apex_gain": gain_apex.tolist(),
        "beta_increase_rad": d_beta.tolist(),
        "speed_change_mps": d_speed.tolist(),
        "k_t": kts.tolist(),
    }
    return ExperimentResult(
        NAME,
        "One-shot leap: a larger touchdown angle for one stride",
        fig,
        rows,
        data,
        caption="Strides around each leap (0 = the leap stride): the apex of the flight after "
        "each stride above the hip's touchdown height, the touchdown angle and the stride "
        "speed; short dashes at stride 0: the paper's +50 % over the strides before.",
        sources=[r.path for r in recordings],
    )
