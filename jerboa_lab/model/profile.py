"""Robot profiles: the bus description (one or more DBC files) plus a calibration TOML file.

A profile is everything Jerboa Lab knows about one robot: which frames it sends, where on the bus
each quantity the analysis needs lives (boom yaw, elevation and pitch; each motor's position,
velocity and current; the controller's mode and stride, ...), how encoder readings become joint
angles (unit, zero, direction, gear ratio; modular encoders unwrapped), how the leg and tail
angles are composed from the motors, the robot's masses and leg model, and the controller gains
with their safe bounds and the messages that set them (or none: a read-only robot).

The default profile ``jerboa-boom-v1`` ships in the package, as does ``odrive-hopper-v1`` (a
hopper on ODrive CANSimple motor controllers, docs/describe-your-robot.md); ``--profile PATH``
takes a user's TOML (whose ``profile.dbc`` names its DBC files, relative to the TOML).

Validation collects every problem of a profile before it raises: one
:class:`~jerboa_lab.errors.ProfileError` lists them all, each naming file, key, the problem and
what to write instead (``.errors`` holds them one by one).
"""

from __future__ import annotations

import difflib
import hashlib
import logging
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache, cached_property
from pathlib import Path
from typing import Any

import numpy as np

from jerboa_lab.errors import ProfileError

DEFAULT_PROFILE = "jerboa-boom-v1"
DATA_DIR = Path(__file__).with_name("data")

MOTORS: tuple[str, ...] = ("hip_left", "hip_right", "tail_a", "tail_b")
"""The Jerboa's motor names in bus order: the per-motor telemetry columns (``pos_<m>_rad``...) and
the simulator's four motors. A profile's motors may have any names; those named like these fill
the per-motor columns."""

GAIN_NAMES: tuple[str, ...] = ("k_t", "k_p", "xdot_star", "k", "k_g", "eps", "t_s", "leap")
"""The onboard controller's gains that have telemetry columns (``gain_<name>``), in param-id order."""

JOINTS: tuple[str, ...] = ("leg_angle", "tail_angle", "tail_yaw")
"""Joint quantities composed from motors (``[joints]``): theta1, phi2 and the tail's yaw."""
REQUIRED_JOINTS: tuple[str, ...] = ("leg_angle", "tail_angle")

CONTROLLER_SIGNALS: dict[str, str] = {
    "mode": "",
    "body": "",
    "stride": "",
    "armed": "",
    "td_angle": "rad",
    "pump_accel": "m/s^2",
    "target_speed": "m/s",
    "battery": "V",
    "faults": "",
}
"""Optional controller quantities (``[controller]``) and their SI unit ("" for enumerations)."""

LAB_ROLES: dict[str, tuple[str, ...]] = {
    "estop": ("magic", "reason"),
    "arm": ("arm", "seq"),
    "heartbeat": ("counter",),
    "gain_set": ("param", "seq", "value"),
    "gain_ack": ("param", "seq", "status", "value"),
    "gain_report": ("param", "value"),
}
"""Messages between the lab and the robot's controller (``[lab]``), with the signals each needs.
Any of them may be absent: without gain_set/gain_ack the robot is read-only to the lab."""

MOTOR_SIGNALS: dict[str, str] = {
    "position": "rad",
    "velocity": "rad/s",
    "current": "A",
    "torque": "N*m",
    "temperature": "degC",
    "command": "N*m",
}
"""Per-motor quantities (``[motors.<name>]``), each mapped to a ``Message.signal``."""

REQUIRED_MESSAGES: dict[str, tuple[str, ...]] = {
    "EStop": ("magic", "reason"),
    "Arm": ("arm", "seq"),
    "LabHeartbeat": ("counter",),
    "Boom": ("yaw", "elevation", "pitch", "counter"),
    **{
        f"MotorStatus{m.title().replace('_', '')}": (
            "position",
            "velocity",
            "current",
            "temperature",
            "counter",
        )
        for m in MOTORS
    },
    **{f"MotorCommand{m.title().replace('_', '')}": ("torque", "mode", "counter") for m in MOTORS},
    "ControllerState": ("mode", "body", "stride", "armed", "counter"),
    "ControllerTargets": ("td_angle", "pump_accel", "target_speed", "counter"),
    "GainSet": ("param", "seq", "value"),
    "GainAck": ("param", "seq", "status", "value"),
    "GainReport": ("param", "value"),
    "Health": ("battery", "faults", "counter"),
}
"""The Jerboa's own bus (jerboa-boom-v1.dbc): what the simulator's Jerboa electronics send."""

# Unit conversions to SI: (unit as written, normalised) -> (SI unit, factor); "counts" needs
# counts_per_rev. Spellings are normalised by _norm_unit.
_UNITS: dict[str, tuple[str, float]] = {
    "rad": ("rad", 1.0),
    "deg": ("rad", math.pi / 180.0),
    "rev": ("rad", 2.0 * math.pi),
    "turn": ("rad", 2.0 * math.pi),
    "rad/s": ("rad/s", 1.0),
    "deg/s": ("rad/s", math.pi / 180.0),
    "rev/s": ("rad/s", 2.0 * math.pi),
    "turn/s": ("rad/s", 2.0 * math.pi),
    "rpm": ("rad/s", 2.0 * math.pi / 60.0),
    "a": ("A", 1.0),
    "ma": ("A", 1e-3),
    "n*m": ("N*m", 1.0),
    "mn*m": ("N*m", 1e-3),
    "degc": ("degC", 1.0),
    "v": ("V", 1.0),
    "mv": ("V", 1e-3),
    "m/s": ("m/s", 1.0),
    "m/s^2": ("m/s^2", 1.0),
    "": ("", 1.0),
}


def _norm_unit(u: str) -> str:
    u = u.strip().lower().replace(" ", "").replace("·", "*").replace(".", "*")
    return {
        "nm": "n*m",
        "radians": "rad",
        "rad/sec": "rad/s",
        "revs": "rev",
        "turns": "turn",
        "rev/sec": "rev/s",
        "°": "deg",
        "degrees": "deg",
        "°c": "degc",
        "c": "degc",
        "m/s2": "m/s^2",
        "m/s**2": "m/s^2",
        "amp": "a",
        "amps": "a",
    }.get(u, u)


def motor_message(kind: str, motor: str) -> str:
    """DBC message name for a motor: ``motor_message('MotorStatus', 'hip_left')`` -> MotorStatusHipLeft."""
    return kind + motor.title().replace("_", "")


@dataclass(frozen=True)
class SignalMap:
    """Where one quantity lives on the bus and how the DBC's value becomes SI.

    ``si = factor * dbc_value + offset``: ``factor`` is the unit conversion (rev -> rad, counts ->
    rad...) times ``scale``; the DBC's own factor and offset are applied first. ``wrap``: the field
    is a modular encoder and is unwrapped (integers at their bit width, floats at ``modulus``,
    in the DBC's unit)."""

    message: str
    signal: str
    factor: float = 1.0
    offset: float = 0.0
    wrap: bool = False
    modulus: float | None = None
    unit: str = ""
    key: str = ""  # the TOML key that declared it (for messages)

    @property
    def ref(self) -> str:
        return f"{self.message}.{self.signal}"


