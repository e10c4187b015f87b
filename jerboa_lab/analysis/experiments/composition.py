"""The composition figure: three bodies x four templates, the last strides averaged at touchdown.

The figure is :func:`jerboa_lab.analysis.report.composition_figure` itself (``jerboa-lab report``
draws the same one). The paper's claims it checks, per body: the vertical limit cycle keeps its
size across bodies (peak compression of the mean stride), stance time roughly constant, pitch
deflections small (a1 range against a2's) and shape destabilised in stance, stabilised in flight
(stance pushes a2 away from its touchdown value, flight brings it back by the next touchdown).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from jerboa_lab.analysis.experiments.core import ClaimRow, ExperimentResult, Recording

NAME = "composition"
N_STRIDES = 5
"""Strides averaged per body (the paper's five)."""


def _trimmed(recordings: Sequence[Recording]) -> list[Any]:
    """Resampled strides cut to the longest body's median stride (as ``report`` does)."""
    from jerboa_lab.analysis.averages import StrideSamples

    samples = [r.samples for r in recordings if r.samples is not None and len(r.samples.table)]
    if not samples:
        return []
    durs = []
    for s in samples:
        d = (s.table["t_next_td"] - s.table["t_td"]).to_numpy(float)
        if np.isfinite(d).any():
            durs.append(float(np.nanmedian(d)))
    cut = max(durs) if durs else float(samples[0].grid[-1])
    keep = samples[0].grid <= cut + 1e-9
    return [
        StrideSamples(
            s.grid[keep], s.align, {k: v[:, keep] for k, v in s.data.items()}, s.table, s.file
        )
        for s in samples
    ]


def _shape_push_and_return(tab: Any) -> tuple[float, float]:
    """Mean |a2(LO) - a2(TD)| (the stance's push on the shape) and mean |a2(next TD) - a2(TD)|
    (what is left after the flight) over consecutive strides of one file (kg m^2 rad)."""
    pushes = np.abs(tab["a2_lo"].to_numpy(float) - tab["a2_td"].to_numpy(float))
    left = []
    for _, t in tab.groupby("file", sort=False):
        t = t.sort_values("stride")
        nxt = np.flatnonzero(np.diff(t["stride"].to_numpy(int)) == 1)
        a2 = t["a2_td"].to_numpy(float)
        left.append(np.abs(a2[nxt + 1] - a2[nxt]))
    res = np.concatenate(left) if left else np.zeros(0)
    return float(np.nanmean(pushes)), float(np.nanmean(res)) if res.size else float("nan")


def analyze(
    recordings: Sequence[Recording], profile: Any = None, *, n_strides: int = N_STRIDES
) -> ExperimentResult:
    from jerboa_lab.analysis.averages import group_averages
    from jerboa_lab.analysis.report import composition_figure
    from jerboa_lab.errors import ConfigError
    from jerboa_lab.model.profile import load_profile

    prof = load_profile(profile)
    samples = _trimmed(recordings)
    if not samples:
        raise ConfigError("composition: no valid strides in any recording")
    averages = group_averages(samples, "body", max_strides=n_strides)
    from jerboa_lab.analysis.style import ordered_groups

    per: dict[str, dict[str, float]] = {}
    for body in ordered_groups(averages):
        avg = averages[body]
        tab = avg.table
        chi = avg.mean["chi_m"]
        a1, a2 = avg.mean["a1"], avg.mean["a2"]
        push, back = _shape_push_and_return(tab)
        per[body] = {
            "n_strides": int(avg.n_strides),
            "stance_ms": 1e3 * float(np.nanmean(tab["stance_s"])),
            "stance_std_ms": 1e3 * float(np.nanstd(tab["stance_s"])),
            "peak_chi_mm": 1e3 * float(np.nanmax(chi)) if np.isfinite(chi).any() else np.nan,
            "a1_range": 1e3 * float(np.nanmax(a1) - np.nanmin(a1)),
            "a2_range": 1e3 * float(np.nanmax(a2) - np.nanmin(a2)),
            "a2_stance_push": 1e3 * push,
            "a2_flight_residual": 1e3 * back,
        }
    title = f"Composition: {', '.join(per)}; last {n_strides} strides averaged, aligned at TD"
    fig = composition_figure(averages, prof, title=title)
    peaks = np.array([v["peak_chi_mm"] for v in per.values()])
    stances = np.array([v["stance_ms"] for v in per.values()])
    spread = float(np.ptp(peaks) / np.mean(peaks)) if peaks.size else np.nan
    st_spread = float(np.ptp(stances) / np.mean(stances)) if stances.size else np.nan
    many = len(per) > 1
    rows = [
        ClaimRow(
            NAME,
            "vertical limit cycle across bodies",
            "keeps its profile and size",
            "peak χ of the mean stride: "
            + ", ".join(f"{b} {v['peak_chi_mm']:.1f} mm" for b, v in per.items())
            + (f" (spread {100 * spread:.0f} %)" if many else ""),
            ("yes" if spread < 0.2 else "no") if many else "n/a",
            "" if many else "one body only: nothing to compare",
        ),
        ClaimRow(
            NAME,
            "stance time T_s",
            "roughly constant",
            ", ".join(
                f"{b} {v['stance_ms']:.1f} ± {v['stance_std_ms']:.1f} ms" for b, v in per.items()
            )
            + (f" (spread {100 * st_spread:.0f} %)" if many else ""),
            ("yes" if st_spread < 0.15 else "no") if many else "n/a",
        ),
    ]
    if "planar" in per:
        v = per["planar"]
        rows.append(
            ClaimRow(
                NAME,
                "planar pitch a1",
                "pitch deflections small",
                f"a1 range {v['a1_range']:.2f} vs a2 range {v['a2_range']:.2f} g·m²·rad",
                "yes" if v["a1_range"] < v["a2_range"] else "no",
            )
        )
    pulled = {b: v["a2_flight_residual"] < 0.3 * v["a2_stance_push"] for b, v in per.items()}
    rows.append(
        ClaimRow(
            NAME,
            "shape a2",
            "destabilised in stance, stabilised in flight",
            "|a2(LO) − a2(TD)| in stance -> |a2(next TD) − a2(TD)| after flight: "
            + ", ".join(
                f"{b} {v['a2_stance_push']:.2f} -> {v['a2_flight_residual']:.2f}"
                for b, v in per.items()
            )
            + " g·m²·rad",
            "yes" if all(pulled.values()) else "partly" if any(pulled.values()) else "no",
            "stance pushes a2 away (the pump's disturbance); flight brings it back (yes: to "
            "within 30 % of the push)",
        )
    )
    return ExperimentResult(
        NAME,
        title,
        fig,
        rows,
        {"bodies": per, "peak_chi_spread": spread},
        caption="Mean ± std of the last strides of each body aligned at touchdown (stance "
        "shaded); data solid, template dashed. The same figure as jerboa-lab report's.",
        sources=[r.path for r in recordings],
    )
