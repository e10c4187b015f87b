"""The composition figure, return-map plots and stride summary -> HTML, PDF or PNG.

The composition figure follows the paper: one column per template (vertical phase plane, leg
angle, pitch a1, shape a2), one row per group, mean +- std of the strides aligned at TD, stance
shaded, and the 1-DOF template's prediction in black (from :mod:`jerboa_lab.templates`):
the loaded vertical template's cycle (gravity in stance and flight, the leg's damper, TD at rest
length and LO where the leg force vanishes: the stride table's events; docs/fidelity.md), the fore-aft template's constant-rate sweep v1 T_s / rho_l, and the HIR hybrid system
(pitch controlled in stance, shape in flight) started from the measured mean TD state.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.analysis.averages import GroupAverage

__all__ = [
    "composition_figure",
    "return_map_figure",
    "summary_table",
    "write_report",
]

_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")
SUMMARY_COLUMNS: tuple[str, ...] = (
    "stance_s", "flight_s", "kappa", "w_rad", "w_tan", "beta_td", "gamma", "apex_z", "speed_mean",
    "peak_tau_tail",
)  # fmt: skip


def _style() -> dict[str, Any]:
    return {
        "font.size": 8,
        "axes.titlesize": 9,
        "axes.labelsize": 8,
        "legend.fontsize": 7,
        "xtick.labelsize": 7,
        "ytick.labelsize": 7,
        "axes.spines.top": False,
        "axes.spines.right": False,
        "lines.linewidth": 1.2,
        "savefig.dpi": 200,
        "pdf.fonttype": 42,
    }


def _gains(avg: GroupAverage, profile: Any) -> dict[str, float]:
    g = dict(profile.default_gains())
    for name in g:
        col = f"gain_{name}"
        if col in avg.table and np.isfinite(avg.table[col].to_numpy(float)).any():
            g[name] = float(np.nanmedian(avg.table[col].to_numpy(float)))
    return g


def _predictions(avg: GroupAverage, profile: Any) -> dict[str, Any]:
    """Template predictions for one group, on the group's own time axis (seconds from TD)."""
    from jerboa_lab import templates as tp

    out: dict[str, Any] = {}
    gains = _gains(avg, profile)
    tab = avg.table
    try:
        # the loaded vertical template (docs/fidelity.md): gravity, the damper and the stride
        # table's events, so the curve and the table's kappa describe the same cycle
        from jerboa_lab.templates.composition import LoadedVertical

        lv = LoadedVertical.from_profile(profile, gains)
        cyc = lv.cycle_stance
        sag = lv.g_eff_mps2 / (lv.mass_ratio * lv.omega_radps**2)
        out["vertical"] = (cyc.chi_m, cyc.chidot_mps / lv.omega_radps, sag)
    except (tp.TemplateError, ValueError, ArithmeticError):
        pass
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