@dataclass(frozen=True)
class GainSpec:
    """One controller gain: bus param id, unit, default and safe bounds."""

    name: str
    id: int
    unit: str
    default: float
    min: float
    max: float
    description: str = ""

    def clamp(self, value: float) -> tuple[float, bool]:
        """Value limited to the safe bounds, and whether it had to be limited.

        A value within float32 rounding of a bound (the bus carries float32: 0.3 arrives as
        0.30000001) is that bound, not a clamped value."""
        x = float(value)
        for bound in (self.min, self.max):
            if abs(x - bound) <= 1e-6 * max(1.0, abs(bound)):
                return bound, False
        v = min(max(x, self.min), self.max)
        return v, v != x


@dataclass(frozen=True)
class BusConfig:
    bitrate_bps: int = 1_000_000
    gap_threshold_s: float = 0.010
    telemetry_rate_hz: float = 500.0


@dataclass(frozen=True)
class BoomCalibration:
    """Boom geometry: z = h_pivot + R sin(elev), x = R cos(elev) * yaw (arc length at hip height).

    ``yaw``, ``elevation`` and ``pitch`` say which signals carry the three boom angles."""

    radius_m: float
    pivot_height_m: float
    yaw_zero_rad: float = 0.0
    elevation_zero_rad: float = 0.0
    pitch_zero_rad: float = 0.0
    yaw: SignalMap | None = None
    elevation: SignalMap | None = None
    pitch: SignalMap | None = None


@dataclass(frozen=True)
class MotorCalibration:
    """joint angle = direction * (encoder - zero_rad) / gear_ratio; joint torque = gear_ratio *
    motor torque. ``signals`` maps position/velocity/current/torque/temperature/command to the
    bus; ``command_enable`` is a signal of the command's message that zeroes it when 0."""

    zero_rad: float = 0.0
    direction: int = 1
    gear_ratio: float = 1.0
    signals: Mapping[str, SignalMap] = field(default_factory=dict)
    command_enable: str | None = None


@dataclass(frozen=True)
class JointMap:
    """A joint angle composed from motors: ``mean`` of them, or ``halfdiff`` (a - b) / 2."""

    motors: tuple[str, ...]
    combine: str = "mean"


LAB_SENT_ROLES: tuple[str, ...] = ("estop", "arm", "heartbeat", "gain_set")
"""The ``[lab]`` roles the lab sends (the others are the robot's answers)."""


@dataclass(frozen=True)
class LabMessages:
    """Message names for the lab's side of the bus; None: the robot has no such message.

    Lab code addresses these roles, never the Jerboa's literal names, so a lab whose DBC puts
    its e-stop, arm, heartbeat or gain messages under other names or IDs names them here."""

    estop: str | None = None
    arm: str | None = None
    heartbeat: str | None = None
    gain_set: str | None = None
    gain_ack: str | None = None
    gain_report: str | None = None

    def named(self) -> dict[str, str]:
        """Role -> message name, for the roles the profile names."""
        return {r: n for r in LAB_ROLES if (n := getattr(self, r))}

    def sent(self) -> frozenset[str]:
        """Names of the messages the lab sends (e-stop, arm, heartbeat, gain set)."""
        return frozenset(n for r in LAB_SENT_ROLES if (n := getattr(self, r)))


@dataclass(frozen=True)
class TorqueCalibration:
    """Motor current to torque: K_T, or a flux-saturation table (odd-extended) when given."""

    kt_nm_per_a: float
    motor_stall_nm: float
    current_a: tuple[float, ...] | None = None
    motor_temp_warn_c: float = 60.0  # winding temperature: warn from here
    motor_temp_limit_c: float = 80.0  # past this the dashboard raises an alarm
    torque_nm: tuple[float, ...] | None = None

    def torque(self, current_a: np.ndarray | float) -> np.ndarray:
        """Torque of one motor (N*m) from its q-axis current (A)."""
        i = np.asarray(current_a, dtype=np.float64)
        if self.current_a is None:
            return self.kt_nm_per_a * i
        return np.sign(i) * np.interp(np.abs(i), self.current_a, self.torque_nm)  # type: ignore[arg-type]

    def current(self, torque_nm: np.ndarray | float) -> np.ndarray:
        """Inverse of :meth:`torque` (the simulator's current sensor uses it)."""
        tau = np.asarray(torque_nm, dtype=np.float64)
        if self.current_a is None:
            return tau / self.kt_nm_per_a
        return np.sign(tau) * np.interp(np.abs(tau), self.torque_nm, self.current_a)  # type: ignore[arg-type]


@dataclass(frozen=True)
class RobotParams:
    """Rigid-body parameters of the planar tailed monoped (paper's Table I and domain digest).

    No defaults: the profile TOML is the one home of a robot's constants (a missing key is a
    ProfileError naming file and key)."""

    body_mass_kg: float
    tail_mass_kg: float
    leg_length_m: float
    tail_length_m: float
    inertia_ratio: float
    com_offset_m: tuple[float, float]
    gravity_mps2: float

    @property
    def total_mass_kg(self) -> float:
        return self.body_mass_kg + self.tail_mass_kg

    @property
    def tail_inertia_kgm2(self) -> float:
        """i_t = m_t * rho_t^2 about the hip."""
        return self.tail_mass_kg * self.tail_length_m**2

    @property
    def body_inertia_kgm2(self) -> float:
        """i_b = inertia_ratio * i_t (about the hip)."""
        return self.inertia_ratio * self.tail_inertia_kgm2

    @property
    def m2(self) -> np.ndarray:
        """Attitude inertia M2 = [[i_b + i_t, i_t], [i_t, i_t]] (kg*m^2); a = M2 (phi1, phi2)."""
        ib, it = self.body_inertia_kgm2, self.tail_inertia_kgm2
        return np.array([[ib + it, it], [it, it]])


@dataclass(frozen=True)
class LegModel:
    """Stance spring-damper of the compliant leg, as natural frequency and damping ratio."""

    omega_radps: float
    damping_ratio: float

    def stiffness(self, mass_kg: float) -> float:
        """k_s = m * omega^2 (N/m)."""
        return mass_kg * self.omega_radps**2

    def damping(self, mass_kg: float) -> float:
        """c = 2 * beta * omega * m (N*s/m)."""
        return 2.0 * self.damping_ratio * self.omega_radps * mass_kg

    def static_sag_m(self, gravity: float) -> float:
        return gravity / self.omega_radps**2


