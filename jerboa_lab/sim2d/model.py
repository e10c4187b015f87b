"""The physical model: a planar tailed monoped on a boom, in pymunk.

Rigid bodies: the chassis (mass, inertia, CoM offset from the hip), a tail point mass on a revolute
joint at the hip, a light thigh rotating about the hip and a light toe on a prismatic shank (pymunk
groove joint, hard stops at both ends) with a spring and a real damper in parallel. The toe is a
small non-rotating circle that sticks to the ground by friction. The three bodies of the paper are
made by adding real constraints (``vertical``: theta1, x and phi1 locked; ``point-mass``: phi1
locked; ``planar``: all free). The boom is a planar constraint only: x is the arc length along the
boom path and the boom's own mass is ignored.

Signs follow docs/sim2d.md and the shared domain digest: x forward, z up, angles and torques CCW
seen from the robot's right side; leg angle 0 = straight down, toe at hip + theta2 (sin, -cos);
tail angle 0 = pointing straight aft.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import pymunk
from pymunk._chipmunk_cffi import lib as _cp  # direct calls in the hot loop (pymunk's own C API)

from jerboa_lab.model.profile import MOTORS, Profile, load_profile
from jerboa_lab.sim2d.params import SimParams

_TOE, _GROUND = 1, 2
SLIP_SPEED_MPS = 0.05
"""Toe speed along the ground, while in contact, above which the toe counts as slipping."""
SLIP_GRACE_S = 0.002
"""The toe's own impact speed is arrested within this time after touchdown; slip counts after."""
FALL_HEIGHT_M = 0.045
"""Hip height below which the robot has fallen (leg at its compression stop or lying flat)."""
FALL_PITCH_RAD = math.pi / 3
DEBOUNCE_S = 0.005
"""A contact lost and regained within this time is one stance, not two."""


@dataclass
class TrueState:
    """Ground-truth state of the simulated robot (hip frame, conventions of docs/sim2d.md)."""

    t: float = 0.0
    x: float = 0.0
    z: float = 0.15
    xdot: float = 0.0
    zdot: float = 0.0
    phi1: float = 0.0
    phi1dot: float = 0.0
    theta1: float = 0.0
    theta1dot: float = 0.0
    theta2: float = 0.105
    theta2dot: float = 0.0
    phi2: float = 0.0
    phi2dot: float = 0.0
    in_contact: bool = False
    toe_x: float = 0.0
    slipping: bool = False
    leg_force_n: float = 0.0


TRUE_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(TrueState))


@dataclass
class Sensors:
    """What the robot's own sensors read, before quantisation (the CAN layer quantises).

    Boom encoders invert the boom geometry (z = h_pivot + R sin(elev), x = R cos(elev) yaw) with the
    profile's zero offsets added back. Motor arrays are in MOTORS order, each in its motor's own
    frame: encoder = zero_rad + direction * joint angle.
    """

    boom_yaw_rad: float
    boom_elevation_rad: float
    body_pitch_rad: float
    motor_pos_rad: np.ndarray
    motor_vel_radps: np.ndarray
    motor_current_a: np.ndarray


SENSOR_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(Sensors))


