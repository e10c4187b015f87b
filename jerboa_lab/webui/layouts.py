"""Plot layouts: the charts a user built in the Plots tab, as a JSON file they can share.

A layout names its charts and what each one draws. A series is named by its column:
a telemetry column as is (``z_m``, see :data:`jerboa_lab.model.telemetry.COLUMNS`) or a
stride-table column with the ``stride:`` prefix (``stride:kappa``, see
:data:`jerboa_lab.model.strides.STRIDE_COLUMNS`); the two tables share a few names (``body``,
the ``gain_*`` columns), so the prefix says which one is meant. A chart's ``x`` is ``"time"``
(the series against time, the newest ``window_s``) or a column (an XY chart, e.g. a phase
plane ``z_m`` against ``zdot_mps``; x and y from the same table)::

    {"format": "jerboa-lab/plot-layout", "version": 1, "name": "phase planes",
     "charts": [{"title": "vertical phase plane", "x": "z_m", "y": ["zdot_mps"]},
                {"title": "leg", "x": "time", "y": ["theta1_rad", "stride:beta_td"],
                 "window_s": 10}]}

Loading validates everything and refuses what it cannot draw with the reason (a typed
:class:`LayoutError` naming the file, the key and the problem): unknown columns (with the
nearest known names), label columns that are not numbers, XY charts mixing the two tables.
No viser here: the rules are testable alone.
"""

from __future__ import annotations

import difflib
import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jerboa_lab.errors import ConfigError, OutputExistsError
from jerboa_lab.model.strides import STRIDE_COLUMNS
from jerboa_lab.model.telemetry import COLUMN_BY_NAME

FORMAT = "jerboa-lab/plot-layout"
VERSION = 1
TIME = "time"
STRIDE_PREFIX = "stride:"
MAX_CHARTS = 12
MAX_SERIES = 8
MAX_WINDOW_S = 120.0
DEFAULT_WINDOW_S = 5.0
MAX_FILE_BYTES = 256_000
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9 _.\-]{0,63}")

TELEMETRY_PLOTTABLE: tuple[str, ...] = tuple(n for n in COLUMN_BY_NAME if n != "t_s")
"""Telemetry columns a chart can draw (all but the time base itself)."""
STRIDE_LABELS = frozenset({"file", "body", "reason"})
"""Stride-table columns that hold text, not numbers: nothing to plot."""
STRIDE_PLOTTABLE: tuple[str, ...] = tuple(n for n in STRIDE_COLUMNS if n not in STRIDE_LABELS)


class LayoutError(ConfigError):
    """A layout file (or a chart built in the page) cannot be drawn; the message says why."""


def column_options() -> list[str]:
    """Every series name a chart accepts, telemetry first: what the page's pickers offer."""
    return [*TELEMETRY_PLOTTABLE, *(STRIDE_PREFIX + c for c in STRIDE_PLOTTABLE)]


def table_of(ref: str) -> str:
    """``"strides"`` for a ``stride:`` series, ``"telemetry"`` otherwise."""
    return "strides" if ref.startswith(STRIDE_PREFIX) else "telemetry"


def column_of(ref: str) -> str:
    """The column name inside its table (``stride:kappa`` -> ``kappa``)."""
    return ref.removeprefix(STRIDE_PREFIX)


def check_column(ref: Any) -> str:
    """``ref`` if a chart can draw it; raises :class:`LayoutError` with the reason otherwise."""
    if not isinstance(ref, str) or not ref.strip():
        raise LayoutError(f"a series must be a column name, not {ref!r}")
    ref = ref.strip()
    if ref.startswith(STRIDE_PREFIX):
        col = column_of(ref)
        if col in STRIDE_LABELS:
            raise LayoutError(f"{ref!r} is a text column of the stride table, not a number")
        if col not in STRIDE_COLUMNS:
            near = difflib.get_close_matches(col, STRIDE_PLOTTABLE, n=3)
            hint = f"; did you mean {', '.join(STRIDE_PREFIX + n for n in near)}?" if near else ""
            raise LayoutError(
                f"unknown stride-table column {col!r} (docs/strides.md lists them){hint}"
            )
        return ref
    if ref == "t_s":
        raise LayoutError("'t_s' is the time base: use x = \"time\" for a chart against time")
    if ref not in COLUMN_BY_NAME:
        near = difflib.get_close_matches(ref, TELEMETRY_PLOTTABLE, n=3)
        stride = f"; the stride table has {STRIDE_PREFIX}{ref}" if ref in STRIDE_COLUMNS else ""
        hint = f"; did you mean {', '.join(near)}?" if near else ""
        raise LayoutError(
            f"unknown telemetry column {ref!r} (docs/telemetry.md lists them){stride}{hint}"
        )
    return ref


@dataclass(frozen=True)
class ChartSpec:
    """One chart: ``y`` series against ``x`` (``"time"`` or a column of the same table)."""

    title: str
    x: str
    y: tuple[str, ...]
    window_s: float = DEFAULT_WINDOW_S

    @property
    def xy(self) -> bool:
        return self.x != TIME

    def to_dict(self) -> dict[str, Any]:
        return {"title": self.title, "x": self.x, "y": list(self.y), "window_s": self.window_s}


