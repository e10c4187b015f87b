"""Headless simulation: physics + emulated firmware, tick by tick or as a whole run.

:class:`SimLoop` is the 500 Hz loop the CAN runtime drives (it interleaves received lab frames with
:meth:`SimLoop.on_frame`); :func:`simulate` runs a whole experiment and returns a :class:`SimRun`
with the ground truth, the sensors, the commands, the firmware's state and a ground-truth stride
table in the analysis' column names; :func:`predict_stride` runs one stride from a measured
touchdown state (the dashboard's overlay).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jerboa_lab.errors import ConfigError
from jerboa_lab.model.frames import Body
from jerboa_lab.model.profile import GAIN_NAMES, Profile, load_profile
from jerboa_lab.sim2d.canbus import SensorNoise
from jerboa_lab.sim2d.firmware import Firmware
from jerboa_lab.sim2d.model import (
    SENSOR_FIELDS,
    TRUE_FIELDS,
    HopperSim,
    Sensors,
    TrueState,
    default_start,
)
from jerboa_lab.sim2d.params import SimParams

_ROUND = 1.5 * 2.0**52
"""Adding and subtracting it rounds a float to the nearest integer, ties to even (see advance)."""

FIRMWARE_FIELDS = ("mode", "stride", "armed", "td_angle_rad", "pump_accel_mps2", "target_speed_mps")


def sensor_quanta(profile: Profile) -> dict[str, float]:
    """Resolution of each sensor reading on the bus (the DBC signal scales)."""
    db = profile.db

    def scale(msg: str, sig: str) -> float:
        return float(db.get_message_by_name(msg).get_signal_by_name(sig).scale)

    return {
        "boom_yaw_rad": scale("Boom", "yaw"),
        "boom_elevation_rad": scale("Boom", "elevation"),
        "body_pitch_rad": scale("Boom", "pitch"),
        "motor_pos_rad": scale("MotorStatusHipLeft", "position"),
        "motor_vel_radps": scale("MotorStatusHipLeft", "velocity"),
        "motor_current_a": scale("MotorStatusHipLeft", "current"),
    }


def quantise(s: Sensors, quanta: Mapping[str, float]) -> Sensors:
    """Sensors rounded to the bus resolution (what the firmware would read off its encoders)."""
    qy, qe, qp = quanta["boom_yaw_rad"], quanta["boom_elevation_rad"], quanta["body_pitch_rad"]
    qm, qv, qc = quanta["motor_pos_rad"], quanta["motor_vel_radps"], quanta["motor_current_a"]
    return Sensors(
        round(s.boom_yaw_rad / qy) * qy,
        round(s.boom_elevation_rad / qe) * qe,
        round(s.body_pitch_rad / qp) * qp,
        np.array([round(v / qm) * qm for v in s.motor_pos_rad.tolist()]),
        np.array([round(v / qv) * qv for v in s.motor_vel_radps.tolist()]),
        np.array([round(v / qc) * qc for v in s.motor_current_a.tolist()]),
    )


def _noise_sigmas(noise: SensorNoise | None) -> tuple[float, ...]:
    """Per-sample std of a tick's 15 noise samples, or () if the noise is all zero."""
    if noise is None:
        return ()
    sig = (
        (noise.boom_yaw_rad, noise.boom_elevation_rad, noise.body_pitch_rad)
        + (noise.motor_pos_rad,) * 4
        + (noise.motor_vel_radps,) * 4
        + (noise.motor_current_a,) * 4
    )
    return tuple(float(v) for v in sig) if any(v > 0 for v in sig) else ()


