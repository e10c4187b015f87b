"""What every experiment shares: the per-recording job, the result, the claim table, the files.

:func:`analyze_recording` is the per-file job of every experiment, on the simulator's runs and on
the lab's logs alike: it loads the log, runs the lab's stride pipeline on it
(:func:`jerboa_lab.analysis.batch.analyze_telemetry`, with the strides resampled for averages)
and adds the few per-file quantities the experiments read that the stride table does not carry:
the tail's swing and the hip height at touchdown per stride, when the robot fell, and the
hanging-test estimate of i_b/i_t. It never raises for a bad file: the error comes back in
``Recording.error`` and the experiment names it.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "FALL_HEIGHT_M",
    "FALL_PITCH_RAD",
    "ClaimRow",
    "ExperimentResult",
    "Recording",
    "analyze_recording",
    "recording_job",
    "write_outputs",
    "figure_style",
    "markdown_table",
    "output_paths",
]

FALL_PITCH_RAD = math.pi / 3
"""A body pitched past 60 degrees has fallen (the simulator's own criterion, docs/sim2d.md)."""
FALL_HEIGHT_M = 0.045
"""A hip lower than this above the ground is lying on it (the simulator's criterion)."""
SESSION_PREFIX = "jerboa.session."


def recording_job(profile: str | None = None, t_max: float = 1.0) -> Any:
    """The stride job of every experiment: kinematic events, strides resampled on a 2 ms time
    grid up to ``t_max`` seconds from touchdown (the composition figure's averages)."""
    from jerboa_lab.analysis.batch import StrideJob

    return StrideJob(profile, "kinematic", False, "time", int(round(t_max / 0.002)) + 1, t_max)


@dataclass
class Recording:
    """One analysed log: its stride table, resampled strides, metadata and per-file figures."""

    path: str
    table: Any = None  # pandas DataFrame: the stride table + tail_swing_rad, z_td_m
    samples: Any = None  # StrideSamples (valid strides on the time grid)
    meta: dict[str, str] = field(default_factory=dict)  # jerboa.session.* without the prefix
    duration_s: float = 0.0
    fell_at_s: float = math.nan  # first time the body pitched past 60 deg or the hip lay down
    strides_before_fall: int = 0  # complete strides before fell_at_s (all of them if no fall)
    hang: dict[str, float] = field(default_factory=dict)  # i_b/i_t estimate and its properties
    series: dict[str, Any] = field(default_factory=dict)  # t_s, phi1_rad, phi2_rad (no strides)
    error: str = ""
    warnings: list[str] = field(default_factory=list)

    @property
    def n_strides(self) -> int:
        return 0 if self.table is None else len(self.table)

    @property
    def fell(self) -> bool:
        return bool(np.isfinite(self.fell_at_s))

    @property
    def body(self) -> str:
        """The body the recording declares (metadata), else its stride table's."""
        if self.meta.get("body"):
            return str(self.meta["body"])
        if self.table is not None and len(self.table) and "body" in self.table:
            return str(self.table["body"].iloc[0])
        return "unknown"

    def tail_mass_kg(self, default: float) -> float:
        """The tail mass the recording declares, else ``default`` (the profile's)."""
        try:
            return float(self.meta["tail_mass_kg"])
        except (KeyError, TypeError, ValueError):
            return float(default)

    def gain(self, name: str, default: float = math.nan) -> float:
        """The gain in force over the recording's strides (median), else its metadata's."""
        col = f"gain_{name}"
        if self.table is not None and col in self.table and len(self.table):
            v = self.table[col].to_numpy(float)
            if np.isfinite(v).any():
                return float(np.nanmedian(v))
        try:
            return float(json.loads(self.meta.get("gains", "{}")).get(name, default))
        except (TypeError, ValueError, AttributeError):
            return default


def _session(tel: Any) -> dict[str, str]:
    md = (getattr(tel.meta, "extra", {}) or {}).get("recording_metadata", {}) or {}
    return {
        str(k)[len(SESSION_PREFIX) :]: str(v)
        for k, v in md.items()
        if str(k).startswith(SESSION_PREFIX)
    }


def _fall_time(c: Mapping[str, np.ndarray]) -> float:
    t = np.asarray(c["t_s"], float)
    phi1, z = np.asarray(c["phi1_rad"], float), np.asarray(c["z_m"], float)
    with np.errstate(invalid="ignore"):
        bad = (np.abs(phi1) > FALL_PITCH_RAD) | (z < FALL_HEIGHT_M)
    if "valid" in c:
        bad &= np.asarray(c["valid"], bool)
    k = np.flatnonzero(bad)
    return float(t[k[0]]) if k.size else math.nan


def _stride_extras(c: Mapping[str, np.ndarray], table: Any) -> None:
    """Add ``tail_swing_rad`` (peak-to-peak tail angle over the stride) and ``z_td_m`` (hip
    height at touchdown) to the stride table, in place."""
    t = np.asarray(c["t_s"], float)
    phi2, z = np.asarray(c["phi2_rad"], float), np.asarray(c["z_m"], float)
    t_td, t_nx = table["t_td"].to_numpy(float), table["t_next_td"].to_numpy(float)
    swing = np.full(len(table), np.nan)
    i0 = np.searchsorted(t, t_td)
    i1 = np.searchsorted(t, np.where(np.isfinite(t_nx), t_nx, t_td))
    for k, (a, b) in enumerate(zip(i0.tolist(), i1.tolist(), strict=True)):
        if b - a >= 2:
            seg = phi2[a:b]
            if np.isfinite(seg).any():
                swing[k] = float(np.nanmax(seg) - np.nanmin(seg))
    ok = np.isfinite(z)
    z_td = np.interp(t_td, t[ok], z[ok]) if ok.any() else np.full(len(table), np.nan)
    table["tail_swing_rad"] = swing
    table["z_td_m"] = z_td


def analyze_recording(path: str | Path, job: Any = None) -> Recording:
    """Load one log and run the lab's pipeline on it, plus the experiments' per-file figures.

    Errors come back in ``error`` (a batch goes on), as :func:`~jerboa_lab.analysis.batch.
    analyze_file` does.
    """
    import jerboa_lab
    from jerboa_lab.analysis.batch import analyze_telemetry
    from jerboa_lab.analysis.inertia import inertia_ratio_from_telemetry
    from jerboa_lab.errors import JerboaError

    job = job if job is not None else recording_job()
    name = str(path)
    try:
        tel = jerboa_lab.load(path, profile=job.profile)
        fr = analyze_telemetry(tel, job, name)
    except JerboaError as e:
        return Recording(name, error=str(e))
    except OSError as e:
        return Recording(name, error=f"{e.strerror or e}")
    c = tel.columns
    table = fr.table
    rec = Recording(name, table, fr.samples, _session(tel), float(tel.duration_s))
    rec.warnings = list(fr.warnings)
    if len(tel):
        rec.fell_at_s = _fall_time(c)
        if table is not None and len(table):
            _stride_extras(c, table)
            t_nx = table["t_next_td"].to_numpy(float)
            rec.strides_before_fall = int(
                np.sum(t_nx <= rec.fell_at_s) if rec.fell else np.isfinite(t_nx).sum()
            )
        ratio, props = inertia_ratio_from_telemetry(tel)
        rec.hang = {"ratio": float(ratio), **{k: float(v) for k, v in props.items()}}
        if not rec.n_strides:  # a hanging test, perhaps: keep its angles (every 10 ms)
            rec.series = {k: np.asarray(c[k], float)[::5] for k in ("t_s", "phi1_rad", "phi2_rad")}
    return rec


# ----------------------------------------------------------------------------------- results


@dataclass(frozen=True)
class ClaimRow:
    """One line of an experiment's table: the paper's statement beside the measured one."""

    experiment: str
    quantity: str
    paper: str
    measured: str
    agrees: str  # "yes", "no", "partly" or "n/a"
    note: str = ""


@dataclass
class ExperimentResult:
    """An experiment's figure, the numbers it draws (``data``), its claim rows and notes."""

    name: str
    title: str
    figure: Any  # matplotlib Figure
    rows: list[ClaimRow]
    data: dict[str, Any]
    caption: str = ""
    notes: list[str] = field(default_factory=list)
    sources: list[str] = field(default_factory=list)


def figure_style() -> dict[str, Any]:
    """The shared rc settings (:func:`jerboa_lab.analysis.style.rc_params`)."""
    from jerboa_lab.analysis.style import rc_params

    return rc_params()


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def markdown_table(rows: Sequence[ClaimRow]) -> str:
    head = ["quantity", "paper", "measured", "agrees", "note"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r.quantity, r.paper, r.measured, r.agrees, r.note]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines) + "\n"


