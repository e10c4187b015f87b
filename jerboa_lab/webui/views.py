"""Pure view computations of the dashboard: robot drawing, plot series, health and tuning text.

No viser here: everything is arrays in, arrays or text out, so it is tested with numbers.
Geometry follows docs/conventions (x forward, z up, seen from the robot's right side, angles
CCW positive): toe = hip + L (sin θs, −cos θs) with θs = θ1 + φ1; the tail points aft at φ2 = 0,
so its tip is hip + ρt (−cos(φ1+φ2), −sin(φ1+φ2)).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from jerboa_lab.model.profile import MOTORS, Profile

CURRENT_CONTINUOUS_A = 10.0  # the paper: about 10 A (1 N*m) continuous per motor
TEMP_WARN_C = 60.0
TEMP_LIMIT_C = 80.0
STALE_AFTER_S = 1.0


# ------------------------------------------------------------------------------------- geometry
@dataclass(frozen=True)
class RobotDrawing:
    """Points of the robot in the sagittal plane (x, z), hip at the origin."""

    hip: tuple[float, float]
    toe: tuple[float, float]
    tail_tip: tuple[float, float]
    pitch_rad: float
    leg_length_m: float
    stance: bool


def leg_length(z_m: float, theta_s_rad: float, rho_l: float) -> float:
    """Leg length: the rest length in flight, z / cos θs when the toe would be below ground."""
    c = math.cos(theta_s_rad)
    if not math.isfinite(z_m) or c <= 1e-3:
        return rho_l
    return float(min(rho_l, max(0.0, z_m / c)))


def robot_drawing(row: Mapping[str, float], profile: Profile) -> RobotDrawing:
    """The robot at one telemetry sample (``row`` holds z_m, theta1_rad, phi1_rad, phi2_rad)."""
    z = float(row["z_m"])
    phi1 = float(row["phi1_rad"])
    theta_s = float(row["theta1_rad"]) + phi1
    a_tail = phi1 + float(row["phi2_rad"])
    rho_l = profile.robot.leg_length_m
    rho_t = profile.robot.tail_length_m
    L = leg_length(z, theta_s, rho_l)
    toe = (L * math.sin(theta_s), z - L * math.cos(theta_s))
    tail = (-rho_t * math.cos(a_tail), z - rho_t * math.sin(a_tail))
    return RobotDrawing((0.0, z), toe, tail, phi1, L, rho_l - 1e-4 > L)


def quat_pitch(phi_rad: float) -> tuple[float, float, float, float]:
    """wxyz quaternion of a CCW pitch seen from the right side (a rotation about −y)."""
    return (math.cos(phi_rad / 2), 0.0, -math.sin(phi_rad / 2), 0.0)


# ------------------------------------------------------------------------------------- series
def decimate_index(n: int, max_points: int) -> np.ndarray:
    """Evenly spaced sample indices (always including the newest) to at most ``max_points``."""
    if n <= max_points:
        return np.arange(n)
    step = math.ceil(n / max_points)
    return np.arange(n - 1, -1, -step)[::-1]


def last_row(tel: Any) -> dict[str, float] | None:
    """The newest sample whose kinematic state is known, as a dict of floats."""
    if not len(tel):
        return None
    valid = tel.columns.get("valid")
    idx = np.flatnonzero(valid) if valid is not None else np.arange(len(tel))
    if not idx.size:
        return None
    i = int(idx[-1])
    return {k: float(v[i]) for k, v in tel.columns.items()}


def clock_text(newest_unix: float, t_s: float, updates: int, age_ms: float) -> str:
    """The Live tab's clock line (HTML): the newest frame's local time of day and its session
    time, not unix seconds. The unix stamp rides along in a visually hidden span, the line the
    benchmarks and browser tests read (``newest frame: T (unix s) · page update N · M ms old``)."""
    import html

    local = time.strftime("%H:%M:%S", time.localtime(newest_unix))
    ms = int((newest_unix % 1.0) * 1000)
    hidden = (
        '<span aria-hidden="true" style="position:absolute;width:1px;height:1px;'
        'overflow:hidden;clip-path:inset(50%);white-space:nowrap">'
        f"newest frame: {newest_unix:.3f} (unix s) · page update {updates} · "
        f"{age_ms:.0f} ms old</span>"
    )
    return (
        html.escape(
            f"Newest frame {local}.{ms:03d} (t = {t_s:.2f} s) · page update {updates} · "
            f"{age_ms:.0f} ms old when sent"
        )
        + hidden
    )


def converted_rows(feed: Any, seconds: float | None) -> Any:
    """The newest ``seconds`` of ``feed``'s rows converted so far (its ``converted_window``),
    for the readers beside the page update: the control panels, the events scan, the analyses.
    A live feed converts under a lock, and a conversion on another thread would hold the next
    page update waiting for it; the page update converts 32 times a second, so these rows are
    at most one update old. A feed that converts nothing itself (a replay) is read as it is."""
    read = getattr(feed, "converted_window", None) or feed.telemetry_window
    return read(seconds)


def newest_unix(tel: Any) -> float | None:
    """Absolute time of the newest sample, or None if empty."""
    if not len(tel):
        return None
    return float(tel.meta.t0_unix + tel.t[-1])


def minmax_buckets(n: int, max_points: int) -> tuple[int, int]:
    """(buckets, samples per bucket) of a min/max decimation of ``n`` samples to ``max_points``.

    Each bucket gives two points (its min and its max, in time order) and the newest sample is
    kept exactly, so ``2 * buckets + 1 <= max_points``; 0 buckets means no decimation needed.
    """
    if n <= max_points:
        return 0, 1
    nb = max(1, (max_points - 1) // 2)
    step = math.ceil((n - 1) / nb)
    return (n - 1) // step, step


def minmax_decimate(
    x: np.ndarray, ys: Mapping[str, np.ndarray], max_points: int
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Min/max decimation for line charts: spikes survive, unlike taking every k-th sample.

    The samples before the newest are cut into equal buckets (counted back from the newest; the
    oldest partial bucket, less than one bucket wide, is dropped). A bucket is drawn as two points
    at its first and last time, with each series' extreme values in the order they occurred, so
    every min and max of the window appears in the chart and is off by at most one bucket in
    time. The newest sample is appended unchanged. NaN samples are ignored (all-NaN -> NaN).
    """
    n = len(x)
    nb, step = minmax_buckets(n, max_points)
    if nb == 0:
        return x, dict(ys)
    a = n - 1 - nb * step
    rows = np.arange(nb)
    xb = x[a : n - 1].reshape(nb, step)
    x_out = np.empty(2 * nb + 1, x.dtype)
    x_out[0:-1:2], x_out[1:-1:2], x_out[-1] = xb[:, 0], xb[:, -1], x[-1]
    out: dict[str, np.ndarray] = {}
    for k, y in ys.items():
        yb = y[a : n - 1].reshape(nb, step)
        nan = np.isnan(yb)
        ilo = np.where(nan, np.inf, yb).argmin(axis=1)
        ihi = np.where(nan, -np.inf, yb).argmax(axis=1)
        v = np.empty(2 * nb + 1, np.float64)
        v[0:-1:2] = yb[rows, np.minimum(ilo, ihi)]
        v[1:-1:2] = yb[rows, np.maximum(ilo, ihi)]
        v[-1] = y[-1]
        out[k] = v
    return x_out, out