class SimLoop:
    """Physics + firmware, one 500 Hz control tick per :meth:`tick`.

    Order within a tick at time t: frames received before t go through :meth:`on_frame` (the caller
    does that), then :meth:`tick` reads the sensors at t, runs the firmware and steps the physics to
    t + dt under the new command. The firmware sees sensors quantised to the bus resolution
    (``quantise=True``); ``tick`` returns the unquantised ones (the CAN layer quantises itself).
    """

    def __init__(
        self,
        profile: Profile | str | None,
        body: Body | str,
        *,
        gains: Mapping[str, float] | None = None,
        seed: int = 0,
        initial: TrueState | None = None,
        armed: bool = True,
        require_heartbeat: bool = False,
        quantise: bool = True,
        noise: SensorNoise | None = None,
        clamp_gains: bool = True,
        **param_overrides: Any,
    ):
        self.profile = load_profile(profile)
        self.body = Body.parse(body)
        self.params = SimParams.from_profile(self.profile, self.body, **param_overrides)
        self.sim = HopperSim(self.params, seed=seed, initial=initial, profile=self.profile)
        self.firmware = Firmware(
            self.profile,
            self.body,
            gains=gains,
            armed=armed,
            require_heartbeat=require_heartbeat,
            control_hz=self.params.control_hz,
            clamp_gains=clamp_gains,
        )
        self.seed = seed
        self.dt = 1.0 / self.params.control_hz
        self._quanta = sensor_quanta(self.profile) if quantise else None
        qn = self._quanta
        self._q: tuple[float, ...] | None
        if qn is None:
            self._q = None
        else:
            names = ("boom_yaw_rad", "boom_elevation_rad", "body_pitch_rad", "motor_pos_rad",
                     "motor_vel_radps")  # fmt: skip
            quanta = tuple(qn[k] for k in names)
            self._q = quanta + tuple(1.0 / v for v in quanta)
        self._tick0 = int(round(self.sim.t * self.params.control_hz))
        self.ticks = 0
        self._n_sub = max(1, int(round(self.dt * self.params.physics_hz)))
        self._last: tuple = ()  # the true state of the last tick, in TRUE_FIELDS order
        self._sens: tuple = ()  # its unquantised sensor values (see last_sensors)
        self.noise = noise if noise is not None and _noise_sigmas(noise) else None
        """Sensor noise the firmware and the bus both see (None: noise-free sensors)."""
        self._nz_sigma = _noise_sigmas(noise) if self.noise is not None else ()
        self._nz_rng = np.random.default_rng([seed, 0x4E5A])  # its own stream: noise
        self._nz_rows: list[list[float]] = []

    @property
    def t(self) -> float:
        """Time of the next tick (s)."""
        return (self._tick0 + self.ticks) * self.dt

    @property
    def events(self) -> list[tuple[str, float]]:
        return self.sim.events

    def on_frame(
        self, name: str, signals: Mapping[str, float], t: float | None = None
    ) -> list[tuple[str, dict[str, float]]]:
        """Deliver a lab frame to the firmware (at time ``t``, default now); returns its answers."""
        return self.firmware.on_frame(name, signals, self.t if t is None else t)

    def periodic(self) -> list[tuple[str, dict[str, float]]]:
        """The firmware's own frames due now (ControllerState, ControllerTargets, Health, ...)."""
        return self.firmware.periodic(self.t)

    def advance(self) -> None:
        """Run one control tick without building the objects :meth:`tick` returns.

        The headless hot loop: afterwards :attr:`last_state` holds the true state at the tick's
        start (TRUE_FIELDS order), :attr:`last_sensors` the unquantised sensor values (yaw,
        elevation, pitch, motor positions, velocities, currents) and ``firmware._cmd`` the
        command applied (floats).
        """
        t = (self._tick0 + self.ticks) * self.dt
        sim = self.sim
        v, yaw, elev, pitch, pos, vel = sim._read_sensors()  # _read + sensor_values in one call
        fw = self.firmware
        if self.noise is not None:  # one sample per sensor, read by the firmware and sent
            nz = self._noise_row()
            yaw, elev, pitch = yaw + nz[0], elev + nz[1], pitch + nz[2]
            pos = (pos[0] + nz[3], pos[1] + nz[4], pos[2] + nz[5], pos[3] + nz[6])
            vel = (vel[0] + nz[7], vel[1] + nz[8], vel[2] + nz[9], vel[3] + nz[10])
        q = self._q
        if q is not None:  # what the firmware reads off its encoders: the bus resolution
            # (x + R) - R is round-half-even(x), exactly Python's round(), for |x| < 2**51,
            # without its call and int object: 2.5x faster, and ten of them run every tick
            qy, qe, qp, qm, qv, iy, ie, ip, im, iv = q
            p0, p1, p2, p3 = pos
            v0, v1, v2, v3 = vel
            R = _ROUND
            fw._control(
                t,
                ((yaw * iy + R) - R) * qy,
                ((elev * ie + R) - R) * qe,
                ((pitch * ip + R) - R) * qp,
                (((p0 * im + R) - R) * qm, ((p1 * im + R) - R) * qm, ((p2 * im + R) - R) * qm,
                 ((p3 * im + R) - R) * qm),
                (((v0 * iv + R) - R) * qv, ((v1 * iv + R) - R) * qv, ((v2 * iv + R) - R) * qv,
                 ((v3 * iv + R) - R) * qv),
            )  # fmt: skip
        else:
            fw._control(t, yaw, elev, pitch, pos, vel)
        sim._advance(self._n_sub, fw._cmd)
        self.ticks += 1
        self._last = v
        # the currents are those of the torque now applied (the motor drivers' current loops)
        cur = sim._current_t
        if self.noise is not None:
            cur = (cur[0] + nz[11], cur[1] + nz[12], cur[2] + nz[13], cur[3] + nz[14])
        self._sens = (yaw, elev, pitch, pos, vel, cur)

    def _noise_row(self) -> list[float]:
        """This tick's 15 noise samples (yaw, elevation, pitch, 4 positions, 4 velocities,
        4 currents), drawn 1000 ticks at a time (one numpy call per tick would cost more than
        the firmware)."""
        if not self._nz_rows:
            block = self._nz_rng.standard_normal((1000, 15)) * np.asarray(self._nz_sigma)
            self._nz_rows = block.tolist()[::-1]
        return self._nz_rows.pop()

    @property
    def last_state(self) -> tuple:
        """True state at the start of the last tick, in TRUE_FIELDS order."""
        return self._last

    @property
    def last_sensors(self) -> tuple:
        """Unquantised sensor values of the last tick (yaw, elevation, pitch, motor pos, vel,
        current), the motor values as 4-tuples in MOTORS order; with :attr:`noise`, the noisy
        values the firmware read (before quantisation)."""
        return self._sens

    def tick(self) -> tuple[TrueState, Sensors, np.ndarray]:
        """Run one control tick; returns (true state at t, sensors at t, command applied after t)."""
        self.advance()
        y, e, p, pos, vel, cur = self._sens
        sensors = Sensors(y, e, p, np.array(pos), np.array(vel), np.array(cur))
        return TrueState(*self._last), sensors, np.array(self.firmware._cmd)