@dataclass(frozen=True)
class Profile:
    """A loaded, validated robot profile."""

    name: str
    path: Path
    dbc_path: Path
    boom: BoomCalibration
    torque: TorqueCalibration
    robot: RobotParams
    leg: LegModel
    description: str = ""
    bus: BusConfig = field(default_factory=BusConfig)
    motors: Mapping[str, MotorCalibration] = field(default_factory=dict)
    gains: Mapping[str, GainSpec] = field(default_factory=dict)
    hash: str = ""
    toml_bytes: bytes = field(default=b"", repr=False)  # exactly what was hashed and parsed
    dbc_bytes: bytes = field(default=b"", repr=False)
    overrides: Mapping[str, object] = field(default_factory=dict)
    """Dotted TOML keys set from outside the file (``--set robot.com_offset_m=...``), in the hash."""
    dbc_paths: tuple[Path, ...] = ()
    joints: Mapping[str, JointMap] = field(default_factory=dict)
    controller: Mapping[str, SignalMap] = field(default_factory=dict)
    lab: LabMessages = field(default_factory=LabMessages)

    @cached_property
    def db(self) -> Any:
        """The cantools database of the profile's DBC files (merged)."""
        return _merge_dbcs([_load_dbc(p) for p in self.dbc_paths or (self.dbc_path,)])

    @cached_property
    def codec(self) -> Any:
        """Vectorised frame codec built from the DBC (see :mod:`jerboa_lab.model.codec`)."""
        from jerboa_lab.model.codec import Codec

        return Codec.from_db(self.db, source=self.dbc_path)

    def frame_id(self, message: str) -> int:
        return int(self.db.get_message_by_name(message).frame_id)

    def gain_by_id(self, param: int) -> GainSpec | None:
        for g in self.gains.values():
            if g.id == param:
                return g
        return None

    def default_gains(self) -> dict[str, float]:
        return {name: g.default for name, g in self.gains.items()}

    def calibration_text(self) -> str:
        """The calibration TOML as loaded (not re-read: the file may have changed since)."""
        return self.toml_bytes.decode("utf-8") if self.toml_bytes else self.path.read_text("utf-8")

    # ------------------------------------------------------------------------- what it can do
    @property
    def can_tune(self) -> bool:
        """The lab can change gains: the profile has gains and GainSet/GainAck messages."""
        return bool(self.gains) and bool(self.lab.gain_set) and bool(self.lab.gain_ack)

    @property
    def can_command(self) -> bool:
        """The lab can command the controller (arm, e-stop, tune): it reports its state and takes
        gain changes. False for a robot whose controller has no such messages."""
        return self.can_tune and "mode" in self.controller and bool(self.lab.arm)

    @property
    def read_only(self) -> bool:
        """The lab only listens: no controller-state or gain messages (the tuning panel says so)."""
        return not self.can_command

    @property
    def is_jerboa_bus(self) -> bool:
        """The bus is the Jerboa's (every message of :data:`REQUIRED_MESSAGES` with its signals)."""
        names = {m.name: m for m in self.db.messages}
        return all(
            n in names and set(s) <= {x.name for x in names[n].signals}
            for n, s in REQUIRED_MESSAGES.items()
        )

    def quantities(self) -> dict[str, SignalMap]:
        """Every mapped quantity by its TOML key (``boom.yaw``, ``motors.hip.position``, ...)."""
        out: dict[str, SignalMap] = {}
        for k in ("yaw", "elevation", "pitch"):
            s = getattr(self.boom, k)
            if s is not None:
                out[f"boom.{k}"] = s
        for m, mc in self.motors.items():
            for k, s in mc.signals.items():
                out[f"motors.{m}.{k}"] = s
        for k, s in self.controller.items():
            out[f"controller.{k}"] = s
        return out

    def required_quantities(self) -> list[str]:
        """The quantity keys the analysis cannot do without: the boom's three angles and the
        positions of the motors the leg and tail angles are composed from."""
        req = ["boom.yaw", "boom.elevation", "boom.pitch"]
        for j in REQUIRED_JOINTS:
            jm = self.joints.get(j)
            for m in jm.motors if jm else ():
                k = f"motors.{m}.position"
                if k not in req:
                    req.append(k)
        return req

    def message_roles(self) -> dict[str, list[str]]:
        """Message name -> the quantity keys (and lab roles) it carries."""
        out: dict[str, list[str]] = {}
        for k, s in self.quantities().items():
            out.setdefault(s.message, []).append(k)
        for role in LAB_ROLES:
            n = getattr(self.lab, role)
            if n:
                out.setdefault(n, []).append(f"lab.{role}")
        return out


# ----------------------------------------------------------------------------------------- loading


def load_profile(
    spec: str | Path | Profile | None = None,
    *,
    overrides: Mapping[str, object] | None = None,
) -> Profile:
    """Load a profile by built-in name (default ``jerboa-boom-v1``) or TOML path, and validate it.

    ``overrides`` maps dotted TOML keys (``"robot.com_offset_m"``) to values that replace (or add
    to) the file's before validation, for body parameters a log's metadata lacks. They are
    validated like the file's own values, recorded in :attr:`Profile.overrides` and in the hash.
    """
    if isinstance(spec, Profile):
        if not overrides:
            return spec
        return _parse(spec.path, {**spec.overrides, **overrides})
    if spec is None or str(spec) == DEFAULT_PROFILE:
        path = DATA_DIR / f"{DEFAULT_PROFILE}.toml"
    else:
        path = Path(spec)
        if path.is_dir():
            tomls = sorted(path.glob("*.toml"))
            if len(tomls) != 1:
                raise ProfileError(
                    path,
                    f"a profile folder must hold exactly one .toml file, found {len(tomls)}",
                    fix="pass the profile's .toml file itself",
                )
            path = tomls[0]
        if not path.exists():
            builtin = DATA_DIR / f"{spec}.toml"
            if builtin.exists():
                path = builtin
            else:
                raise ProfileError(
                    path, "no such profile file", fix=f"built-in profiles: {', '.join(builtins())}"
                )
    return _parse(path, overrides)


def builtins() -> list[str]:
    """Names of the profiles that ship with Jerboa Lab."""
    return sorted(p.stem for p in DATA_DIR.glob("*.toml"))


def _apply_overrides(path: Path, doc: dict[str, Any], overrides: Mapping[str, object]) -> None:
    """Set each dotted key of ``overrides`` in the parsed TOML ``doc`` (creating tables)."""
    for key, value in overrides.items():
        parts = str(key).split(".")
        if not all(parts):
            raise ProfileError(
                path, "not a dotted profile key", str(key), fix="e.g. robot.com_offset_m"
            )
        node = doc
        for i, part in enumerate(parts[:-1]):
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ProfileError(
                    path,
                    f"cannot set {key}: {'.'.join(parts[: i + 1])} is a value, not a table",
                    str(key),
                )
            node = nxt
        node[parts[-1]] = value


_MAPPING_TABLES = ("joints", "controller", "lab")


def _fill_format1(doc: dict[str, Any]) -> None:
    """A profile written before bus mappings existed (no ``profile.format``) describes the
    Jerboa's bus: its mapping tables are the built-in jerboa-boom-v1's. Physical constants are
    never filled in."""
    ref = _reference_doc()
    for t in _MAPPING_TABLES:
        if t not in doc:
            doc[t] = ref[t]
    boom = doc.get("boom")
    if isinstance(boom, dict):
        for k in ("yaw", "elevation", "pitch"):
            boom.setdefault(k, ref["boom"][k])
    motors = doc.get("motors")
    if isinstance(motors, dict):
        for m, mc in motors.items():
            if isinstance(mc, dict) and m in ref["motors"]:
                for k, v in ref["motors"][m].items():
                    if k in MOTOR_SIGNALS or k == "command_enable":
                        mc.setdefault(k, v)


