"""The robot's main controller (firmware), emulated: the paper's four decoupled template controllers.

Runs at 500 Hz from the robot's own sensing only (boom and motor encoders, motor currents); contact
is detected the way firmware can, from the leg length implied by the boom height and the leg angle
(the leg's extension is not sensed), never from the physics engine. Controllers (Table II):

- stance, tail: energy pump g_v = k_t x2 / (|x| + eps), x = (chi, chidot/omega), applied feed-forward
  as tau_t = -rho_t m_b g_v (a tail torque pushes the hip along the leg by
  (tau_t / (rho_t m_b)) cos(xi), xi = theta1 - phi2), scaled for the body's own pitch reaction
  where pitch is free;
- stance, hip: Raibert pitch correction tau_h = -g_p(a1, a1dot) = k_g k a1 + k_g a1dot;
- flight, hip: Raibert stepping, a PD servo of the absolute leg angle theta1 + phi1 to
  beta = xdot T_s / (2 rho_l) + k_p (xdot - xdot*) (+ the one-shot leap angle);
- flight, tail: shape reorientation tau_t = g_sh(a2, a2dot) = -k_g k a2 - k_g a2dot,

with a = M2 (phi1, phi2) and M2 from the profile. It also obeys the lab's frames (GainSet, Arm,
EStop, LabHeartbeat) and produces the controller's own frames (ControllerState, ControllerTargets,
GainAck, GainReport, Health) by DBC message and signal name.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from jerboa_lab.errors import ConfigError
from jerboa_lab.model.frames import ESTOP_MAGIC, AckStatus, Body, Fault, Mode
from jerboa_lab.model.profile import MOTORS, Profile
from jerboa_lab.sim2d.model import Sensors
from jerboa_lab.templates.controllers import (
    pitch_control,
    pump_accel,
    raibert_td_angle,
    shape_control,
)

HEARTBEAT_TIMEOUT_S = 0.5
TD_COMPRESSION_M = 0.0015
"""Estimated leg compression that declares touchdown."""
LO_COMPRESSION_M = 0.0005
"""Estimated compression below which the leg has certainly lifted off."""
MIN_PHASE_S = 0.02
"""Debounce: no phase change sooner than this after the last one."""
STANDING_S = 0.25
"""A stance longer than this is standing: the shape controller then also holds the tail (or gravity
would swing the uncontrolled tail round its joint)."""
LEG_KP_NM_PER_RAD = 3.0
"""Flight hip servo stiffness (the leg and hip rotors are light: about 4e-4 kg m^2)."""
LEG_KD_NMS_PER_RAD = 0.06
SWING_RAMP_S = 0.02
"""The flight hip servo's torque ramps up over this time after liftoff: the firmware declares
liftoff when the estimated leg force reaches zero, while the toe may still rest on the ground
with a newton or so; swinging it forward at full torque then drags it (a slip)."""
MIN_COS_XI = 0.35
"""The pump's 1/cos(xi) geometric correction is limited to 1/0.35."""
FLIGHT_FIT_MIN = 8
"""Flight ticks before the stepping controller uses the fitted flight speed."""
BATTERY_V = 22.2

ESTIMATE_FIELDS = ("x", "z", "xdot", "zdot", "phi1", "phi1dot", "theta1", "theta1dot", "phi2",
                   "phi2dot", "theta_s", "theta_sdot", "chi", "chidot")  # fmt: skip
"""The firmware's state estimate, :attr:`Firmware.estimate`."""

_STANCE, _FLIGHT = Mode.STANCE, Mode.FLIGHT  # looked up once: enum attribute access is slow
_STATUS_MESSAGES = ("ControllerState", "ControllerTargets", "Health", "GainReport")
_DEFAULT_CYCLE_S = {"ControllerState": 0.002, "ControllerTargets": 0.01, "Health": 0.1,
                    "GainReport": 0.5}  # fmt: skip


class _AlphaBeta:
    """Alpha-beta tracker: position and rate from a quantised position signal."""

    __slots__ = ("a", "b", "dt", "x", "v", "ready")

    def __init__(self, dt: float, alpha: float = 0.7, beta: float = 0.35):
        self.a, self.b, self.dt = alpha, beta, dt
        self.x = self.v = 0.0
        self.ready = False

    def update(self, meas: float, rate: float | None = None) -> None:
        if not self.ready:
            self.x, self.v, self.ready = meas, (rate or 0.0), True
            return
        xp = self.x + self.v * self.dt
        r = meas - xp
        self.x = xp + self.a * r
        self.v += self.b * r / self.dt


