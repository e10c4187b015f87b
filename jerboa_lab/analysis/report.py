"""The composition figure, return-map plots and stride summary -> HTML, PDF or PNG.

The composition figure follows the paper: one row per body (or group), one column per template
(vertical phase plane, leg angle, pitch a1, shape a2), mean +- std of the strides aligned at TD,
stance shaded, and each 1-DOF template's prediction dashed black (from
:mod:`jerboa_lab.templates`): the loaded vertical template's cycle (gravity in stance and flight,
the leg's damper, TD at rest length and LO where the leg force vanishes: the stride table's
events; docs/fidelity.md), the fore-aft template's constant-rate sweep v1 T_s / rho_l, and the
HIR hybrid system (pitch controlled in stance, shape in flight) started from the measured mean TD
state.

Every figure of one report takes its colours, units and line styles from
:mod:`jerboa_lab.analysis.style` (a body is the same colour everywhere, a1 is in g·m²·rad
everywhere) and carries one shared legend. A mean is drawn only where at least N strides
contribute (N is printed on the figure), so it does not jump where the last few strides end.

Entry points for other figures (``jerboa-lab experiment``): :func:`composition_figure`,
:func:`return_map_figure`, :func:`summary_table` / :func:`summary_cells`,
:func:`table_figure`, :func:`html_table`, :func:`save_png` (PNG at :data:`style.DPI`).
"""

from __future__ import annotations

import base64
import contextlib
import html
import io
import math
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.analysis import style
from jerboa_lab.analysis.averages import GroupAverage

__all__ = [
    "MEAN_MIN_FRACTION",
    "SUMMARY_COLUMNS",
    "composition_figure",
    "format_value",
    "html_table",
    "mean_min_strides",
    "return_map_figure",
    "save_png",
    "summary_cells",
    "summary_table",
    "table_figure",
    "verdict_cells",
    "write_report",
]

SUMMARY_COLUMNS: tuple[str, ...] = (
    "stance_s", "flight_s", "kappa", "w_rad", "w_tan", "beta_td", "gamma", "apex_z", "speed_mean",
    "peak_tau_tail",
)  # fmt: skip

MEAN_MIN_FRACTION = 0.5
"""By default a group's mean is drawn where at least this fraction of its strides contribute."""


def _style() -> dict[str, Any]:
    return style.rc_params()


# ----------------------------------------------------------------------------------- helpers


def mean_min_strides(n_strides: int, min_strides: int | None = None) -> int:
    """The N of "mean drawn where at least N strides contribute" for a group of ``n_strides``:
    ``min_strides`` when given (at most the group's size), else half the group, at least 1."""
    if n_strides <= 0:
        return 1
    if min_strides is not None:
        return max(1, min(int(min_strides), n_strides))
    return max(1, math.ceil(MEAN_MIN_FRACTION * n_strides))


def _masked(avg: GroupAverage, key: str, n_min: int, scale: float = 1.0) -> tuple[Any, Any]:
    """Mean and std of ``key`` (scaled), NaN where fewer than ``n_min`` strides contribute."""
    cnt = avg.count.get(key)
    mu, sd = avg.mean[key] * scale, avg.std[key] * scale
    if cnt is None:
        return mu, sd
    ok = np.asarray(cnt) >= n_min
    return np.where(ok, mu, np.nan), np.where(ok, sd, np.nan)


def format_value(v: Any, decimals: int = 2) -> str:
    """A number with fixed decimals (never ``2.348e-06``); ``-`` for NaN/None; integers as is."""
    if v is None:
        return "-"
    if isinstance(v, bool | np.bool_):
        return "yes" if v else "no"
    if isinstance(v, int | np.integer):
        return str(int(v))
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return "-"
    out = f"{f:,.{decimals}f}".replace(",", " ")  # thin grouping, no exponent
    return "0" + out[2:] if out.startswith("-0") and float(out) == 0 else out


def _gain_unit(group_by: str | None, profile: Any) -> str:
    if not group_by or not group_by.startswith("gain_") or profile is None:
        return ""
    spec = profile.gains.get(group_by[5:])
    return spec.unit if spec is not None else ""


def _labels(
    groups: Sequence[str], group_by: str | None, profile: Any, labels: Mapping[str, str] | None
) -> dict[str, str]:
    unit = _gain_unit(group_by, profile)
    return {g: (labels or {}).get(g) or style.group_label(group_by, g, unit) for g in groups}