def composition_figure(
    averages: Mapping[str, GroupAverage], profile: Any = None, *, title: str = ""
) -> Any:
    """The paper's composition figure as a matplotlib Figure."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from jerboa_lab.model.profile import load_profile

    prof = load_profile(profile)
    order = {b: i for i, b in enumerate(("vertical", "point-mass", "planar"))}
    groups = sorted(averages, key=lambda g: (order.get(g, len(order)), g))  # the paper's order
    nrow = max(len(groups), 1)
    with plt.rc_context(_style()):
        fig, axes = plt.subplots(nrow, 4, figsize=(7.2, 1.9 * nrow + 0.5), squeeze=False)
        cols = ("vertical", "leg angle (fore-aft)", "pitch", "shape")
        for j, name in enumerate(cols):
            axes[0, j].set_title(name)
        for i, g in enumerate(groups):
            avg = averages[g]
            color = _COLORS[i % len(_COLORS)]
            pred = _predictions(avg, prof)
            x = avg.grid
            stance_end = avg.stance_s if avg.align == "time" else 1.0
            label = f"{g} (n={avg.n_strides})"
            # vertical phase plane (stance only)
            ax = axes[i, 0]
            m1, m2_ = avg.mean["chi_m"] * 1e3, avg.mean["x2_m"] * 1e3
            ax.plot(m1, m2_, color=color, label="data")
            ax.text(0.98, 0.02, label, transform=ax.transAxes, ha="right", va="bottom", fontsize=6)
            s1 = avg.std["chi_m"] * 1e3
            ax.fill_betweenx(m2_, m1 - s1, m1 + s1, color=color, alpha=0.2, linewidth=0)
            if "vertical" in pred:
                c, x2, sag = pred["vertical"]
                ax.plot(c * 1e3, x2 * 1e3, color="k", linewidth=1.0, label="template")
                ax.axvline(sag * 1e3, color="k", linestyle=":", linewidth=0.7)
            ax.set_xlabel("χ (mm)")
            ax.set_ylabel(f"{g}\nχ̇/ω (mm)")
            if i == 0:
                ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.08), frameon=False, ncol=2)
            # time series columns
            for j, (key, scale, ylab) in enumerate(
                (
                    ("theta_s_rad", 1.0, "θ1 + φ1 (rad)"),
                    ("a1", 1e3, "a1 (g·m²·rad)"),
                    ("a2", 1e3, "a2 (g·m²·rad)"),
                ),
                start=1,
            ):
                ax = axes[i, j]
                mu, sd = avg.mean[key] * scale, avg.std[key] * scale
                ax.axvspan(0.0, stance_end, color="0.88", linewidth=0)
                ax.plot(x, mu, color=color)
                ax.fill_between(x, mu - sd, mu + sd, color=color, alpha=0.2, linewidth=0)
                if key == "theta_s_rad" and "leg" in pred:
                    t, b = pred["leg"]
                    ax.plot(_to_axis(avg, t), b, color="k", linewidth=1.0)
                # phi1 locked (a1 = a2 up to i_b phi1): no pitch controller to predict
                pitch_locked = np.nanmax(np.abs(avg.mean["a1"] - avg.mean["a2"])) < 0.05 * max(
                    np.nanmax(np.abs(avg.mean["a2"])), 1e-9
                )
                if key in ("a1", "a2") and "hir" in pred and not (key == "a1" and pitch_locked):
                    t, p1, p2 = pred["hir"]
                    ax.plot(
                        _to_axis(avg, t),
                        (p1 if key == "a1" else p2) * scale,
                        color="k",
                        linewidth=1.0,
                    )
                if key == "theta_s_rad":  # a locked leg is flat, not a plot of encoder noise
                    lo_, hi_ = ax.get_ylim()
                    if hi_ - lo_ < 0.1:
                        mid = 0.5 * (hi_ + lo_)
                        ax.set_ylim(mid - 0.05, mid + 0.05)
                ax.set_ylabel(ylab)
                ax.set_xlabel(
                    "time from TD (s)" if avg.align == "time" else "phase (stance | flight)"
                )
        if title:
            fig.suptitle(title, fontsize=9)
        fig.tight_layout()
    return fig


def return_map_figure(maps: Mapping[str, Mapping[str, Any]]) -> Any:
    """Scatter x[n+1] against x[n] per template and group, with the fitted map (solid), the
    template's predicted slope (dashed), the full model's (dotted) and the identity."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    names = sorted(
        {n for res in maps.values() for n in res},
        key=lambda n: list(_MAP_ORDER).index(n) if n in _MAP_ORDER else 99,
    )
    ncol = 3
    nrow = max(1, int(np.ceil(len(names) / ncol)))
    with plt.rc_context(_style()):
        fig, axes = plt.subplots(nrow, ncol, figsize=(7.2, 2.3 * nrow), squeeze=False)
        for k, name in enumerate(names):
            ax = axes[k // ncol, k % ncol]
            verdicts = []
            lo, hi = np.inf, -np.inf
            for i, (g, res) in enumerate(maps.items()):
                rm = res.get(name)
                if rm is None or rm.x_n is None or not len(rm.x_n):
                    continue
                d = rm.x_n.shape[1] - 1  # 2-D maps: plot the last coordinate (w_rad)
                xa, xb = rm.x_n[:, d], rm.x_n1[:, d]
                color = _COLORS[i % len(_COLORS)]
                ax.plot(xa, xb, ".", color=color, markersize=3, label=g)
                lo, hi = min(lo, xa.min(), xb.min()), max(hi, xa.max(), xb.max())
                if getattr(rm, "degenerate", None) is not None:
                    verdicts.append(f"{g}: n/a ({rm.degenerate})")
                    continue
                if np.isfinite(rm.spectral_radius):
                    fp = rm.fixed_point[d]
                    slope = rm.jacobian[d, d]
                    xx = np.linspace(xa.min(), xa.max(), 2)
                    ax.plot(xx, fp + slope * (xx - fp), color=color, linewidth=0.9)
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
                        sp = float(np.real(e[np.argmax(np.abs(e))]))
                        ax.plot(xx, fp + sp * (xx - fp), color=color, linewidth=0.8, linestyle=ls)
                verdicts.append(
                    f"{g}: {rm.verdict}"
                    + (f" (ρ={rm.spectral_radius:.2f})" if np.isfinite(rm.spectral_radius) else "")
                )
            if np.isfinite(lo):
                pad = 0.05 * (hi - lo + 1e-12)
                ax.plot(
                    [lo - pad, hi + pad],
                    [lo - pad, hi + pad],
                    color="0.5",
                    linestyle="--",
                    linewidth=0.7,
                )
            col = _MAP_ORDER.get(name, name)
            ax.set_title(name, loc="left")
            ax.set_xlabel(f"{col}[n]")
            ax.set_ylabel(f"{col}[n+1]")
            ax.text(0.02, 0.98, "\n".join(verdicts), transform=ax.transAxes, va="top", fontsize=6)
        for k in range(len(names), nrow * ncol):
            axes[k // ncol, k % ncol].axis("off")
        fig.tight_layout()
    return fig


_MAP_ORDER: dict[str, str] = {
    "kappa": "κ", "w": "w_rad (m/s)", "pitch": "a1", "shape": "a2", "speed": "speed (m/s)",
    "apex": "apex z (m)",
}  # fmt: skip


def summary_table(table: Any, group_by: str | None = "body") -> Any:
    """Per group: strides, valid strides, mean and std of the main stride quantities (valid only)."""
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
    return pd.DataFrame(rows)


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    return buf.getvalue()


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
) -> Path:
    """Write ``.html`` (figures embedded, tables), ``.pdf`` (one page per figure + table) or
    ``.png`` (the composition figure alone). ``notes`` (inputs that failed, gave no strides or
    are damaged) are listed on the page and in the PDF's table page."""
    import matplotlib.pyplot as plt

    from jerboa_lab.analysis.returnmaps import format_verdicts
    from jerboa_lab.errors import ConfigError

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".html", ".htm", ".pdf", ".png"):
        raise ConfigError(f"{out}: the report is written as .html, .pdf or .png")
    out.parent.mkdir(parents=True, exist_ok=True)
    comp = composition_figure(averages, profile, title="" if suffix == ".html" else title)
    try:
        if suffix == ".png":
            comp.savefig(out, bbox_inches="tight")
            return out
        rmf = return_map_figure(maps)
        summ = summary_table(table, group_by)
        verdicts = format_verdicts(maps)
        if suffix == ".pdf":
            from matplotlib.backends.backend_pdf import PdfPages

            with PdfPages(out) as pdf:
                pdf.savefig(comp, bbox_inches="tight")
                pdf.savefig(rmf, bbox_inches="tight")
                tf = _text_figure(title, verdicts, summ, notes)
                pdf.savefig(tf, bbox_inches="tight")
                plt.close(tf)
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
<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}}
table{{border-collapse:collapse;font-size:12px}}td,th{{border:1px solid #ccc;padding:2px 6px;text-align:right}}
pre{{background:#f6f6f6;padding:8px;font-size:12px}}img{{max-width:100%}}</style></head><body>
<h1>{html.escape(title)}</h1>
<ul>{src}</ul>
<h2>Composition</h2>
<p>Mean ± std of the valid strides aligned at touchdown; stance shaded; template predictions in black.</p>
<img alt="composition figure" src="data:image/png;base64,{imgs[0]}">
<h2>Return maps</h2>
<pre>{html.escape(verdicts)}</pre>
<img alt="return maps" src="data:image/png;base64,{imgs[1]}">
<h2>Stride summary</h2>
{summ.to_html(index=False, float_format=lambda v: f"{v:.4g}", na_rep="-")}
</body></html>
"""
        out.write_text(doc, encoding="utf-8")
        return out
    finally:
        plt.close(comp)


def _text_figure(title: str, verdicts: str, summ: Any, notes: Sequence[str] = ()) -> Any:
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(8.3, 11.7))
    left_out = "".join(f"\n  {n}" for n in notes)
    if left_out:
        left_out = "\n\nInputs left out or damaged" + left_out
    body = f"{title}{left_out}\n\nReturn-map verdicts\n{verdicts}\n\nStride summary\n{summ.to_string(index=False, float_format=lambda v: f'{v:.4g}')}"
    fig.text(0.03, 0.97, body, family="monospace", fontsize=5.5, va="top")
    return fig
