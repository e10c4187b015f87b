"""Physical parameters of the simulated Jerboa (SI units, radians).

The robot's constants (masses, lengths, inertia ratio, leg model, motor stall, boom geometry) come
from the robot profile only, through :meth:`SimParams.from_profile`: they have no code defaults
here. The fields with defaults are the simulator's own documented choices, values the paper does
not give (leg and toe masses, rotor inertias, physics rate, friction); see docs/sim2d.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from jerboa_lab.errors import ConfigError
from jerboa_lab.model.frames import Body
from jerboa_lab.model.profile import Profile


@dataclass(frozen=True)
class SimParams:
    """Everything physical about one simulated robot on one body (locked-DOF configuration).

    Masses: ``body_mass_kg`` is everything but the tail (leg and toe included, as in the paper's
    m_b); the simulator splits off ``leg_mass_kg`` (thigh, at the hip) and ``toe_mass_kg``.
    ``body_inertia_kgm2`` is the chassis inertia about its own CoM; ``com_offset_m`` is that CoM
    relative to the hip in the body frame (forward, up), aft negative. Build it with
    :meth:`from_profile`; the fields without defaults are the profile's.
    """

    # from the profile (no defaults: one home for the robot's constants)
    body: Body
    body_mass_kg: float
    tail_mass_kg: float
    leg_length_m: float
    tail_length_m: float
    body_inertia_kgm2: float
    com_offset_m: tuple[float, float]
    leg_omega_radps: float
    leg_damping_ratio: float
    motor_stall_nm: float
    gravity_mps2: float
    boom_radius_m: float
    boom_pivot_height_m: float
    leg_reference_mass_kg: float
    """The mass the leg model's omega and damping ratio refer to (the profile robot's total mass):
    the spring and damper are parts of the leg and do not change when, say, the tail does."""
    # the simulator's own choices (the paper does not give them; docs/sim2d.md)
    physics_hz: float = 2000.0
    control_hz: float = 500.0
    friction: float = 1.0
    toe_mass_kg: float = 0.010
    toe_radius_m: float = 0.004
    leg_mass_kg: float = 0.040
    leg_inertia_kgm2: float = 4.0e-4
    tail_own_inertia_kgm2: float = 5.0e-5
    leg_min_length_m: float = 0.04
    hip_radius_m: float = 0.03
    """The hip's collision circle (motor housings): what a fallen robot lies on."""
    tail_tip_radius_m: float = 0.004
    """The tail end's collision circle."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "body", Body.parse(self.body))
        object.__setattr__(self, "com_offset_m", tuple(float(v) for v in self.com_offset_m))
        positive = [
            "body_mass_kg",
            "tail_mass_kg",
            "leg_length_m",
            "tail_length_m",
            "body_inertia_kgm2",
            "leg_omega_radps",
            "motor_stall_nm",
            "physics_hz",
            "control_hz",
            "toe_mass_kg",
            "toe_radius_m",
            "leg_mass_kg",
            "leg_inertia_kgm2",
            "tail_own_inertia_kgm2",
            "leg_min_length_m",
            "hip_radius_m",
            "tail_tip_radius_m",
            "boom_radius_m",
            "leg_reference_mass_kg",
        ]
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"sim parameter {name} must be a positive number, got {v}")
        for name in ("leg_damping_ratio", "friction", "gravity_mps2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"sim parameter {name} must be >= 0, got {v}")
        if self.physics_hz < 2000:
            raise ConfigError(f"physics_hz must be >= 2000 (got {self.physics_hz})")
        ratio = self.physics_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise ConfigError("physics_hz must be a whole multiple of control_hz")
        if self.leg_mass_kg + self.toe_mass_kg >= 0.5 * self.body_mass_kg:
            raise ConfigError("leg and toe masses must be small against body_mass_kg")
        if not self.leg_min_length_m < self.leg_length_m:
            raise ConfigError("leg_min_length_m must be shorter than leg_length_m")
        if not self.hip_radius_m + self.toe_radius_m < self.leg_min_length_m:
            raise ConfigError("hip_radius_m + toe_radius_m must be below leg_min_length_m")

    # ------------------------------------------------------------------------------ derived

    @property
    def total_mass_kg(self) -> float:
        return self.body_mass_kg + self.tail_mass_kg

    @property
    def chassis_mass_kg(self) -> float:
        """The rigid body proper: body mass without the leg and toe."""
        return self.body_mass_kg - self.leg_mass_kg - self.toe_mass_kg

    @property
    def leg_stiffness_npm(self) -> float:
        """k_s = m_ref * omega^2 (m_ref: the reference robot's whole mass, which the leg carries)."""
        return self.leg_reference_mass_kg * self.leg_omega_radps**2

    @property
    def leg_damping_nspm(self) -> float:
        """c = 2 * beta * omega * m_ref (a real damper in parallel with the spring)."""
        return 2.0 * self.leg_damping_ratio * self.leg_omega_radps * self.leg_reference_mass_kg

    @property
    def tail_inertia_kgm2(self) -> float:
        """i_t about the hip: point mass m_t at rho_t."""
        return self.tail_mass_kg * self.tail_length_m**2

    @property
    def body_inertia_hip_kgm2(self) -> float:
        """i_b about the hip (parallel-axis theorem on the CoM offset)."""
        dx, dz = self.com_offset_m
        return self.body_inertia_kgm2 + self.chassis_mass_kg * (dx * dx + dz * dz)

    @property
    def m2(self) -> np.ndarray:
        """True attitude inertia M2 = [[i_b + i_t, i_t], [i_t, i_t]] (about the hip)."""
        ib, it = self.body_inertia_hip_kgm2, self.tail_inertia_kgm2
        return np.array([[ib + it, it], [it, it]])

    @property
    def substeps(self) -> int:
        return int(round(self.physics_hz / self.control_hz))

    @property
    def locks(self) -> tuple[str, ...]:
        """The DOFs this body locks with constraints: of ``theta1``, ``x``, ``phi1``."""
        return {
            Body.VERTICAL: ("theta1", "x", "phi1"),
            Body.POINT_MASS: ("phi1",),
            Body.PLANAR: (),
            Body.UNKNOWN: (),
        }[self.body]

    def with_(self, **changes: Any) -> SimParams:
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["body"] = self.body.label
        d["com_offset_m"] = list(self.com_offset_m)
        return d

    @property
    def robot_com_offset_m(self) -> tuple[float, float]:
        """The whole robot's CoM relative to the hip (body frame) with the tail level and aft."""
        m = self.total_mass_kg
        dx, dz = self.com_offset_m
        mc = self.chassis_mass_kg
        x = (mc * dx - self.tail_mass_kg * self.tail_length_m) / m
        z = (mc * dz - self.toe_mass_kg * self.leg_length_m) / m
        return (x, z)

    @classmethod
    def from_profile(
        cls, profile: Profile, body: Body | str, *, counterbalance: bool = True, **overrides: Any
    ) -> SimParams:
        """Parameters of the profile's robot on ``body``; ``overrides`` set any field by name.

        With ``counterbalance`` (the default) the body CoM is the profile's ``com_offset_m``
        shifted forward so that the whole robot's CoM sits at the hip with the tail level (the
        paper's design assumption; the real robot carried a counterweight for it). Without it, the
        150 g tail alone puts the robot's CoM about 19 mm aft of the hip. A ``com_offset_m``
        override is taken literally (the body CoM relative to the hip).
        """
        r = profile.robot
        base: dict[str, Any] = dict(
            body=Body.parse(body),
            body_mass_kg=r.body_mass_kg,
            tail_mass_kg=r.tail_mass_kg,
            leg_length_m=r.leg_length_m,
            tail_length_m=r.tail_length_m,
            body_inertia_kgm2=r.body_inertia_kgm2,
            com_offset_m=tuple(r.com_offset_m),
            leg_omega_radps=profile.leg.omega_radps,
            leg_damping_ratio=profile.leg.damping_ratio,
            motor_stall_nm=profile.torque.motor_stall_nm,
            gravity_mps2=r.gravity_mps2,
            boom_radius_m=profile.boom.radius_m,
            boom_pivot_height_m=profile.boom.pivot_height_m,
            leg_reference_mass_kg=r.total_mass_kg,
        )
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ConfigError(
                f"unknown sim parameter(s) {unknown}; known: {', '.join(sorted(known))}"
            )
        base.update(overrides)
        params = cls(**base)
        if counterbalance and "com_offset_m" not in overrides:
            shift = params.tail_mass_kg * params.tail_length_m / params.chassis_mass_kg
            dx, dz = params.com_offset_m
            params = replace(params, com_offset_m=(dx + shift, dz))
        return params