def save_png(fig: Any, out: str | Path | io.BytesIO, *, dpi: int = style.DPI) -> None:
    """Write ``fig`` as PNG at ``dpi`` (passed explicitly: an rc_context's ``savefig.dpi`` is
    gone by the time a caller saves the figure)."""
    fig.savefig(out, format="png", dpi=dpi, bbox_inches="tight")


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    save_png(fig, buf)
    return buf.getvalue()


# ----------------------------------------------------------------------------------- templates


def _gains(avg: GroupAverage, profile: Any) -> dict[str, float]:
    g = dict(profile.default_gains())
    for name in g:
        col = f"gain_{name}"
        if col in avg.table and np.isfinite(avg.table[col].to_numpy(float)).any():
            g[name] = float(np.nanmedian(avg.table[col].to_numpy(float)))
    return g


_CYCLES: dict[tuple[Any, ...], tuple[Any, np.ndarray, np.ndarray, float]] = {}


def _vertical_cycle(profile: Any, gains: Mapping[str, float]) -> tuple[Any, Any, float]:
    """The loaded vertical template's stance cycle (chi, chidot / omega) and static sag, for a
    profile and gain set; kept (a few dozen sets) since every figure of a report asks again."""
    from jerboa_lab.templates.composition import LoadedVertical

    key = (id(profile), profile.name, tuple(sorted(gains.items())))
    if key not in _CYCLES:
        lv = LoadedVertical.from_profile(profile, gains)
        cyc = lv.cycle_stance
        sag = lv.g_eff_mps2 / (lv.mass_ratio * lv.omega_radps**2)
        if len(_CYCLES) > 32:
            _CYCLES.clear()
        # the profile is kept with its entry, so its id is not reused while the entry lives
        _CYCLES[key] = (profile, cyc.chi_m, cyc.chidot_mps / lv.omega_radps, float(sag))
    return _CYCLES[key][1:]


def _predictions(avg: GroupAverage, profile: Any) -> dict[str, Any]:
    """Template predictions for one group, on the group's own time axis (seconds from TD)."""
    from jerboa_lab import templates as tp

    out: dict[str, Any] = {}
    gains = _gains(avg, profile)
    tab = avg.table
    # the loaded vertical template (docs/fidelity.md): gravity, the damper and the stride
    # table's events, so the curve and the table's kappa describe the same cycle
    with contextlib.suppress(tp.TemplateError, ValueError, ArithmeticError):
        out["vertical"] = _vertical_cycle(profile, gains)
    ts, tf = avg.stance_s, avg.flight_s
    if np.isfinite(ts) and len(tab):
        v1 = float(np.nanmean(tab["xdot_td"]))
        b0 = float(np.nanmean(tab["beta_td"]))
        fa = tp.ForeAftTemplate.from_profile(profile, gains)
        t = np.linspace(0.0, ts, 50)
        out["leg"] = (t, b0 - float(fa.sweep(v1)) * t / ts)
    if np.isfinite(ts) and np.isfinite(tf) and len(tab):
        a0 = np.array([np.nanmean(tab["a1_td"]), np.nanmean(tab["a2_td"])])
        i0 = 0
        adot0 = np.array([avg.mean["a1dot"][i0], avg.mean["a2dot"][i0]])
        # the pump's disturbance on shape, as HIR models it: the constant a2 acceleration that
        # best fits the mean stance trajectory (a2 = a0 + a2dot0 t + delta t^2 / 2)
        t_axis = avg.grid if avg.align == "time" else avg.grid * ts
        st = (t_axis < ts) & np.isfinite(avg.mean["a2"])
        delta = 0.0
        if st.sum() >= 5:
            c2, c1, _ = np.polyfit(t_axis[st], avg.mean["a2"][st], 2)
            delta, adot0[1] = 2.0 * c2, c1
        if np.isfinite(a0).all() and np.isfinite(adot0).all():
            run = tp.simulate_hir(
                a0,
                adot0,
                k=gains["k"],
                k_g=gains["k_g"],
                t_stance_s=ts,
                t_flight_s=tf,
                n_strides=1,
                delta=float(delta),
            )
            out["hir"] = (run.t_s, run.state[:, 0], run.state[:, 1])
    return out