# ---------------------------------------------------------------------------------- whole runs


@dataclass
class SimRun:
    """A headless run: ground truth, sensors, commands and firmware state per 500 Hz tick."""

    params: SimParams
    gains: dict[str, float]
    seed: int
    t: np.ndarray
    truth: dict[str, np.ndarray]
    sensors: dict[str, np.ndarray]
    commands: np.ndarray
    firmware: dict[str, np.ndarray]
    events: list[tuple[str, float]]
    strides: Any = None  # pandas.DataFrame with the STRIDE_COLUMNS
    label: str = ""
    fell_at: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n_strides(self) -> int:
        return 0 if self.strides is None else len(self.strides)

    def event_times(self, kind: str) -> np.ndarray:
        return np.array([t for k, t in self.events if k == kind])


def _schedule(
    gain_schedule: Iterable[tuple[float, str, float]],
    leap_at: Iterable[float],
    leap_rad: float,
    profile: Profile,
) -> list[tuple[float, int, float]]:
    items = []
    for t, name, value in gain_schedule:
        spec = profile.gains.get(name)
        if spec is None:
            raise ConfigError(f"unknown gain {name!r} in gain_schedule")
        items.append((float(t), spec.id, float(value)))
    for t in leap_at:
        items.append((float(t), profile.gains["leap"].id, float(leap_rad)))
    return sorted(items)