class HopperSim:
    """The simulated robot's physics. ``step`` advances it under per-motor torques."""

    def __init__(
        self,
        params: SimParams,
        *,
        seed: int = 0,
        initial: TrueState | None = None,
        profile: Profile | None = None,
    ):
        self.params = params
        self.profile = load_profile(profile)
        self.seed = seed
        self.events: list[tuple[str, float]] = []
        self._rng = np.random.default_rng(seed)
        cal = [self.profile.motors[m] for m in MOTORS]
        self._dir = np.array([c.direction for c in cal], dtype=np.float64)
        self._zero = np.array([c.zero_rad for c in cal], dtype=np.float64)
        self.applied_motor_torque_nm = np.zeros(4)
        """Per-motor torque applied in the last step, motor frames, after saturation."""
        self.applied_joint_torque_nm = (0.0, 0.0)
        self._current = np.zeros(4)
        """(hip, tail) joint torques applied in the last step."""
        self._k = params.leg_stiffness_npm
        self._c = params.leg_damping_nspm
        self._n = 0  # physics steps taken
        self._in_contact = False
        self._slipping = False
        self._fallen = False
        self._t_loaded = 0.0
        self._t_begin = 0.0
        self._build()
        self._cp_bodies = tuple(b._body for b in (self.chassis, self.thigh, self.tail, self.toe))
        self._dirs = tuple(float(v) for v in self._dir)
        self._tau_last = [0.0, 0.0, 0.0, 0.0]
        tq = self.profile.torque
        self._kt = tq.kt_nm_per_a if tq.current_a is None else None
        self.reset(initial if initial is not None else self.default_initial())

    # ------------------------------------------------------------------------------ building

    def _build(self) -> None:
        p = self.params
        space = pymunk.Space()
        space.gravity = (0.0, -p.gravity_mps2)
        space.iterations = 10
        space.collision_slop = 1e-4
        space.collision_bias = 0.9**1000  # 10 % of any overlap removed per millisecond
        self.space = space

        self.chassis = pymunk.Body(p.chassis_mass_kg, p.body_inertia_kgm2)
        self.chassis.center_of_gravity = p.com_offset_m
        self.thigh = pymunk.Body(p.leg_mass_kg, p.leg_inertia_kgm2)
        self.toe = pymunk.Body(p.toe_mass_kg, math.inf)  # a point: it never rotates
        self.tail = pymunk.Body(p.tail_mass_kg, p.tail_own_inertia_kgm2)
        self.tail.center_of_gravity = (-p.tail_length_m, 0.0)
        toe_shape = pymunk.Circle(self.toe, p.toe_radius_m)
        toe_shape.friction = p.friction
        toe_shape.elasticity = 0.0
        toe_shape.collision_type = _TOE
        ground = pymunk.Segment(
            space.static_body, (-1e6, -p.toe_radius_m), (1e6, -p.toe_radius_m), 0.0
        )
        ground.friction = 1.0
        ground.elasticity = 0.0
        ground.collision_type = _GROUND
        space.add(self.chassis, self.thigh, self.toe, self.tail, toe_shape, ground)

        joints: list[pymunk.Constraint] = [
            pymunk.PivotJoint(self.chassis, self.thigh, (0.0, 0.0), (0.0, 0.0)),
            pymunk.PivotJoint(self.chassis, self.tail, (0.0, 0.0), (0.0, 0.0)),
            pymunk.GrooveJoint(
                self.thigh, self.toe, (0.0, -p.leg_min_length_m), (0.0, -p.leg_length_m), (0, 0)
            ),
        ]
        self._locks: dict[str, pymunk.Constraint] = {}
        if "phi1" in p.locks:
            self._locks["phi1"] = pymunk.GearJoint(space.static_body, self.chassis, 0.0, 1.0)
        if "theta1" in p.locks:
            self._locks["theta1"] = pymunk.GearJoint(self.chassis, self.thigh, 0.0, 1.0)
        if "x" in p.locks:
            self._locks["x"] = pymunk.GrooveJoint(
                space.static_body, self.chassis, (0.0, -100.0), (0.0, 100.0), (0.0, 0.0)
            )
        bias = 0.5 ** (p.physics_hz / 200.0)  # ~0.35 % of joint error fixed per step at 2 kHz
        for j in [*joints, *self._locks.values()]:
            j.error_bias = bias
        space.add(*joints, *self._locks.values())
        space.on_collision(_TOE, _GROUND, begin=self._on_begin, separate=self._on_sep)

    # ------------------------------------------------------------------------------ contact

    def _on_begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        t = self._t_end
        self._in_contact = True
        self._t_loaded = t
        self._t_begin = t
        if self.events and self.events[-1][0] == "lo" and t - self.events[-1][1] < DEBOUNCE_S:
            self.events.pop()  # chatter: the same stance continues
        else:
            self.events.append(("td", t))

    def _on_sep(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        if self._in_contact:
            self._in_contact = False
            self._slipping = False
            self.events.append(("lo", self._t_loaded))  # when the ground force reached zero

    # ------------------------------------------------------------------------------ state

    @property
    def t(self) -> float:
        return self._n / self.params.physics_hz

    def default_initial(self) -> TrueState:
        """At rest in the air, leg straight down, 40 mm above touchdown; the seed jitters it."""
        p = self.params
        j = self._rng.uniform(-1.0, 1.0, size=3)
        return TrueState(
            z=p.leg_length_m + 0.04 + 0.002 * j[0],
            phi1=0.0 if "phi1" in p.locks else 0.01 * j[1],
            phi2=0.02 * j[2],
            theta2=p.leg_length_m,
        )

    def reset(self, s: TrueState) -> None:
        """Place every body at state ``s`` (locked DOFs forced to their locks; time starts at s.t).

        A state ``in_contact`` puts the toe on the ground at the given leg angle (z adjusted), so a
        measured touchdown state starts a stance at once.
        """
        p = self.params
        x, z, xd, zd = s.x, s.z, s.xdot, s.zdot
        phi1, phi1d, th1, th1d = s.phi1, s.phi1dot, s.theta1, s.theta1dot
        if "phi1" in p.locks:
            phi1, phi1d = 0.0, 0.0
        if "theta1" in p.locks:
            th1, th1d = 0.0, 0.0
        if "x" in p.locks:
            xd = 0.0
        th2 = min(max(s.theta2, p.leg_min_length_m), p.leg_length_m)
        th2d = s.theta2dot if th2 < p.leg_length_m else min(s.theta2dot, 0.0)
        ts, tsd = phi1 + th1, phi1d + th1d
        if s.in_contact:
            z = th2 * math.cos(ts) - 2e-5  # toe centre a hair into the ground
        self._n = int(round(s.t * p.physics_hz))
        self._t_end = self.t
        hip = pymunk.Vec2d(x, z)
        v = pymunk.Vec2d(xd, zd)
        for b in (self.chassis, self.thigh, self.tail):
            b.position = hip
        self.chassis.angle, self.chassis.angular_velocity = phi1, phi1d
        self.thigh.angle, self.thigh.angular_velocity = ts, tsd
        self.tail.angle = phi1 + s.phi2
        self.tail.angular_velocity = phi1d + s.phi2dot
        for b in (self.chassis, self.thigh, self.tail):
            b.velocity = (0.0, 0.0)
            b.velocity = v - b.velocity_at_local_point((0.0, 0.0))  # so that the hip moves at v
        u = pymunk.Vec2d(math.sin(ts), -math.cos(ts))
        self.toe.position = hip + th2 * u
        self.toe.velocity = v + th2d * u + th2 * tsd * pymunk.Vec2d(math.cos(ts), math.sin(ts))
        if "x" in self._locks:
            lock = self._locks["x"]
            lock.groove_a = (x, -100.0)
            lock.groove_b = (x, 100.0)
        self.space.reindex_shapes_for_body(self.toe)
        self._in_contact = False
        self._slipping = False

    def _read(self) -> tuple:
        """State values in TRUE_FIELDS order."""
        c = self.chassis._body
        hp = _cp.cpBodyGetPosition(c)
        x, z = hp.x, hp.y
        phi1 = _cp.cpBodyGetAngle(c)
        phi1d = _cp.cpBodyGetAngularVelocity(c)
        th = self.thigh._body
        hv = _cp.cpBodyGetVelocity(th)  # the thigh's CoG is the hip
        vx, vz = hv.x, hv.y
        ts = _cp.cpBodyGetAngle(th)
        tsd = _cp.cpBodyGetAngularVelocity(th)
        toe = self.toe._body
        tp, tv = _cp.cpBodyGetPosition(toe), _cp.cpBodyGetVelocity(toe)
        dx, dz = tp.x - x, tp.y - z
        th2 = math.sqrt(dx * dx + dz * dz)
        th2d = (dx * (tv.x - vx) + dz * (tv.y - vz)) / th2
        force = self._k * (self.params.leg_length_m - th2) - self._c * th2d
        tail = self.tail._body
        return (
            self.t,
            x,
            z,
            vx,
            vz,
            phi1,
            phi1d,
            ts - phi1,
            tsd - phi1d,
            th2,
            th2d,
            _cp.cpBodyGetAngle(tail) - phi1,
            _cp.cpBodyGetAngularVelocity(tail) - phi1d,
            self._in_contact,
            tp.x,
            self._slipping,
            force,
        )

    @property
    def state(self) -> TrueState:
        return TrueState(*self._read())

    @property
    def fallen(self) -> bool:
        return self._fallen

    def sensors(self, state: TrueState | None = None) -> Sensors:
        """The robot's own sensor readings for the current (or given) true state."""
        s = self.state if state is None else state
        b = self.profile.boom
        sin_e = min(max((s.z - b.pivot_height_m) / b.radius_m, -1.0), 1.0)
        elev = math.asin(sin_e)
        yaw = s.x / (b.radius_m * math.cos(elev))
        joint = np.array([s.theta1, s.theta1, s.phi2, s.phi2, s.theta1dot, s.theta1dot,
                          s.phi2dot, s.phi2dot])  # fmt: skip
        return Sensors(
            boom_yaw_rad=yaw + b.yaw_zero_rad,
            boom_elevation_rad=elev + b.elevation_zero_rad,
            body_pitch_rad=s.phi1 + b.pitch_zero_rad,
            motor_pos_rad=self._zero + self._dir * joint[:4],
            motor_vel_radps=self._dir * joint[4:],
            motor_current_a=self._current.copy(),
        )

    # ------------------------------------------------------------------------------ stepping

    def step(self, dt: float, motor_torque_nm: np.ndarray) -> None:
        """Advance ``dt`` seconds under per-motor torques (motor frames), saturated at stall."""
        p = self.params
        n = max(1, int(round(dt * p.physics_hz)))
        h = 1.0 / p.physics_hz
        stall = p.motor_stall_nm
        tau = [min(max(float(v), -stall), stall) for v in motor_torque_nm]
        if len(tau) != 4:
            raise ValueError("motor_torque_nm needs one torque per motor (4)")
        if tau != self._tau_last:
            self._tau_last = tau
            self.applied_motor_torque_nm = np.array(tau)
            if self._kt is not None:  # plain K_T: skip the general (table) conversion
                self._current = self.applied_motor_torque_nm / self._kt
            else:
                self._current = np.asarray(self.profile.torque.current(tau), dtype=np.float64)
        d = self._dirs
        tau_h = d[0] * tau[0] + d[1] * tau[1]
        tau_t = d[2] * tau[2] + d[3] * tau[3]
        self.applied_joint_torque_nm = (tau_h, tau_t)
        chassis, thigh, tail, toe = self._cp_bodies
        space = self.space
        get_p, get_v = _cp.cpBodyGetPosition, _cp.cpBodyGetVelocity
        set_f, set_t, cp_step = _cp.cpBodySetForce, _cp.cpBodySetTorque, _cp.cpSpaceStep
        at_point = _cp.cpBodyApplyForceAtWorldPoint
        tau_c = -tau_h - tau_t
        k, c, rest = self._k, self._c, p.leg_length_m
        toe_weight = p.toe_mass_kg * p.gravity_mps2
        sqrt = math.sqrt
        if space._bodies_to_check:
            space.step(0.0)  # let pymunk validate newly added bodies once
        space._locked = True
        try:
            for _ in range(n):
                # The shank: a linear spring and a real (explicit) damper along hip -> toe.
                # pymunk's DampedSpring damps with the two bodies' own masses only, which is not
                # a physical damper when the thigh is pinned to a heavy chassis.
                hp, hv, tp, tv = get_p(thigh), get_v(thigh), get_p(toe), get_v(toe)
                dx, dz = tp.x - hp.x, tp.y - hp.y
                length = sqrt(dx * dx + dz * dz)
                ux, uz = dx / length, dz / length
                ldot = ux * (tv.x - hv.x) + uz * (tv.y - hv.y)
                # pymunk moves positions first in a step, then applies forces: evaluate the spring
                # at the position it will act at (a one-step lag is negative damping k*h, 6 % of c)
                f = k * (rest - length - h * ldot) - c * ldot
                if f * uz < toe_weight and self._in_contact:  # the leg presses the toe down
                    self._t_loaded = self._t_end  # the ground force is still > 0 at this time
                set_f(toe, (f * ux, f * uz))
                set_t(chassis, tau_c)  # before the force below, which adds its own moment
                at_point(chassis, (-f * ux, -f * uz), hp)  # on the heavy chassis, at the hip
                set_t(thigh, tau_h)
                set_t(tail, tau_t)
                self._n += 1
                self._t_end = self._n * h
                cp_step(space._space, h)
        finally:
            space._locked = False
        self._check()

    def _check(self) -> None:
        """Slip and fall detection, once per call to :meth:`step`."""
        t = self.t
        loaded = t - self._t_loaded < 2.0 / self.params.physics_hz
        if self._in_contact and loaded and t - self._t_begin > SLIP_GRACE_S:
            slipping = abs(_cp.cpBodyGetVelocity(self.toe._body).x) > SLIP_SPEED_MPS
            if slipping and not self._slipping:
                self.events.append(("slip", t))
            self._slipping = slipping
        if not self._fallen:
            c = self.chassis._body
            z = _cp.cpBodyGetPosition(c).y
            if z < FALL_HEIGHT_M or abs(_cp.cpBodyGetAngle(c)) > FALL_PITCH_RAD:
                self._fallen = True
                self.events.append(("fall", t))