def _to_axis(avg: GroupAverage, t: np.ndarray) -> np.ndarray:
    """Seconds from TD -> the figure's x axis (phase when aligned by phase)."""
    if avg.align == "time":
        return t
    ts, tf = avg.stance_s, avg.flight_s
    return np.where(t < ts, t / ts, 1.0 + (t - ts) / tf)


# ----------------------------------------------------------------------------------- figures


def composition_figure(
    averages: Mapping[str, GroupAverage],
    profile: Any = None,
    *,
    title: str = "",
    group_by: str | None = None,
    min_strides: int | None = None,
    colours: Mapping[str, str] | None = None,
    labels: Mapping[str, str] | None = None,
) -> Any:
    """The paper's composition figure as a matplotlib Figure: rows = groups (bodies in the
    paper's order vertical, point-mass, planar), columns = templates.

    ``group_by`` names the grouping column so row labels name their variable (``k_t = 10``);
    ``labels`` overrides a group's label. ``min_strides``: a mean is drawn only where at least
    this many strides contribute (default: half of each group's strides; the N of each row is
    printed in its label). ``colours`` overrides :func:`style.group_colours` (pass the same
    mapping to every figure of one report). Data solid in the group's colour, templates dashed
    black, one legend for the figure.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from jerboa_lab.model.profile import load_profile

    prof = load_profile(profile)
    groups = style.ordered_groups(averages)
    colour = dict(colours) if colours else style.group_colours(groups)
    names = _labels(groups, group_by, prof, labels)
    q = style.QUANTITIES
    tmpl = style.TEMPLATE_STYLE["template"]
    data_lw = style.TEMPLATE_STYLE["data"]["linewidth"]
    nrow = max(len(groups), 1)
    with plt.rc_context(_style()):
        fig, axes = plt.subplots(nrow, 4, figsize=(7.2, 1.75 * nrow + 0.9), squeeze=False)
        for j, (_key, name) in enumerate(style.TEMPLATE_COLUMNS):
            axes[0, j].set_title(name)
        for i, g in enumerate(groups):
            avg = averages[g]
            c = colour.get(g, style.group_colour(g, i))
            n_min = mean_min_strides(avg.n_strides, min_strides)
            pred = _predictions(avg, prof)
            x = avg.grid
            stance_end = avg.stance_s if avg.align == "time" else 1.0
            # vertical phase plane (stance only)
            ax = axes[i, 0]
            m1, s1 = _masked(avg, "chi_m", n_min, q["chi_m"].scale)
            m2_, _ = _masked(avg, "x2_m", n_min, q["x2_m"].scale)
            ax.plot(m1, m2_, color=c, linewidth=data_lw)
            ax.fill_betweenx(m2_, m1 - s1, m1 + s1, color=c, alpha=style.BAND_ALPHA, linewidth=0)
            if "vertical" in pred:
                cc, x2, sag = pred["vertical"]
                ax.plot(cc * q["chi_m"].scale, x2 * q["x2_m"].scale, **tmpl)
                ax.axvline(sag * q["chi_m"].scale, color="0.45", linestyle="-.", linewidth=0.7)
            ax.set_xlabel(style.axis_label("chi_m"))
            ax.set_ylabel(style.axis_label("x2_m"))
            # the row's name, beside its first axes, out of every curve's way
            ax.annotate(
                f"{names[g]}\nn = {avg.n_strides}, mean where ≥ {n_min}",
                xy=(0.0, 0.5),
                xycoords="axes fraction",
                xytext=(-38, 0),
                textcoords="offset points",
                ha="right",
                va="center",
                rotation=90,
                color=c,
                fontweight="bold",
                fontsize=7,
            )
            # time series columns
            pitch_locked = np.nanmax(np.abs(avg.mean["a1"] - avg.mean["a2"])) < 0.05 * max(
                np.nanmax(np.abs(avg.mean["a2"])), 1e-9
            )  # phi1 locked (a1 = a2 up to i_b phi1): no pitch controller to predict
            for j, key in enumerate(("theta_s_rad", "a1", "a2"), start=1):
                ax = axes[i, j]
                scale = q[key].scale
                mu, sd = _masked(avg, key, n_min, scale)
                ax.axvspan(0.0, stance_end, color="0.9", linewidth=0)
                ax.plot(x, mu, color=c, linewidth=data_lw)
                ax.fill_between(x, mu - sd, mu + sd, color=c, alpha=style.BAND_ALPHA, linewidth=0)
                if key == "theta_s_rad" and "leg" in pred:
                    t, b = pred["leg"]
                    ax.plot(_to_axis(avg, t), b, **tmpl)
                if key in ("a1", "a2") and "hir" in pred and not (key == "a1" and pitch_locked):
                    t, p1, p2 = pred["hir"]
                    ax.plot(_to_axis(avg, t), (p1 if key == "a1" else p2) * scale, **tmpl)
                if key == "theta_s_rad":  # a locked leg is flat, not a plot of encoder noise
                    lo_, hi_ = ax.get_ylim()
                    if hi_ - lo_ < 0.1:
                        mid = 0.5 * (hi_ + lo_)
                        ax.set_ylim(mid - 0.05, mid + 0.05)
                ax.set_ylabel(style.axis_label(key))
                ax.set_xlabel(style.axis_label("time" if avg.align == "time" else "phase"))
        extra = [
            (Patch(color="0.9"), "stance"),
            (
                matplotlib.lines.Line2D([], [], color="0.45", linestyle="-.", linewidth=0.7),
                "static sag g/ω²",
            ),
        ]
        top = 1.0
        if title:
            fig.suptitle(title, fontsize=9, y=0.995)
            top = 1.0 - 0.2 / fig.get_figheight()
        style.shared_legend(
            fig, {g: colour.get(g, "k") for g in groups}, labels=names, extra=extra, y=top
        )
        note = (
            "Mean (solid) ± std (band) of the valid strides aligned at touchdown, drawn where at "
            "least N of the group's n strides contribute; templates dashed."
        )
        fig.text(0.5, 0.0, "\n".join(textwrap.wrap(note, 130)), ha="center", va="bottom",
                 fontsize=6.5, color="0.3")  # fmt: skip
        leg_h = 0.2 / fig.get_figheight()
        fig.tight_layout(rect=(0.04, 0.3 / fig.get_figheight(), 1.0, top - leg_h))
    return fig


_MAP_ORDER: dict[str, str] = {
    "kappa": "κ", "w": "w_rad (m/s)", "pitch": "a1", "shape": "a2", "speed": "speed (m/s)",
    "apex": "apex z (m)",
}  # fmt: skip


def _map_column(rm: Any) -> str:
    cols = tuple(getattr(rm, "columns", ()) or ())
    return cols[-1] if cols else ""


def return_map_figure(
    maps: Mapping[str, Mapping[str, Any]],
    *,
    colours: Mapping[str, str] | None = None,
    group_by: str | None = None,
    labels: Mapping[str, str] | None = None,
    profile: Any = None,
) -> Any:
    """Scatter x[n+1] against x[n] per template and group, in the same units as every other
    figure (:data:`style.QUANTITIES`), with the fitted map (solid), the template's predicted
    slope (dashed), the full model's (dotted) and the identity (thin grey); one legend."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    names = sorted(
        {n for res in maps.values() for n in res},
        key=lambda n: list(_MAP_ORDER).index(n) if n in _MAP_ORDER else 99,
    )
    groups = style.ordered_groups(maps)
    colour = dict(colours) if colours else style.group_colours(groups)
    prof = None
    if group_by and group_by.startswith("gain_"):
        from jerboa_lab.model.profile import load_profile

        prof = load_profile(profile)
    glabel = _labels(groups, group_by, prof, labels)
    ident = style.TEMPLATE_STYLE["identity"]
    ncol = 3
    nrow = max(1, int(np.ceil(len(names) / ncol)))
    any_full = False
    with plt.rc_context(_style()):
        fig, axes = plt.subplots(nrow, ncol, figsize=(7.2, 2.3 * nrow + 0.4), squeeze=False)
        for k, name in enumerate(names):
            ax = axes[k // ncol, k % ncol]
            verdicts = []
            lo, hi = np.inf, -np.inf
            col = ""
            for i, g in enumerate(groups):
                rm = maps[g].get(name)
                if rm is None or rm.x_n is None or not len(rm.x_n):
                    continue
                col = col or _map_column(rm)
                scale = style.QUANTITIES[col].scale if col in style.QUANTITIES else 1.0
                d = rm.x_n.shape[1] - 1  # 2-D maps: plot the last coordinate (w_rad)
                xa, xb = rm.x_n[:, d] * scale, rm.x_n1[:, d] * scale
                c = colour.get(g, style.group_colour(g, i))
                ax.plot(xa, xb, ".", color=c, markersize=3)
                lo, hi = min(lo, xa.min(), xb.min()), max(hi, xa.max(), xb.max())
                if getattr(rm, "degenerate", None) is not None:
                    verdicts.append(f"{glabel[g]}: n/a ({rm.degenerate})")
                    continue
                if np.isfinite(rm.spectral_radius):
                    fp = rm.fixed_point[d] * scale
                    slope = rm.jacobian[d, d]
                    xx = np.linspace(xa.min(), xa.max(), 2)
                    ax.plot(xx, fp + slope * (xx - fp), color=c, linewidth=0.9)
                    # each prediction's slope beside the fitted one, through the fitted fixed
                    # point: the real part of its eigenvalue of largest modulus (template
                    # dashed, full model dotted)
                    for eig, ls in ((rm.predicted_eigenvalues, "--"),
                                    (getattr(rm, "full_model_eigenvalues", None), ":")):  # fmt: skip
                        if eig is None:
                            continue
                        e = np.atleast_1d(np.asarray(eig))
                        if not np.isfinite(np.abs(e)).all():
                            continue
                        any_full = any_full or ls == ":"
                        sp = float(np.real(e[np.argmax(np.abs(e))]))
                        ax.plot(xx, fp + sp * (xx - fp), color=c, linewidth=0.8, linestyle=ls)
                verdicts.append(
                    f"{glabel[g]}: {rm.verdict}"
                    + (f" (ρ={rm.spectral_radius:.2f})" if np.isfinite(rm.spectral_radius) else "")
                )
            if np.isfinite(lo):
                pad = 0.05 * (hi - lo + 1e-12)
                ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], **ident)
            q = style.QUANTITIES.get(col)
            sym = q.symbol if q else _MAP_ORDER.get(name, name)
            unit = f" ({q.unit})" if q and q.unit else ""
            ax.set_title(name, loc="left")
            ax.set_xlabel(f"{sym}[n]{unit}")
            ax.set_ylabel(f"{sym}[n+1]{unit}")
            ax.text(0.02, 0.98, "\n".join(verdicts), transform=ax.transAxes, va="top", fontsize=6,
                    bbox={"facecolor": "white", "alpha": 0.7, "linewidth": 0, "pad": 1})  # fmt: skip
        for k in range(len(names), nrow * ncol):
            axes[k // ncol, k % ncol].axis("off")
        from matplotlib.lines import Line2D

        extra = [(Line2D([], [], **ident), "identity")]
        style.shared_legend(
            fig,
            {g: colour.get(g, "k") for g in groups},
            labels=glabel,
            template=True,
            full_model=any_full,
            extra=extra,
        )
        fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.32 / fig.get_figheight()))
    return fig