def simulate(
    profile: Profile | str | None,
    body: Body | str,
    *,
    duration_s: float | None = None,
    n_strides: int | None = None,
    gains: Mapping[str, float] | None = None,
    seed: int = 0,
    initial: TrueState | None = None,
    gain_schedule: Sequence[tuple[float, str, float]] = (),
    leap_at: Sequence[float] = (),
    leap_rad: float = 0.05,
    stop_on_fall: bool = True,
    max_duration_s: float = 120.0,
    progress: bool = False,
    label: str = "",
    noise: SensorNoise | None = None,
    armed: bool = True,
    clamp_gains: bool = True,
    on_tick: Callable[[SimLoop], bool | None] | None = None,
    **param_overrides: Any,
) -> SimRun:
    """Run the robot headless for ``duration_s`` or until ``n_strides`` complete strides.

    ``gain_schedule`` items ``(t, gain, value)`` and ``leap_at`` times (a one-shot ``leap`` of
    ``leap_rad``) go to the firmware as GainSet frames, so they are clamped and acked as on the
    bus. Without ``initial`` the robot starts at rest 40 mm above touchdown (jittered by ``seed``),
    moving at ``xdot_star`` unless x is locked. Stops at a fall when ``stop_on_fall``.
    ``noise`` (a :class:`~jerboa_lab.sim2d.canbus.SensorNoise`) is added to the sensors the
    firmware reads; ``run.sensors`` then holds those noisy values and
    ``run.extra["sensor_noise_applied"]`` is True, so the frames made from the run
    (``TickBlock.from_simrun``) carry the same samples instead of adding noise again.
    ``clamp_gains`` False runs start ``gains`` outside the profile's bounds as given (the
    stability envelope's experiments; a GainSet is clamped either way).
    ``on_tick(loop)`` runs before every control tick (a perturbation experiment pushes the true
    state there, as a hand on the robot would, while the firmware runs on); returning True ends
    the run.
    """
    if duration_s is None and n_strides is None:
        raise ConfigError("give duration_s or n_strides")
    prof = load_profile(profile)
    bod = Body.parse(body)
    if initial is None:
        params = SimParams.from_profile(prof, bod, **param_overrides)
        start = default_start(params, seed)
        g0 = prof.default_gains() | dict(gains or {})
        if "x" not in params.locks:
            spec = prof.gains["xdot_star"]
            start.xdot = float(spec.clamp(g0["xdot_star"])[0] if clamp_gains else g0["xdot_star"])
        initial = start
    loop = SimLoop(
        prof,
        bod,
        gains=gains,
        seed=seed,
        initial=initial,
        noise=noise,
        armed=armed,  # False: the firmware idles (no torque), as before the lab's Arm frame
        clamp_gains=clamp_gains,
        **param_overrides,
    )
    gains0 = dict(loop.firmware.gains)
    sched = _schedule(gain_schedule, leap_at, leap_rad, prof)
    limit = duration_s if duration_s is not None else max_duration_s
    n_ticks = int(math.ceil(limit * loop.params.control_hz - 1e-9))
    fw = loop.firmware
    truth_rows: list[tuple] = []
    sens_rows: list[tuple] = []
    cmds: list[tuple[float, ...]] = []
    fw_rows: list[tuple] = []
    gain_rows: list[tuple] = []
    ts: list[float] = []
    seq = 0
    tg = fw.targets
    gains_version = fw.gains_version
    gains_now = tuple(fw.gains[g] for g in GAIN_NAMES)
    n_td = n_seen = 0
    fell_at = None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_ticks, unit="tick", desc=f"sim {bod.label}", leave=False)
    for _ in range(n_ticks):
        t = loop.t
        while sched and sched[0][0] <= t + 1e-12:
            _, pid, value = sched.pop(0)
            loop.on_frame("GainSet", {"param": pid, "seq": seq % 256, "value": value}, t)
            seq += 1
        if on_tick is not None and on_tick(loop):
            break
        loop.advance()
        ts.append(t)
        truth_rows.append(loop._last)
        sens_rows.append(loop._sens)
        cmds.append(fw._cmd)
        fw_rows.append(
            (fw.mode, fw.stride, fw.armed, tg["td_angle_rad"], tg["pump_accel_mps2"],
             tg["target_speed_mps"])
        )  # fmt: skip
        if fw.gains_version != gains_version:  # gains change rarely: one tuple until they do
            gains_version = fw.gains_version
            gains_now = tuple(fw.gains[g] for g in GAIN_NAMES)
        gain_rows.append(gains_now)
        if bar is not None and len(ts) % 250 == 0:
            bar.update(250)
        if loop.sim.fallen and fell_at is None:
            fell_at = loop.sim.t
        if fell_at is not None and stop_on_fall and loop.sim.t > fell_at + 0.05:
            break
        if n_strides is not None:
            events = loop.events
            while n_seen < len(events):
                n_td += events[n_seen][0] == "td"
                n_seen += 1
            if n_td > n_strides and _ended(loop):
                break
    if bar is not None:
        bar.close()
    # one conversion per table (flat float rows), then the columns: a list comprehension per
    # column cost as much as a third of the physics
    tr = _table(truth_rows, len(TRUE_FIELDS))
    truth = {f: np.ascontiguousarray(tr[:, i]) for i, f in enumerate(TRUE_FIELDS)}
    for f in ("in_contact", "slipping"):
        truth[f] = truth[f].astype(bool)
    sr = _table([r[:3] + r[3] + r[4] + r[5] for r in sens_rows], 15)
    cols = (0, 1, 2, slice(3, 7), slice(7, 11), slice(11, 15))  # SENSOR_FIELDS order
    sensors = {f: np.ascontiguousarray(sr[:, c]) for f, c in zip(SENSOR_FIELDS, cols, strict=True)}
    fr = _table(fw_rows, len(FIRMWARE_FIELDS))
    fwd = {f: np.ascontiguousarray(fr[:, i]) for i, f in enumerate(FIRMWARE_FIELDS)}
    fwd["mode"] = fwd["mode"].astype(np.int64)
    fwd["stride"] = fwd["stride"].astype(np.int64)
    fwd["armed"] = fwd["armed"].astype(bool)
    gr = _table(gain_rows, len(GAIN_NAMES))
    for i, g in enumerate(GAIN_NAMES):
        fwd[f"gain_{g}"] = np.ascontiguousarray(gr[:, i])
    run = SimRun(
        params=loop.params,
        gains=gains0,
        seed=seed,
        t=np.array(ts),
        truth=truth,
        sensors=sensors,
        commands=np.array(cmds).reshape(-1, 4),
        firmware=fwd,
        events=list(loop.events),
        label=label or f"sim:{bod.label}:seed{seed}",
        fell_at=fell_at,
        extra={"sensor_noise_applied": loop.noise is not None},
    )
    run.strides = stride_table(run, prof)
    return run


