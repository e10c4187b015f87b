"""Robot profiles: the bus description (a DBC file) plus a calibration/parameter TOML file.

A profile is everything Jerboa Lab knows about one robot: which frames it sends, how encoder counts
become angles, the robot's masses and leg model, and the controller gains with their safe bounds.
The default profile ``jerboa-boom-v1`` ships in the package; ``--profile PATH`` takes a user's TOML
(whose ``profile.dbc`` key points at its DBC, relative to the TOML).

Every validation error is a :class:`~jerboa_lab.errors.ProfileError` naming file, key and problem.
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
"""Motor names in bus order (MotorStatus/MotorCommand IDs follow this order)."""

GAIN_NAMES: tuple[str, ...] = ("k_t", "k_p", "xdot_star", "k", "k_g", "eps", "t_s", "leap")
"""The 8 controller gains, in param-id order."""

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


def motor_message(kind: str, motor: str) -> str:
    """DBC message name for a motor: ``motor_message('MotorStatus', 'hip_left')`` -> MotorStatusHipLeft."""
    return kind + motor.title().replace("_", "")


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
    """Boom geometry: z = h_pivot + R sin(elev), x = R cos(elev) * yaw (arc length at hip height)."""

    radius_m: float
    pivot_height_m: float
    yaw_zero_rad: float = 0.0
    elevation_zero_rad: float = 0.0
    pitch_zero_rad: float = 0.0


@dataclass(frozen=True)
class MotorCalibration:
    """angle = direction * (encoder - zero_rad)."""

    zero_rad: float = 0.0
    direction: int = 1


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

    @cached_property
    def db(self) -> Any:
        """The cantools database of the profile's DBC."""
        return _load_dbc(self.dbc_path)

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


# ----------------------------------------------------------------------------------------- loading


def load_profile(spec: str | Path | Profile | None = None) -> Profile:
    """Load a profile by built-in name (default ``jerboa-boom-v1``) or TOML path, and validate it."""
    if isinstance(spec, Profile):
        return spec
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
                    path, "no such profile file", fix=f"built-in profiles: {DEFAULT_PROFILE}"
                )
    return _parse(path)