# ----------------------------------------------------------------------------------- tables


def summary_table(table: Any, group_by: str | None = "body") -> Any:
    """Per group: strides, valid strides, mean and std of the main stride quantities (valid
    only), in SI units (:func:`summary_cells` formats it for a page)."""
    import pandas as pd

    key = group_by if group_by and group_by in table else None
    rows = []
    groups = table.groupby(key, sort=True) if key else [("all", table)]
    for g, sub in groups:
        v = sub[sub["valid"]]
        row: dict[str, Any] = {"group": g, "strides": len(sub), "valid": len(v)}
        for c in SUMMARY_COLUMNS:
            if c in v:
                row[f"{c} mean"] = float(np.nanmean(v[c])) if len(v) else np.nan
                row[f"{c} std"] = float(np.nanstd(v[c])) if len(v) else np.nan
        rows.append(row)
    out = pd.DataFrame(rows)
    if len(out):  # the paper's order (bodies first), not alphabetical
        rank = {g: i for i, g in enumerate(style.ordered_groups(out["group"].astype(str)))}
        out = out.iloc[np.argsort([rank[str(g)] for g in out["group"]], kind="stable")]
        out = out.reset_index(drop=True)
    return out


def summary_cells(
    summ: Any, *, group_by: str | None = None, profile: Any = None
) -> tuple[list[str], list[list[str]]]:
    """:func:`summary_table` as text cells for a page: headers ``stance (ms)`` etc., cells
    ``90.1 ± 1.2`` in each quantity's display unit and fixed decimals (:data:`style.QUANTITIES`)."""
    groups = [str(g) for g in summ["group"]] if len(summ) else []
    names = _labels(groups, group_by, profile, None)
    quantities = [c for c in SUMMARY_COLUMNS if f"{c} mean" in summ]
    head = ["group", "strides", "valid"] + [style.axis_label(c) for c in quantities]
    rows = []
    for _, r in summ.iterrows():
        cells = [names.get(str(r["group"]), str(r["group"])), str(int(r["strides"])),
                 str(int(r["valid"]))]  # fmt: skip
        for c in quantities:
            q = style.QUANTITIES.get(c, style.Quantity(c, "", 1.0, 3))
            m, s = r[f"{c} mean"] * q.scale, r[f"{c} std"] * q.scale
            cells.append(
                "-"
                if not np.isfinite(m)
                else f"{format_value(m, q.decimals)} ± {format_value(s, q.decimals)}"
            )
        rows.append(cells)
    return head, rows


