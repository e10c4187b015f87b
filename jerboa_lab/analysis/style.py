"""One visual vocabulary for every figure of a report or an experiment.

Why: a reader compares figures side by side, so a body keeps its colour, a quantity keeps its unit
and the template keeps its line style across the composition figure, the return maps, the tables
and every ``jerboa-lab experiment`` figure. Everything here is plain data plus a few helpers that
touch matplotlib only through the objects passed in (no import at module load).

- :data:`BODY_COLOURS`: one colour per body (Okabe-Ito, readable by colour-blind readers and in
  greyscale print); :func:`group_colour` extends it to any other group label (a tail mass, a file).
- :data:`TEMPLATE_STYLE`: data solid in the group's colour, the template's prediction dashed
  black, the full model's dotted; :data:`BAND_ALPHA` for the +- std band.
- :data:`QUANTITIES`: per quantity, the display scale from SI and the unit label, so
  ``a1`` reads in g·m²·rad in every figure and table. :func:`axis_label` builds ``name (unit)``.
- :data:`BODY_ORDER`, :data:`TEMPLATE_COLUMNS`: the paper's row and column order.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

__all__ = [
    "BAND_ALPHA",
    "BODY_COLOURS",
    "BODY_ORDER",
    "DPI",
    "EXTRA_COLOURS",
    "QUANTITIES",
    "TEMPLATE_COLUMNS",
    "TEMPLATE_STYLE",
    "Quantity",
    "axis_label",
    "group_colour",
    "group_colours",
    "group_label",
    "ordered_groups",
    "rc_params",
    "shared_legend",
]

DPI: int = 200
"""Raster resolution of every PNG a report or experiment writes (``--help`` states it)."""

BODY_ORDER: tuple[str, ...] = ("vertical", "point-mass", "planar")
"""The paper's row order: the body with the fewest free DOF first."""

BODY_COLOURS: dict[str, str] = {
    "vertical": "#E69F00",  # orange
    "point-mass": "#009E73",  # bluish green
    "planar": "#0072B2",  # blue
    "unknown": "#7F7F7F",  # grey
}
"""One colour per :class:`jerboa_lab.model.frames.Body` label (``Body.X.label``)."""

EXTRA_COLOURS: tuple[str, ...] = ("#D55E00", "#CC79A7", "#56B4E9", "#000000", "#F0E442")
"""Colours for group labels that are not bodies (tail masses, files, gains), in order."""

TEMPLATE_STYLE: dict[str, dict[str, Any]] = {
    "data": {"linestyle": "-", "linewidth": 1.3},
    "template": {"color": "k", "linestyle": "--", "linewidth": 1.0},
    "full_model": {"color": "k", "linestyle": ":", "linewidth": 1.0},
    "identity": {"color": "0.6", "linestyle": "-", "linewidth": 0.6},
}
"""Line styles: measured data solid (in the group's colour), template dashed, full model dotted."""

BAND_ALPHA: float = 0.2
"""Opacity of the +- std band around a mean."""

TEMPLATE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("vertical", "vertical (stance phase plane)"),
    ("leg", "fore-aft (leg angle)"),
    ("pitch", "pitch (a1)"),
    ("shape", "shape (a2)"),
)
"""The composition figure's columns, in the paper's order: (key, column title)."""


@dataclass(frozen=True)
class Quantity:
    """How one quantity is shown: ``display = si * scale``, labelled ``symbol (unit)``."""

    symbol: str
    unit: str
    scale: float = 1.0
    decimals: int = 2


QUANTITIES: dict[str, Quantity] = {
    "chi_m": Quantity("χ", "mm", 1e3, 1),
    "x2_m": Quantity("χ̇/ω", "mm", 1e3, 1),
    "z_m": Quantity("z", "mm", 1e3, 1),
    "apex_z": Quantity("apex z", "mm", 1e3, 1),
    "theta_s_rad": Quantity("θ1 + φ1", "rad", 1.0, 3),
    "theta1_rad": Quantity("θ1", "rad", 1.0, 3),
    "beta_td": Quantity("β_TD", "rad", 1.0, 3),
    "gamma": Quantity("γ", "rad", 1.0, 3),
    "a1": Quantity("a1", "g·m²·rad", 1e3, 2),
    "a2": Quantity("a2", "g·m²·rad", 1e3, 2),
    "a1dot": Quantity("ȧ1", "g·m²·rad/s", 1e3, 1),
    "a2dot": Quantity("ȧ2", "g·m²·rad/s", 1e3, 1),
    "stance_s": Quantity("stance", "ms", 1e3, 1),
    "flight_s": Quantity("flight", "ms", 1e3, 1),
    "kappa": Quantity("κ", "", 1.0, 3),
    "w_rad": Quantity("w_rad", "m/s", 1.0, 3),
    "w_tan": Quantity("w_tan", "m/s", 1.0, 3),
    "speed_mean": Quantity("speed", "m/s", 1.0, 3),
    "xdot_td": Quantity("ẋ_TD", "m/s", 1.0, 3),
    "a1_td": Quantity("a1 at TD", "g·m²·rad", 1e3, 2),
    "a2_td": Quantity("a2 at TD", "g·m²·rad", 1e3, 2),
    "peak_tau_tail": Quantity("peak τ_tail", "N·m", 1.0, 3),
    "time": Quantity("time from TD", "s", 1.0, 3),
    "phase": Quantity("phase", "stance | flight", 1.0, 2),
}
"""Display scale and unit per quantity (keys are stride-table / series column names)."""