def _parse(path: Path, overrides: Mapping[str, object] | None = None) -> Profile:
    try:
        raw_bytes = path.read_bytes()
        if not raw_bytes.strip():
            raise ProfileError(
                path, "the file is empty", fix="start from 'jerboa-lab profile --export DIR'"
            )
        doc = tomllib.loads(raw_bytes.decode("utf-8"))
    except UnicodeDecodeError as e:
        line = raw_bytes[: e.start].count(b"\n") + 1
        raise ProfileError(
            path,
            f"not UTF-8 text: byte 0x{raw_bytes[e.start]:02X} at line {line} ({e.reason})",
            fix="save the file as UTF-8",
        ) from None
    except tomllib.TOMLDecodeError as e:
        raise ProfileError(path, f"invalid TOML: {e}") from None
    except OSError as e:
        raise ProfileError(path, f"cannot read: {e.strerror}") from None

    overrides = dict(overrides or {})
    _apply_overrides(path, doc, overrides)
    prof_t = doc.get("profile")
    if not (isinstance(prof_t, dict) and "format" in prof_t):
        _fill_format1(doc)
    r = _Reader(path, doc)
    name = r.str_("profile.name")
    r.num("profile.format", 1.0, lo=1, hi=2, integer=True)
    dbc_paths = _dbc_paths(r)

    bus = BusConfig(
        bitrate_bps=r.num("bus.bitrate_bps", BusConfig.bitrate_bps, lo=10_000, integer=True),
        gap_threshold_s=r.num("bus.gap_threshold_s", BusConfig.gap_threshold_s, lo=1e-4, hi=10.0),
        telemetry_rate_hz=r.num("bus.telemetry_rate_hz", 500.0, lo=1.0, hi=10_000.0),
    )
    pending: dict[str, _Pending] = {}
    boom_kw = dict(
        radius_m=r.num("boom.radius_m", None, lo=0.05, hi=20.0),
        pivot_height_m=r.num("boom.pivot_height_m", None, lo=-5.0, hi=5.0),
        yaw_zero_rad=r.num("boom.yaw_zero_rad", 0.0),
        elevation_zero_rad=r.num("boom.elevation_zero_rad", 0.0),
        pitch_zero_rad=r.num("boom.pitch_zero_rad", 0.0),
    )
    for k in ("yaw", "elevation", "pitch"):
        r.signal(pending, f"boom.{k}", "rad", required=True)

    motor_kw: dict[str, dict[str, Any]] = {}
    motors_t = r.table("motors")
    if not motors_t and r.get("motors") is None:
        r.error(
            "motors", "no [motors.<name>] tables", fix="add one per motor, see docs/can-profile.md"
        )
    for m, mt in motors_t.items():
        k = f"motors.{m}"
        if not isinstance(mt, dict):
            r.error(k, "must be a table", fix=f"write it as [motors.{m}] with its keys below")
            continue
        d = r.num(
            f"{k}.direction",
            None,
            integer=True,
            fix="1, or -1 for a mirrored motor; every motor must say which",
        )
        if d is not None and d not in (-1, 1):
            r.error(f"{k}.direction", f"must be 1 or -1, got {d}", fix="write 1 or -1")
        motor_kw[m] = dict(
            zero_rad=r.num(f"{k}.zero_rad", 0.0),
            direction=d,
            gear_ratio=r.num(
                f"{k}.gear_ratio",
                1.0,
                lo=1e-3,
                hi=1e4,
                open_lo=True,
                fix="motor turns per joint turn (2.0 for a 2:1 belt)",
            ),
            command_enable=r.opt_str(f"{k}.command_enable"),
        )
        for q, unit in MOTOR_SIGNALS.items():
            r.signal(pending, f"{k}.{q}", unit)
        if f"{k}.current" in pending and f"{k}.torque" in pending:
            r.error(f"{k}.torque", "give current or torque, not both", fix="remove one")

    joints: dict[str, JointMap] = {}
    for j in JOINTS:
        jk = f"joints.{j}"
        v = r.get(jk)
        if v is None:
            if j in REQUIRED_JOINTS:
                r.missing(
                    jk, f'add {j} = {{ motors = ["<motor>"], combine = "mean" }} under [joints]'
                )
            continue
        if isinstance(v, str):
            v = {"motors": [v]}
        if not isinstance(v, dict):
            r.error(
                jk,
                f"must be a table, got {type(v).__name__}",
                fix=f'{j} = {{ motors = ["<motor>"], combine = "mean" }}',
            )
            continue
        r.seen.update({f"{jk}.motors", f"{jk}.combine"})
        ms = v.get("motors")
        comb = v.get("combine", "mean" if j != "tail_yaw" else "halfdiff")
        extra = set(v) - {"motors", "combine"}
        for e in sorted(extra):
            r.error(f"{jk}.{e}", "unknown key", fix="a joint has motors and combine")
        if not (isinstance(ms, list) and ms and all(isinstance(x, str) for x in ms)):
            r.error(f"{jk}.motors", "must be a list of motor names", fix='e.g. motors = ["hip"]')
            continue
        bad = [x for x in ms if x not in motors_t]
        for x in bad:
            close = difflib.get_close_matches(x, list(motors_t), n=1)
            r.error(
                f"{jk}.motors",
                f"names motor {x!r}, which has no [motors.{x}] table",
                fix=f"did you mean {close[0]}?" if close else f"motors: {', '.join(motors_t)}",
            )
        if comb not in ("mean", "halfdiff"):
            r.error(f"{jk}.combine", f"unknown combination {comb!r}", fix='"mean" or "halfdiff"')
        elif comb == "halfdiff" and len(ms) != 2:
            r.error(f"{jk}.motors", "halfdiff needs exactly two motors", fix="name two motors")
        for x in ms:
            if isinstance(motors_t.get(x), dict) and "position" not in motors_t[x]:
                r.missing(
                    f"motors.{x}.position",
                    f'add position = {{ signal = "<Message>.<signal>", unit = "rad" }} under [motors.{x}]',
                )
        joints[j] = JointMap(tuple(ms), str(comb))

    cur = r.get("torque.current_a")
    tq = r.get("torque.torque_nm")
    cur_t = tq_t = None
    if (cur is None) != (tq is None):
        r.error(
            "torque.current_a",
            "current_a and torque_nm must be given together",
            fix="give both lists, or neither",
        )
    elif cur is not None:
        cur_t = r.num_list("torque.current_a")
        tq_t = r.num_list("torque.torque_nm")
        if cur_t is not None and tq_t is not None:
            if len(cur_t) != len(tq_t) or len(cur_t) < 2:
                r.error(
                    "torque.torque_nm",
                    "needs >= 2 points, as many as current_a",
                    fix="one torque per current",
                )
            elif any(b <= a for a, b in zip(cur_t, cur_t[1:], strict=False)) or cur_t[0] < 0:
                r.error(
                    "torque.current_a",
                    "must be >= 0 and strictly ascending",
                    fix="sort the currents",
                )
            elif any(b < a for a, b in zip(tq_t, tq_t[1:], strict=False)):
                r.error("torque.torque_nm", "must be non-decreasing", fix="sort the torques")
    torque_kw = dict(
        kt_nm_per_a=r.num("torque.kt_nm_per_a", None, lo=1e-4, hi=100.0),
        motor_stall_nm=r.num("torque.motor_stall_nm", None, lo=1e-3, hi=1000.0),
        motor_temp_warn_c=r.num("torque.motor_temp_warn_c", 60.0, lo=-50.0, hi=300.0),
        motor_temp_limit_c=r.num("torque.motor_temp_limit_c", 80.0, lo=-50.0, hi=300.0),
        current_a=tuple(cur_t) if cur_t else None,
        torque_nm=tuple(tq_t) if tq_t else None,
    )
    w, lim = torque_kw["motor_temp_warn_c"], torque_kw["motor_temp_limit_c"]
    if w is not None and lim is not None and w > lim:
        r.error(
            "torque.motor_temp_warn_c", "must not exceed motor_temp_limit_c", fix=f"at most {lim}"
        )
    com = r.num_list("robot.com_offset_m")
    if com is not None and len(com) != 2:
        r.error("robot.com_offset_m", "must be [forward, up] in metres", fix="two numbers")
        com = None
    robot_kw = dict(
        body_mass_kg=r.num("robot.body_mass_kg", None, lo=1e-3, hi=1e3, open_lo=True),
        tail_mass_kg=r.num("robot.tail_mass_kg", None, lo=1e-4, hi=1e3, open_lo=True),
        leg_length_m=r.num("robot.leg_length_m", None, lo=1e-3, hi=10.0),
        tail_length_m=r.num("robot.tail_length_m", None, lo=1e-3, hi=10.0),
        inertia_ratio=r.num("robot.inertia_ratio", None, lo=1e-4, hi=1e4),
        com_offset_m=(float(com[0]), float(com[1])) if com else None,
        gravity_mps2=r.num("robot.gravity_mps2", None, lo=0.0, hi=100.0),
    )
    leg_kw = dict(
        omega_radps=r.num("leg.omega_radps", None, lo=0.1, hi=1e4),
        damping_ratio=r.num("leg.damping_ratio", None, lo=0.0, hi=10.0),
    )
    for q, unit in CONTROLLER_SIGNALS.items():
        r.signal(pending, f"controller.{q}", unit, wrap_default=q == "stride")
    lab_kw = {role: r.opt_str(f"lab.{role}") for role in LAB_ROLES}
    gains = _parse_gains(r)
    description = r.opt_str("profile.description") or ""
    r.refuse_unknown_keys()

    # ---- the DBC files: each loaded and checked, then merged
    dbs = []
    dbc_bytes = b""
    complete = Path("<missing>") not in dbc_paths
    for dp in dbc_paths if complete else ():
        try:
            dbs.append(_load_dbc(dp))
            dbc_bytes += (b"\0" if dbc_bytes else b"") + dp.read_bytes()
        except ProfileError as e:
            r.errors.append(e)
    db = None
    if dbs and len(dbs) == len(dbc_paths):
        dbc_label = dbc_paths[0] if len(dbc_paths) == 1 else Path(", ".join(map(str, dbc_paths)))
        db = _check_dbcs(r, dbs, dbc_paths)
        names = {m.name for m in db.messages}
        wanted = sorted({p.message for p in pending.values()} | {n for n in lab_kw.values() if n})
        if wanted and not names & set(wanted):  # another robot's DBC: say so once
            r.error(
                None,
                f"all {len(wanted)} messages the profile names are missing from this DBC "
                f"({', '.join(wanted[:4])}{', ...' if len(wanted) > 4 else ''})",
                fix="point profile.dbc at your robot's DBC, or map its messages in the TOML",
                path=dbc_label,
            )
            maps = {}
        else:
            maps = _resolve_signals(r, db, pending, dbc_label)
            _check_roles(r, db, lab_kw, motor_kw, maps, dbc_label)
        if not r.errors:
            from jerboa_lab.model.codec import Codec

            try:
                Codec.from_db(db, source=dbc_label)  # refuses layouts the codec cannot handle
            except ProfileError as e:
                r.errors.append(e)
    else:
        maps = {}
    r.raise_if_errors()

    hashed = raw_bytes + b"\0" + dbc_bytes
    if overrides:
        hashed += b"\0" + repr(sorted((k, repr(v)) for k, v in overrides.items())).encode()
    digest = hashlib.sha256(hashed).hexdigest()[:16]
    motors = {
        m: MotorCalibration(
            zero_rad=kw["zero_rad"],
            direction=int(kw["direction"]),
            gear_ratio=kw["gear_ratio"],
            command_enable=kw["command_enable"],
            signals={
                q: maps[f"motors.{m}.{q}"] for q in MOTOR_SIGNALS if f"motors.{m}.{q}" in maps
            },
        )
        for m, kw in motor_kw.items()
    }
    prof = Profile(
        name=name,
        path=path.resolve(),
        dbc_path=dbc_paths[0],
        dbc_paths=tuple(dbc_paths),
        description=description,
        bus=bus,
        boom=BoomCalibration(
            **boom_kw, **{k: maps[f"boom.{k}"] for k in ("yaw", "elevation", "pitch")}
        ),
        motors=motors,
        joints=joints,
        controller={
            q: maps[f"controller.{q}"] for q in CONTROLLER_SIGNALS if f"controller.{q}" in maps
        },
        lab=LabMessages(**lab_kw),
        torque=TorqueCalibration(**torque_kw),
        robot=RobotParams(**robot_kw),
        leg=LegModel(**leg_kw),
        gains=gains,
        hash=digest,
        toml_bytes=raw_bytes,
        dbc_bytes=dbc_bytes,
        overrides=overrides,
    )
    prof.__dict__["db"] = db  # cached_property slot: reuse the database we just validated
    return prof