def verdict_cells(
    maps: Mapping[str, Mapping[str, Any]], *, group_by: str | None = None, profile: Any = None
) -> tuple[list[str], list[list[str]]]:
    """The return-map verdicts as table cells (one row per group and template): pairs, the
    measured eigenvalues, the 95 % interval of the spectral radius, the template's and the full
    model's eigenvalues, whether each agrees (template/full model), the verdict and why not."""
    from jerboa_lab.analysis import returnmaps as rmod

    groups = style.ordered_groups(maps)
    names = _labels(groups, group_by, profile, None)
    head = ["group", "map", "pairs", "measured λ", "|λ| 95 % CI", "template λ", "full model λ",
            "agrees", "verdict", "why not"]  # fmt: skip
    rows = []
    for g in groups:
        for name, rm in maps[g].items():
            eig, ci_v, tm, full, agree, why = rmod.verdict_cells(rm)
            ci = "-" if ci_v is None else f"[{ci_v[0]:.2f}, {ci_v[1]:.2f}]"
            rows.append(
                [names[g], name, str(rm.n_pairs), eig, ci, tm, full, agree, rm.verdict, why]
            )
    return head, rows


def html_table(head: Sequence[str], rows: Sequence[Sequence[str]], *, cls: str = "") -> str:
    """A real ``<table>`` (header row, one ``<tr>`` per row, numbers right-aligned) inside a
    wrapper that scrolls rather than widening the page."""
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    numeric = _numeric_columns(len(head), rows)

    def td(v: str, j: int) -> str:
        body = html.escape(v)
        if numeric[j] and " ± " in v:  # the std may go under the mean in a narrow window
            m, sd = v.split(" ± ", 1)
            body = f'{html.escape(m)} <span class="sd">± {html.escape(sd)}</span>'
        return f'<td class="{"num" if numeric[j] else "txt"}">{body}</td>'

    body = "".join("<tr>" + "".join(td(v, j) for j, v in enumerate(r)) + "</tr>" for r in rows)
    c = f' class="{html.escape(cls)}"' if cls else ""
    return (
        f'<div class="table-wrap"><table{c}><thead><tr>{th}</tr></thead>'
        f"<tbody>{body}</tbody></table></div>"
    )