def time_series(tel: Any, window_s: float, max_points: int = 400) -> dict[str, np.ndarray]:
    """The plotted series of the newest ``window_s``: x is seconds relative to now (<= 0).

    Min/max decimated to at most ``max_points`` (about two per pixel of chart width is plenty).
    """
    t = tel.t
    if not len(t):
        return {}
    i0 = int(np.searchsorted(t, t[-1] - window_s))
    c = tel.columns

    def col(name: str) -> np.ndarray:
        a = c.get(name)
        return np.full(len(t) - i0, np.nan) if a is None else a[i0:].astype(np.float64)

    raw = {
        "z_m": col("z_m"),
        "theta_s_rad": col("theta1_rad") + col("phi1_rad"),
        "td_angle_cmd_rad": col("td_angle_cmd_rad"),
        "phi1_rad": col("phi1_rad"),
        "phi2_rad": col("phi2_rad"),
        "tau_hip_nm": col("tau_hip_nm"),
        "tau_hip_cmd_nm": col("tau_hip_cmd_nm"),
        "tau_tail_nm": col("tau_tail_nm"),
        "tau_tail_cmd_nm": col("tau_tail_cmd_nm"),
        "stance": (col("mode") == 1).astype(np.float64),
    }
    x, out = minmax_decimate(t[i0:] - t[-1], raw, max_points)
    return {"t": x, **out}


