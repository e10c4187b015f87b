"""Planar failure: with its CoM aft of the hip the planar body fails after about 10 strides.

Recordings are grouped by body. Per recording: whether the robot fell (body pitch past 60
degrees or the hip on the ground, from the telemetry) and the complete strides before it. The
point-mass body (pitch locked) with the same CoM is the contrast: it does not fall.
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

NAME = "planar-failure"
PAPER_STRIDES = 10
RANGE = (5, 20)
"""Strides to failure "about 10": the mean within this range agrees."""


def analyze(recordings: Sequence[Recording], profile: Any = None) -> ExperimentResult:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from jerboa_lab.analysis.style import group_colour, ordered_groups
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.model.profile import load_profile

    prof = load_profile(profile)
    ib = prof.robot.body_inertia_kgm2
    recs = [r for r in recordings if r.table is not None]
    if not recs:
        raise ConfigError("planar-failure: no recording could be analysed")
    by: dict[str, list[Recording]] = {}
    for r in recs:
        by.setdefault(r.body, []).append(r)
    per: dict[str, dict[str, Any]] = {}
    with plt.rc_context(figure_style()):
        fig, axs = plt.subplots(1, 2, figsize=(7.2, 2.6), constrained_layout=True)
        for i, body in enumerate(ordered_groups(by)):
            c = group_colour(body)
            rs = by[body]
            n = np.array([r.strides_before_fall for r in rs], float)
            fell = np.array([r.fell for r in rs])
            per[body] = {
                "strides": n.tolist(),
                "fell": fell.tolist(),
                "duration_s": [r.duration_s for r in rs],
            }
            x = i + np.linspace(-0.25, 0.25, len(rs)) if len(rs) > 1 else np.array([float(i)])
            if fell.any():
                axs[0].scatter(x[fell], n[fell], color=c, marker="x", s=18, label=f"{body}: fell")
            if (~fell).any():
                axs[0].scatter(
                    x[~fell],
                    n[~fell],
                    color=c,
                    marker="o",
                    s=14,
                    facecolors="none",
                    label=f"{body}: still hopping at the end",
                )
            for r in rs:
                t = r.table
                if len(t):
                    phi1 = (t["a1_td"] - t["a2_td"]).to_numpy(float) / ib
                    axs[1].plot(t["stride"], phi1, color=c, linewidth=0.8)
        axs[0].set_xticks(range(len(by)), ordered_groups(by))
        axs[0].axhline(PAPER_STRIDES, color="k", linestyle="--", linewidth=1.0, label="paper: ~10")
        axs[0].set_ylabel("strides before failure")
        axs[0].legend(loc="best", frameon=False, fontsize=6)
        axs[1].set_xlabel("stride")
        axs[1].set_ylabel("body pitch φ1 at touchdown (rad)")
    rows = []
    if "planar" in per:
        p = per["planar"]
        n, fell = np.array(p["strides"]), np.array(p["fell"])
        m = float(np.mean(n[fell])) if fell.any() else float("nan")
        ok = bool(fell.all()) and RANGE[0] <= m <= RANGE[1]
        rows.append(
            ClaimRow(
                NAME,
                "planar body, CoM aft of the hip",
                "fails after about 10 strides",
                f"{int(fell.sum())}/{len(n)} runs fell after " + mean_range(n[fell], "strides", 1),
                "yes" if ok else "no",
                f"mean in {RANGE[0]}-{RANGE[1]} strides and every run fell",
            )
        )
    for body in ("point-mass", "vertical"):
        if body in per:
            p = per[body]
            fell = np.array(p["fell"])
            rows.append(
                ClaimRow(
                    NAME,
                    f"{body} body, same CoM",
                    "pitch locked: does not fail",
                    f"{int(fell.sum())}/{len(fell)} runs fell; "
                    + mean_range(p["strides"], "strides hopped", 0),
                    "yes" if not fell.any() else "no",
                )
            )
    return ExperimentResult(
        NAME,
        "Planar failure: CoM aft of the hip",
        fig,
        rows,
        {"bodies": per},
        caption="Strides before failure per run (x: fell, o: still hopping when the run ended) "
        "and the body pitch at each touchdown: the planar body's pitch drifts until it falls.",
        sources=[r.path for r in recordings],
    )
