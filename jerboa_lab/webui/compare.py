"""Compare and Simulate: recordings (and simulated bodies) grouped, as the composition figure.

Each loaded recording becomes an :class:`Entry` (telemetry + the analysis' stride table + labels).
Entries are grouped by body, tail mass, file or a gain; the composition figure has one column
per template (vertical χ, fore-aft leg angle, pitch a1, shape a2), mean ± std of the last
``n_strides`` valid strides of each entry aligned at touchdown, stance shaded, the template
prediction in black; a summary table per group sits under it.

The Simulate panel runs the headless simulator in a child process (so a long run can be
cancelled by terminating it) and adds the result as an entry, converted through the same bus
frames -> telemetry -> analysis path as a recording.
"""

from __future__ import annotations

import io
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

from jerboa_lab.model.frames import Body
from jerboa_lab.model.profile import Profile

log = logging.getLogger(__name__)

GROUP_BY = ("body", "tail mass", "file", "gain k_t", "gain k_p", "gain xdot_star")
N_GRID = 120
SIM_SPEED_ESTIMATE = 3.0  # simulated seconds per wall second, for the progress estimate
STRIDE_S_ESTIMATE = 0.3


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


def composition_figure(comps: Mapping[str, GroupComposition]) -> np.ndarray:
    """The interactive page's composition figure as an RGB image (one column per template)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 3.0), dpi=75, layout="constrained")
    axes = fig.subplots(1, len(COLUMNS))
    colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf"]
    for j, (key, title) in enumerate(COLUMNS):
        a = axes[j]
        for k, (label, c) in enumerate(comps.items()):
            col = colors[k % len(colors)]
            m, s = c.mean[key], c.std[key]
            a.plot(c.t, m, color=col, lw=1.2, label=f"{label} (n={c.n_strides})")
            a.fill_between(c.t, m - s, m + s, color=col, alpha=0.2, lw=0)
            if k == 0:
                a.axvspan(0.0, c.stance_s, color="0.85", zorder=0)
                a.plot(c.t, c.prediction[key], "k-", lw=1.0)
        a.set_title(title, fontsize=8)
        a.set_xlabel("t from TD (s)", fontsize=7)
        a.tick_params(labelsize=6)
    if comps:
        axes[0].legend(fontsize=6, loc="best")
    buf = io.BytesIO()
    fig.savefig(buf, format="raw", dpi=75)
    w, h = fig.canvas.get_width_height()
    return np.ascontiguousarray(np.frombuffer(buf.getvalue(), np.uint8).reshape(h, w, 4)[:, :, :3])


def summary_markdown(groups: Mapping[str, Sequence[Entry]]) -> str:
    """One row per group: entries, valid strides, apex, κ, speed, stance and flight times, and
    the event source the strides were cut with."""
    head = (
        "| group | files | strides | apex z (m) | κ | speed (m/s) | stance (s) | flight (s) "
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

    from jerboa_lab.analysis.returnmaps import format_verdicts, template_return_maps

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
    return "```\n" + format_verdicts(maps) + "\n```"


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
        self.proc = ctx.Process(target=_child, args=(runner, req, str(profile.path), self.q), daemon=True)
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
    ) -> None:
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
        with self.panel.add_tab("Compare"):
            self.group_by = gui.add_dropdown("Group by", GROUP_BY, initial_value="body")
            self.group_by.on_update(lambda e: self._guarded(e, self.refresh))
            self.full_box = gui.add_checkbox(
                "Full-model column",
                False,
                disabled=full_model is None,
                hint="the simulator's own return map in the verdict table (kick experiments: a "
                "few seconds per body, then cached), as `strides --full-model`",
            )
            self.full_box.on_update(lambda e: self._guarded(e, self.refresh))
            self.upload = gui.add_upload_button("Add recording (.mcap)")
            self.upload.on_upload(self._on_upload)
            self.clear = gui.add_button("Clear")
            self.clear.on_click(lambda e: self._guarded(e, self._clear))
            self.status_md = gui.add_markdown("*no recordings loaded*")
            self.figure = gui.add_image(np.full((225, 750, 3), 255, np.uint8), format="png")
            self.summary_md = gui.add_markdown("")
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
        self.panel.dock_right()
        self.panel.set_width(780)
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
            self.summary_md.content = ""
            return
        groups = groups_of(entries, self.group_by.value)
        comps = {}
        for label, es in groups.items():
            c = composition(es, self.profile)
            if c is not None:
                comps[label] = c
        from jerboa_lab.webui.render import render

        self.figure.image = render(composition_figure, comps)
        self.summary_md.content = (
            summary_markdown(groups)
            + "\n\n"
            + verdicts_markdown(
                groups,
                self.profile,
                full_model=self._cached_full_model if self.full_box.value else None,
            )
        )
        self.status_md.content = f"{len(entries)} runs in {len(groups)} groups: " + ", ".join(
            groups
        )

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