def axis_label(key: str) -> str:
    """``symbol (unit)`` for a known quantity, the key itself otherwise."""
    q = QUANTITIES.get(key)
    if q is None:
        return key
    return f"{q.symbol} ({q.unit})" if q.unit else q.symbol


def group_colour(group: str, index: int = 0) -> str:
    """A body's colour, or the ``index``-th extra colour for any other group label."""
    key = str(group).strip().lower().replace("_", "-").replace(" ", "-")
    if key in BODY_COLOURS:
        return BODY_COLOURS[key]
    return EXTRA_COLOURS[index % len(EXTRA_COLOURS)]


def group_label(group_by: str | None, value: Any, unit: str = "") -> str:
    """A row or legend label that names its variable: ``k_t = 10 N·m/rad``, not ``10.0``.

    Bodies, files and the single ``all`` group read as themselves; a ``gain_`` column reads as
    the gain's name; numbers drop trailing zeros (``10.0`` -> ``10``).
    """
    text = str(value)
    if not group_by or group_by in ("body", "file", "group") or text == "all":
        return text
    name = group_by[5:] if group_by.startswith("gain_") else group_by
    with contextlib.suppress(ValueError):
        text = f"{float(text):g}"
    return f"{name} = {text}" + (f" {unit}" if unit else "")


def ordered_groups(groups: Iterable[str]) -> list[str]:
    """Groups in the paper's order: bodies in :data:`BODY_ORDER`, then the rest sorted, numbers
    by value (``8`` before ``10``)."""
    rank = {b: i for i, b in enumerate(BODY_ORDER)}

    def key(g: Any) -> tuple[int, int, float, str]:
        try:
            return (rank.get(str(g), len(rank)), 0, float(str(g)), "")
        except ValueError:
            return (rank.get(str(g), len(rank)), 1, 0.0, str(g))

    return sorted(set(groups), key=key)


def group_colours(groups: Iterable[str]) -> dict[str, str]:
    """Colour per group for one report: bodies keep theirs, others take extras in order, so the
    same call on the same groups gives every figure of the report the same mapping."""
    out: dict[str, str] = {}
    k = 0
    for g in ordered_groups(groups):
        if str(g).lower() in BODY_COLOURS:
            out[g] = BODY_COLOURS[str(g).lower()]
        else:
            out[g] = EXTRA_COLOURS[k % len(EXTRA_COLOURS)]
            k += 1
    return out


def rc_params() -> dict[str, Any]:
    """Matplotlib rc settings shared by every figure (fonts, spines, PDF font embedding)."""
    return {
        "font.size": 8,
        "axes.titlesize": 8,
        "axes.labelsize": 8,
        "legend.fontsize": 7,
        "xtick.labelsize": 7,
        "ytick.labelsize": 7,
        "axes.spines.top": False,
        "axes.spines.right": False,
        "lines.linewidth": TEMPLATE_STYLE["data"]["linewidth"],
        "savefig.dpi": DPI,
        "pdf.fonttype": 42,
    }


def shared_legend(
    fig: Any,
    colours: dict[str, str],
    *,
    labels: dict[str, str] | None = None,
    template: bool = True,
    full_model: bool = False,
    extra: Iterable[tuple[Any, str]] = (),
    loc: str = "upper center",
    y: float = 1.0,
) -> Any:
    """One figure-level legend: a solid line per group, then the template (dashed) and full
    model (dotted) styles, placed above the axes so it overlaps no data."""
    from matplotlib.lines import Line2D

    handles: list[Any] = []
    names: list[str] = []
    for g, c in colours.items():
        handles.append(Line2D([], [], color=c, **TEMPLATE_STYLE["data"]))
        names.append((labels or {}).get(g, g))
    if template:
        handles.append(Line2D([], [], **TEMPLATE_STYLE["template"]))
        names.append("template")
    if full_model:
        handles.append(Line2D([], [], **TEMPLATE_STYLE["full_model"]))
        names.append("full model")
    for h, n in extra:
        handles.append(h)
        names.append(n)
    return fig.legend(
        handles,
        names,
        loc=loc,
        bbox_to_anchor=(0.5, y),
        ncol=min(len(handles), 6),
        frameon=False,
    )
