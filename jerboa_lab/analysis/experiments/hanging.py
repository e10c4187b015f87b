"""The hanging test: the robot suspended at its CoM, the tail driven by a sinusoidal torque.

Angular momentum about the pivot is conserved, so a1 = (i_b + i_t) φ1 + i_t φ2 barely moves
while a2 oscillates, and the ratio that makes a1 stillest is i_b/i_t
(:func:`jerboa_lab.analysis.inertia.inertia_ratio_from_telemetry`, as ``jerboa-lab inertia``).
The estimate is compared with the truth the recording declares (``true_inertia_ratio`` in its
metadata: the simulator's i_b about the hip over its i_t) and with the profile's ratio.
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

NAME = "hanging"
TOLERANCE = 0.05
"""Relative error of the estimate that agrees with the truth."""


def analyze(recordings: Sequence[Recording], profile: Any = None) -> ExperimentResult:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from jerboa_lab.analysis.inertia import check_hanging_test
    from jerboa_lab.analysis.style import TEMPLATE_STYLE, group_colours
    from jerboa_lab.errors import ConfigError, PreconditionError
    from jerboa_lab.model.profile import load_profile

    prof = load_profile(profile)
    tests, notes = [], []
    for r in recordings:
        if r.n_strides or not r.hang or not r.series:
            continue
        try:
            check_hanging_test(r.hang["ratio"], r.hang)
        except PreconditionError as e:
            notes.append(f"{r.path}: not a usable hanging test: {e}")
            continue
        tests.append(r)
    if not tests:
        raise ConfigError(
            "hanging: no usable hanging test among the recordings (no strides, the tail driven, "
            "a1 still); " + "; ".join(notes)
        )
    it = prof.robot.tail_mass_kg * prof.robot.tail_length_m**2
    colours = group_colours([f"test {i + 1}" for i in range(len(tests))])
    with plt.rc_context(figure_style()):
        fig, axs = plt.subplots(1, 2, figsize=(7.2, 2.6), constrained_layout=True)
        for i, r in enumerate(tests):
            c = colours[f"test {i + 1}"]
            s = r.series
            ratio = r.hang["ratio"]
            a1 = ((ratio + 1) * s["phi1_rad"] + s["phi2_rad"]) * it
            a2 = (s["phi1_rad"] + s["phi2_rad"]) * it
            axs[0].plot(s["t_s"], 1e3 * (a2 - np.nanmean(a2)), color=c, linewidth=0.8)
            axs[0].plot(s["t_s"], 1e3 * (a1 - np.nanmean(a1)), color=c, linewidth=1.6)
            axs[1].plot(s["phi2_rad"], s["phi1_rad"], color=c, linewidth=0.6)
            truth = _truth(r)
            if np.isfinite(truth):
                p2 = np.linspace(np.nanmin(s["phi2_rad"]), np.nanmax(s["phi2_rad"]), 2)
                m = np.nanmean(s["phi1_rad"]) + np.nanmean(s["phi2_rad"]) / (truth + 1)
                axs[1].plot(p2, m - p2 / (truth + 1), **TEMPLATE_STYLE["template"])
        axs[0].set_xlabel("time (s)")
        axs[0].set_ylabel("a (g·m²·rad, mean removed)")
        axs[0].set_title("a2 oscillates (thin), a1 barely moves (thick)")
        axs[1].set_xlabel("tail angle φ2 (rad)")
        axs[1].set_ylabel("body pitch φ1 (rad)")
        axs[1].set_title("φ1 = −φ2/(1 + i_b/i_t): the truth dashed")
    ratios = np.array([r.hang["ratio"] for r in tests])
    truths = np.array([_truth(r) for r in tests])
    still = np.array([r.hang["stillness"] for r in tests])
    err = (ratios - truths) / truths
    has_truth = np.isfinite(truths).any()
    rows = [
        ClaimRow(
            NAME,
            "i_b/i_t from the hanging test",
            "a1 barely moves; the ratio follows",
            "estimate "
            + ", ".join(f"{v:.3f}" for v in ratios)
            + "; a1 stillness "
            + ", ".join(f"{v:.3f}" for v in still),
            "yes" if np.all(still < 0.3) else "no",
            "stillness = rms(a1)/rms(i_t φ2) at the estimate (0 = perfectly still)",
        ),
        ClaimRow(
            NAME,
            "estimate against the truth",
            "the recording's true i_b/i_t "
            + ", ".join(f"{v:.3f}" for v in truths)
            + f"; profile {prof.robot.inertia_ratio:.3f}",
            "error " + ", ".join(f"{100 * v:+.2f} %" for v in err) if has_truth else "no truth",
            ("yes" if np.nanmax(np.abs(err)) < TOLERANCE else "no") if has_truth else "n/a",
            "the sim's i_b is about the hip: the profile's i_b plus the counterbalanced CoM's "
            "offset (parallel axes), so it is larger than the profile's ratio says",
        ),
    ]
    data = {
        "ratio": ratios.tolist(),
        "truth": truths.tolist(),
        "stillness": still.tolist(),
        "profile_ratio": prof.robot.inertia_ratio,
    }
    return ExperimentResult(
        NAME,
        "Hanging test: i_b/i_t from a tail swing at the CoM",
        fig,
        rows,
        data,
        caption="Suspended at the hip with a sinusoidal feed-forward tail torque: a1 and a2 over "
        "time at the estimated ratio, and body pitch against tail angle with the true ratio's "
        "line dashed.",
        notes=notes,
        sources=[r.path for r in recordings],
    )


def _truth(r: Recording) -> float:
    try:
        return float(r.meta["true_inertia_ratio"])
    except (KeyError, TypeError, ValueError):
        return float("nan")