def _numeric_columns(n: int, rows: Sequence[Sequence[str]]) -> list[bool]:
    """Per column: right-aligned numbers (every cell a number or ``-``, at least one number)?
    The first column (the group) is always text."""
    out = []
    for j in range(n):
        vals = [str(r[j]) for r in rows if j < len(r) and str(r[j]).strip() not in ("", "-")]
        out.append(j > 0 and bool(vals) and all(_numeric(v) for v in vals))
    return out


def _numeric(v: str) -> bool:
    """Whether a cell holds numbers only (``90.1 ± 1.2``, ``[0.2, 0.4]``, ``0.5±0.1j``)."""
    t = v.strip()
    return any(ch.isdigit() for ch in t) and all(ch in "0123456789.-+±j,[] " for ch in t)


TABLE_CSS = """\
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
.table-wrap{max-width:100%;overflow-x:auto;margin:0.5em 0 1.5em}
table{border-collapse:collapse;font-size:12px;width:100%}
th{background:#f0f0f0;font-weight:600;white-space:normal;vertical-align:bottom}
td,th{border:1px solid #ccc;padding:2px 5px}
td.num{text-align:right;font-variant-numeric:tabular-nums}
td.num .sd{white-space:nowrap}
td.txt{text-align:left;white-space:normal;overflow-wrap:break-word}
td:first-child{white-space:nowrap}
img{max-width:100%;height:auto}
.caption{color:#555;font-size:13px}
"""