def _parse(path: Path) -> Profile:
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

    r = _Reader(path, doc)
    name = r.str_("profile.name")
    dbc_rel = r.str_("profile.dbc")
    dbc_path = (path.parent / dbc_rel).resolve()
    if not dbc_path.exists():
        raise ProfileError(
            path,
            f"DBC file {dbc_rel!r} not found",
            "profile.dbc",
            fix="the path is relative to this file",
        )
    if not dbc_path.is_file():
        raise ProfileError(
            path, f"{dbc_rel!r} is a directory, not a DBC file", "profile.dbc", fix="name the .dbc"
        )

    bus = BusConfig(
        bitrate_bps=int(r.num("bus.bitrate_bps", BusConfig.bitrate_bps, lo=10_000, integer=True)),
        gap_threshold_s=r.num("bus.gap_threshold_s", BusConfig.gap_threshold_s, lo=1e-4, hi=10.0),
        telemetry_rate_hz=r.num("bus.telemetry_rate_hz", 500.0, lo=1.0, hi=10_000.0),
    )
    boom = BoomCalibration(
        radius_m=r.num("boom.radius_m", None, lo=0.05, hi=20.0),
        pivot_height_m=r.num("boom.pivot_height_m", None, lo=-5.0, hi=5.0),
        yaw_zero_rad=r.num("boom.yaw_zero_rad", 0.0),
        elevation_zero_rad=r.num("boom.elevation_zero_rad", 0.0),
        pitch_zero_rad=r.num("boom.pitch_zero_rad", 0.0),
    )
    extra = set(r.table("motors")) - set(MOTORS)
    if extra:
        raise ProfileError(
            path, f"unknown motor(s) {sorted(extra)}", "motors", fix=f"expected {list(MOTORS)}"
        )

    motors: dict[str, MotorCalibration] = {}
    for m in MOTORS:
        d = r.num(
            f"motors.{m}.direction",
            None,
            integer=True,
            fix="1, or -1 for a mirrored motor; every motor must say which",
        )
        if d not in (-1, 1):
            raise ProfileError(path, f"must be 1 or -1, got {d}", f"motors.{m}.direction")
        motors[m] = MotorCalibration(zero_rad=r.num(f"motors.{m}.zero_rad", 0.0), direction=int(d))
    cur = r.get("torque.current_a")
    tq = r.get("torque.torque_nm")
    if (cur is None) != (tq is None):
        raise ProfileError(
            path, "current_a and torque_nm must be given together", "torque.current_a"
        )
    if cur is not None:
        cur_t = r.num_list("torque.current_a")
        tq_t = r.num_list("torque.torque_nm")
        if len(cur_t) != len(tq_t) or len(cur_t) < 2:
            raise ProfileError(path, "needs >= 2 points, as many as current_a", "torque.torque_nm")
        if any(b <= a for a, b in zip(cur_t, cur_t[1:], strict=False)) or cur_t[0] < 0:
            raise ProfileError(path, "must be >= 0 and strictly ascending", "torque.current_a")
        if any(b < a for a, b in zip(tq_t, tq_t[1:], strict=False)):
            raise ProfileError(path, "must be non-decreasing", "torque.torque_nm")
        cur, tq = tuple(cur_t), tuple(tq_t)
    torque = TorqueCalibration(
        kt_nm_per_a=r.num("torque.kt_nm_per_a", None, lo=1e-4, hi=100.0),
        motor_stall_nm=r.num("torque.motor_stall_nm", None, lo=1e-3, hi=1000.0),
        motor_temp_warn_c=r.num("torque.motor_temp_warn_c", 60.0, lo=-50.0, hi=300.0),
        motor_temp_limit_c=r.num("torque.motor_temp_limit_c", 80.0, lo=-50.0, hi=300.0),
        current_a=cur,
        torque_nm=tq,
    )
    if torque.motor_temp_warn_c > torque.motor_temp_limit_c:
        raise ProfileError(path, "must not exceed motor_temp_limit_c", "torque.motor_temp_warn_c")
    com = r.num_list("robot.com_offset_m")
    if len(com) != 2:
        raise ProfileError(path, "must be [forward, up] in metres", "robot.com_offset_m")
    robot = RobotParams(
        body_mass_kg=r.num("robot.body_mass_kg", None, lo=1e-3, hi=1e3, open_lo=True),
        tail_mass_kg=r.num("robot.tail_mass_kg", None, lo=1e-4, hi=1e3, open_lo=True),
        leg_length_m=r.num("robot.leg_length_m", None, lo=1e-3, hi=10.0),
        tail_length_m=r.num("robot.tail_length_m", None, lo=1e-3, hi=10.0),
        inertia_ratio=r.num("robot.inertia_ratio", None, lo=1e-4, hi=1e4),
        com_offset_m=(float(com[0]), float(com[1])),
        gravity_mps2=r.num("robot.gravity_mps2", None, lo=0.0, hi=100.0),
    )
    leg = LegModel(
        omega_radps=r.num("leg.omega_radps", None, lo=0.1, hi=1e4),
        damping_ratio=r.num("leg.damping_ratio", None, lo=0.0, hi=10.0),
    )
    gains = _parse_gains(r)
    r.get("profile.description")
    r.refuse_unknown_keys()

    from jerboa_lab.model.codec import Codec

    db = _load_dbc(dbc_path)
    _check_dbc(db, dbc_path)
    Codec.from_db(db, source=dbc_path)  # refuses layouts the vectorised codec cannot handle

    dbc_bytes = dbc_path.read_bytes()
    digest = hashlib.sha256(raw_bytes + b"\0" + dbc_bytes).hexdigest()[:16]
    prof = Profile(
        name=name,
        path=path.resolve(),
        dbc_path=dbc_path,
        description=str(r.get("profile.description") or ""),
        bus=bus,
        boom=boom,
        motors=motors,
        torque=torque,
        robot=robot,
        leg=leg,
        gains=gains,
        hash=digest,
        toml_bytes=raw_bytes,
        dbc_bytes=dbc_bytes,
    )
    prof.__dict__["db"] = db  # cached_property slot: reuse the database we just validated
    return prof


