"""Compare and Simulate: recordings (and simulated bodies) grouped, as the composition figure.

Each loaded recording becomes an :class:`Entry` (telemetry + the analysis' stride table + labels).
Entries are grouped by body, tail mass, file or a gain; the composition has one interactive
chart per template (vertical χ, fore-aft leg angle, pitch a1, shape a2), mean ± std of the last
``n_strides`` valid strides of each entry aligned at touchdown, stance shaded, the template
prediction in black, drawn by the browser at the panel's width (a picture scaled down to the
panel was unreadable). Under it: a summary table per group, the invalid strides with the reason
in words, and the return-map verdicts as a table, each narrow enough for the panel.

The Simulate panel runs the headless simulator in a child process (so a long run can be
cancelled by terminating it) and adds the result as an entry, converted through the same bus
frames -> telemetry -> analysis path as a recording.
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.analysis.style import group_colours
from jerboa_lab.model.frames import Body
from jerboa_lab.model.profile import Profile

log = logging.getLogger(__name__)

GROUP_BY = ("body", "tail mass", "file", "gain k_t", "gain k_p", "gain xdot_star")
N_GRID = 120
SIM_SPEED_ESTIMATE = 3.0  # simulated seconds per wall second, for the progress estimate
STRIDE_S_ESTIMATE = 0.3
N_LAST_STRIDES = 5  # per run, in the composition
PANEL_WIDTH_PX = 780
PRIMARY_WIDTH_PX = 880  # compare-only: floating over the 3-D view, fits a 1280 px window
PRIMARY_HEIGHT_PX = 700


@dataclass
class Entry:
    """One recording or simulated run, analysed."""

    label: str
    tel: Any
    table: Any
    series: dict[str, np.ndarray]
    td_t: np.ndarray
    body: str = "unknown"
    tail_mass_kg: float = math.nan
    gains: dict[str, float] = field(default_factory=dict)
    source: str = "file"  # or "sim"
    events: str = "kinematic"  # what defined TD/LO: the kinematics (as the CLI) or the robot


def entry_from_telemetry(
    tel: Any,
    profile: Profile,
    label: str,
    *,
    body: str | None = None,
    tail_mass_kg: float | None = None,
    source: str = "file",
    events: str = "kinematic",
) -> Entry:
    """Analyse a telemetry table into an entry (labels from the session metadata if not given).

    ``events`` is the CLI's default, the kinematic events (toe height, leg force), so Compare
    and ``jerboa-lab strides`` give the same kappa; "robot" uses the robot's reported mode.
    """
    from jerboa_lab.analysis.strides import analyze
    from jerboa_lab.webui.template_panel import gains_in_force

    sa = analyze(tel, profile, events=events)
    extra = getattr(tel.meta, "extra", {}) or {}
    if body is None:
        body = str(extra.get("body") or _body_from_column(tel))
    if tail_mass_kg is None:
        try:
            tail_mass_kg = float(extra.get("tail_mass_kg", profile.robot.tail_mass_kg))
        except (TypeError, ValueError):
            tail_mass_kg = profile.robot.tail_mass_kg
    return Entry(label, tel, sa.table, sa.series, np.asarray(sa.events.td["t"]), body,
                 tail_mass_kg, gains_in_force(tel, profile), source, events)  # fmt: skip


def _body_from_column(tel: Any) -> str:
    col = tel.columns.get("body")
    if col is None or not len(col):
        return "unknown"
    vals = col[col >= 0]
    if not vals.size:
        return "unknown"
    return Body(int(np.bincount(vals).argmax())).label


def group_key(e: Entry, by: str) -> str:
    if by == "body":
        return e.body
    if by == "tail mass":
        return f"tail {e.tail_mass_kg * 1000:.0f} g"
    if by == "file":
        return e.label
    if by.startswith("gain "):
        g = by.removeprefix("gain ")
        return f"{g} = {e.gains.get(g, math.nan):.3g}"
    raise ValueError(f"cannot group by {by!r}; choose one of {', '.join(GROUP_BY)}")


def groups_of(entries: Sequence[Entry], by: str) -> dict[str, list[Entry]]:
    out: dict[str, list[Entry]] = {}
    for e in entries:
        out.setdefault(group_key(e, by), []).append(e)
    return out


# ------------------------------------------------------------------------------ composition
@dataclass
class GroupComposition:
    """Mean ± std per template column of one group, on a common time-from-TD grid."""

    t: np.ndarray
    mean: dict[str, np.ndarray]
    std: dict[str, np.ndarray]
    stance_s: float
    n_strides: int
    prediction: dict[str, np.ndarray]


COLUMNS = (
    ("chi_m", "vertical: χ (m)"),
    ("theta_s_rad", "fore-aft: θ1+φ1 (rad)"),
    ("a1", "pitch: a1"),
    ("a2", "shape: a2"),
)


def _strides(e: Entry, n: int) -> list[int]:
    tab = e.table
    if tab is None or not len(tab):
        return []
    ok = tab["valid"].to_numpy(bool) & np.isfinite(tab["t_next_td"].to_numpy(float))
    return [int(i) for i in np.flatnonzero(ok)[-n:]]


def composition(
    entries: Sequence[Entry], profile: Profile, n_strides: int = 5
) -> GroupComposition | None:
    """Aligned-at-TD averages of the last ``n_strides`` valid strides of each entry."""
    picks = [(e, i) for e in entries for i in _strides(e, n_strides)]
    if not picks:
        return None
    from jerboa_lab.analysis.averages import resample_strides

    durations = [float(e.table["t_next_td"].iloc[i] - e.table["t_td"].iloc[i]) for e, i in picks]
    stance = float(np.mean([float(e.table["stance_s"].iloc[i]) for e, i in picks]))
    t_max = float(np.mean(durations))
    grid = np.linspace(0.0, t_max, N_GRID)
    per_key: dict[str, list[np.ndarray]] = {k: [] for k, _ in COLUMNS}
    for e in entries:
        rows = _strides(e, n_strides)
        if not rows:
            continue
        tab = e.table.iloc[rows]
        # the analysis' resampling: seconds from TD, NaN past each stride's own next TD
        _grid, data = resample_strides(
            e.tel.t,
            {k: e.series[k] for k, _ in COLUMNS},
            tab["t_td"].to_numpy(float),
            tab["t_lo"].to_numpy(float),
            tab["t_next_td"].to_numpy(float),
            align="time",
            n=N_GRID,
            t_max=t_max,
        )
        for k in per_key:
            per_key[k].append(data[k])
    mean, std = {}, {}
    import warnings

    for k, parts in per_key.items():
        m = np.vstack(parts)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean[k] = np.nanmean(m, axis=0)
            std[k] = np.nanstd(m, axis=0)
    return GroupComposition(
        grid, mean, std, stance, len(picks), _prediction(entries, picks, grid, stance, profile)
    )


def _prediction(
    entries: Sequence[Entry], picks: list, grid: np.ndarray, stance: float, profile: Profile
) -> dict[str, np.ndarray]:
    """Template predictions: the loaded vertical template's stance (gravity, damper, force-zero
    liftoff; docs/fidelity.md) from the mean TD rate, a linear leg sweep through stance
    (θ̈1 ≈ 0), and the attitude targets a = 0."""
    from jerboa_lab.templates.composition import LoadedVertical

    e0 = entries[0]
    pred: dict[str, np.ndarray] = {"a1": np.zeros_like(grid), "a2": np.zeros_like(grid)}
    w_rad = np.array([float(e.table["w_rad"].iloc[i]) for e, i in picks])
    chidot = float(-np.nanmean(w_rad))
    chi = np.full_like(grid, np.nan)
    try:
        vt = LoadedVertical.from_profile(profile, e0.gains)
        sr = vt.stance(chidot, n_samples=200)
        inside = grid <= sr.t_s[-1]
        chi[inside] = np.interp(grid[inside], sr.t_s, sr.chi_m)
    except Exception as ex:  # no cycle for these gains, or a bad TD rate
        log.debug("no vertical prediction: %s", ex)
    pred["chi_m"] = chi
    b_td = float(np.nanmean([float(e.table["beta_td"].iloc[i]) for e, i in picks]))
    b_lo = float(np.nanmean([float(e.table["beta_lo"].iloc[i]) for e, i in picks]))
    sweep = np.full_like(grid, np.nan)
    st = grid <= stance
    sweep[st] = b_td + (b_lo - b_td) * grid[st] / max(stance, 1e-6)
    pred["theta_s_rad"] = sweep
    return pred


CHART_ASPECT = 2.4  # width / height of each composition chart


def _rgba(hex_colour: str, alpha: float) -> str:
    r, g, b = (int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r},{g},{b},{alpha})"


def composition_chart(
    comps: Mapping[str, GroupComposition], key: str, title: str
) -> dict[str, Any] | None:
    """One template column of the composition as an interactive uPlot chart (the arguments of
    ``gui.add_uplot``): per group its mean and a ± std band, stance of the first group shaded,
    the template prediction in black. Drawn by the browser at the panel's width (never a
    scaled-down picture), with a cursor that reads the values. None without groups.

    The groups' grids (0 .. each group's mean stride) go onto one grid to the longest; a group
    is NaN past its own stride (drawn as nothing there).
    """
    if not comps:
        return None
    t_end = max(float(c.t[-1]) for c in comps.values())
    t = np.linspace(0.0, t_end, N_GRID)
    first = next(iter(comps.values()))
    data: list[np.ndarray] = [t, (t <= first.stance_s).astype(float)]
    series: list[dict[str, Any]] = [
        {"label": "t from TD (s)"},
        {"label": "stance", "stroke": "rgba(0,0,0,0)", "fill": "rgba(120,120,120,0.16)",
         "scale": "stance", "width": 0.0},
    ]  # fmt: skip
    bands: list[dict[str, Any]] = []

    def on_grid(c: GroupComposition, y: np.ndarray) -> np.ndarray:
        out = np.interp(t, c.t, y, left=np.nan, right=np.nan)
        out[t > float(c.t[-1]) + 1e-12] = np.nan
        return out

    # a body keeps its colour of the report and the experiments (analysis/style.py)
    colours = group_colours(comps)
    for label, c in comps.items():
        col = colours[label]
        m, sd = on_grid(c, c.mean[key]), on_grid(c, c.std[key])
        i = len(data)
        data += [m, m + sd, m - sd]
        series += [
            {"label": f"{label} (n={c.n_strides})", "stroke": col, "width": 1.5},
            {"label": "+σ", "stroke": _rgba(col, 0.35), "width": 0.5},
            {"label": "−σ", "stroke": _rgba(col, 0.35), "width": 0.5},
        ]
        bands.append({"series": (i + 1, i + 2), "fill": _rgba(col, 0.15)})
    data.append(on_grid(first, first.prediction[key]))
    series.append({"label": "template", "stroke": "#000000", "width": 1.0})
    return {
        "data": tuple(data),
        "series": tuple(series),
        "bands": tuple(bands),
        "title": title,
        "scales": {"x": {"time": False}, "stance": {"auto": False, "range": (0.0, 1.0)}},
        "aspect": CHART_ASPECT,
    }


def summary_markdown(groups: Mapping[str, Sequence[Entry]]) -> str:
    """One row per group: entries, valid strides, apex, κ, speed, stance and flight times, and
    the event source the strides were cut with."""
    head = (
        "| group | runs | valid strides | apex z (m) | κ | speed (m/s) | stance (s) | flight (s) "
        "| events |\n|---|---|---|---|---|---|---|---|---|"
    )
    rows = [head]
    for label, entries in groups.items():
        tabs = [e.table[e.table["valid"].astype(bool)] for e in entries if e.table is not None]
        if not tabs:
            rows.append(f"| {label} | {len(entries)} | 0 | | | | | | |")
            continue
        import pandas as pd

        t = pd.concat(tabs)

        def ms(c: str, fmt: str = "{:.3f}", t: Any = t) -> str:
            v = t[c].to_numpy(float)
            return (fmt + " ± " + fmt).format(np.nanmean(v), np.nanstd(v)) if len(v) else ""

        rows.append(
            f"| {label} | {len(entries)} | {len(t)} | {ms('apex_z')} | {ms('kappa')} | "
            f"{ms('speed_mean', '{:.2f}')} | {ms('stance_s')} | {ms('flight_s')} | "
            f"{'+'.join(sorted({e.events for e in entries}))} |"
        )
    return "\n".join(rows)


def verdicts_markdown(groups: Mapping[str, Sequence[Entry]], profile: Profile,
                      n_boot: int = 300, full_model: Any = None) -> str:  # fmt: skip
    """The CLI's verdict table (jerboa_lab.analysis.returnmaps) for the groups, as markdown:
    measured eigenvalues and interval, the template's prediction, the full model's (when
    ``full_model(table, profile) -> {body: {map: FullModelMap}}`` is given: the simulator's own
    return map, ``cli.simbridge.full_model_for_table``) and whether each agrees."""
    import pandas as pd

    from jerboa_lab.analysis.returnmaps import template_return_maps

    tabs = []
    full: dict[str, Any] = {}
    for label, entries in groups.items():
        mine = []
        for e in entries:
            if e.table is not None and len(e.table):
                t = e.table.copy()
                t["file"], t["group"] = e.label, label
                mine.append(t)
        tabs += mine
        if full_model is not None and mine:
            per_body = full_model(pd.concat(mine, ignore_index=True), profile)
            if len(per_body) == 1:  # a group of one body: its full model (else not one map)
                full[label] = next(iter(per_body.values()))
    if not tabs:
        return ""
    maps = template_return_maps(pd.concat(tabs, ignore_index=True), group_by="group",
                                profile=profile, n_boot=n_boot,
                                full_model=full or None)  # fmt: skip
    return verdicts_table(maps, full_model=full_model is not None)


def verdicts_table(maps: Mapping[str, Mapping[str, Any]], *, full_model: bool = False) -> str:
    """The CLI's verdicts (:func:`jerboa_lab.analysis.returnmaps.format_verdicts`: the same
    numbers) as a markdown table that fits the panel: one row per group and template, the
    reasons a prediction misses as notes under it, the full-model column only when asked."""
    from jerboa_lab.analysis.returnmaps import verdict_cells

    srcs = sorted({rm.events for res in maps.values() for rm in res.values() if rm.events})
    head = ["group", "map", "pairs", "measured eigenvalues", "spectral radius 95 % CI", "template"]
    head += ["full model"] if full_model else []
    head += ["agrees", "verdict"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    notes: list[str] = []
    for gname, res in maps.items():
        for name, rm in res.items():
            eig, ci_v, tmpl, full, agree, why = verdict_cells(rm)
            ci = "-" if ci_v is None else f"{ci_v[0]:.2f} – {ci_v[1]:.2f}"
            if rm.degenerate is None and not full_model:
                agree = agree.split("/")[0]
            cells = [gname, name, str(rm.n_pairs), eig, ci, tmpl]
            cells += [full] if full_model else []
            cells += [agree, rm.verdict]
            rows.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
            if why:
                notes.append(f"- {gname}, {name}: {why}")
    events = ", ".join(srcs) if srcs else "unknown"
    out = [f"**Return maps** (events: {events}, what defines touchdown and liftoff)", "", *rows]
    if notes:
        out += ["", "Why a prediction misses:", *notes]
    return "\n".join(out)


def invalid_strides_markdown(entries: Sequence[Entry], max_rows: int = 12) -> str:
    """The invalid strides of each run with the reason in words (the stride table's
    ``reason``): a count per run, then the strides themselves, newest last."""
    from jerboa_lab.webui.views import reason_text

    out = ["**Invalid strides** (left out of the figure and the statistics)", ""]
    rows: list[str] = []
    counts: list[str] = []
    for e in entries:
        tab = e.table
        if tab is None or not len(tab) or "valid" not in tab:
            continue
        bad = tab[~tab["valid"].astype(bool)]
        counts.append(f"- {e.label}: {len(bad)} of {len(tab)} strides invalid")
        for _, r in bad.iterrows():
            why = reason_text(r.get("reason", "")) or "invalid"
            rows.append(f"| {e.label} | {int(r['stride'])} | {float(r['t_td']):.2f} | {why} |")
    if not counts:
        return ""
    out += counts
    if rows:
        shown = rows[-max_rows:]
        out += ["", "| run | stride | TD at (s) | why |", "|---|---|---|---|", *shown]
        if len(rows) > len(shown):
            out += ["", f"*… and {len(rows) - len(shown)} more before these*"]
    return "\n".join(out)


# ------------------------------------------------------------------------------ simulation
@dataclass(frozen=True)
class SimRequest:
    """What the Simulate panel asks for."""

    body: str = "point-mass"
    n_strides: int = 10
    tail_mass_kg: float = 0.150
    leg_stiffness_npm: float | None = None  # None: the profile's leg
    damping_ratio: float | None = None
    com_offset_m: tuple[float, float] = (0.0, 0.0)
    gains: Mapping[str, float] = field(default_factory=dict)
    seed: int = 0

    def overrides(self, profile: Profile) -> dict[str, Any]:
        o: dict[str, Any] = {
            "tail_mass_kg": float(self.tail_mass_kg),
            "com_offset_m": tuple(self.com_offset_m),
        }
        if self.leg_stiffness_npm is not None:
            m = profile.robot.body_mass_kg + float(self.tail_mass_kg)
            o["leg_omega_radps"] = math.sqrt(float(self.leg_stiffness_npm) / m)
        if self.damping_ratio is not None:
            o["leg_damping_ratio"] = float(self.damping_ratio)
        return o

    @property
    def label(self) -> str:
        return f"sim {self.body} tail {self.tail_mass_kg * 1000:.0f} g"


def _child(runner: Any, req: SimRequest, profile_path: str, q: Any) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's; it ends this job
    try:
        from jerboa_lab.model.profile import load_profile

        q.put(("ok", runner(req, load_profile(profile_path))))
    except Exception as e:  # sent back as a message for the panel
        q.put(("error", f"{type(e).__name__}: {e}"))


class SimJob:
    """A cancellable simulation in a child process, with an estimated progress."""

    def __init__(self, req: SimRequest, profile: Profile, runner: Any) -> None:
        ctx = mp.get_context("spawn")
        self.req = req
        self.q = ctx.Queue()
        self.proc = ctx.Process(
            target=_child, args=(runner, req, str(profile.path), self.q), daemon=True
        )
        self.t0 = time.monotonic()
        self.expected_s = 1.5 + req.n_strides * STRIDE_S_ESTIMATE / SIM_SPEED_ESTIMATE
        self.proc.start()
        self.result: Any = None
        self.error: str | None = None
        self.cancelled = False

    def progress(self) -> float:
        """0..1, estimated from the elapsed time (the simulator reports no progress itself)."""
        return min(0.95, (time.monotonic() - self.t0) / self.expected_s)

    def poll(self) -> bool:
        """True when finished (result, error or cancelled)."""
        if self.cancelled:
            return True
        try:
            status, value = self.q.get_nowait()
        except Exception:
            if not self.proc.is_alive() and self.q.empty():
                self.error = self.error or "the simulation process ended without a result"
                return True
            return False
        if status == "ok":
            self.result = value
        else:
            self.error = str(value)
        return True

    def cancel(self) -> None:
        self.cancelled = True
        if self.proc.is_alive():
            self.proc.terminate()
        self.proc.join(timeout=2.0)


# ------------------------------------------------------------------------------ the view
class CompareView:
    """The Compare and Simulate tabs (shared views; actions need a trusted, unlocked browser)."""

    def __init__(
        self,
        app: Any,
        profile: Profile,
        *,
        paths: Sequence[str | Path] = (),
        simulate: Any = None,
        full_model: Any = None,
        primary: bool = False,
    ) -> None:
        """``primary``: Compare is what the session is for (``dashboard --compare`` without
        live data or a replay): its panel takes the width the live panel would have."""
        self.app = app
        self._full_model = full_model  # (table, profile) -> {body: maps}, from the CLI; None: none
        self._full_cache: dict[tuple, Any] = {}
        self.profile = profile
        self.entries: list[Entry] = []
        self.job: SimJob | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        gui = app.web.viser.gui
        self.panel = gui.add_panel()
        self._tab = self.panel.add_tab("Compare")
        with self._tab:
            self.group_by = gui.add_dropdown("Group by", GROUP_BY, initial_value="body", order=1.0)
            self.group_by.on_update(lambda e: self._guarded(e, self.refresh))
            self.full_box = gui.add_checkbox(
                "Full-model column",
                False,
                disabled=full_model is None,
                order=2.0,
                hint="the simulator's own return map in the verdict table (kick experiments: a "
                "few seconds per body, then cached), as `strides --full-model`",
            )
            self.full_box.on_update(lambda e: self._guarded(e, self.refresh))
            self.upload = gui.add_upload_button("Add recording (.mcap)", order=3.0)
            self.upload.on_upload(self._on_upload)
            self.clear = gui.add_button("Clear", order=4.0)
            self.clear.on_click(lambda e: self._guarded(e, self._clear))
            self.status_md = gui.add_markdown("*no recordings loaded*", order=10.0)
            self.figure_note = gui.add_markdown("", order=11.0)
            self.charts: list[Any] = []  # one uPlot per template column (order 12.x)
            self.summary_md = gui.add_markdown("", order=20.0)
            self.invalid_md = gui.add_markdown("", order=21.0)
            self.verdicts_md = gui.add_markdown("", order=22.0)
        self._runner = simulate  # (SimRequest, Profile) -> Telemetry, from the CLI; None: no panel
        if simulate is not None:
            with self.panel.add_tab("Simulate"):
                self.sim_body = gui.add_dropdown("Body", ("point-mass", "vertical", "planar"))
                self.sim_n = gui.add_number("Strides", 10, min=1, max=200, step=1)
                self.sim_tail = gui.add_number(
                    "Tail mass (kg)", profile.robot.tail_mass_kg, min=0.02, max=0.5, step=0.005
                )
                m = profile.robot.total_mass_kg
                self.sim_k = gui.add_number(
                    "Leg stiffness (N/m)",
                    round(profile.leg.stiffness(m), 1),
                    min=200.0,
                    max=20000.0,
                    step=10.0,
                )
                self.sim_zeta = gui.add_number(
                    "Leg damping ratio", profile.leg.damping_ratio, min=0.0, max=1.0, step=0.01
                )
                self.sim_com = gui.add_vector2(
                    "CoM offset (m, fwd/up)", tuple(profile.robot.com_offset_m), step=0.001
                )
                self.sim_gains = {
                    g: gui.add_number(
                        f"sim {g}",
                        spec.default,
                        min=spec.min,
                        max=spec.max,
                        # a fixed gain (min == max) is shown, not editable
                        step=(spec.max - spec.min) / 100 or max(abs(spec.default) / 100, 1e-6),
                        disabled=spec.max <= spec.min,
                    )
                    for g, spec in profile.gains.items()
                    if g != "leap"
                }
                self.sim_run = gui.add_button("Run simulation", color="blue")
                self.sim_run.on_click(lambda e: self._guarded(e, self._start_sim))
                self.sim_cancel = gui.add_button("Cancel", disabled=True)
                self.sim_cancel.on_click(lambda e: self._guarded(e, self._cancel_sim))
                self.sim_progress = gui.add_progress_bar(0.0, visible=False)
                self.sim_md = gui.add_markdown("")
        if primary:
            # Over the (empty) 3-D view: viser keeps a second panel docked on one edge at its
            # default 300 px, where a chart or a table of nine columns cannot be read.
            self.panel.float(x=8, y=8, width=PRIMARY_WIDTH_PX, height=PRIMARY_HEIGHT_PX)
        else:
            self.panel.dock_right()
            self.panel.set_width(PANEL_WIDTH_PX)
        if not paths:
            self.panel.minimize()
        if paths:
            threading.Thread(target=self._load_paths, args=(list(paths),), daemon=True).start()
        self._thread = threading.Thread(target=self._watch, name="jerboa-compare", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ permission
    def allowed(self, client_id: int) -> bool:
        """Trusted origin, and the control token when this session has controls."""
        if not self.app.web.guard.is_trusted(client_id):
            return False
        if self.app.control is None:
            return True
        s = self.app.sessions.get(client_id)
        return s is not None and s.unlocked

    def _guarded(self, event: Any, fn: Any) -> None:
        if not self.allowed(event.client_id):
            self.status_md.content = "Refused: unlock with the control token first."
            return
        fn()

    # ------------------------------------------------------------------ loading
    def add_entry(self, e: Entry) -> None:
        with self._lock:
            self.entries.append(e)
        self.refresh()

    def _load_paths(self, paths: list[str | Path]) -> None:
        from jerboa_lab.webui.replay import load_recording_telemetry

        for k, p in enumerate(paths):
            self.status_md.content = f"loading {Path(p).name} ({k + 1}/{len(paths)})…"
            try:
                tel, _rec = load_recording_telemetry(p, self.profile)
                self.add_entry(entry_from_telemetry(tel, self.profile, Path(p).name))
            except Exception as e:
                self.status_md.content = f"could not load {p}: {e}"
                log.warning("compare: %s: %s", p, e)

    def _on_upload(self, event: Any) -> None:
        if not self.allowed(event.client_id):
            self.status_md.content = "Refused: unlock with the control token first."
            return
        f = self.upload.value
        import tempfile

        with tempfile.NamedTemporaryFile(suffix=".mcap", delete=False) as tmp:
            tmp.write(f.content)
        threading.Thread(target=self._load_paths, args=([tmp.name],), daemon=True).start()

    def _clear(self) -> None:
        with self._lock:
            self.entries.clear()
        self.refresh()

    # ------------------------------------------------------------------ drawing
    def refresh(self) -> None:
        with self._lock:
            entries = list(self.entries)
        if not entries:
            self.status_md.content = "*no recordings loaded*"
            self._set_charts({})
            self.summary_md.content = self.invalid_md.content = self.verdicts_md.content = ""
            return
        groups = groups_of(entries, self.group_by.value)
        comps = {}
        for label, es in groups.items():
            c = composition(es, self.profile, N_LAST_STRIDES)
            if c is not None:
                comps[label] = c
        self._set_charts(comps)
        self.summary_md.content = summary_markdown(groups)
        self.invalid_md.content = invalid_strides_markdown(entries)
        self.verdicts_md.content = verdicts_markdown(
            groups,
            self.profile,
            full_model=self._cached_full_model if self.full_box.value else None,
        )
        self.status_md.content = f"{len(entries)} runs in {len(groups)} groups: " + ", ".join(
            groups
        )

    def _set_charts(self, comps: Mapping[str, GroupComposition]) -> None:
        """Replace the composition charts (their series depend on the groups)."""
        for h in self.charts:
            h.remove()
        self.charts = []
        if not comps:
            self.figure_note.content = ""
            return
        self.figure_note.content = (
            f"**Composition**: mean ± std of the last {N_LAST_STRIDES} valid strides of each run, "
            "aligned at touchdown; stance shaded; black: the template's prediction. Drag to "
            "zoom, double-click to reset; the corner button opens a chart full-size."
        )
        from jerboa_lab.webui.timeline import push_uplot

        gui = self.app.web.viser.gui
        with self._tab:
            for j, (key, title) in enumerate(COLUMNS):
                chart = composition_chart(comps, key, title)
                if chart is None:
                    continue
                h = gui.add_uplot(
                    tuple(np.zeros(2) for _ in chart["data"]),
                    chart["series"],
                    title=chart["title"],
                    bands=chart["bands"],
                    scales=chart["scales"],
                    aspect=chart["aspect"],
                    legend={"show": True},
                    order=12.0 + 0.1 * j,
                )
                push_uplot(h, chart["data"])  # NaN (past a stride's end) as null: no line there
                self.charts.append(h)

    def _cached_full_model(self, table: Any, profile: Profile) -> Any:
        """The full model of a group, once per (body, gains in force): it runs the simulator."""
        gains = sorted((c, round(float(np.nanmedian(table[c])), 6)) for c in table.columns
                       if c.startswith("gain_") and np.isfinite(table[c].to_numpy(float)).any())  # fmt: skip
        key = (tuple(sorted(map(str, table["body"].unique()))) if "body" in table else (), *gains)
        if key not in self._full_cache:
            self.status_md.content = "running the full model (kick experiments on the sim)…"
            self._full_cache[key] = self._full_model(table, profile)
        return self._full_cache[key]

    # ------------------------------------------------------------------ simulate
    def _request(self) -> SimRequest:
        com = tuple(float(v) for v in self.sim_com.value)
        return SimRequest(
            body=str(self.sim_body.value),
            n_strides=int(self.sim_n.value),
            tail_mass_kg=float(self.sim_tail.value),
            leg_stiffness_npm=float(self.sim_k.value),
            damping_ratio=float(self.sim_zeta.value),
            com_offset_m=(com[0], com[1]),
            gains={g: float(h.value) for g, h in self.sim_gains.items()},
        )

    def _start_sim(self) -> None:
        if self.job is not None:
            self.sim_md.content = "a simulation is already running"
            return
        req = self._request()
        self.job = SimJob(req, self.profile, self._runner)
        self.sim_cancel.disabled = False
        self.sim_run.disabled = True
        self.sim_progress.visible = True
        self.sim_md.content = f"running {req.label}, {req.n_strides} strides…"

    def _cancel_sim(self) -> None:
        if self.job is not None:
            self.job.cancel()

    def _watch(self) -> None:
        while not self._stop.wait(0.2):
            job = self.job
            if job is None:
                continue
            try:
                if not job.poll():
                    self.sim_progress.value = 100.0 * job.progress()
                    continue
                self.job = None
                self.sim_progress.visible = False
                self.sim_cancel.disabled = True
                self.sim_run.disabled = False
                if job.cancelled:
                    self.sim_md.content = "simulation cancelled"
                elif job.error:
                    self.sim_md.content = f"simulation failed: {job.error}"
                else:
                    self.add_entry(
                        entry_from_telemetry(job.result, self.profile, job.req.label, source="sim")
                    )
                    self.sim_md.content = f"added **{job.req.label}** to Compare"
            except Exception:
                log.exception("simulate panel")

    def stop(self) -> None:
        self._stop.set()
        if self.job is not None:
            self.job.cancel()
