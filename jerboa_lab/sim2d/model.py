"""The physical model: a planar tailed monoped on a boom, in pymunk.

Rigid bodies: the chassis (mass, inertia, CoM offset from the hip), a tail point mass on a revolute
joint at the hip, a light thigh rotating about the hip and a light toe on a prismatic shank (pymunk
groove joint, hard stops at both ends) with a spring and a real damper in parallel. The toe is a
small non-rotating circle that sticks to the ground by friction. The hip (a circle of
``hip_radius_m``) and the tail's end (a circle of ``tail_tip_radius_m``) collide with the ground
too, so a robot that falls, or is disarmed, collapses onto the ground and lies there instead of
sinking through it; the robot's own parts do not collide with each other. The three bodies of the paper are
made by adding real constraints (``vertical``: theta1, x and phi1 locked; ``point-mass``: phi1
locked; ``planar``: all free). The boom is a planar constraint only: x is the arc length along the
boom path and the boom's own mass is ignored.

Signs follow docs/sim2d.md and the shared domain digest: x forward, z up, angles and torques CCW
seen from the robot's right side; leg angle 0 = straight down, toe at hip + theta2 (sin, -cos);
tail angle 0 = pointing straight aft.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import pymunk
from pymunk._chipmunk_cffi import ffi as _ffi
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
    """Ground-truth state of the simulated robot (hip frame, conventions of docs/sim2d.md).

    The default leg length ``theta2 = inf`` means fully extended: :meth:`HopperSim.reset`
    limits it to the profile's rest length (no leg length is written here)."""

    t: float = 0.0
    x: float = 0.0
    z: float = 0.15
    xdot: float = 0.0
    zdot: float = 0.0
    phi1: float = 0.0
    phi1dot: float = 0.0
    theta1: float = 0.0
    theta1dot: float = 0.0
    theta2: float = math.inf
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


# Chipmunk's cpBody, in doubles from its start (two function pointers first): mass, 1/mass,
# inertia, 1/inertia, cog (2), p = the CoG in the world (2), v (2), f (2), angle, w, torque.
_P, _V, _F, _A, _W, _T = 8, 10, 12, 14, 15, 16


def _body_view(body: pymunk.Body) -> memoryview | None:
    """The cpBody's leading doubles as a writable memoryview, or None if the layout differs.

    The hot loop reads positions and velocities and writes forces through it instead of one cffi
    call (and one struct allocation) per value. pymunk declares cpBody opaque, so the layout is
    checked here against pymunk's own accessors on a scratch body; any mismatch (a future pymunk)
    falls back to the accessor calls.
    """
    try:
        probe = pymunk.Body(2.0, 3.0)
        probe.position, probe.velocity = (1.5, 2.5), (3.5, 4.5)
        probe.angle, probe.angular_velocity = 0.7, 0.9
        _cp.cpBodySetForce(probe._body, (5.5, 6.5))
        _cp.cpBodySetTorque(probe._body, 7.5)
        mv = memoryview(_ffi.buffer(_ffi.cast("char *", probe._body), 8 * (_T + 1))).cast("d")
        ok = list(mv[_P:]) == [1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 0.7, 0.9, 7.5] and mv[2] == 2.0
        mv[_F], mv[_T] = -1.25, -2.5
        f = _cp.cpBodyGetForce(probe._body)
        ok = ok and (f.x, f.y, _cp.cpBodyGetTorque(probe._body)) == (-1.25, 6.5, -2.5)
        mv.release()
        if not ok:
            return None
        return memoryview(_ffi.buffer(_ffi.cast("char *", body._body), 8 * (_T + 1))).cast("d")
    except Exception:  # noqa: BLE001 - any trouble: use the accessors
        return None


def _jittered_start(p: SimParams, rng: np.random.Generator) -> TrueState:
    """:meth:`HopperSim.default_initial` with the jitter drawn from ``rng``."""
    j = rng.uniform(-1.0, 1.0, size=3)
    return TrueState(
        z=p.leg_length_m + 0.04 + 0.002 * j[0],
        phi1=0.0 if "phi1" in p.locks else 0.01 * j[1],
        phi2=0.02 * j[2],
        theta2=p.leg_length_m,
    )


