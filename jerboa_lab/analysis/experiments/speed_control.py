"""Speed control: the point-mass body hops forward at a commanded speed for 20+ strides.

Recordings are grouped by the target speed in force (``gain_xdot_star``, from their gain
reports). Per recording: the strides hopped before any fall, and the converged stride speed (the
mean of the last strides) against the target.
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

NAME = "speed-control"
PAPER_STRIDES = 20
TAIL = 5
"""Last strides whose mean speed is the converged one."""
SPEED_TOL_MPS = 0.05
"""A converged speed within this of the target counts as controlled."""


def analyze(recordings: Sequence[Recording], profile: Any = None) -> ExperimentResult:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from jerboa_lab.analysis.style import TEMPLATE_STYLE, group_colour
    from jerboa_lab.errors import ConfigError

    recs = [r for r in recordings if r.table is not None and len(r.table) > TAIL]
    if not recs:
        raise ConfigError(f"speed-control: no recording with more than {TAIL} strides")
    runs = []
    with plt.rc_context(figure_style()):
        fig, ax = plt.subplots(figsize=(5.0, 2.8), constrained_layout=True)
        for r in recs:
            t = r.table.sort_values("stride")
            target = r.gain("xdot_star")
            v = t["speed_mean"].to_numpy(float)
            conv = float(np.nanmean(v[-TAIL:]))
            runs.append(
                {
                    "file": r.path,
                    "body": r.body,
                    "target_mps": target,
                    "converged_mps": conv,
                    "strides": r.strides_before_fall,
                    "fell": r.fell,
                }
            )
            ax.plot(t["stride"], v, color=group_colour(r.body), linewidth=1.0)
            ax.axhline(target, **TEMPLATE_STYLE["template"])
            if r.fell:
                ax.plot(t["stride"].iloc[-1], v[-1], "x", color="k")
        ax.set_xlabel("stride")
        ax.set_ylabel("stride speed (m/s)")
        bodies = sorted({r.body for r in recs})
        ax.set_title(f"{', '.join(bodies)}: measured (solid), target ẋ* (dashed)")
    strides = np.array([x["strides"] for x in runs])
    err = np.array([x["converged_mps"] - x["target_mps"] for x in runs])
    fell = sum(x["fell"] for x in runs)
    rows = [
        ClaimRow(
            NAME,
            "strides at controlled speed",
            f"{PAPER_STRIDES}+ (limited by space)",
            f"{int(strides.min())}-{int(strides.max())} strides over {len(runs)} runs, {fell} fell",
            "yes" if strides.min() >= PAPER_STRIDES and not fell else "no",
            "the run's length sets the count when nothing fails",
        ),
        ClaimRow(
            NAME,
            "converged speed",
            "the commanded ẋ*",
            "; ".join(f"ẋ* {x['target_mps']:+.2f} -> {x['converged_mps']:+.3f} m/s" for x in runs),
            "yes" if np.all(np.abs(err) < SPEED_TOL_MPS) else "no",
            f"within {SPEED_TOL_MPS} m/s counts as controlled",
        ),
    ]
    return ExperimentResult(
        NAME,
        "Speed control: forward hopping at the commanded speed",
        fig,
        rows,
        {"runs": runs, "speed_error_mps": err.tolist()},
        caption="Stride speed per stride of each run, its target dashed; x marks a fall.",
        sources=[r.path for r in recordings],
    )