def _jsonable(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, np.generic):
        return _jsonable(v.item())
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def output_paths(out_dir: str | Path, stem: str) -> list[Path]:
    """Every file :func:`write_outputs` writes for ``stem`` in ``out_dir``."""
    d = Path(out_dir)
    return [d / f"{stem}{s}" for s in (".png", ".pdf", ".html", ".csv", ".md", ".json")]


def write_outputs(result: ExperimentResult, out_dir: str | Path, *, dpi: int = 200) -> list[Path]:
    """Write the figure (PNG at ``dpi``, PDF), an HTML page (figure, table, notes), the claim
    table (CSV, markdown) and the figure's numbers (JSON) as ``out_dir/NAME.*``."""
    import matplotlib.pyplot as plt
    import pandas as pd

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    png, pdf, page, csv, md, js = output_paths(d, result.name)
    fig = result.figure
    try:
        fig.savefig(png, dpi=dpi, bbox_inches="tight")  # dpi passed here: rc_context ends early
        fig.savefig(pdf, bbox_inches="tight")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=min(dpi, 150), bbox_inches="tight")
    finally:
        plt.close(fig)
    table = pd.DataFrame([r.__dict__ for r in result.rows])
    table.to_csv(csv, index=False)
    md.write_text(f"# {result.title}\n\n{markdown_table(result.rows)}", encoding="utf-8")
    js.write_text(json.dumps(_jsonable(result.data), indent=1) + "\n", encoding="utf-8")
    img = base64.b64encode(buf.getvalue()).decode()
    rows = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in r.__dict__.values()) + "</tr>"
        for r in result.rows
    )
    head = "".join(f"<th>{html.escape(k)}</th>" for k in ClaimRow.__dataclass_fields__)
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in result.notes)
    srcs = "".join(f"<li>{html.escape(s)}</li>" for s in result.sources[:50])
    more = len(result.sources) - 50
    if more > 0:
        srcs += f"<li>... and {more} more</li>"
    page.write_text(
        f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{html.escape(result.title)}</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}}