def table_figure(
    title: str,
    sections: Sequence[tuple[str, Sequence[str], Sequence[Sequence[str]]]],
    *,
    notes: Sequence[str] = (),
    landscape: bool = True,
) -> Any:
    """One A4 page of real tables (matplotlib ``table``), each ``(heading, head, rows)``
    fitted to the page width; long cells wrap. ``notes`` are listed under the title."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    w, h = (11.69, 8.27) if landscape else (8.27, 11.69)
    with plt.rc_context(_style()):
        fig = plt.figure(figsize=(w, h))
        y = 1.0 - 0.55 / h
        fig.text(0.04, y, title, fontsize=12, fontweight="bold", va="top")
        y -= 0.35 / h
        line_h = 0.16 / h  # one 6.5 pt text line, with padding
        if notes:
            fig.text(0.04, y, "Inputs left out or damaged:", fontsize=8, va="top")
            y -= line_h
            for n in notes:
                for ln in textwrap.wrap(n, 170):
                    fig.text(0.06, y, ln, fontsize=7, va="top")
                    y -= line_h
            y -= 0.1 / h
        for heading, head, rows in sections:
            fig.text(0.04, y, heading, fontsize=9, fontweight="bold", va="top")
            y -= 0.22 / h
            widths = _col_widths(head, rows)
            wrap = [max(8, int(150 * f)) for f in widths]
            cells = [["\n".join(textwrap.wrap(str(v), wrap[j])) or "-" for j, v in enumerate(r)]
                     for r in rows]  # fmt: skip
            hdr = ["\n".join(textwrap.wrap(str(v), max(wrap[j], 8))) for j, v in enumerate(head)]
            nlines = [max(c.count("\n") + 1 for c in r) for r in [hdr, *cells]]
            numeric = _numeric_columns(len(head), rows)
            height = sum(nlines) * line_h
            ax = fig.add_axes((0.04, max(0.02, y - height), 0.92, min(height, y - 0.02)))
            ax.axis("off")
            tab = ax.table(
                cellText=cells or [["-"] * len(head)],
                colLabels=hdr,
                colWidths=widths,
                bbox=(0.0, 0.0, 1.0, 1.0),
                cellLoc="right",
            )
            tab.auto_set_font_size(False)
            tab.set_fontsize(6.5)
            for (r, cidx), cell in tab.get_celld().items():
                cell.set_linewidth(0.4)
                cell.set_edgecolor("0.75")
                if r == 0:
                    cell.set_facecolor("0.93")
                    cell.set_text_props(fontweight="bold", ha="center")
                elif not numeric[cidx]:
                    cell.get_text().set_horizontalalignment("left")
                    cell.PAD = 0.03
                cell.set_height(nlines[r] / sum(nlines))
            y -= height + 0.3 / h
    return fig


def _col_widths(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[float]:
    """Column widths (fractions of the page) from the longest cell, long text capped."""
    n = [max([len(str(head[j])) * 0.7] + [len(str(r[j])) for r in rows]) for j in range(len(head))]
    n = [min(max(v, 4.0), 48.0) for v in n]
    tot = sum(n)
    return [v / tot for v in n]


# ----------------------------------------------------------------------------------- the report


def write_report(
    out: str | Path,
    averages: Mapping[str, GroupAverage],
    table: Any,
    maps: Mapping[str, Mapping[str, Any]],
    *,
    profile: Any = None,
    group_by: str | None = "body",
    title: str = "Jerboa Lab report",
    sources: Sequence[str] = (),
    notes: Sequence[str] = (),
    min_strides: int | None = None,
    dpi: int = style.DPI,
) -> Path:
    """Write ``.html`` (figures embedded, tables), ``.pdf`` (one page per figure, then the
    tables) or ``.png`` (the composition figure alone, at ``dpi``). ``notes`` (inputs that
    failed, gave no strides or are damaged) are listed on the page and the PDF's table page."""
    import matplotlib.pyplot as plt

    from jerboa_lab.errors import ConfigError
    from jerboa_lab.model.profile import load_profile

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".html", ".htm", ".pdf", ".png"):
        raise ConfigError(f"{out}: the report is written as .html, .pdf or .png")
    out.parent.mkdir(parents=True, exist_ok=True)
    prof = load_profile(profile)
    # one colour per group for every figure of this report
    colours = style.group_colours(list(averages) + list(maps))
    comp = composition_figure(
        averages, prof, title="" if suffix == ".html" else title, group_by=group_by,
        min_strides=min_strides, colours=colours,
    )  # fmt: skip
    try:
        if suffix == ".png":
            save_png(comp, out, dpi=dpi)
            return out
        rmf = return_map_figure(maps, colours=colours, group_by=group_by, profile=prof)
        summ = summary_table(table, group_by)
        s_head, s_rows = summary_cells(summ, group_by=group_by, profile=prof)
        v_head, v_rows = verdict_cells(maps, group_by=group_by, profile=prof)
        events = sorted({rm.events for res in maps.values() for rm in res.values() if rm.events})
        ev = f"events: {', '.join(events) if events else 'unknown'} (what defines TD/LO)"
        if suffix == ".pdf":
            from matplotlib.backends.backend_pdf import PdfPages

            with PdfPages(out) as pdf:
                pdf.savefig(comp, bbox_inches="tight")
                pdf.savefig(rmf, bbox_inches="tight")
                for page in _table_pages(title, s_head, s_rows, v_head, v_rows, ev, notes):
                    pdf.savefig(page)
                    plt.close(page)
            plt.close(rmf)
            return out
        imgs = [base64.b64encode(_png(f)).decode() for f in (comp, rmf)]
        plt.close(rmf)
        src = "".join(f"<li>{html.escape(s)}</li>" for s in sources)
        if notes:
            items = "".join(f"<li>{html.escape(s)}</li>" for s in notes)
            src += (
                f'</ul><h2 class="notes">Inputs left out or damaged</h2><ul class="notes">{items}'
            )
        doc = f"""<!doctype html>
<html><head><meta charset="utf-8"><meta name="viewport" content="width=device-width">
<title>{html.escape(title)}</title>
<style>{TABLE_CSS}</style></head><body>
<h1>{html.escape(title)}</h1>
<ul>{src}</ul>
<h2>Composition</h2>
<p class="caption">Mean ± std of the valid strides aligned at touchdown, drawn where at least N
of a group's n strides contribute (N and n in each row's label); stance shaded; templates dashed
black.</p>
<img alt="composition figure" src="data:image/png;base64,{imgs[0]}">
<h2>Return maps</h2>
<img alt="return maps" src="data:image/png;base64,{imgs[1]}">
<p class="caption">{html.escape(ev)}. λ: eigenvalues of the fitted map; agrees: the
prediction's spectral radius inside the measured interval (template/full model).</p>
{html_table(v_head, v_rows, cls="verdicts")}
<h2>Stride summary</h2>
<p class="caption">Mean ± std over the valid strides of each group.</p>
{html_table(s_head, s_rows, cls="summary")}
</body></html>
"""
        out.write_text(doc, encoding="utf-8")
        return out
    finally:
        plt.close(comp)


def _table_pages(
    title: str,
    s_head: Sequence[str],
    s_rows: Sequence[Sequence[str]],
    v_head: Sequence[str],
    v_rows: Sequence[Sequence[str]],
    events: str,
    notes: Sequence[str],
    *,
    rows_per_page: int = 28,
) -> list[Any]:
    """The PDF's table pages: the stride summary, then the verdicts, split to fit A4."""
    pages = []
    chunks = [v_rows[i : i + rows_per_page] for i in range(0, len(v_rows), rows_per_page)] or [[]]
    first = [("Stride summary (mean ± std over the valid strides)", s_head, s_rows),
             (f"Return-map verdicts ({events})", v_head, chunks[0])]  # fmt: skip
    pages.append(table_figure(title, first, notes=notes))
    for k, ch in enumerate(chunks[1:], start=2):
        pages.append(table_figure(f"{title} (tables, page {k})",
                                  [("Return-map verdicts, continued", v_head, ch)]))  # fmt: skip
    return pages