def _table(rows: list[tuple], width: int) -> np.ndarray:
    """Rows of numbers (bools and ints included) as an (N, width) float64 array."""
    return np.array(rows, dtype=np.float64).reshape(len(rows), width)


def _ended(loop: SimLoop) -> bool:
    return bool(loop.events) and loop.events[-1][0] in ("td", "slip")


def predict_stride(
    profile: Profile | str | None,
    state: TrueState,
    gains: Mapping[str, float] | None,
    body: Body | str,
    *,
    seed: int = 0,
    **param_overrides: Any,
) -> SimRun:
    """One stride headless from a measured touchdown ``state`` (toe placed on the ground)."""
    td = dataclasses.replace(state, in_contact=True)
    return simulate(
        profile,
        body,
        n_strides=1,
        gains=gains,
        seed=seed,
        initial=td,
        max_duration_s=2.0,
        label="prediction",
        **param_overrides,
    )


# ---------------------------------------------------------------------------------- strides


def _interp(run: SimRun, name: str, t: float) -> float:
    return float(np.interp(t, run.t, run.truth[name]))


def _leg_frame(run: SimRun, t: float) -> tuple[float, float, float]:
    """(w_tan, w_rad, beta): the hip velocity at time t in the leg's polar frame, and the angle."""
    vx, vz = _interp(run, "xdot", t), _interp(run, "zdot", t)
    beta = _interp(run, "theta1", t) + _interp(run, "phi1", t)
    ux, uz = -math.sin(beta), math.cos(beta)  # unit vector toe -> hip
    return vx * uz - vz * ux, vx * ux + vz * uz, beta