@dataclass
class _Pending:
    """A ``Message.signal`` reference read from the TOML, resolved against the DBC later."""

    key: str
    message: str
    signal: str
    si: str  # the quantity's SI unit ("" for enumerations and counters)
    unit: str | None = None
    scale: float = 1.0
    offset: float = 0.0
    direction: int = 1
    wrap: bool = False
    modulus: float | None = None
    counts_per_rev: float | None = None


_SIGNAL_KEYS = (
    "signal",
    "unit",
    "scale",
    "offset",
    "direction",
    "wrap",
    "modulus",
    "counts_per_rev",
)


def _dbc_paths(r: _Reader) -> list[Path]:
    v = r.get("profile.dbc")
    if isinstance(v, list) and v and all(isinstance(x, str) and x for x in v):
        rels = list(v)
    else:
        rels = [r.str_("profile.dbc")] if v is None or not isinstance(v, list) else []
        if isinstance(v, list):
            r.error(
                "profile.dbc",
                "must be a file name or a list of file names",
                fix='dbc = "robot.dbc" or dbc = ["motors.dbc", "boom.dbc"]',
            )
    out: list[Path] = []
    for rel in rels:
        if rel is None:
            continue
        p = (r.path.parent / rel).resolve()
        if not p.exists():
            r.error(
                "profile.dbc",
                f"DBC file {rel!r} not found",
                fix="the path is relative to this file",
            )
        elif not p.is_file():
            r.error("profile.dbc", f"{rel!r} is a directory, not a DBC file", fix="name the .dbc")
        else:
            out.append(p)
    if len(out) != len(rels):
        out.append(Path("<missing>"))  # the DBC checks are skipped: the list is incomplete
    return out