def make_chart(
    x: str, y: Sequence[str], title: str | None = None, window_s: float = DEFAULT_WINDOW_S
) -> ChartSpec:
    """A checked chart (raises :class:`LayoutError` with the reason)."""
    if not y:
        raise LayoutError("a chart needs at least one series")
    if len(y) > MAX_SERIES:
        raise LayoutError(f"a chart holds at most {MAX_SERIES} series, not {len(y)}")
    ys = tuple(check_column(r) for r in y)
    if len(set(ys)) != len(ys):
        raise LayoutError("a series appears twice in the chart")
    x = TIME if x == TIME else check_column(x)
    if x != TIME:
        bad = [r for r in ys if table_of(r) != table_of(x)]
        if bad:
            raise LayoutError(
                f"an XY chart pairs samples of one table: x {x!r} is a {table_of(x)} column, "
                f"{bad[0]!r} a {table_of(bad[0])} one"
            )
    try:
        w = float(window_s)
    except (TypeError, ValueError):
        raise LayoutError(f"window_s must be a number of seconds, not {window_s!r}") from None
    if not 0.1 <= w <= MAX_WINDOW_S:
        raise LayoutError(f"window_s {w:g} s is outside [0.1, {MAX_WINDOW_S:g}] s")
    if title is None or not str(title).strip():
        title = " · ".join(ys) + ("" if x == TIME else f" vs {x}")
    return ChartSpec(str(title).strip()[:120], x, ys, w)


@dataclass(frozen=True)
class Layout:
    """A named set of charts."""

    name: str
    charts: tuple[ChartSpec, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "name": self.name,
            "charts": [c.to_dict() for c in self.charts],
        }


def check_name(name: Any) -> str:
    """A layout name usable as a file name: letters, digits, blanks, ``_ . -``, <= 64."""
    text = str(name).strip() if isinstance(name, str) else ""
    if not _NAME.fullmatch(text) or text.endswith("."):
        raise LayoutError(
            f"layout name {name!r}: use 1-64 letters, digits, blanks, '_', '.' or '-' "
            "(starting with a letter or digit)"
        )
    return text


def layout_from_dict(data: Any, source: str = "layout") -> Layout:
    """Validate a parsed layout document; :class:`LayoutError` says where and what is wrong."""
    if not isinstance(data, Mapping):
        raise LayoutError(f"{source}: a layout is a JSON object, not {type(data).__name__}")
    if data.get("format") != FORMAT:
        raise LayoutError(f"{source}: format: expected {FORMAT!r}, found {data.get('format')!r}")
    if data.get("version") != VERSION:
        raise LayoutError(
            f"{source}: version: this Jerboa Lab reads version {VERSION}, "
            f"found {data.get('version')!r}"
        )
    try:
        name = check_name(data.get("name"))
    except LayoutError as e:
        raise LayoutError(f"{source}: name: {e}") from None
    charts = data.get("charts")
    if not isinstance(charts, list):
        raise LayoutError(f"{source}: charts: expected a list of charts")
    if len(charts) > MAX_CHARTS:
        raise LayoutError(f"{source}: charts: at most {MAX_CHARTS}, found {len(charts)}")
    out = []
    for i, c in enumerate(charts):
        where = f"{source}: charts[{i}]"
        if not isinstance(c, Mapping):
            raise LayoutError(f"{where}: a chart is an object with x and y")
        unknown = set(c) - {"title", "x", "y", "window_s"}
        if unknown:
            raise LayoutError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
        y = c.get("y")
        if not isinstance(y, list):
            raise LayoutError(f"{where}.y: expected a list of column names")
        x = c.get("x", TIME)
        try:
            out.append(make_chart(x, y, c.get("title"), c.get("window_s", DEFAULT_WINDOW_S)))
        except LayoutError as e:
            raise LayoutError(f"{where}: {e}") from None
    return Layout(name, tuple(out))


# ------------------------------------------------------------------------------------- files
def default_layouts_dir() -> Path:
    """``$XDG_CONFIG_HOME/jerboa-lab/layouts`` (``~/.config/jerboa-lab/layouts`` by default)."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "jerboa-lab" / "layouts"


def layout_path(folder: str | Path, name: str) -> Path:
    """The file of the layout called ``name`` in ``folder``."""
    return Path(folder).expanduser() / f"{check_name(name)}.json"


def load_layout(path: str | Path) -> Layout:
    """Read and validate a layout file (raises :class:`LayoutError` naming the file)."""
    p = Path(path).expanduser()
    try:
        size = p.stat().st_size
    except OSError as e:
        raise LayoutError(f"{p}: cannot read the layout: {e.strerror or e}") from None
    if size > MAX_FILE_BYTES:
        raise LayoutError(f"{p}: {size} bytes is too large for a layout ({MAX_FILE_BYTES} max)")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise LayoutError(f"{p}: cannot read the layout: {e}") from None
    except json.JSONDecodeError as e:
        raise LayoutError(f"{p}: not JSON: {e.msg} at line {e.lineno} column {e.colno}") from None
    return layout_from_dict(data, str(p))


def save_layout(layout: Layout, folder: str | Path, *, force: bool = False) -> Path:
    """Write ``layout`` as ``<folder>/<name>.json``; an existing file is replaced only with
    ``force`` (:class:`~jerboa_lab.errors.OutputExistsError` otherwise). Written to a temporary
    file first, so a reader never sees half a layout."""
    p = layout_path(folder, layout.name)
    if p.exists() and not force:
        raise OutputExistsError(p, "tick 'replace' to overwrite it, or choose another name")
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(layout.to_dict(), indent=2) + "\n", encoding="utf-8")
    tmp.replace(p)
    return p


def list_layouts(folder: str | Path) -> list[str]:
    """Names of the layout files in ``folder`` (sorted; none if it does not exist)."""
    d = Path(folder).expanduser()
    if not d.is_dir():
        return []
    return sorted(p.stem for p in d.glob("*.json") if _NAME.fullmatch(p.stem))