def stride_table(run: SimRun, profile: Profile | None = None) -> Any:
    """Ground-truth stride table (jerboa_lab.model.strides.STRIDE_COLUMNS) from a run."""
    import pandas as pd

    from jerboa_lab.model.strides import STRIDE_COLUMNS

    prof = load_profile(profile)
    m2 = run.params.m2
    rho_l = run.params.leg_length_m
    tds = [t for k, t in run.events if k == "td"]
    los = [t for k, t in run.events if k == "lo"]
    falls = [t for k, t in run.events if k == "fall"]
    slips = [t for k, t in run.events if k == "slip"]
    rows = []
    tail_tau = np.zeros(len(run.t))
    if len(run.t):
        stall = run.params.motor_stall_nm
        dirs = np.array([prof.motors[m].direction for m in ("tail_a", "tail_b")], dtype=float)
        tail_tau = np.abs((np.clip(run.commands[:, 2:], -stall, stall) * dirs).sum(axis=1))
    t_end = run.t[-1] + 1.0 / run.params.control_hz if len(run.t) else 0.0
    for i in range(len(tds) - 1):
        t_td, t_next = tds[i], tds[i + 1]
        if t_next > t_end + 1e-9:
            break
        lo = [t for t in los if t_td < t < t_next]
        t_lo = lo[0] if lo else math.nan
        w_tan, w_rad, beta_td = _leg_frame(run, t_td)
        if lo:
            beta_lo = _interp(run, "theta1", t_lo) + _interp(run, "phi1", t_lo)
            w_rad_lo = _interp(run, "theta2dot", t_lo)  # toe fixed: the hip's radial velocity
        else:
            w_rad_lo, beta_lo = math.nan, math.nan
        a_td = m2 @ np.array([_interp(run, "phi1", t_td), _interp(run, "phi2", t_td)])
        a_lo = (
            m2 @ np.array([_interp(run, "phi1", t_lo), _interp(run, "phi2", t_lo)])
            if lo
            else np.array([math.nan, math.nan])
        )
        flight = (run.t >= (t_lo if lo else t_td)) & (run.t <= t_next)
        sel = (run.t >= t_td) & (run.t < t_next)
        apex = float(run.truth["z"][flight].max()) if flight.any() else math.nan
        x_td, x_next = _interp(run, "x", t_td), _interp(run, "x", t_next)
        stance_s = t_lo - t_td
        k_td = int(np.searchsorted(run.t, t_td))
        k_td = min(k_td, len(run.t) - 1)
        reasons = []
        if any(t_td <= t <= t_next for t in falls):
            reasons.append("fall")
        if any(t_td <= t <= t_next for t in slips):
            reasons.append("slip")
        if sel.any():
            for g in GAIN_NAMES:
                col = run.firmware[f"gain_{g}"][sel]
                if g != "leap" and np.ptp(col) > 0:
                    reasons.append("gain_change")
                    break
            if not run.firmware["armed"][sel].all():
                reasons.append("disarmed")
        if not lo:
            reasons.append("no_liftoff")
        xdot_td = _interp(run, "xdot", t_td)
        row = {
            "file": run.label,
            "stride": i,
            "t_td": t_td,
            "t_lo": t_lo,
            "t_next_td": t_next,
            "stance_s": stance_s,
            "flight_s": t_next - t_lo,
            "body": run.params.body.label,
            "beta_td": beta_td,
            "beta_lo": beta_lo,
            "gamma": beta_td - beta_lo,
            "beta_neutral": 0.5 * (beta_td - beta_lo),
            "beta_neutral_pred": xdot_td * stance_s / (2.0 * rho_l),
            "beta_cmd": float(run.firmware["td_angle_rad"][max(k_td - 1, 0)]),
            "xdot_td": xdot_td,
            "zdot_td": _interp(run, "zdot", t_td),
            "w_tan": w_tan,
            "w_rad": w_rad,
            "w_rad_lo": w_rad_lo,
            "kappa": -w_rad_lo / w_rad if w_rad != 0 else math.nan,
            "a1_td": float(a_td[0]),
            "a2_td": float(a_td[1]),
            "a1_lo": float(a_lo[0]),
            "a2_lo": float(a_lo[1]),
            "apex_z": apex,
            "speed_mean": (x_next - x_td) / (t_next - t_td),
            "stride_length": x_next - x_td,
            "peak_tau_tail": float(tail_tau[sel].max()) if sel.any() else 0.0,
            "valid": not reasons,
            "reason": ",".join(reasons),
            "tail_swing": float(np.ptp(run.truth["phi2"][sel])) if sel.any() else math.nan,
        }
        for g in GAIN_NAMES:
            row[f"gain_{g}"] = float(run.firmware[f"gain_{g}"][k_td])
        rows.append(row)
    cols = list(STRIDE_COLUMNS) + ["tail_swing"]
    return pd.DataFrame(rows, columns=cols)