def _parse_gains(r: _Reader) -> dict[str, GainSpec]:
    table = r.table("gains")
    unknown = [g for g in table if g not in GAIN_NAMES]
    missing = [g for g in GAIN_NAMES if g not in table]
    gains: dict[str, GainSpec] = {}
    ids: dict[int, str] = {}
    for gname in table:
        k = f"gains.{gname}"
        if not isinstance(table[gname], dict):
            r.error(
                k,
                "must be a table",
                fix=f"write it as [gains.{gname}] with id, unit, default, min, max",
            )
            continue
        if gname in unknown:
            close = difflib.get_close_matches(gname, missing, n=1)
            if close:  # a misspelt gain of the controller, not a gain of another controller
                r.error(k, f"unknown gain {gname!r}", fix=f"did you mean {close[0]}?")
        gid = r.num(f"{k}.id", None, lo=0, hi=255, integer=True)
        if gid is not None and gid in ids:
            r.error(
                f"{k}.id", f"id {gid} is used by {ids[gid]} too", fix="every gain needs its own id"
            )
        elif gid is not None:
            ids[gid] = gname
        lo, hi = r.num(f"{k}.min", None), r.num(f"{k}.max", None)
        default = r.num(f"{k}.default", None)
        if lo is not None and hi is not None and not lo <= hi:
            r.error(f"{k}.min", f"min {lo} > max {hi}", fix="swap them")
        elif None not in (lo, hi, default) and not lo <= default <= hi:
            r.error(
                f"{k}.default",
                f"default {default} outside [{lo}, {hi}]",
                fix="a value inside the bounds",
            )
        gains[gname] = GainSpec(
            name=gname,
            id=-1 if gid is None else int(gid),
            unit=r.opt_str(f"{k}.unit") or "",
            default=default,  # type: ignore[arg-type]
            min=lo,  # type: ignore[arg-type]
            max=hi,  # type: ignore[arg-type]
            description=r.opt_str(f"{k}.description") or "",
        )
    return dict(sorted(gains.items(), key=lambda kv: kv[1].id))


def _load_dbc(path: Path) -> Any:
    import cantools

    try:
        head = path.read_bytes()[:4096]
    except OSError as e:
        raise ProfileError(path, f"cannot read DBC: {e.strerror}") from None
    if not head.strip():
        raise ProfileError(
            path, "the DBC file is empty", fix="a DBC starts with VERSION and BO_ lines"
        )
    if b"\0" in head or sum(b < 9 or 13 < b < 32 for b in head) > len(head) // 100:
        raise ProfileError(
            path, "binary data, not a DBC text file", fix="point profile.dbc at a .dbc"
        )
    log = logging.getLogger("cantools")
    level = log.level
    log.setLevel(logging.ERROR)  # its warnings (e.g. overwritten IDs) are checked by _check_dbcs
    try:
        return cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except Exception as e:  # cantools raises many types; they all mean "bad DBC"
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        first = "".join(c if c.isprintable() else "?" for c in first)
        raise ProfileError(path, f"invalid DBC: {first[:200]}") from None
    finally:
        log.setLevel(level)


def _merge_dbcs(dbs: list[Any]) -> Any:
    """One database of the messages of several DBC files (the first alone when only one)."""
    if len(dbs) == 1:
        return dbs[0]
    from cantools.database.can import Database

    return Database(
        messages=[m for d in dbs for m in d.messages],
        nodes=[n for d in dbs for n in d.nodes],
        strict=False,
    )


def _check_dbcs(r: _Reader, dbs: list[Any], paths: list[Path]) -> Any:
    """Every message ID unique across the files; every signal's scale, offset and limits
    usable. Returns the merged database."""
    by_id: dict[tuple[int, bool], tuple[str, Path]] = {}
    by_name: dict[str, Path] = {}
    for db, path in zip(dbs, paths, strict=True):
        for m in db.messages:
            key = (int(m.frame_id), bool(m.is_extended_frame))
            if key in by_id:
                other, where = by_id[key]
                also = "" if where == path else f" in {where.name}"
                r.error(
                    m.name,
                    f"frame ID 0x{key[0]:03X} is used by {other}{also} too",
                    fix="every message needs its own ID",
                    path=path,
                )
            else:
                by_id[key] = (m.name, path)
            if m.name in by_name and by_name[m.name] != path:
                r.error(
                    m.name,
                    f"message name also defined in {by_name[m.name].name}",
                    fix="rename one of them",
                    path=path,
                )
            by_name.setdefault(m.name, path)
            for s in m.signals:
                k = f"{m.name}.{s.name}"
                sc, off = float(s.scale), float(s.offset)
                if not math.isfinite(sc) or sc == 0.0:
                    r.error(
                        k,
                        f"scale {sc:g}: every value would be {off:g}, and none can be encoded",
                        fix="write the signal's real factor, e.g. (0.01,0)",
                        path=path,
                    )
                if not math.isfinite(off):
                    r.error(k, f"offset {off}", fix="a finite offset, e.g. (0.01,0)", path=path)
                lo, hi = s.minimum, s.maximum
                if lo is not None and hi is not None and float(lo) > float(hi):
                    r.error(
                        k,
                        f"minimum {lo} above maximum {hi}",
                        fix="write [min|max] in ascending order",
                        path=path,
                    )
    return _merge_dbcs(dbs)


def _resolve_signals(
    r: _Reader, db: Any, pending: Mapping[str, _Pending], label: Path
) -> dict[str, SignalMap]:
    """Each TOML reference checked against the DBC and turned into a :class:`SignalMap`."""
    names = {m.name: m for m in db.messages}
    out: dict[str, SignalMap] = {}
    told: set[str] = set()
    for key, p in pending.items():
        msg = names.get(p.message)
        if msg is None:
            if p.message not in told:
                told.add(p.message)
                close = difflib.get_close_matches(p.message, list(names), n=1)
                r.error(
                    p.message,
                    f"message missing from the DBC (named by {key} in {r.path.name})",
                    fix=f"did you mean {close[0]}?"
                    if close
                    else f"add it to the DBC, or fix {key}",
                    path=label,
                )
            continue
        sigs = {s.name: s for s in msg.signals}
        s = sigs.get(p.signal)
        if s is None:
            close = difflib.get_close_matches(p.signal, list(sigs), n=1)
            r.error(
                f"{p.message}.{p.signal}",
                f"signal missing from the DBC (named by {key} in {r.path.name})",
                fix=f"did you mean {p.message}.{close[0]}?"
                if close
                else f"{p.message} has {', '.join(sigs)}",
                path=label,
            )
            continue
        if msg.is_extended_frame:
            r.error(
                p.message,
                f"extended (29-bit) ID 0x{msg.frame_id:08X}",
                fix="Jerboa Lab decodes 11-bit IDs",
                path=label,
            )
        if float(s.scale) < 0:
            r.error(
                f"{p.message}.{p.signal}",
                f"negative scale {s.scale:g} (named by {key})",
                fix="keep the DBC factor positive and write direction = -1 in the profile",
                path=label,
            )
        factor = p.scale * p.direction
        unit = ""
        if p.si:
            dbc_u = _norm_unit(s.unit or "")
            toml_u = _norm_unit(p.unit) if p.unit is not None else None
            if toml_u is not None and dbc_u and toml_u != dbc_u and dbc_u in _UNITS:
                r.error(
                    f"{key}.unit",
                    f"says {p.unit!r} but the DBC's {p.message}.{p.signal} is in {s.unit!r}",
                    fix="remove unit here (the DBC's is used) or correct it",
                )
                continue
            u = toml_u if toml_u is not None else dbc_u
            if u in ("counts", "counts/s"):
                if not p.counts_per_rev:
                    r.error(
                        f"{key}.counts_per_rev",
                        'required with unit = "counts"',
                        fix="add counts_per_rev = <encoder counts per motor turn>",
                    )
                    continue
                si, f_u = ("rad" if u == "counts" else "rad/s"), 2.0 * math.pi / p.counts_per_rev
            elif u in _UNITS and u:
                si, f_u = _UNITS[u]
            else:
                accepted = sorted(k for k, v in _UNITS.items() if v[0] == p.si)
                r.error(
                    f"{key}.unit",
                    f"unit {p.unit if p.unit is not None else s.unit!r} "
                    f"{'unknown' if u else 'not given (the DBC has none)'}",
                    fix=f"write unit = one of {', '.join(repr(a) for a in accepted)}"
                    + (", 'counts'" if p.si in ("rad", "rad/s") else ""),
                )
                continue
            if si != p.si:
                r.error(
                    f"{key}.unit",
                    f"{u!r} is not a unit of {p.si}",
                    fix=f"the quantity is in {p.si}",
                )
                continue
            factor *= f_u
            unit = p.si
        modulus = p.modulus
        if p.wrap and s.is_float and modulus is None:
            r.error(
                f"{key}.modulus",
                "a float signal wraps only at a given period",
                fix="add modulus = <period in the DBC's unit>, e.g. 1.0 for turns",
            )
        out[key] = SignalMap(
            message=p.message,
            signal=p.signal,
            factor=factor,
            offset=p.offset,
            wrap=p.wrap,
            modulus=modulus,
            unit=unit,
            key=key,
        )
    return out