def default_start(params: SimParams, seed: int = 0) -> TrueState:
    """What ``HopperSim(params, seed=seed).default_initial()`` returns, without building the
    physics (~0.6 ms a grid point): that constructor's own start takes the seed's first draw,
    ``default_initial`` the next."""
    rng = np.random.default_rng(seed)
    _jittered_start(params, rng)
    return _jittered_start(params, rng)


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
        self.applied_joint_torque_nm = (0.0, 0.0)
        """(hip, tail) joint torques applied in the last step."""
        self._k = params.leg_stiffness_npm
        self._c = params.leg_damping_nspm
        self._rest = params.leg_length_m
        self._toe_weight = params.toe_mass_kg * params.gravity_mps2
        self._stall = params.motor_stall_nm
        self._hz = params.physics_hz
        self._h = 1.0 / self._hz  # a physics step (s)
        self._slip_window = 2.0 / self._hz  # see _check
        self._n = 0  # physics steps taken
        self._in_contact = False
        self._slipping = False
        self._fallen = False
        self._t_loaded = 0.0
        self._t_begin = 0.0
        self._build()
        self._cp_bodies = tuple(b._body for b in (self.chassis, self.thigh, self.tail, self.toe))
        views = [_body_view(b) for b in (self.chassis, self.thigh, self.tail, self.toe)]
        self._views = tuple(views) if all(v is not None for v in views) else None
        self._cog = tuple(float(v) for v in self.params.com_offset_m)
        self._dirs = tuple(float(v) for v in self._dir)
        self._zeros = tuple(float(v) for v in self._zero)
        bm = self.profile.boom
        self._boom = (bm.radius_m, bm.pivot_height_m, bm.yaw_zero_rad, bm.elevation_zero_rad,
                      bm.pitch_zero_rad)  # fmt: skip
        self._current_t = (0.0, 0.0, 0.0, 0.0)
        self._cmd_last: tuple = (0.0, 0.0, 0.0, 0.0)  # the last command given, as given
        self._tau_last: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)  # after saturation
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
        robot = pymunk.ShapeFilter(group=1)  # the robot's parts never collide with each other
        hip_shape = pymunk.Circle(self.chassis, p.hip_radius_m, (0.0, 0.0))
        tip_shape = pymunk.Circle(self.tail, p.tail_tip_radius_m, (-p.tail_length_m, 0.0))
        for sh in (toe_shape, hip_shape, tip_shape):
            sh.filter = robot
        for sh in (hip_shape, tip_shape):
            sh.friction = 0.6
            sh.elasticity = 0.0
        ground = pymunk.Segment(
            space.static_body, (-1e6, -p.toe_radius_m), (1e6, -p.toe_radius_m), 0.0
        )
        ground.friction = 1.0
        ground.elasticity = 0.0
        ground.collision_type = _GROUND
        space.add(
            self.chassis, self.thigh, self.toe, self.tail, toe_shape, hip_shape, tip_shape, ground
        )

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
        return _jittered_start(self.params, self._rng)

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
        if self._views is None:
            return self._read_accessors()
        return self._read_sensors()[0]

    def _read_sensors(self) -> tuple:
        """``(state, yaw, elevation, pitch, motor pos, motor vel)``: the state (:meth:`_read`,
        TRUE_FIELDS order) and its :meth:`sensor_values` in one call, the headless loop's form
        (one call instead of two, the sensors from the state's own locals instead of seven
        indexings and a seven-argument call). The same operations in the same order as
        ``sensor_values``, so the same floats (tests/sim2d/test_envelope.py pins it)."""
        if self._views is None:
            v = self._read_accessors()
            return (v, *self.sensor_values(v[1], v[2], v[5], v[7], v[8], v[11], v[12])[:5])
        c, th, ta, to = self._views
        cos = math.cos
        # literal offsets into the cpBody views (p = 8, 9; v = 10, 11; angle 14, w 15), as in
        # _substeps: the loop reads the state every tick
        phi1, phi1d = c[14], c[15]
        cx, cz = self._cog
        cs, sn = cos(phi1), math.sin(phi1)
        x = c[8] - (cs * cx - sn * cz)  # the hip: the chassis origin, not its CoG
        z = c[9] - (sn * cx + cs * cz)
        vx, vz = th[10], th[11]  # the thigh's CoG is the hip
        tpx = to[8]
        dx, dz = tpx - x, to[9] - z
        th2 = math.sqrt(dx * dx + dz * dz)
        th2d = (dx * (to[10] - vx) + dz * (to[11] - vz)) / th2
        theta1, theta1d = th[14] - phi1, th[15] - phi1d
        phi2, phi2d = ta[14] - phi1, ta[15] - phi1d
        state = (self._n / self._hz, x, z, vx, vz, phi1, phi1d, theta1, theta1d, th2, th2d, phi2,
                 phi2d, self._in_contact, tpx, self._slipping,
                 self._k * (self._rest - th2) - self._c * th2d)  # fmt: skip
        r, h, yaw0, elev0, pitch0 = self._boom  # the sensors: as sensor_values
        sin_e = (z - h) / r
        elev = math.asin(-1.0 if sin_e < -1.0 else 1.0 if sin_e > 1.0 else sin_e)
        (d0, d1, d2, d3), (z0, z1, z2, z3) = self._dirs, self._zeros
        return (
            state,
            x / (r * cos(elev)) + yaw0,
            elev + elev0,
            phi1 + pitch0,
            (z0 + d0 * theta1, z1 + d1 * theta1, z2 + d2 * phi2, z3 + d3 * phi2),
            (d0 * theta1d, d1 * theta1d, d2 * phi2d, d3 * phi2d),
        )

    def _read_accessors(self) -> tuple:
        """:meth:`_read` through pymunk's accessor calls (if the cpBody layout is not the known one)."""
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
        yaw, elev, pitch, pos, vel, cur = self.sensor_values(
            s.x, s.z, s.phi1, s.theta1, s.theta1dot, s.phi2, s.phi2dot
        )
        return Sensors(yaw, elev, pitch, np.array(pos), np.array(vel), np.array(cur))

    def sensor_values(
        self,
        x: float,
        z: float,
        phi1: float,
        theta1: float,
        theta1dot: float,
        phi2: float,
        phi2dot: float,
    ) -> tuple[float, float, float, tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """:meth:`sensors` as plain floats (yaw, elevation, pitch, motor pos, vel, current): the
        hot loop's form, without building arrays."""  # fmt: skip
        b = self._boom
        sin_e = (z - b[1]) / b[0]
        elev = math.asin(-1.0 if sin_e < -1.0 else 1.0 if sin_e > 1.0 else sin_e)
        yaw = x / (b[0] * math.cos(elev))
        (d0, d1, d2, d3), (z0, z1, z2, z3) = self._dirs, self._zeros
        return (
            yaw + b[2],
            elev + b[3],
            phi1 + b[4],
            (z0 + d0 * theta1, z1 + d1 * theta1, z2 + d2 * phi2, z3 + d3 * phi2),
            (d0 * theta1dot, d1 * theta1dot, d2 * phi2dot, d3 * phi2dot),
            self._current_t,
        )

    # ------------------------------------------------------------------------------ stepping

    @property
    def applied_motor_torque_nm(self) -> np.ndarray:
        """Per-motor torque applied in the last step, motor frames, after saturation."""
        return np.array(self._tau_last)

    @property
    def motor_current_a(self) -> np.ndarray:
        """Per-motor current of the torque applied in the last step (the profile's torque model)."""
        return np.array(self._current_t)

    def step(self, dt: float, motor_torque_nm: Sequence[float]) -> None:
        """Advance ``dt`` seconds under per-motor torques (motor frames), saturated at stall."""
        if len(motor_torque_nm) != 4:
            raise ValueError("motor_torque_nm needs one torque per motor (4)")
        # floats here, once: the hot loop's commands are floats already (see _set_torques)
        self._advance(max(1, int(round(dt * self._hz))), tuple(float(v) for v in motor_torque_nm))

    def _advance(self, n: int, cmd: tuple) -> None:
        """:meth:`step` for ``n`` physics steps under a 4-tuple of motor torques."""
        if cmd != self._cmd_last:
            self._set_torques(cmd)
        tau_h, tau_t = self.applied_joint_torque_nm
        space = self.space
        if space._bodies_to_check:
            space.step(0.0)  # let pymunk validate newly added bodies once
        space._locked = True
        try:
            if self._views is None:
                self._substeps_accessors(n, self._h, tau_h, tau_t)
            else:
                self._substeps(n, self._h, tau_h, tau_t)
        finally:
            space._locked = False
        self._check()

    def _set_torques(self, cmd: tuple) -> None:
        """Saturate a new command (4 floats: :meth:`step` converts) at stall; the joint torques
        and motor currents it makes. The hot loop's command changes every tick: plain locals,
        no indexing."""
        self._cmd_last = cmd
        lim = self._stall
        c0, c1, c2, c3 = cmd
        t0 = lim if c0 > lim else -lim if c0 < -lim else c0
        t1 = lim if c1 > lim else -lim if c1 < -lim else c1
        t2 = lim if c2 > lim else -lim if c2 < -lim else c2
        t3 = lim if c3 > lim else -lim if c3 < -lim else c3
        tau = (t0, t1, t2, t3)
        if tau == self._tau_last:
            return
        self._tau_last = tau
        kt = self._kt
        if kt is not None:  # plain K_T: skip the general (table) conversion
            self._current_t = (t0 / kt, t1 / kt, t2 / kt, t3 / kt)
        else:
            cur = np.asarray(self.profile.torque.current(list(tau)), dtype=np.float64)
            self._current_t = tuple(cur.tolist())
        d0, d1, d2, d3 = self._dirs
        self.applied_joint_torque_nm = (d0 * t0 + d1 * t1, d2 * t2 + d3 * t3)

    def _substeps(self, n: int, h: float, tau_h: float, tau_t: float) -> None:
        """``n`` physics steps of ``h`` under constant joint torques, reading and writing the
        bodies through their memory views (see :func:`_body_view`).

        The shank: a linear spring and a real (explicit) damper along hip -> toe, applied here
        each step. pymunk's DampedSpring damps with the two bodies' own masses only, which is
        not a physical damper when the thigh is pinned to a heavy chassis. pymunk moves
        positions first in a step, then applies forces: the spring is evaluated at the position
        it will act at (a one-step lag is negative damping k*h, 6 % of c at 2 kHz).
        """
        ch, th, ta, to = self._views  # type: ignore[misc]
        k, c, rest = self._k, self._c, self._rest
        khc = k * h + c
        toe_weight = self._toe_weight
        tau_c = -tau_h - tau_t
        sqrt, cp_step, space = math.sqrt, _cp.cpSpaceStep, self.space._space
        nn = self._n
        # literal offsets into the cpBody views (p = 8, 9; v = 10, 11; f = 12, 13; torque = 16):
        # this loop runs at 2 kHz and every global name lookup counts
        for _ in range(n):
            hx, hz = th[8], th[9]  # the thigh's CoG is the hip
            dx, dz = to[8] - hx, to[9] - hz
            length = sqrt(dx * dx + dz * dz)
            ux, uz = dx / length, dz / length
            ldot = ux * (to[10] - th[10]) + uz * (to[11] - th[11])
            f = k * (rest - length) - khc * ldot
            fx, fz = f * ux, f * uz
            if self._in_contact and fz < toe_weight:  # the leg presses the toe down
                self._t_loaded = nn * h  # the ground force is still > 0 at this time
            to[12] = fx
            to[13] = fz
            # -f on the heavy chassis at the hip: the force, and its moment about the CoG
            ch[12] = -fx
            ch[13] = -fz
            ch[16] = tau_c - (hx - ch[8]) * fz + (hz - ch[9]) * fx
            th[16] = tau_h
            ta[16] = tau_t
            nn += 1
            self._t_end = nn * h  # the contact callbacks read it during the step
            cp_step(space, h)
        self._n = nn

    def _substeps_accessors(self, n: int, h: float, tau_h: float, tau_t: float) -> None:
        """:meth:`_substeps` through pymunk's accessor calls."""
        chassis, thigh, tail, toe = self._cp_bodies
        get_p, get_v = _cp.cpBodyGetPosition, _cp.cpBodyGetVelocity
        set_f, set_t, cp_step = _cp.cpBodySetForce, _cp.cpBodySetTorque, _cp.cpSpaceStep
        at_point = _cp.cpBodyApplyForceAtWorldPoint
        tau_c = -tau_h - tau_t
        k, c, rest = self._k, self._c, self._rest
        toe_weight = self._toe_weight
        sqrt = math.sqrt
        for _ in range(n):
            hp, hv, tp, tv = get_p(thigh), get_v(thigh), get_p(toe), get_v(toe)
            dx, dz = tp.x - hp.x, tp.y - hp.y
            length = sqrt(dx * dx + dz * dz)
            ux, uz = dx / length, dz / length
            ldot = ux * (tv.x - hv.x) + uz * (tv.y - hv.y)
            f = k * (rest - length - h * ldot) - c * ldot
            if f * uz < toe_weight and self._in_contact:
                self._t_loaded = self._t_end
            set_f(toe, (f * ux, f * uz))
            set_t(chassis, tau_c)  # before the force below, which adds its own moment
            at_point(chassis, (-f * ux, -f * uz), hp)
            set_t(thigh, tau_h)
            set_t(tail, tau_t)
            self._n += 1
            self._t_end = self._n * h
            cp_step(self.space._space, h)

    def _check(self) -> None:
        """Slip and fall detection, once per call to :meth:`step`."""
        views = self._views
        if self._in_contact:  # (the time only when needed: this runs at 500 Hz)
            t = self._n / self._hz
            if t - self._t_loaded < self._slip_window and t - self._t_begin > SLIP_GRACE_S:
                vx = views[3][10] if views is not None else _cp.cpBodyGetVelocity(self.toe._body).x
                slipping = abs(vx) > SLIP_SPEED_MPS
                if slipping and not self._slipping:
                    self.events.append(("slip", t))
                self._slipping = slipping
        if not self._fallen:
            if views is not None:  # literal offsets (_P + 1, _A): this runs at 500 Hz
                z, a = views[1][9], views[0][14]  # the hip (thigh CoG), the pitch
            else:
                c = self.chassis._body
                z, a = _cp.cpBodyGetPosition(c).y, _cp.cpBodyGetAngle(c)
            if z < FALL_HEIGHT_M or a > FALL_PITCH_RAD or a < -FALL_PITCH_RAD:
                self._fallen = True
                self.events.append(("fall", self._n / self._hz))