table{{border-collapse:collapse;font-size:13px;width:100%;table-layout:fixed}}
td,th{{border:1px solid #ccc;padding:3px 6px;text-align:left;vertical-align:top;
overflow-wrap:anywhere}}img{{max-width:100%}}</style></head><body>
<h1>{html.escape(result.title)}</h1>
<p>{html.escape(result.caption)}</p>
<img alt="{html.escape(result.name)} figure" src="data:image/png;base64,{img}">
<h2>The paper beside the measurement</h2>
<table><tr>{head}</tr>{rows}</table>
{"<h2>Notes</h2><ul>" + notes + "</ul>" if notes else ""}
<h2>Recordings</h2><ul>{srcs}</ul>
</body></html>
""",
        encoding="utf-8",
    )
    return [png, pdf, page, csv, md, js]


# ----------------------------------------------------------------------------------- helpers


def stacked(recordings: Sequence[Recording]) -> Any:
    """Every recording's stride table stacked (with a ``recording`` index column)."""
    import pandas as pd

    parts = []
    for i, r in enumerate(recordings):
        if r.table is not None and len(r.table):
            t = r.table.copy()
            t["recording"] = i
            parts.append(t)
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def mean_range(v: Sequence[float] | np.ndarray, unit: str = "", digits: int = 1) -> str:
    """``mean (min-max), n = N`` of the finite values."""
    a = np.asarray(v, float)
    a = a[np.isfinite(a)]
    if not a.size:
        return "no data"
    u = f" {unit}" if unit else ""
    return (
        f"{a.mean():.{digits}f}{u} (range {a.min():.{digits}f}-{a.max():.{digits}f}, n = {a.size})"
    )