# ------------------------------------------------------------------------------------- health
def _fmt_bytes(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000  # type: ignore[assignment]
    return f"{n} B"


def temp_limits(profile: Profile | None) -> tuple[float, float]:
    """(warn, limit) motor temperatures in °C: the profile's, else the defaults."""
    tq = getattr(profile, "torque", None)
    return (
        float(getattr(tq, "motor_temp_warn_c", TEMP_WARN_C)),
        float(getattr(tq, "motor_temp_limit_c", TEMP_LIMIT_C)),
    )


def motor_warnings(tel: Any, profile: Profile | None = None) -> list[str]:
    """Thermal warnings: temperature near the limit, or RMS current above the continuous rating."""
    warn_c, limit_c = temp_limits(profile)
    out = []
    for m in MOTORS:
        temp = tel.columns.get(f"temp_{m}_c")
        cur = tel.columns.get(f"current_{m}_a")
        if temp is not None and len(temp) and np.isfinite(temp[-1]) and temp[-1] >= warn_c:
            out.append(f"{m}: {temp[-1]:.0f} °C (limit {limit_c:.0f} °C)")
        if cur is not None and len(cur):
            c = cur[np.isfinite(cur)]
            if c.size:
                rms = float(np.sqrt(np.mean(c**2)))
                if rms > CURRENT_CONTINUOUS_A:
                    out.append(f"{m}: {rms:.1f} A rms > {CURRENT_CONTINUOUS_A:.0f} A continuous")
    return out


def lab_sent_messages(profile: Profile) -> frozenset[str]:
    """Messages the DBC says this app sends (EStop, Arm, LabHeartbeat, GainSet).

    They are silent on purpose (the heartbeat only while armed, EStop only while latched), so
    their rolling counter resumes after a pause: the accounting counts no drops for them
    (:func:`jerboa_lab.ingest.accounting.lab_sent_messages`).
    """
    from jerboa_lab.ingest.accounting import lab_sent_messages as sent

    return sent(profile)


def last_seen_text(now: float, last_t: float) -> str:
    """Time since an ID was last seen; never negative (a frame stamped a little after ``now``,
    by another clock or a snapshot taken before the frame's batch, was seen just now)."""
    if not math.isfinite(last_t):
        return "never"
    ago = max(0.0, now - last_t)
    return f"{ago * 1000:.0f} ms" if ago < 10 else f"{ago:.0f} s"


def per_id_table(stats: Any, profile: Profile, now: float) -> str:
    """The per-ID accounting as one markdown table (rows on consecutive lines)."""
    per_id = getattr(stats, "per_id", {}) or {}
    if not per_id:
        return ""
    lab = lab_sent_messages(profile)
    rows = ["| ID | message | drops | last seen |", "|---|---|---|---|"]
    for fid in sorted(per_id):
        s = per_id[fid]
        name = getattr(s, "name", "") or "?"
        paused = name in lab or getattr(s, "on_demand", False)
        drops = "— (sent here, paused on purpose)" if paused else str(getattr(s, "dropped", 0))
        seen = last_seen_text(now, getattr(s, "last_t", math.nan))
        rows.append(f"| 0x{fid:03X} | {name} | {drops} | {seen} |")
    return "\n".join(rows)


def health_markdown(stats: Any, tel: Any, profile: Profile, now: float | None = None) -> str:
    """The Health tab: rates, load, drops, last-seen ages, recording, battery, faults, motors."""
    now = time.time() if now is None else now
    lines = []
    newest = newest_unix(tel)
    age = now - newest if newest is not None else math.inf
    if age > STALE_AFTER_S:
        lines.append(
            f"### ⚠ STALE: no data for {age:.1f} s" if math.isfinite(age) else "### ⚠ NO DATA"
        )
    if stats is not None:
        lines.append(
            f"**{getattr(stats, 'frames_per_s', 0.0):,.0f} frames/s** · bus load "
            f"{getattr(stats, 'bus_load_pct', 0.0):.1f} % "
            f"(≤ {getattr(stats, 'bus_load_max_pct', 0.0):.1f} % with stuffing) · "
            f"overflow {getattr(stats, 'overflow', 0)}"
        )
        rec = getattr(stats, "recording_path", None)
        if rec:
            lines.append(
                f"Recording `{rec}` · {_fmt_bytes(int(getattr(stats, 'recording_bytes', 0)))}"
            )
        else:
            lines.append("Not recording")
        if getattr(stats, "recorder_error", None):
            lines.append(f"**Recording failed:** {stats.recorder_error}")
        if getattr(stats, "source_error", None):
            lines.append(f"**Source error:** {stats.source_error}")
        table = per_id_table(stats, profile, now)
        if table:
            lines.append(table)
    row = last_row(tel)
    if row is not None:
        bat = tel.columns.get("battery_v")
        bv = float(bat[-1]) if bat is not None and len(bat) else math.nan
        faults = int(tel.columns["faults"][-1]) if "faults" in tel.columns and len(tel) else -1
        lines.append(f"Battery **{bv:.2f} V** · faults: **{fault_text(faults)}**")
        temps = " · ".join(f"{m} {row.get(f'temp_{m}_c', math.nan):.0f} °C" for m in MOTORS)
        lines.append(f"Motors: {temps}")
    for w in motor_warnings(tel, profile):
        lines.append(f"- ⚠ **{w}**")
    return "\n\n".join(lines)


def fault_text(faults: int) -> str:
    """Health.faults as words: 'unknown' (< 0), 'none', or the fault names."""
    from jerboa_lab.model.frames import Fault

    if faults < 0:
        return "unknown"
    if faults == 0:
        return "none"
    return ", ".join(f.name.lower().replace("_", " ") for f in Fault if faults & f)  # type: ignore[operator]


# ------------------------------------------------------------------------------------- alarms
MAX_PITCH_RAD = 1.2  # |φ1| past this: fallen or pitched over (the stride table's limit)


def alarms(
    tel: Any,
    profile: Profile,
    *,
    now: float | None = None,
    stats: Any = None,
    estop_latched: bool = False,
    expect_data: bool = True,
    last_seen_unix: float | None = None,
) -> list[str]:
    """The conditions nobody may miss, one line each (empty when all is well).

    FAULT mode and fault bits, e-stop (the robot's mode or the latch here), lost lab heartbeat,
    stale data, a motor past the profile's temperature limit, a pose the robot on its boom
    cannot have (hip below the ground or above the boom's reach, pitched over), and a failed
    recording or source.
    """
    from jerboa_lab.model.frames import Fault, Mode

    now = time.time() if now is None else now
    out: list[str] = []
    newest = newest_unix(tel)
    if newest is None and last_seen_unix is not None:
        newest = last_seen_unix  # the window is empty, but data was seen: stale, not "no data"
    if newest is None:
        if expect_data:
            out.append("NO DATA from the robot")
    elif now - newest > STALE_AFTER_S:
        out.append(f"STALE — no data for {now - newest:.1f} s (what is shown is old)")
    if estop_latched:
        out.append("E-STOP latched: EStop repeating at 10 Hz until released")
    row = last_row(tel)
    if row is not None:
        mode = int(row.get("mode", -1)) if math.isfinite(row.get("mode", math.nan)) else -1
        faults = row.get("faults", math.nan)
        faults = int(faults) if math.isfinite(faults) else -1
        if mode == Mode.ESTOPPED:
            out.append("Robot E-STOPPED")
        elif mode == Mode.FAULT:
            out.append(f"Robot in FAULT ({fault_text(faults)})")
        if faults > 0:
            if faults & Fault.HEARTBEAT_LOST:
                out.append("Lab heartbeat lost: the controller disarmed the robot")
            others = faults & ~int(Fault.HEARTBEAT_LOST)
            if others:
                out.append(f"Driver/encoder fault: {fault_text(others)}")
        _, limit_c = temp_limits(profile)
        for m in MOTORS:
            temp = row.get(f"temp_{m}_c", math.nan)
            if math.isfinite(temp) and temp > limit_c:
                out.append(f"Motor {m} at {temp:.0f} °C, past its {limit_c:.0f} °C limit")
        out.extend(pose_alarms(row, profile))
    if stats is not None:
        if getattr(stats, "recorder_error", None):
            out.append(f"Recording failed: {stats.recorder_error}")
        if getattr(stats, "source_error", None):
            out.append(f"Bus error: {stats.source_error}")
    return out


def pose_alarms(row: Mapping[str, float], profile: Profile) -> list[str]:
    """A state the robot on its boom cannot be in: the data (or the encoders) are wrong."""
    out = []
    z, phi1 = row.get("z_m", math.nan), row.get("phi1_rad", math.nan)
    z_max = profile.boom.pivot_height_m + profile.boom.radius_m
    if math.isfinite(z) and z < 0.0:
        out.append(f"Implausible pose: hip {z:.2f} m, below the ground (check the boom encoder)")
    elif math.isfinite(z) and z > z_max:
        out.append(f"Implausible pose: hip {z:.2f} m, above the boom's reach {z_max:.2f} m")
    if math.isfinite(phi1) and abs(phi1) > MAX_PITCH_RAD:
        out.append(f"Implausible pose: body pitched {phi1:+.2f} rad (fallen?)")
    return out


# ------------------------------------------------------------------------------------- tuning
def before_after(
    strides: Any, t_change: float | None, xdot_star: float | None, n_before: int = 10
) -> str:
    """Before/after statistics of the valid strides around the last gain change (markdown).

    ``strides`` is a stride table (pandas, columns per docs/strides.md; the whole session's for
    the live panel) whose ``t_td`` is on the same clock as ``t_change`` (seconds of the
    telemetry table). "since change" is every valid stride from the change on; "before" the
    same number of valid strides just before it, so the two rows compare like with like (until
    the first stride after the change is complete, "before" shows the last ``n_before``).
    Without a change: the last ``n_before`` strides.
    """
    if strides is None or len(strides) == 0:
        return "*no strides yet*"
    # row indices into numpy columns, not pandas selections: this runs after every stride
    # over the whole session's table
    rows = np.arange(len(strides))
    if "valid" in strides:
        rows = rows[strides["valid"].to_numpy().astype(bool)]
    t = strides["t_td"].to_numpy(float)[rows]
    if t_change is None:
        groups = {"last strides": rows[-n_before:]}
    else:
        after = rows[t >= t_change]
        n = len(after) if len(after) else n_before
        groups = {"before": rows[t < t_change][-n:], "since change": after}
    col = {c: strides[c].to_numpy(float) for c in ("kappa", "speed_mean", "apex_z")}
    peaks = {c: strides[[f"{c}_td", f"{c}_lo"]].to_numpy(float) for c in ("a1", "a2")}
    out = [
        "| | n | apex z (m) | κ mean ± std | speed err (m/s) | a1 peak | a2 peak |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, g in groups.items():
        if len(g) == 0:
            out.append(f"| {label} | 0 | | | | | |")
            continue
        kappa = col["kappa"][g]
        speed_err = (
            float(np.nanmean(col["speed_mean"][g] - xdot_star))
            if xdot_star is not None
            else math.nan
        )
        a1 = float(np.nanmax(np.abs(peaks["a1"][g])))
        a2 = float(np.nanmax(np.abs(peaks["a2"][g])))
        out.append(
            f"| {label} | {len(g)} | {np.nanmean(col['apex_z'][g]):.3f} | "
            f"{np.nanmean(kappa):.3f} ± {np.nanstd(kappa):.3f} | {speed_err:+.3f} | "
            f"{a1:.4f} | {a2:.4f} |"
        )
    return "\n".join(out)


def last_gain_change_t(strides: Any, ignore: tuple[str, ...] = ("leap",)) -> float | None:
    """``t_td`` of the first stride after the last change of a reported gain (the stride
    table's ``gain_*`` columns: the robot's own report), or None if the gains never changed.
    The one-shot leap is ignored (it is set and cleared again by design)."""
    if strides is None or len(strides) < 2:
        return None
    cols = [c for c in strides.columns if c.startswith("gain_") and c[5:] not in ignore]
    if not cols:
        return None
    g = strides[cols].to_numpy(float)
    changed = np.flatnonzero(np.any(np.abs(np.diff(g, axis=0)) > 1e-9, axis=1))
    if not changed.size:
        return None
    return float(strides["t_td"].to_numpy(float)[changed[-1] + 1])


STRIDE_TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("stride", "stride", "{:.0f}"),
    ("t_td", "TD at (s)", "{:.2f}"),
    ("stance_s", "stance (s)", "{:.3f}"),
    ("flight_s", "flight (s)", "{:.3f}"),
    ("apex_z", "apex z (m)", "{:.3f}"),
    ("kappa", "κ", "{:.3f}"),
    ("speed_mean", "speed (m/s)", "{:.2f}"),
    ("beta_td", "TD angle (rad)", "{:.3f}"),
)
"""(column, heading with unit, format) of the live stride table."""


INVALID_REASONS: dict[str, str] = {
    "gap": "data gap",
    "estop": "e-stop",
    "fault": "fault",
    "fall": "fall (long stance, hip low or pitched over)",
    "long_flight": "flight too long",
    "slip": "toe slipped",
    "not_ballistic": "flight not ballistic",
    "gain_change": "gain changed",
}
"""Plain words for the stride table's ``reason`` codes (jerboa_lab.analysis.strides)."""


def reason_text(reason: Any) -> str:
    """A stride's ``reason`` (``gap+fall``) in plain words (``data gap, fall (...)``)."""
    codes = [c for c in str(reason or "").split("+") if c and c != "nan"]
    return ", ".join(INVALID_REASONS.get(c, c.replace("_", " ")) for c in codes)


def stride_table_markdown(strides: Any, n: int = 8) -> str:
    """The last ``n`` strides as a markdown table: headings with units, and for an invalid
    stride the reason it is invalid (the stride table's ``reason``) instead of ``valid False``."""
    if strides is None or len(strides) == 0:
        return "*no strides yet*"
    cols = [c for c in STRIDE_TABLE_COLUMNS if c[0] in strides]
    has_valid = "valid" in strides
    head = "| " + " | ".join(h for _, h, _ in cols) + (" | valid |" if has_valid else " |")
    sep = "|" + "---|" * (len(cols) + int(has_valid))
    # the shown columns as lists (not iterrows: a Series per row costs a millisecond or more,
    # after every stride)
    tail = strides.tail(n)
    names = [c for c, _, _ in cols] + (["valid"] if has_valid else [])
    names += ["reason"] if has_valid and "reason" in strides else []
    vals = {c: tail[c].tolist() for c in names}
    rows = []
    for i in range(len(tail)):
        cells = []
        for c, _, f in cols:
            v = vals[c][i]
            try:
                cells.append(f.format(v))
            except (TypeError, ValueError):
                cells.append(str(v))
        if has_valid:
            why = reason_text(vals["reason"][i] if "reason" in vals else "")
            cells.append("yes" if bool(vals["valid"][i]) else f"no: {why or 'invalid'}")
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join([head, sep, *rows])