def _parse_gains(r: _Reader) -> dict[str, GainSpec]:
    table = r.table("gains")
    missing = [g for g in GAIN_NAMES if g not in table]
    if missing:
        raise ProfileError(
            r.path, f"missing gain(s) {missing}", "gains", fix="every gain needs a table"
        )
    gains: dict[str, GainSpec] = {}
    ids: dict[int, str] = {}
    for gname in table:
        k = f"gains.{gname}"
        gid = int(r.num(f"{k}.id", None, lo=0, hi=255, integer=True))
        if gid in ids:
            raise ProfileError(r.path, f"id {gid} is used by {ids[gid]} too", f"{k}.id")
        ids[gid] = gname
        lo, hi = r.num(f"{k}.min", None), r.num(f"{k}.max", None)
        default = r.num(f"{k}.default", None)
        if not lo <= hi:
            raise ProfileError(r.path, f"min {lo} > max {hi}", f"{k}.min")
        if not lo <= default <= hi:
            raise ProfileError(r.path, f"default {default} outside [{lo}, {hi}]", f"{k}.default")
        gains[gname] = GainSpec(
            name=gname,
            id=gid,
            unit=str(r.get(f"{k}.unit") or ""),
            default=default,
            min=lo,
            max=hi,
            description=str(r.get(f"{k}.description") or ""),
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
    log.setLevel(logging.ERROR)  # its warnings (e.g. overwritten IDs) are checked by _check_dbc
    try:
        return cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except Exception as e:  # cantools raises many types; they all mean "bad DBC"
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        first = "".join(c if c.isprintable() else "?" for c in first)
        raise ProfileError(path, f"invalid DBC: {first[:200]}") from None
    finally:
        log.setLevel(level)


def _check_dbc(db: Any, path: Path) -> None:
    by_id: dict[tuple[int, bool], str] = {}
    for m in db.messages:
        key = (int(m.frame_id), bool(m.is_extended_frame))
        if key in by_id:
            raise ProfileError(
                path,
                f"frame ID 0x{key[0]:03X} is used by {by_id[key]} too",
                m.name,
                fix="every message needs its own ID",
            )
        by_id[key] = m.name
    names = {m.name: m for m in db.messages}
    for msg, sigs in REQUIRED_MESSAGES.items():
        if msg not in names:
            raise ProfileError(path, "message missing from the DBC", msg)
        have = {s.name for s in names[msg].signals}
        for s in sigs:
            if s not in have:
                raise ProfileError(path, "signal missing from the DBC", f"{msg}.{s}")
        if names[msg].is_extended_frame:
            raise ProfileError(
                path,
                f"extended (29-bit) ID 0x{names[msg].frame_id:08X}",
                msg,
                fix="the Jerboa bus uses 11-bit IDs",
            )


class _Reader:
    """Typed access to nested TOML keys with errors that name file and dotted key."""

    def __init__(self, path: Path, doc: dict[str, Any]):
        self.path = path
        self.doc = doc
        self.seen: set[str] = set()  # every key the parser asked for

    def get(self, key: str) -> Any:
        self.seen.add(key)
        node: Any = self.doc
        parts = key.split(".")
        for i, part in enumerate(parts):
            if not isinstance(node, dict):
                raise ProfileError(
                    self.path,
                    f"must be a table, got {type(node).__name__} {node!r}",
                    ".".join(parts[:i]),
                    fix=f"write it as [{'.'.join(parts[:i])}] with its keys below",
                )
            if part not in node:
                return None
            node = node[part]
        return node

    def refuse_unknown_keys(self) -> None:
        """A key nobody reads is a typo (``radius`` for ``radius_m``): refuse it, suggest a fix."""
        for key in _leaf_keys(self.doc):
            if key in self.seen:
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
            raise ProfileError(self.path, "unknown key", key, fix=fix)

    def refuse_misspelling_of(self, key: str) -> None:
        """A required ``key`` is missing: if the file has it misspelt (``radius`` for
        ``radius_m``, ``[legs]`` for ``[leg]``), the typo is the error to report, with the fix."""
        section, _, leaf = key.rpartition(".")
        node = self.get(section) if section else self.doc
        real = _reference_keys()  # a key the built-in profile has is real, not a typo
        if isinstance(node, dict):
            unread = [k for k in node if f"{section}.{k}" not in self.seen
                      and f"{section}.{k}" not in real and not isinstance(node[k], dict)]  # fmt: skip
            close = difflib.get_close_matches(leaf, unread, n=1)
            if close:
                raise ProfileError(
                    self.path, "unknown key", f"{section}.{close[0]}", fix=f"did you mean {leaf}?"
                )
        elif node is None and section and "." not in section:
            tables = [k for k, v in self.doc.items()
                      if isinstance(v, dict) and k != section and not any(
                          r.startswith(k + ".") for r in real)]  # fmt: skip
            close = difflib.get_close_matches(section, tables, n=1)
            if close:
                raise ProfileError(
                    self.path, "unknown key", f"{close[0]}.{leaf}", fix=f"did you mean [{section}]?"
                )

    def table(self, key: str) -> dict[str, Any]:
        v = self.get(key)
        if v is None:
            return {}
        if not isinstance(v, dict):
            raise ProfileError(self.path, "must be a table", key)
        return v

    def str_(self, key: str) -> str:
        v = self.get(key)
        section, _, leaf = key.rpartition(".")
        if v is None or v == "":
            raise ProfileError(
                self.path,
                "required text value is missing",
                key,
                fix=f'add {leaf} = "..." under [{section}]',
            )
        if not isinstance(v, str):
            raise ProfileError(
                self.path, f"must be text, got {type(v).__name__} {v!r}", key, fix="quote it"
            )
        return v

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
    ) -> float:
        v = self.get(key)
        if v is None:
            if default is None:
                self.refuse_misspelling_of(key)
                section, _, leaf = key.rpartition(".")
                raise ProfileError(
                    self.path,
                    "required number is missing",
                    key,
                    fix=fix or f"add {leaf} = <number> under [{section}]",
                )
            return default
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ProfileError(self.path, f"must be a number, got {type(v).__name__} {v!r}", key)
        if not math.isfinite(v):
            raise ProfileError(self.path, f"must be finite, got {v}", key)
        if integer and not float(v).is_integer():
            raise ProfileError(self.path, f"must be a whole number, got {v}", key)
        if lo is not None and (v < lo or (open_lo and v <= 0)):
            raise ProfileError(self.path, f"{v} is below the minimum {lo}", key)
        if hi is not None and v > hi:
            raise ProfileError(self.path, f"{v} is above the maximum {hi}", key)
        return int(v) if integer else float(v)

    def num_list(self, key: str, default: list[float] | None = None) -> list[float]:
        v = self.get(key)
        if v is None and default is not None:
            return default
        if v is None:
            section, _, leaf = key.rpartition(".")
            raise ProfileError(
                self.path,
                "required list of numbers is missing",
                key,
                fix=f"add {leaf} = [<number>, ...] under [{section}]",
            )
        if not isinstance(v, list) or not all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v
        ):
            raise ProfileError(self.path, "must be a list of finite numbers", key)
        return [float(x) for x in v]


@cache
def _reference_keys() -> frozenset[str]:
    """Every dotted key of the built-in profile's TOML: the keys a profile can have."""
    with open(DATA_DIR / f"{DEFAULT_PROFILE}.toml", "rb") as f:
        return frozenset(_leaf_keys(tomllib.load(f)))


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
