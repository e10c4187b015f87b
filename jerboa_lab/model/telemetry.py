"""The canonical telemetry table: one uniform time base, SI columns with their unit in the name.

Every source (live bus, CAN log, MCAP, simulator) ends up here and every consumer (analysis, web
UI, exports) reads only this. It is a thin typed wrapper over a dict of equal-length numpy columns
rather than a pandas DataFrame, because:

- hour-long logs (1.8 M rows x ~70 columns) must build within 2x the table's own memory, and a
  DataFrame's block consolidation copies every column once more;
- the live dashboard appends and reads the newest window many times a second, which is cheap on
  numpy arrays and expensive on DataFrames;
- analysis functions are array-in/array-out anyway.

:meth:`Telemetry.to_pandas` gives a DataFrame (time index in seconds) for notebooks.

Validity: ``valid_<group>`` columns say, per sample, whether the frames of that group bracketing
the sample are closer than the gap threshold. Samples inside a gap are invalid (their values are
NaN for continuous signals), never invented. ``valid`` is the AND of boom and the four motors: the
kinematic state is known.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from jerboa_lab.errors import JerboaError
from jerboa_lab.model.profile import GAIN_NAMES, MOTORS


@dataclass(frozen=True)
class Column:
    name: str
    unit: str
    dtype: str
    doc: str


def _c(name: str, unit: str, doc: str, dtype: str = "float64") -> Column:
    return Column(name, unit, dtype, doc)


_MOTOR_COLS = [
    c
    for m in MOTORS
    for c in (
        _c(f"pos_{m}_rad", "rad", f"{m} motor angle, calibrated (zero offset and direction)"),
        _c(f"vel_{m}_radps", "rad/s", f"{m} motor angular velocity, calibrated"),
        _c(f"current_{m}_a", "A", f"{m} q-axis current, signed with the motor's direction"),
        _c(f"temp_{m}_c", "degC", f"{m} driver temperature"),
        _c(f"tau_cmd_{m}_nm", "N*m", f"{m} commanded torque, in the joint's sign convention"),
    )
]

COLUMNS: tuple[Column, ...] = (
    _c("t_s", "s", "time from session start (uniform grid)"),
    # boom / body
    _c("x_m", "m", "hip forward position: arc length at hip height, R cos(elev) * yaw"),
    _c("z_m", "m", "hip height above the ground: h_pivot + R sin(elev)"),
    _c("xdot_mps", "m/s", "forward hip velocity (Savitzky-Golay derivative of x, not across gaps)"),
    _c("zdot_mps", "m/s", "vertical hip velocity (Savitzky-Golay derivative of z)"),
    _c("yaw_rad", "rad", "boom yaw, unwrapped, zero-offset"),
    _c("elevation_rad", "rad", "boom elevation, zero-offset"),
    _c("phi1_rad", "rad", "body pitch phi1, CCW positive seen from the right (nose up)"),
    _c("phi1dot_radps", "rad/s", "body pitch rate (Savitzky-Golay derivative)"),
    # joints
    _c("theta1_rad", "rad", "leg angle relative to body: mean of the two hip motors"),
    _c("theta1dot_radps", "rad/s", "leg angular velocity: mean of the two hip motor velocities"),
    _c(
        "phi2_rad", "rad", "tail angle relative to body (0 = straight aft): mean of the tail motors"
    ),
    _c("phi2dot_radps", "rad/s", "tail angular velocity: mean of the two tail motor velocities"),
    _c("tail_yaw_rad", "rad", "tail yaw: half the difference of the two tail motors"),
    _c("tau_hip_nm", "N*m", "hip torque on the leg, measured: K_T (i_left + i_right)"),
    _c("tau_tail_nm", "N*m", "tail torque on the tail, measured: K_T (i_a + i_b)"),
    _c("tau_hip_cmd_nm", "N*m", "hip torque commanded (sum of the two hip motor commands)"),
    _c("tau_tail_cmd_nm", "N*m", "tail torque commanded (sum of the two tail motor commands)"),
    *_MOTOR_COLS,
    # controller
    _c(
        "mode",
        "",
        "ControllerState.mode (0 idle, 1 stance, 2 flight, 3 fault, 4 e-stopped); -1 unknown",
        "int8",
    ),
    _c(
        "body",
        "",
        "ControllerState.body (0 unknown, 1 vertical, 2 point-mass, 3 planar); -1 unknown",
        "int8",
    ),
    _c("stride_counter", "", "ControllerState.stride, unwrapped; -1 unknown", "int64"),
    _c("armed", "", "ControllerState.armed (1/0); -1 unknown", "int8"),
    _c("td_angle_cmd_rad", "rad", "commanded absolute touchdown angle theta_s (ControllerTargets)"),
    _c("pump_accel_cmd_mps2", "m/s^2", "commanded pump acceleration (ControllerTargets)"),
    _c("target_speed_cmd_mps", "m/s", "target speed in force (ControllerTargets)"),
    *(
        _c(f"gain_{g}", "", f"gain {g} in force (GainReport/GainAck, held); NaN until first report")
        for g in GAIN_NAMES
    ),
    _c("battery_v", "V", "battery voltage (Health)"),
    _c("faults", "", "Health.faults bit field; -1 unknown", "int32"),
    # validity
    *(
        _c(
            f"valid_{g}",
            "",
            f"frames of group {g} bracket this sample within the gap threshold",
            "bool",
        )
        for g in ("boom", *MOTORS, *(f"cmd_{m}" for m in MOTORS), "state", "targets", "health")
    ),
    _c("valid", "", "kinematic state known: boom and all four motor status groups valid", "bool"),
)

COLUMN_BY_NAME: dict[str, Column] = {c.name: c for c in COLUMNS}
VALID_GROUPS: tuple[str, ...] = tuple(
    c.name.removeprefix("valid_") for c in COLUMNS if c.name.startswith("valid_")
)
STRIDE_QUANTITIES: dict[str, str] = {
    "x_m": "boom yaw",
    "z_m": "boom elevation",
    "phi1_rad": "body pitch",
    "theta1_rad": "leg angle",
    "phi2_rad": "tail angle",
}
"""The columns every stride needs, with the quantity each comes from: a table is ``valid`` only
where all are known; ingest checks them at load, the "0 strides" warning names the missing."""


@dataclass
class TelemetryMeta:
    """Where a table came from and what its frames looked like."""

    source: str = ""
    profile_name: str = ""
    profile_hash: str = ""
    t0_unix: float = 0.0  # absolute time of t_s = 0
    rate_hz: float = 500.0
    frame_counts: dict[str, int] = field(default_factory=dict)  # message name -> frames decoded
    dropped_frames: dict[str, int] = field(default_factory=dict)  # from rolling counters
    duplicate_frames: dict[str, int] = field(default_factory=dict)
    interpolated_samples: dict[str, int] = field(default_factory=dict)  # grid samples bridged
    unknown_ids: dict[int, int] = field(default_factory=dict)
    malformed_frames: dict[int, int] = field(default_factory=dict)  # wrong DLC, per ID
    error_frames: int = 0
    gaps: list[tuple[str, float, float]] = field(default_factory=list)  # (group, t_start, t_end)
    extra: dict[str, Any] = field(default_factory=dict)  # body, tail mass, notes, truncation...

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["unknown_ids"] = {f"0x{k:03X}": v for k, v in self.unknown_ids.items()}
        d["malformed_frames"] = {f"0x{k:03X}": v for k, v in self.malformed_frames.items()}
        return d


class SchemaError(JerboaError, ValueError):
    """A telemetry table does not match the canonical schema."""


class Telemetry:
    """Equal-length numpy columns on a uniform time base, plus :class:`TelemetryMeta`."""

    __slots__ = ("columns", "meta")

    def __init__(self, columns: Mapping[str, np.ndarray], meta: TelemetryMeta | None = None):
        self.columns: dict[str, np.ndarray] = dict(columns)
        self.meta = meta or TelemetryMeta()

    # ------------------------------------------------------------------------------ access
    def __len__(self) -> int:
        t = self.columns.get("t_s")
        return 0 if t is None else len(t)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"telemetry has no column {name!r} (see docs/telemetry.md)") from None

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    @property
    def t(self) -> np.ndarray:
        return self.columns["t_s"]

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.columns.values())

    def slice(self, start: int, stop: int | None = None) -> Telemetry:
        """Rows [start, stop) as views (no copy)."""
        return Telemetry({k: v[start:stop] for k, v in self.columns.items()}, self.meta)

    def window(self, t_start: float, t_stop: float) -> Telemetry:
        i0, i1 = np.searchsorted(self.t, [t_start, t_stop])
        return self.slice(int(i0), int(i1))

    def to_pandas(self) -> Any:
        import pandas as pd

        df = pd.DataFrame({k: v for k, v in self.columns.items() if k != "t_s"})
        df.index = pd.Index(self.t, name="t_s")
        df.attrs["meta"] = self.meta.to_dict()
        return df

    # ------------------------------------------------------------------------------ checks
    def validate(self, *, strict: bool = True) -> None:
        """Raise :class:`SchemaError` if columns are missing, mistyped or of unequal length."""
        n = len(self)
        for c in COLUMNS:
            a = self.columns.get(c.name)
            if a is None:
                if strict:
                    raise SchemaError(f"missing column {c.name}")
                continue
            if a.shape != (n,):
                raise SchemaError(f"column {c.name} has shape {a.shape}, expected ({n},)")
            if a.dtype != np.dtype(c.dtype):
                raise SchemaError(f"column {c.name} is {a.dtype}, expected {c.dtype}")
        if n > 1:
            dt = np.diff(self.t)
            step = 1.0 / self.meta.rate_hz
            if not np.allclose(dt, step, rtol=1e-6, atol=1e-9):
                raise SchemaError("t_s is not a uniform grid at meta.rate_hz")

    @classmethod
    def empty(cls, meta: TelemetryMeta | None = None) -> Telemetry:
        return cls({c.name: np.empty(0, c.dtype) for c in COLUMNS}, meta)

    @classmethod
    def concat(cls, parts: Iterable[Telemetry]) -> Telemetry:
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty()
        keys = parts[0].columns.keys()
        return cls({k: np.concatenate([p.columns[k] for p in parts]) for k in keys}, parts[0].meta)


def empty_column(name: str, n: int) -> np.ndarray:
    """A column of ``n`` 'unknown' values: NaN for floats, -1 for ints, False for bools."""
    c = COLUMN_BY_NAME[name]
    if c.dtype == "float64":
        return np.full(n, np.nan)
    if c.dtype == "bool":
        return np.zeros(n, bool)
    return np.full(n, -1, dtype=c.dtype)