def _check_roles(
    r: _Reader,
    db: Any,
    lab: Mapping[str, str | None],
    motors: Mapping[str, Mapping[str, Any]],
    maps: Mapping[str, SignalMap],
    label: Path,
) -> None:
    names = {m.name: m for m in db.messages}
    for role, sigs in LAB_ROLES.items():
        n = lab.get(role)
        if not n:
            continue
        m = names.get(n)
        if m is None:
            close = difflib.get_close_matches(n, list(names), n=1)
            r.error(
                n,
                f"message missing from the DBC (named by lab.{role} in {r.path.name})",
                fix=f"did you mean {close[0]}?" if close else f"add it, or remove lab.{role}",
                path=label,
            )
            continue
        have = {s.name for s in m.signals}
        for s in sigs:
            if s not in have:
                r.error(
                    f"{n}.{s}",
                    f"signal missing from the DBC (lab.{role} needs {', '.join(sigs)})",
                    fix=f"add {s} to {n}",
                    path=label,
                )
        if m.is_extended_frame:
            r.error(
                n,
                f"extended (29-bit) ID 0x{m.frame_id:08X}",
                fix="Jerboa Lab decodes 11-bit IDs",
                path=label,
            )
    if bool(lab.get("gain_set")) != bool(lab.get("gain_ack")):
        r.error(
            "lab.gain_set",
            "gain_set and gain_ack come together",
            fix="name both messages, or neither (a read-only robot)",
        )
    if lab.get("gain_set") and not r.table("gains"):
        r.error(
            "lab.gain_set",
            "the profile has no [gains.<name>] tables to set",
            fix="describe the gains, or remove gain_set and gain_ack",
        )
    for m, kw in motors.items():
        en = kw.get("command_enable")
        cmd = maps.get(f"motors.{m}.command")
        if en and cmd is None and f"motors.{m}.command" not in r.seen_signals:
            r.error(f"motors.{m}.command_enable", "needs a command signal", fix="add command = ...")
        elif en and cmd is not None:
            have = {s.name for s in names[cmd.message].signals}
            if en not in have:
                r.error(
                    f"motors.{m}.command_enable",
                    f"{cmd.message} has no signal {en!r}",
                    fix=f"one of {', '.join(sorted(have))}",
                )