class Firmware:
    """The main controller. Call :meth:`on_frame` for every lab frame, :meth:`control` every tick."""

    def __init__(
        self,
        profile: Profile,
        body: Body | str,
        *,
        gains: Mapping[str, float] | None = None,
        armed: bool = False,
        require_heartbeat: bool = True,
        control_hz: float = 500.0,
        clamp_gains: bool = True,
    ):
        """``clamp_gains`` False keeps start gains outside the profile's bounds as given (the
        stability envelope explores beyond them); GainSet frames are clamped either way."""
        self.profile = profile
        self.body = Body.parse(body)
        self.require_heartbeat = require_heartbeat
        self.dt = 1.0 / control_hz
        self.gains: dict[str, float] = profile.default_gains()
        for name, value in (gains or {}).items():
            spec = profile.gains.get(name)
            if spec is None:
                raise ConfigError(f"unknown gain {name!r}; known: {', '.join(profile.gains)}")
            if not math.isfinite(float(value)):
                raise ConfigError(f"gain {name} must be finite, got {value}")
            self.gains[name] = spec.clamp(value)[0] if clamp_gains else float(value)
        self.pump_xi_correction = False
        """Divide the pump torque by cos(xi) too (see :meth:`_pump_torque`; not the paper's)."""
        self.gains_version = 0
        """Counts the changes of :attr:`gains` made through the firmware (GainSet, leap spent)."""
        self.pitch_control = self.body not in (Body.VERTICAL, Body.POINT_MASS)
        """Raibert pitch correction in stance; off on bodies whose pitch is locked (see docs)."""
        self.armed = bool(armed)
        self.mode = Mode.FLIGHT if self.armed else Mode.IDLE
        self.stride = 0
        self.faults = 0
        self.targets: dict[str, float] = {
            "td_angle_rad": 0.0,
            "pump_accel_mps2": 0.0,
            "target_speed_mps": self.gains["xdot_star"],
        }
        self._cmd: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)  # the command, as floats

        r = profile.robot
        (m11, _), (_, m22) = r.m2
        self._pump_lambda = float(m22 / (m11 - m22)) if self.pitch_control else 0.0
        """i_t / i_b on a body free to pitch (see :meth:`_pump_torque`), else 0."""
        self._rho_l, self._rho_t, self._m_b = r.leg_length_m, r.tail_length_m, r.body_mass_kg
        self._m2 = tuple(tuple(float(v) for v in row) for row in r.m2)
        self._omega = profile.leg.omega_radps
        self._k_leg = profile.leg.stiffness(r.total_mass_kg)
        self._c_leg = profile.leg.damping(r.total_mass_kg)
        self._stall = profile.torque.motor_stall_nm
        cal = [profile.motors[m] for m in MOTORS]
        self._dirs = tuple(float(c.direction) for c in cal)
        self._zeros = tuple(float(c.zero_rad) for c in cal)
        self._fx = _AlphaBeta(self.dt)
        self._fz = _AlphaBeta(self.dt)
        self._fp = _AlphaBeta(self.dt)
        self._t_phase = -math.inf
        self._last_hb: float | None = None
        self._outbox: list[tuple[str, dict[str, float]]] = []
        self._counters = dict.fromkeys(_STATUS_MESSAGES, 0)
        self._next_due = dict.fromkeys(_STATUS_MESSAGES, -math.inf)
        self._cycle = dict(_DEFAULT_CYCLE_S)
        for name in _STATUS_MESSAGES:
            try:
                ms = profile.db.get_message_by_name(name).cycle_time
            except KeyError:
                ms = None
            if ms:
                self._cycle[name] = ms / 1000.0
        self._report_idx = 0
        self._est: tuple[float, ...] = (math.nan,) * len(ESTIMATE_FIELDS)
        self._x_raw = 0.0  # x from the boom encoders this tick, before the tracker
        self._fl = [0.0, 0.0, 0.0, 0.0]  # flight fit: n, x0, sums of x and k x
        self._com_tail = r.tail_mass_kg * r.tail_length_m / r.total_mass_kg
        self.flight_speed_mps = math.nan
        """Forward CoM speed fitted over the flight so far (the stepping controller's input)."""
        b = profile.boom
        self._boom = (b.radius_m, b.pivot_height_m, b.yaw_zero_rad, b.elevation_zero_rad,
                      b.pitch_zero_rad)  # fmt: skip

    # ------------------------------------------------------------------------------ lab frames

    def on_frame(
        self, name: str, signals: Mapping[str, float], t: float
    ) -> list[tuple[str, dict[str, float]]]:
        """Handle one received lab frame; returns the frames to send in answer."""
        if name == "EStop":
            if int(round(float(signals.get("magic", -1)))) == ESTOP_MAGIC:
                self.armed = False
                self.mode = Mode.ESTOPPED
                self._cmd = (0.0, 0.0, 0.0, 0.0)
            return []
        if name == "Arm":
            if float(signals.get("arm", 0)) >= 0.5:
                self.armed = True
                self.mode = Mode.FLIGHT
                self.faults &= ~int(Fault.HEARTBEAT_LOST)
                self._last_hb = t
                self._t_phase = -math.inf
            else:
                self.armed = False
                self._cmd = (0.0, 0.0, 0.0, 0.0)
                if self.mode != Mode.ESTOPPED:
                    self.mode = Mode.IDLE
            return []
        if name == "LabHeartbeat":
            self._last_hb = t
            return []
        if name == "GainSet":
            return self._gain_set(signals)
        return []

    def _gain_set(self, signals: Mapping[str, float]) -> list[tuple[str, dict[str, float]]]:
        param = int(round(float(signals.get("param", -1))))
        seq = int(round(float(signals.get("seq", 0))))
        value = float(signals.get("value", math.nan))
        spec = self.profile.gain_by_id(param)
        if spec is None:
            return [("GainAck", _ack(param, seq, AckStatus.UNKNOWN_PARAM, 0.0))]
        current = self.gains[spec.name]
        if not self.armed or self.mode == Mode.ESTOPPED:
            return [("GainAck", _ack(param, seq, AckStatus.REJECTED_NOT_ARMED, current))]
        if not math.isfinite(value):
            return [("GainAck", _ack(param, seq, AckStatus.REJECTED_NOT_FINITE, current))]
        new, clamped = spec.clamp(value)
        self.gains[spec.name] = new
        self.gains_version += 1
        if spec.name == "xdot_star":
            self.targets["target_speed_mps"] = new
        status = AckStatus.CLAMPED if clamped else AckStatus.APPLIED
        return [
            ("GainAck", _ack(param, seq, status, new)),
            ("GainReport", {"param": float(param), "value": new}),
        ]

    # ------------------------------------------------------------------------------ control

    @property
    def command(self) -> np.ndarray:
        """Last per-motor torque command (motor frames, N*m); zeroed at once by EStop or disarm."""
        return np.array(self._cmd)

    @property
    def estimate(self) -> dict[str, float]:
        """The firmware's latest state estimate (x, z, xdot, zdot, phi1, theta_s, chi, ...)."""
        return dict(zip(ESTIMATE_FIELDS, self._est, strict=True))

    def _estimate(
        self,
        yaw_m: float,
        elev_m: float,
        pitch_m: float,
        pos: Sequence[float],
        vel: Sequence[float],
    ) -> tuple[float, ...]:
        """State estimate from the raw readings, in ESTIMATE_FIELDS order."""
        r, h, yaw0, elev0, pitch0 = self._boom
        elev = elev_m - elev0
        z = h + r * math.sin(elev)
        x = r * math.cos(elev) * (yaw_m - yaw0)
        self._x_raw = x
        phi1 = pitch_m - pitch0
        (d0, d1, d2, d3), (z0, z1, z2, z3) = self._dirs, self._zeros
        p0, p1, p2, p3 = pos  # unpacked once: this runs at 500 Hz
        v0, v1, v2, v3 = vel
        theta1 = 0.5 * (d0 * (p0 - z0) + d1 * (p1 - z1))
        theta1dot = 0.5 * (d0 * v0 + d1 * v1)
        phi2 = 0.5 * (d2 * (p2 - z2) + d3 * (p3 - z3))
        phi2dot = 0.5 * (d2 * v2 + d3 * v3)
        fx, fz, fp = self._fx, self._fz, self._fp
        if fp.ready:  # the three alpha-beta trackers, inlined (this runs at 500 Hz)
            a, b, dt = fx.a, fx.b, fx.dt
            bdt = b / dt
            xp = fx.x + fx.v * dt
            r_ = x - xp
            fx.x = x_f = xp + a * r_  # the new values kept in locals too, for the return
            fx.v = xdot = fx.v + bdt * r_
            xp = fz.x + fz.v * dt
            r_ = z - xp
            fz.x = z_f = xp + a * r_
            fz.v = zdot = fz.v + bdt * r_
            xp = fp.x + fp.v * dt
            r_ = phi1 - xp
            fp.x = xp + a * r_
            fp.v = phi1dot = fp.v + bdt * r_
        else:
            fx.update(x)
            fz.update(z)
            fp.update(phi1)
            x_f, xdot, z_f, zdot, phi1dot = fx.x, fx.v, fz.x, fz.v, fp.v
        ts = theta1 + phi1
        tsdot = theta1dot + phi1dot
        c = math.cos(ts)
        if c < 0.2:
            c = 0.2
        theta2 = z_f / c
        theta2dot = (zdot * c + z_f * math.sin(ts) * tsdot) / (c * c)
        return (x_f, z_f, xdot, zdot, phi1, phi1dot, theta1, theta1dot, phi2, phi2dot, ts, tsdot,
                self._rho_l - theta2, -theta2dot)  # fmt: skip

    def control(self, t: float, sensors: Sensors) -> np.ndarray:
        """One 500 Hz tick: estimate, switch phase, run the template controllers.

        Returns the 4 motor torque commands (motor frames, N*m, limited to the motors' stall).
        """
        return self.control_values(
            t,
            float(sensors.boom_yaw_rad),
            float(sensors.boom_elevation_rad),
            float(sensors.body_pitch_rad),
            [float(v) for v in sensors.motor_pos_rad],
            [float(v) for v in sensors.motor_vel_radps],
        )

    def control_values(
        self,
        t: float,
        boom_yaw_rad: float,
        boom_elevation_rad: float,
        body_pitch_rad: float,
        motor_pos_rad: Sequence[float],
        motor_vel_radps: Sequence[float],
    ) -> np.ndarray:
        """:meth:`control` from the readings as plain floats."""
        self._control(
            t, boom_yaw_rad, boom_elevation_rad, body_pitch_rad, motor_pos_rad, motor_vel_radps
        )
        return np.array(self._cmd)

    def _control(
        self,
        t: float,
        boom_yaw_rad: float,
        boom_elevation_rad: float,
        body_pitch_rad: float,
        motor_pos_rad: Sequence[float],
        motor_vel_radps: Sequence[float],
    ) -> None:
        """:meth:`control_values` leaving the command in ``_cmd`` only (the hot loop's form)."""
        e = self._estimate(
            boom_yaw_rad, boom_elevation_rad, body_pitch_rad, motor_pos_rad, motor_vel_radps
        )
        self._est = e
        if self.armed and self.require_heartbeat:
            if self._last_hb is None:
                self._last_hb = t
            elif t - self._last_hb > HEARTBEAT_TIMEOUT_S:
                self.armed = False
                self.mode = Mode.FAULT
                self.faults |= int(Fault.HEARTBEAT_LOST)
        tg = self.targets
        if not self.armed:
            self._cmd = (0.0, 0.0, 0.0, 0.0)
            tg["pump_accel_mps2"] = 0.0
            return

        _x, _z, xdot, _zd, phi1, phi1d, theta1, _th1d, phi2, phi2d, ts, tsd, chi, chidot = e
        mode = self.mode
        if t - self._t_phase >= MIN_PHASE_S:  # debounced: no phase change sooner
            # the phase tests here, the changes in _touchdown / _liftoff: no call on the ticks
            # (nearly all) that change nothing
            if mode != _STANCE and chi > TD_COMPRESSION_M:
                mode = self._touchdown(t)
            elif (
                mode == _STANCE
                and (
                    chi < LO_COMPRESSION_M
                    or (chidot < 0 and self._k_leg * chi + self._c_leg * chidot <= 0)
                )
                or mode not in (_STANCE, _FLIGHT)
            ):
                mode = self._liftoff(t)
        g = self.gains
        k_g, k = g["k_g"], g["k"]
        (m11, m12), (m21, m22) = self._m2
        # the paper's four controllers (jerboa_lab.templates.controllers), played back unchanged
        if mode == _STANCE:
            gv = pump_accel(chi, chidot, self._omega, g["k_t"], g["eps"])  # floats in, float out
            tau_t = self._pump_torque(gv, theta1, phi2)
            if t - self._t_phase > STANDING_S:  # standing, not hopping: keep the tail up too
                a2, a2d = m21 * phi1 + m22 * phi2, m21 * phi1d + m22 * phi2d
                tau_t += shape_control(a2, a2d, k, k_g)
            tau_h = 0.0
            if self.pitch_control:  # tau_h = -g_p(a1, a1dot)
                a1, a1d = m11 * phi1 + m12 * phi2, m11 * phi1d + m12 * phi2d
                tau_h = -pitch_control(a1, a1d, k, k_g)
            tg["pump_accel_mps2"] = gv
        else:
            beta = self._td_angle(self._flight_speed(phi1, phi1 + phi2, xdot))
            tau_h = LEG_KP_NM_PER_RAD * (beta - ts) - LEG_KD_NMS_PER_RAD * tsd
            since = t - self._t_phase
            if since < SWING_RAMP_S:  # the toe may still touch the ground: swing it gently
                tau_h *= since / SWING_RAMP_S
            a2, a2d = m21 * phi1 + m22 * phi2, m21 * phi1d + m22 * phi2d
            tau_t = shape_control(a2, a2d, k, k_g)
            tg["td_angle_rad"] = beta
            tg["pump_accel_mps2"] = 0.0
        lim = self._stall
        d0, d1, d2, d3 = self._dirs
        h, tt = 0.5 * tau_h, 0.5 * tau_t
        c0, c1, c2, c3 = d0 * h, d1 * h, d2 * tt, d3 * tt
        self._cmd = (
            lim if c0 > lim else -lim if c0 < -lim else c0,
            lim if c1 > lim else -lim if c1 < -lim else c1,
            lim if c2 > lim else -lim if c2 < -lim else c2,
            lim if c3 > lim else -lim if c3 < -lim else c3,
        )

    def _pump_torque(self, gv: float, theta1: float, phi2: float) -> float:
        """Tail torque that gives the leg the pump's acceleration ``gv`` on chi.

        The paper's pump is feed-forward: tau = -rho_t m_b gv (Table II, modulo scaling), so the
        force on the leg spring depends on the commanded torque only, not on how far the tail
        has swung; that is why its hop height hardly changes with the tail's mass (the lighter
        tail swings further). The tail torque pushes the hip along the leg by
        tau cos(xi)/(rho_t m_b), xi = theta1 - phi2 (domain.md), about tau/(rho_t m_b) while the
        tail is near the leg's normal. On a body free to pitch, the reaction turns the body the
        other way, and the body's CoM (ahead of the hip, balancing the tail) swings about the
        hip: that adds tau lambda cos(theta1)/(rho_t m_b), lambda = m_b d rho_t / i_b = i_t / i_b
        for the balanced robot (m_b d = m_t rho_t), from the profile's M2: a property of the
        body and the leg angle, not of the tail's swing. Hence
        tau = -rho_t m_b gv / (1 + lambda cos(theta1)) (lambda = 0 where pitch is locked).

        ``pump_xi_correction`` (off by default) divides by cos(xi) + lambda cos(theta1) instead
        (each cosine limited to MIN_COS_XI): the push along the leg stays at the commanded value
        however far the tail swings, so a lighter tail, which swings further, gets more torque
        and hops higher (docs/sim2d.md, 'Tail mass').
        """
        den = 1.0
        if self.pump_xi_correction:
            den = math.cos(theta1 - phi2)
            if den < MIN_COS_XI:
                den = MIN_COS_XI
        lam = self._pump_lambda
        if lam:
            c1 = math.cos(theta1)
            den += lam * (c1 if c1 > MIN_COS_XI else MIN_COS_XI)
        return -self._rho_t * self._m_b * gv / den

    def _flight_speed(self, phi1: float, phi: float, xdot_tracker: float) -> float:
        """Forward speed for the stepping controller: the robot's CoM speed, fitted over the flight.

        In flight nothing pushes the robot along the boom, so its CoM moves at constant speed
        while the hip does not: the shape controller's return swing of the tail decelerates the
        hip by about 0.3 m/s^2. The firmware knows where the tail is (its encoders, phi =
        phi1 + phi2), so x_com = x - (m_t rho_t / m) cos(phi) (the tail's share of the CoM
        offset), plus (m_t rho_t / m) cos(phi1) where the body pitches: its own CoM, by design
        balancing the tail (m_c d = m_t rho_t), turns about the hip too. A least-squares line
        through the flight's x_com
        readings averages the boom encoder's quantisation (0.46 mm a count on the 1.2 m boom,
        about one count a tick at 0.2 m/s; the 500 Hz tracker's rate is off by up to 0.08 m/s)
        down to a few mm/s. The tracker's rate serves for the first FLIGHT_FIT_MIN ticks.
        """
        f = self._fl
        k = f[0]
        x = self._x_raw - self._com_tail * math.cos(phi)
        if self.pitch_control:  # the body's CoM, balancing the tail, turns about the hip too
            x += self._com_tail * math.cos(phi1)
        if k == 0.0:
            f[1] = x
        x -= f[1]
        f[2] += x
        f[3] += k * x
        f[0] = n = k + 1.0
        if n < FLIGHT_FIT_MIN:
            return xdot_tracker
        s1 = 0.5 * n * k  # sums of k and k^2 over k = 0 .. n-1
        s2 = s1 * (2.0 * k + 1.0) / 3.0
        v = (n * f[3] - s1 * f[2]) / ((n * s2 - s1 * s1) * self.dt)
        self.flight_speed_mps = v
        return v

    def _td_angle(self, xdot: float) -> float:
        """Raibert stepping: beta = xdot T_s / (2 rho_l) + k_p (xdot - xdot*), plus any leap."""
        g = self.gains
        beta = raibert_td_angle(xdot, g["t_s"], self._rho_l, g["k_p"], g["xdot_star"])
        if g["leap"] > 0.0:
            direction = 1.0 if (g["xdot_star"] if abs(xdot) < 0.05 else xdot) >= 0 else -1.0
            beta += direction * g["leap"]
        return beta

    def _touchdown(self, t: float) -> Mode:
        """Enter stance at ``t`` (:meth:`_control` tests when: estimated compression above
        TD_COMPRESSION_M); a pending leap is spent."""
        self.mode = _STANCE
        self._t_phase = t
        self.stride += 1
        if self.gains["leap"] != 0.0:  # the leap was this touchdown: one shot, now spent
            self.gains["leap"] = 0.0
            self.gains_version += 1
            self._outbox.append(
                ("GainReport", {"param": float(self.profile.gains["leap"].id), "value": 0.0})
            )
        return _STANCE

    def _liftoff(self, t: float) -> Mode:
        """Enter flight at ``t`` (:meth:`_control` tests when: compression below
        LO_COMPRESSION_M, or the estimated leg force at zero while extending)."""
        self.mode = _FLIGHT
        self._t_phase = t
        self._fl[0] = 0.0  # a new flight: a new speed fit
        self._fl[2] = self._fl[3] = 0.0
        return _FLIGHT

    # ------------------------------------------------------------------------------ own frames

    def periodic(self, t: float) -> list[tuple[str, dict[str, float]]]:
        """Controller frames due at time ``t`` (call every tick): ControllerState (2 ms),
        ControllerTargets (10 ms), Health (100 ms), one GainReport round-robin (500 ms, so every
        gain is reported every 4 s), and any queued reports (e.g. the leap gain spent)."""
        out, self._outbox = self._outbox, []
        for name in _STATUS_MESSAGES:
            if t + 1e-9 < self._next_due[name]:
                continue
            period = self._cycle[name]
            nxt = self._next_due[name] + period
            self._next_due[name] = nxt if nxt > t else t + period
            out.append((name, self._status(name)))
        return out

    def _status(self, name: str) -> dict[str, float]:
        c = self._counters[name] if name != "GainReport" else 0
        if name != "GainReport":
            self._counters[name] = (c + 1) % 256
        if name == "ControllerState":
            return {
                "mode": float(self.mode),
                "body": float(self.body),
                "stride": float(self.stride % 65536),
                "armed": float(self.armed),
                "counter": float(c),
            }
        if name == "ControllerTargets":
            return {
                "td_angle": self.targets["td_angle_rad"],
                "pump_accel": self.targets["pump_accel_mps2"],
                "target_speed": self.targets["target_speed_mps"],
                "counter": float(c),
            }
        if name == "Health":
            return {"battery": BATTERY_V, "faults": float(self.faults), "counter": float(c)}
        specs = list(self.profile.gains.values())
        spec = specs[self._report_idx % len(specs)]
        self._report_idx += 1
        return {"param": float(spec.id), "value": self.gains[spec.name]}

    @property
    def torque_enabled(self) -> bool:
        """Whether the motor drivers should be enabled (MotorCommand.mode)."""
        return self.armed and self.mode in (Mode.STANCE, Mode.FLIGHT)


def _ack(param: int, seq: int, status: AckStatus, value: float) -> dict[str, float]:
    return {"param": float(param), "seq": float(seq), "status": float(status), "value": value}
