"""The robot's main controller (firmware), emulated: the paper's four decoupled template controllers.

Runs at 500 Hz from the robot's own sensing only (boom and motor encoders, motor currents); contact
is detected the way firmware can, from the leg length implied by the boom height and the leg angle
(the leg's extension is not sensed), never from the physics engine. Controllers (Table II):

- stance, tail: energy pump g_v = k_t x2 / (|x| + eps), x = (chi, chidot/omega), applied as
  tau_t = -rho_t m_b g_v / cos(xi), xi = theta1 - phi2 (a tail torque pushes the hip along the leg by
  (tau_t / (rho_t m_b)) cos(xi));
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
from collections.abc import Mapping

import numpy as np

from jerboa_lab.errors import ConfigError
from jerboa_lab.model.frames import ESTOP_MAGIC, AckStatus, Body, Fault, Mode
from jerboa_lab.model.profile import MOTORS, Profile
from jerboa_lab.sim2d.model import Sensors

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
MIN_COS_XI = 0.35
"""The pump's 1/cos(xi) geometric correction is limited to 1/0.35."""
BATTERY_V = 22.2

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
    ):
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
            self.gains[name] = spec.clamp(value)[0]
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
        self.command = np.zeros(4)
        """Last per-motor torque command (motor frames); zeroed at once by EStop or disarm."""

        r = profile.robot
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
        self.estimate: dict[str, float] = {}
        """The firmware's latest state estimate (x, z, xdot, zdot, phi1, theta_s, chi, ...)."""

    # ------------------------------------------------------------------------------ lab frames

    def on_frame(
        self, name: str, signals: Mapping[str, float], t: float
    ) -> list[tuple[str, dict[str, float]]]:
        """Handle one received lab frame; returns the frames to send in answer."""
        if name == "EStop":
            if int(round(float(signals.get("magic", -1)))) == ESTOP_MAGIC:
                self.armed = False
                self.mode = Mode.ESTOPPED
                self.command = np.zeros(4)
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
                self.command = np.zeros(4)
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
        if spec.name == "xdot_star":
            self.targets["target_speed_mps"] = new
        status = AckStatus.CLAMPED if clamped else AckStatus.APPLIED
        return [
            ("GainAck", _ack(param, seq, status, new)),
            ("GainReport", {"param": float(param), "value": new}),
        ]

    # ------------------------------------------------------------------------------ control

    def _estimate(self, s: Sensors) -> dict[str, float]:
        b = self.profile.boom
        elev = s.boom_elevation_rad - b.elevation_zero_rad
        yaw = s.boom_yaw_rad - b.yaw_zero_rad
        z = b.pivot_height_m + b.radius_m * math.sin(elev)
        x = b.radius_m * math.cos(elev) * yaw
        phi1 = s.body_pitch_rad - b.pitch_zero_rad
        d, zr = self._dirs, self._zeros
        pos, vel = [float(v) for v in s.motor_pos_rad], [float(v) for v in s.motor_vel_radps]
        theta1 = 0.5 * (d[0] * (pos[0] - zr[0]) + d[1] * (pos[1] - zr[1]))
        theta1dot = 0.5 * (d[0] * vel[0] + d[1] * vel[1])
        phi2 = 0.5 * (d[2] * (pos[2] - zr[2]) + d[3] * (pos[3] - zr[3]))
        phi2dot = 0.5 * (d[2] * vel[2] + d[3] * vel[3])
        self._fx.update(x)
        self._fz.update(z)
        self._fp.update(phi1)
        z_f, zdot = self._fz.x, self._fz.v
        phi1dot = self._fp.v
        ts = theta1 + phi1
        tsdot = theta1dot + phi1dot
        c = max(math.cos(ts), 0.2)
        theta2 = z_f / c
        theta2dot = (zdot * c + z_f * math.sin(ts) * tsdot) / (c * c)
        return {
            "x": self._fx.x,
            "z": z_f,
            "xdot": self._fx.v,
            "zdot": zdot,
            "phi1": phi1,
            "phi1dot": phi1dot,
            "theta1": theta1,
            "theta1dot": theta1dot,
            "phi2": phi2,
            "phi2dot": phi2dot,
            "theta_s": ts,
            "theta_sdot": tsdot,
            "chi": self._rho_l - theta2,
            "chidot": -theta2dot,
        }

    def control(self, t: float, sensors: Sensors) -> np.ndarray:
        """One 500 Hz tick: estimate, switch phase, run the template controllers.

        Returns the 4 motor torque commands (motor frames, N*m, limited to the motors' stall).
        """
        e = self._estimate(sensors)
        self.estimate = e
        if self.armed and self.require_heartbeat:
            if self._last_hb is None:
                self._last_hb = t
            elif t - self._last_hb > HEARTBEAT_TIMEOUT_S:
                self.armed = False
                self.mode = Mode.FAULT
                self.faults |= int(Fault.HEARTBEAT_LOST)
        if not self.armed:
            self.command = np.zeros(4)
            self.targets["pump_accel_mps2"] = 0.0
            return self.command

        self._switch_phase(t, e)
        g = self.gains
        (m11, m12), (m21, m22) = self._m2
        p1, p2, p1d, p2d = e["phi1"], e["phi2"], e["phi1dot"], e["phi2dot"]
        a = (m11 * p1 + m12 * p2, m21 * p1 + m22 * p2)
        adot = (m11 * p1d + m12 * p2d, m21 * p1d + m22 * p2d)
        if self.mode == Mode.STANCE:
            x1, x2 = e["chi"], e["chidot"] / self._omega
            gv = g["k_t"] * x2 / (math.hypot(x1, x2) + g["eps"])
            cxi = max(math.cos(e["theta1"] - e["phi2"]), MIN_COS_XI)
            tau_t = -self._rho_t * self._m_b * gv / cxi
            if t - self._t_phase > STANDING_S:  # standing, not hopping: keep the tail up too
                tau_t += -g["k_g"] * (g["k"] * a[1] + adot[1])
            tau_h = g["k_g"] * (g["k"] * a[0] + adot[0]) if self.pitch_control else 0.0
            self.targets["pump_accel_mps2"] = gv
        else:
            beta = self._td_angle(e["xdot"])
            tau_h = LEG_KP_NM_PER_RAD * (beta - e["theta_s"]) - LEG_KD_NMS_PER_RAD * e["theta_sdot"]
            tau_t = -g["k_g"] * (g["k"] * a[1] + adot[1])
            self.targets["td_angle_rad"] = beta
            self.targets["pump_accel_mps2"] = 0.0
        lim = self._stall
        d = self._dirs
        h, tt = 0.5 * tau_h, 0.5 * tau_t
        self.command = np.array(
            [min(max(d[i] * v, -lim), lim) for i, v in enumerate((h, h, tt, tt))]
        )
        return self.command

    def _td_angle(self, xdot: float) -> float:
        """Raibert stepping: beta = xdot T_s / (2 rho_l) + k_p (xdot - xdot*), plus any leap."""
        g = self.gains
        beta = xdot * g["t_s"] / (2.0 * self._rho_l) + g["k_p"] * (xdot - g["xdot_star"])
        if g["leap"] > 0.0:
            direction = 1.0 if (g["xdot_star"] if abs(xdot) < 0.05 else xdot) >= 0 else -1.0
            beta += direction * g["leap"]
        return beta

    def _switch_phase(self, t: float, e: Mapping[str, float]) -> None:
        if t - self._t_phase < MIN_PHASE_S:
            return
        chi, chidot = e["chi"], e["chidot"]
        if self.mode != Mode.STANCE and chi > TD_COMPRESSION_M:
            self.mode = Mode.STANCE
            self._t_phase = t
            self.stride += 1
            if self.gains["leap"] != 0.0:  # the leap was this touchdown: one shot, now spent
                self.gains["leap"] = 0.0
                self._outbox.append(
                    ("GainReport", {"param": float(self.profile.gains["leap"].id), "value": 0.0})
                )
        elif (
            self.mode == Mode.STANCE
            and (
                chi < LO_COMPRESSION_M
                or (chidot < 0 and self._k_leg * chi + self._c_leg * chidot <= 0)
            )
            or self.mode not in (Mode.STANCE, Mode.FLIGHT)
        ):
            self.mode = Mode.FLIGHT
            self._t_phase = t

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