class _Reader:
    """Typed access to nested TOML keys; every problem is collected (file, key, problem, fix)
    and :meth:`raise_if_errors` raises them together."""

    def __init__(self, path: Path, doc: dict[str, Any]):
        self.path = path
        self.doc = doc
        self.seen: set[str] = set()  # every key the parser asked for
        self.errors: list[ProfileError] = []
        self._told: set[tuple[str, str]] = set()
        self.seen_signals: set[str] = set()  # quantity keys with a well-formed mapping

    # ---------------------------------------------------------------------------- problems
    def error(
        self, key: str | None, problem: str, fix: str | None = None, path: Any = None
    ) -> None:
        p = self.path if path is None else path
        if (str(p), key or problem) in self._told:
            return
        self._told.add((str(p), key or problem))
        self.errors.append(ProfileError(p, problem, key, fix=fix))

    def missing(self, key: str, fix: str, what: str = "required value is missing") -> None:
        parts = key.split(".")
        bad = self._bad_tables()
        if any(".".join(parts[:i]) in bad for i in range(1, len(parts))):
            return  # its table is not a table: that error says it
        if not self.refuse_misspelling_of(key):
            self.error(key, what, fix=fix)

    def raise_if_errors(self) -> None:
        """One ProfileError: the only one as it is, or all of them, one per line."""
        if not self.errors:
            return
        if len(self.errors) == 1:
            raise self.errors[0]
        first = self.errors[0]
        lines = "\n".join(f"  {e}" for e in self.errors)
        err = ProfileError(self.path, f"{len(self.errors)} problems:\n{lines}")
        err.key = first.key
        err.errors = list(self.errors)  # type: ignore[attr-defined]
        raise err

    # ---------------------------------------------------------------------------- access
    def get(self, key: str) -> Any:
        self.seen.add(key)
        node: Any = self.doc
        parts = key.split(".")
        for i, part in enumerate(parts):
            if not isinstance(node, dict):
                k = ".".join(parts[:i])
                self.error(
                    k,
                    f"must be a table, got {type(node).__name__} {node!r}",
                    fix=f"write it as [{k}] with its keys below",
                )
                return None
            if part not in node:
                return None
            node = node[part]
        return node

    def refuse_unknown_keys(self) -> None:
        """A key nobody reads is a typo (``radius`` for ``radius_m``): refuse it, suggest a fix."""
        tables = {k.rpartition(".")[0] for k in self.seen}
        prefixes = {".".join(t.split(".")[:i]) for t in tables for i in range(1, t.count(".") + 2)}
        told_tables: set[str] = set()
        for key in _leaf_keys(self.doc):
            if key in self.seen or any(key.startswith(s + ".") for s in self._bad_tables()):
                continue
            parts = key.split(".")
            top = next(
                (
                    ".".join(parts[:i])
                    for i in range(1, len(parts))
                    if ".".join(parts[:i]) not in prefixes
                ),
                None,
            )
            if top is not None:  # a whole table nobody reads: one error for it
                if top in told_tables or any(
                    e.key and e.key.startswith(top + ".") for e in self.errors
                ):
                    continue
                told_tables.add(top)
                close = difflib.get_close_matches(top, sorted(prefixes - {""}), n=1)
                fix = f"did you mean [{close[0]}]?" if close else "remove it"
                self.error(key, "unknown key", fix=fix)
                continue
            section, _, leaf = key.rpartition(".")
            known = sorted(
                {k.rpartition(".")[2] for k in self.seen if k.rpartition(".")[0] == section}
            )
            if known:
                close = difflib.get_close_matches(leaf, known, n=1)
                fix = f"did you mean {close[0]}?" if close else f"known keys: {', '.join(known)}"
            else:
                tables = sorted({k.rpartition(".")[0] for k in self.seen} - {""})
                close = difflib.get_close_matches(section, tables, n=1)
                fix = f"did you mean [{close[0]}]?" if close else "remove it"
            self.error(key, "unknown key", fix=fix)

    def _bad_tables(self) -> set[str]:
        return {e.key for e in self.errors if e.key and e.problem.startswith("must be a table")}

    def refuse_misspelling_of(self, key: str) -> bool:
        """A required ``key`` is missing: if the file has it misspelt (``radius`` for
        ``radius_m``, ``[legs]`` for ``[leg]``), the typo is the error to report, with the fix.
        Returns whether it reported one."""
        section, _, leaf = key.rpartition(".")
        node = self.get(section) if section else self.doc
        real = _reference_keys()  # a key the built-in profile has is real, not a typo
        if isinstance(node, dict):
            unread = [k for k in node if f"{section}.{k}" not in self.seen
                      and f"{section}.{k}" not in real and not isinstance(node[k], dict)]  # fmt: skip
            close = difflib.get_close_matches(leaf, unread, n=1)
            if close:
                self.seen.add(f"{section}.{close[0]}")
                self.error(f"{section}.{close[0]}", "unknown key", fix=f"did you mean {leaf}?")
                return True
        elif node is None and section and "." not in section:
            tables = [k for k, v in self.doc.items()
                      if isinstance(v, dict) and k != section and not any(
                          r.startswith(k + ".") for r in real)]  # fmt: skip
            close = difflib.get_close_matches(section, tables, n=1)
            if close:
                bad = f"{close[0]}.{leaf}"
                self.seen.add(bad)
                self.error(bad, "unknown key", fix=f"did you mean [{section}]?")
                return True
        return False

    def table(self, key: str) -> dict[str, Any]:
        v = self.get(key)
        if v is None:
            return {}
        if not isinstance(v, dict):
            self.error(key, "must be a table", fix=f"write it as [{key}] with its keys below")
            return {}
        return v

    def str_(self, key: str) -> str | None:
        v = self.get(key)
        section, _, leaf = key.rpartition(".")
        if v is None or v == "":
            self.missing(
                key, f'add {leaf} = "..." under [{section}]', "required text value is missing"
            )
            return None
        if not isinstance(v, str):
            self.error(key, f"must be text, got {type(v).__name__} {v!r}", fix="quote it")
            return None
        return v

    def opt_str(self, key: str) -> str | None:
        v = self.get(key)
        if v is None:
            return None
        if not isinstance(v, str):
            self.error(key, f"must be text, got {type(v).__name__} {v!r}", fix="quote it")
            return None
        return v or None

    def num(
        self,
        key: str,
        default: float | None,
        *,
        lo: float | None = None,
        hi: float | None = None,
        integer: bool = False,
        open_lo: bool = False,
        fix: str | None = None,
    ) -> Any:
        """The number at ``key`` (``default`` when absent, an error when there is none);
        None after an error."""
        v = self.get(key)
        if v is None:
            if default is None:
                section, _, leaf = key.rpartition(".")
                self.missing(
                    key,
                    fix or f"add {leaf} = <number> under [{section}]",
                    "required number is missing",
                )
                return None
            return default
        if isinstance(v, bool) or not isinstance(v, int | float):
            self.error(
                key, f"must be a number, got {type(v).__name__} {v!r}", fix=fix or "write a number"
            )
            return None
        if not math.isfinite(v):
            self.error(key, f"must be finite, got {v}", fix=fix or "write a finite number")
            return None
        if integer and not float(v).is_integer():
            self.error(key, f"must be a whole number, got {v}", fix=fix or f"e.g. {round(v)}")
            return None
        if lo is not None and (v < lo or (open_lo and v <= 0)):
            self.error(key, f"{v} is below the minimum {lo}", fix=fix or f"at least {lo}")
            return None
        if hi is not None and v > hi:
            self.error(key, f"{v} is above the maximum {hi}", fix=fix or f"at most {hi}")
            return None
        return int(v) if integer else float(v)

    def num_list(self, key: str) -> list[float] | None:
        v = self.get(key)
        section, _, leaf = key.rpartition(".")
        if v is None:
            self.missing(
                key,
                f"add {leaf} = [<number>, ...] under [{section}]",
                "required list of numbers is missing",
            )
            return None
        if not isinstance(v, list) or not all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v
        ):
            self.error(key, "must be a list of finite numbers", fix=f"{leaf} = [<number>, ...]")
            return None
        return [float(x) for x in v]

    def signal(
        self,
        pending: dict[str, _Pending],
        key: str,
        si: str,
        *,
        required: bool = False,
        wrap_default: bool = False,
    ) -> None:
        """A quantity's bus mapping: ``"Message.signal"`` or a table with signal, unit, scale,
        offset, direction, wrap, modulus and counts_per_rev. Added to ``pending`` when valid."""
        v = self.get(key)
        section, _, leaf = key.rpartition(".")
        example = (
            f'{leaf} = {{ signal = "<Message>.<signal>"{", unit = " + repr(si) if si else ""} }}'
        )
        example = example.replace("'", '"')
        if v is None:
            if required:
                self.missing(key, f"add {example} under [{section}]", "required signal is missing")
            return
        opts: dict[str, Any] = {}
        if isinstance(v, dict):
            for k in _SIGNAL_KEYS:
                if k in v:
                    opts[k] = self.get(f"{key}.{k}")
            ref = opts.get("signal")
            if ref is None:
                self.error(f"{key}.signal", "missing", fix='signal = "<Message>.<signal>"')
                return
        else:
            ref = v
        if (
            not isinstance(ref, str)
            or ref.count(".") != 1
            or ref.startswith(".")
            or ref.endswith(".")
        ):
            self.error(
                key if not isinstance(v, dict) else f"{key}.signal",
                f'must be "<Message>.<signal>", got {ref!r}',
                fix=example,
            )
            return
        p = _Pending(key, *ref.split("."), si=si, wrap=wrap_default)
        ok = True
        if "unit" in opts:
            if isinstance(opts["unit"], str):
                p.unit = opts["unit"]
            else:
                self.error(f"{key}.unit", "must be text", fix='e.g. unit = "rev"')
                ok = False
        for k, lo_ in (
            ("scale", None),
            ("offset", None),
            ("modulus", 0.0),
            ("counts_per_rev", 0.0),
        ):
            if k in opts:
                x = self.num(f"{key}.{k}", None, lo=lo_, open_lo=lo_ is not None)
                if x is None:
                    ok = False
                elif k == "scale" and x <= 0:
                    self.error(
                        f"{key}.scale",
                        f"must be > 0, got {x}",
                        fix="a positive factor; write direction = -1 to flip the sign",
                    )
                    ok = False
                else:
                    setattr(p, k, x)
        if "direction" in opts:
            d = self.num(f"{key}.direction", None, integer=True)
            if d not in (-1, 1):
                if d is not None:
                    self.error(f"{key}.direction", f"must be 1 or -1, got {d}", fix="1 or -1")
                ok = False
            else:
                p.direction = int(d)
        if "wrap" in opts:
            if isinstance(opts["wrap"], bool):
                p.wrap = opts["wrap"]
            else:
                self.error(
                    f"{key}.wrap", "must be true or false", fix="wrap = true for a modular encoder"
                )
                ok = False
        if ok:
            pending[key] = p
            self.seen_signals.add(key)


@cache
def _reference_doc() -> dict[str, Any]:
    with open(DATA_DIR / f"{DEFAULT_PROFILE}.toml", "rb") as f:
        return tomllib.load(f)


@cache
def _reference_keys() -> frozenset[str]:
    """Every dotted key of the built-in profile's TOML: the keys a profile can have."""
    return frozenset(_leaf_keys(_reference_doc()))


def _leaf_keys(node: Any, prefix: str = "") -> list[str]:
    """Dotted keys of every non-table value in a parsed TOML document."""
    out: list[str] = []
    for k, v in node.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.extend(_leaf_keys(v, key + "."))
        else:
            out.append(key)
    return out
