"""The simulated robot's CAN traffic, generated in arrays.

Given the robot's sensor and controller values over a block of control ticks (a whole headless run
or a few ticks of the live loop) :class:`FrameGenerator` produces a :class:`FrameBatch` of every
frame the real robot would put on the bus, at its DBC rate, as a bus recorder would see them:

- values are quantised by the DBC's own scales through ``profile.codec`` (whole arrays at once),
  with boom yaw as a modular int24 and motor positions wrapping at +-3.2768 rad, as the DBC says;
- every message with a ``counter`` signal carries its own rolling uint8 counter (255 -> 0), which
  also advances for frames that get dropped, so drops show as counter gaps;
- timestamps follow a 1 Mbit/s bus: at each tick the boom board and the motor drivers send their
  status frames, then, after the controller's compute latency, the controller sends its commands
  and reports. Frames that are ready together go out in arbitration (ID) order, back to back, each
  stamped at its end of frame; the tick start has a small RTOS jitter and each receive stamp a
  few microseconds more;
- optional Gaussian sensor noise (per signal, seeded) is added before quantisation, and an
  optional fraction of frames is dropped at random (seeded).

Which frames are "sensor" frames and which the controller's comes from the DBC's senders; periods
come from the DBC's ``GenMsgCycleTime``. Nothing here makes a ``can.Message``.

A profile whose bus is not the Jerboa's (an ODrive hopper, say) is simulated on the Jerboa's
electronics (:func:`simulated_body`) and its frames are made through its own profile: the joint
values are split onto its motors (gear ratios, directions, zeros) and encoded into its messages.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from jerboa_lab.model.frames import Body, FrameBatch, Mode
from jerboa_lab.model.profile import MOTORS, Profile, motor_message

CONTROL_RATE_HZ = 500.0
CONTROLLER_NODE = "MainController"
LAB_NODE = "LabApp"
LAB_MESSAGES = ("EStop", "Arm", "LabHeartbeat", "GainSet")
FIRMWARE_STATUS_MESSAGES = ("ControllerState", "ControllerTargets", "Health", "GainReport")
DEFAULT_CYCLE_MS = {"Boom": 2, "MotorStatus": 2, "MotorCommand": 2, "ControllerState": 2,
                    "ControllerTargets": 10, "GainReport": 500, "Health": 100}  # fmt: skip
"""The profile's rates, for a user's DBC without GenMsgCycleTime attributes."""
_CONTROLLER_KINDS = ("MotorCommand", *FIRMWARE_STATUS_MESSAGES)


def _kind(name: str) -> str:
    """Message kind: ``MotorStatusTailA`` -> ``MotorStatus``; other names unchanged."""
    for kd in ("MotorStatus", "MotorCommand"):
        if name in (motor_message(kd, m) for m in MOTORS):
            return kd
    return name


# Bits of a classic CAN data frame outside the payload: SOF, 11-bit ID, RTR, IDE, r0, DLC(4),
# CRC(15), CRC delimiter, ACK slot + delimiter, EOF(7), and the 3-bit interframe space.
_FRAME_OVERHEAD_BITS = 1 + 11 + 1 + 1 + 1 + 4 + 15 + 1 + 2 + 7 + 3
# Bits exposed to stuffing: SOF through the CRC (34 + 8 * DLC for a standard frame).
_STUFFABLE_BASE_BITS = 34


def frame_bits(dlc: np.ndarray | int, stuffing: str = "none") -> np.ndarray:
    """Bits a standard-ID classic CAN data frame occupies on the wire, interframe space included.

    ``stuffing`` is ``"none"`` (no stuff bits), ``"worst"`` (a stuff bit after every 4 bits of the
    stuffable region, the bound usually quoted) or ``"typical"`` (half of the worst case).
    """
    n = np.asarray(dlc, dtype=np.int64)
    bits = _FRAME_OVERHEAD_BITS + 8 * n
    if stuffing == "none":
        return bits
    worst = (_STUFFABLE_BASE_BITS + 8 * n - 1) // 4
    if stuffing == "worst":
        return bits + worst
    if stuffing == "typical":
        return bits + worst // 2
    raise ValueError(f"stuffing must be none, worst or typical, not {stuffing!r}")


@dataclass(frozen=True)
class BusLoad:
    """Frame rate and bus utilisation of some traffic."""

    frames_per_s: float
    bits_per_s_no_stuffing: float
    bits_per_s_worst_stuffing: float
    bitrate_bps: int

    @property
    def load_no_stuffing(self) -> float:
        return self.bits_per_s_no_stuffing / self.bitrate_bps

    @property
    def load_worst_stuffing(self) -> float:
        return self.bits_per_s_worst_stuffing / self.bitrate_bps


def bus_load(frames: FrameBatch, duration_s: float, bitrate_bps: int = 1_000_000) -> BusLoad:
    """Frames per second and fraction of the bitrate the frames take, without and with stuffing."""
    if duration_s <= 0:
        raise ValueError("duration must be positive")
    return BusLoad(
        frames_per_s=len(frames) / duration_s,
        bits_per_s_no_stuffing=float(frame_bits(frames.dlc, "none").sum()) / duration_s,
        bits_per_s_worst_stuffing=float(frame_bits(frames.dlc, "worst").sum()) / duration_s,
        bitrate_bps=bitrate_bps,
    )


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviation of the Gaussian noise added to each sensor before quantisation.

    The defaults are modest guesses for the real hardware (optical boom encoders, 12-bit rotor
    sensing, FOC current loops); the DBC quantisation comes on top. ``scaled(0)`` is noise-free.
    """

    boom_yaw_rad: float = 2e-4
    boom_elevation_rad: float = 2e-4
    body_pitch_rad: float = 2e-4
    motor_pos_rad: float = 3e-4
    motor_vel_radps: float = 0.05
    motor_current_a: float = 0.05

    def scaled(self, factor: float) -> SensorNoise:
        if not np.isfinite(factor) or factor < 0:
            raise ValueError(f"noise scale must be a finite number >= 0, got {factor}")
        return SensorNoise(**{f.name: getattr(self, f.name) * factor for f in fields(self)})

    @classmethod
    def none(cls) -> SensorNoise:
        return cls().scaled(0.0)


@dataclass(frozen=True)
class BusOptions:
    """How the generated traffic departs from the ideal: noise, drops, timing."""

    noise: SensorNoise = field(default_factory=SensorNoise.none)
    drop_fraction: float = 0.0
    seed: int = 0
    tick_jitter_s: float = 15e-6  # std of the controller loop's start (RTOS jitter)
    stamp_jitter_s: float = 5e-6  # receive-stamp jitter, uniform in [0, this)
    compute_latency_s: float = 150e-6  # sensor frames received -> first command frame ready
    ambient_temp_c: float = 25.0
    battery_nominal_v: float = 22.2  # 6S LiPo, as the emulated firmware reports
    battery_internal_ohm: float = 0.05

    def __post_init__(self) -> None:
        if not 0.0 <= self.drop_fraction < 1.0:
            raise ValueError(f"drop fraction must be in [0, 1), got {self.drop_fraction}")


@dataclass
class TickBlock:
    """The robot's values at consecutive control ticks: what its frames are made from.

    Times are seconds since the start of the run (``t0_unix`` of the generator is added).
    Motor arrays are (N, 4) in bus order (``MOTORS``); sensor values are the true values in the
    encoders' own frames (zero offsets and directions as mounted), before quantisation.
    """

    t: np.ndarray
    boom_yaw_rad: np.ndarray
    boom_elevation_rad: np.ndarray
    body_pitch_rad: np.ndarray
    motor_pos_rad: np.ndarray
    motor_vel_radps: np.ndarray
    motor_current_a: np.ndarray
    command_nm: np.ndarray
    mode: np.ndarray
    stride: np.ndarray
    armed: np.ndarray
    td_angle_rad: np.ndarray
    pump_accel_mps2: np.ndarray
    target_speed_mps: np.ndarray
    faults: np.ndarray
    noise_applied: bool = False
    """The sensor values already carry the sensor noise (the firmware read the same samples):
    the generator then adds none of its own."""

    def __len__(self) -> int:
        return len(self.t)

    @classmethod
    def from_simrun(cls, run: Any) -> TickBlock:
        """From a headless ``SimRun`` (sensors, commands and firmware arrays per tick)."""
        s, fw = run.sensors, run.firmware
        n = len(run.t)
        zeros = np.zeros(n)
        return cls(
            t=np.asarray(run.t, np.float64),
            boom_yaw_rad=np.asarray(s["boom_yaw_rad"], np.float64),
            boom_elevation_rad=np.asarray(s["boom_elevation_rad"], np.float64),
            body_pitch_rad=np.asarray(s["body_pitch_rad"], np.float64),
            motor_pos_rad=np.asarray(s["motor_pos_rad"], np.float64).reshape(n, 4),
            motor_vel_radps=np.asarray(s["motor_vel_radps"], np.float64).reshape(n, 4),
            motor_current_a=np.asarray(s["motor_current_a"], np.float64).reshape(n, 4),
            command_nm=np.asarray(run.commands, np.float64).reshape(n, 4),
            mode=np.asarray(fw["mode"]).astype(np.int64),
            stride=np.asarray(fw["stride"]).astype(np.int64),
            armed=np.asarray(fw["armed"]).astype(np.int64),
            td_angle_rad=np.asarray(fw.get("td_angle_rad", zeros), np.float64),
            pump_accel_mps2=np.asarray(fw.get("pump_accel_mps2", zeros), np.float64),
            target_speed_mps=np.asarray(fw.get("target_speed_mps", zeros), np.float64),
            faults=np.asarray(fw.get("faults", np.zeros(n, np.int64))).astype(np.int64),
            noise_applied=bool(getattr(run, "extra", {}).get("sensor_noise_applied", False)),
        )

    @classmethod
    def from_rows(
        cls, rows: Sequence[Mapping[str, Any]], *, noise_applied: bool = False
    ) -> TickBlock:
        """From per-tick dicts with this class's field names (the live loop collects these)."""
        out: dict[str, Any] = {}
        for f in fields(cls):
            if f.name != "noise_applied":
                out[f.name] = np.asarray([r[f.name] for r in rows])
        for k in ("motor_pos_rad", "motor_vel_radps", "motor_current_a", "command_nm"):
            out[k] = np.asarray(out[k], np.float64).reshape(len(rows), 4)
        return cls(**out, noise_applied=noise_applied)


@dataclass(frozen=True)
class _Periodic:
    name: str
    frame_id: int
    dlc: int
    period_ticks: int
    group: int  # 0: sensor boards (start of tick); 1: main controller (after compute)
    kind: str = ""  # "MotorStatus"/"MotorCommand" for the per-motor messages, else the name
    motor: int = -1  # index into MOTORS for per-motor messages


class FrameGenerator:
    """Makes the robot's frames for consecutive blocks of ticks; keeps counters between blocks.

    ``frames(block, gains)`` returns the frames of the next block; ``gains`` maps gain names to
    the values in force (floats, or (N,) arrays when they change inside the block). ``replies``
    are event frames (e.g. the firmware's GainAck/GainReport after a GainSet) as
    ``(t_s, message_name, {signal: physical})``; they go out with the controller's frames of the
    tick they fall in.

    With ``firmware_status=True`` the controller's own status frames (ControllerState,
    ControllerTargets, Health, GainReport) are not generated from the arrays: the live robot
    passes the emulated firmware's ``periodic()`` output as ``replies`` instead, so the firmware
    owns their content and counters exactly as on the real robot.
    """

    def __init__(
        self,
        profile: Profile,
        body: str | Body,
        *,
        options: BusOptions | None = None,
        t0_unix: float = 0.0,
        control_rate_hz: float = CONTROL_RATE_HZ,
        firmware_status: bool = False,
    ) -> None:
        self.profile = profile
        self.firmware_status = firmware_status
        self.codec = profile.codec
        self.body = Body.parse(body)
        self.options = options or BusOptions()
        self.t0_unix = float(t0_unix)
        self.dt = 1.0 / control_rate_hz
        self.bitrate = float(profile.bus.bitrate_bps)
        seeds = np.random.SeedSequence(self.options.seed).spawn(3)
        rngs = [np.random.default_rng(s) for s in seeds]
        self._rng_noise, self._rng_timing, self._rng_drop = rngs
        self._tick = 0  # global index of the next tick
        self._counters: dict[str, int] = {}
        self._temp_c = np.full(4, self.options.ambient_temp_c)
        self._gain_report_next = 0
        self._last_gains: dict[str, float] = {}
        self.sent_per_id: dict[int, int] = {}
        self.dropped_per_id: dict[int, int] = {}
        self._generic: _ProfileEmitter | None = None
        if not profile.is_jerboa_bus:  # another robot's bus: frames through its profile
            self._generic = _ProfileEmitter(self)
            self.schedule = self._generic.schedule
            self._families = []
            return
        self.schedule = self._build_schedule()
        self._families = self._build_families()

    # ------------------------------------------------------------------------------ schedule
    def _build_schedule(self) -> list[_Periodic]:
        out: list[_Periodic] = []
        for m in self.profile.db.messages:
            senders = set(m.senders or ())
            cycle_ms = m.cycle_time or DEFAULT_CYCLE_MS.get(_kind(m.name))
            if LAB_NODE in senders or m.name in LAB_MESSAGES or not cycle_ms or m.name == "GainAck":
                continue
            period = max(1, round(cycle_ms / 1000.0 / self.dt))
            group = 1 if CONTROLLER_NODE in senders or _kind(m.name) in _CONTROLLER_KINDS else 0
            if self.firmware_status and m.name in FIRMWARE_STATUS_MESSAGES:
                continue
            kind, motor = m.name, -1
            for kd in ("MotorStatus", "MotorCommand"):
                for j, mo in enumerate(MOTORS):
                    if m.name == motor_message(kd, mo):
                        kind, motor = kd, j
            out.append(
                _Periodic(m.name, int(m.frame_id), int(m.length), period, group, kind, motor)
            )
        return sorted(out, key=lambda p: (p.group, p.frame_id))

    def _build_families(self) -> list[list[_Periodic]]:
        """Periodic messages encoded together: the 4 motors' messages share one layout."""
        fams: dict[tuple[str, int], list[_Periodic]] = {}
        out: list[list[_Periodic]] = []
        for p in self.schedule:
            if p.motor >= 0:
                fams.setdefault((p.kind, p.period_ticks), []).append(p)
            else:
                out.append([p])
        for fam in fams.values():
            lays = [self.codec.messages[p.name] for p in fam]
            same = all(
                dict(lay.signals) == dict(lays[0].signals) and lay.length == lays[0].length
                for lay in lays
            )
            out.extend([fam] if same else [[p] for p in fam])
        return out

    def nominal_rates_hz(self) -> dict[str, float]:
        """Frames per second of each periodic message, from the DBC."""
        return {p.name: 1.0 / (p.period_ticks * self.dt) for p in self.schedule}

    # ------------------------------------------------------------------------------ helpers
    def _noisy(self, x: np.ndarray, sigma: float) -> np.ndarray:
        if sigma <= 0:
            return x
        return x + self._rng_noise.normal(0.0, sigma, size=x.shape)

    def _raw(self, name: str, signal: str, value: np.ndarray, *, modular: bool = False) -> Any:
        """Physical -> raw counts with the DBC's scale and offset: rounded, and saturated at the
        field's range, or (``modular``) kept whole so that the field's bit width wraps them.

        Same rule as ``Codec.to_raw`` (non-finite values become 0), in fewer numpy calls: the live
        robot encodes a few ticks at a time, where per-call overhead dominates.
        """
        sl = self.codec.messages[name].signals[signal]
        v = np.asarray(value, np.float64)
        if sl.is_float:
            return v if sl.scale == 1.0 and sl.offset == 0.0 else (v - sl.offset) / sl.scale
        r = np.rint((v - sl.offset) / sl.scale) if sl.offset else np.rint(v / sl.scale)
        r[~np.isfinite(r)] = 0.0
        if modular:
            np.clip(r, -(2.0**62), 2.0**62, out=r)
        else:
            np.clip(r, sl.raw_min, sl.raw_max, out=r)
        return r.astype(np.int64)

    def _next_counters(self, name: str, n: int) -> np.ndarray:
        c0 = self._counters.get(name, 0)
        self._counters[name] = (c0 + n) % 256
        return (c0 + np.arange(n)) % 256

    def _temperatures(self, current_a: np.ndarray) -> np.ndarray:
        """Winding temperature per tick: first-order I^2 R thermal model, time constant 60 s.

        y[i] = a y[i-1] + (1 - a) x[i], solved in closed form over chunks short enough that
        a^-i stays well conditioned (no per-tick Python loop, no scipy import).
        """
        r_phase, r_th, tau = 0.19, 2.5, 60.0  # ohm, K/W, s: T-motor U8-class guesses
        a = np.exp(-self.dt / tau)
        target = self.options.ambient_temp_c + r_th * r_phase * current_a**2
        out = np.empty_like(current_a)
        chunk = max(1, int(tau / self.dt))  # a^-chunk = e
        for s0 in range(0, len(target), chunk):
            x = target[s0 : s0 + chunk]
            i = np.arange(1, len(x) + 1, dtype=np.float64)[:, None]
            grow = a**-i
            out[s0 : s0 + chunk] = a**i * (self._temp_c + (1.0 - a) * np.cumsum(x * grow, axis=0))
            self._temp_c = out[s0 + len(x) - 1].copy()
        return out

    # ------------------------------------------------------------------------------ payloads
    def _payloads(
        self,
        p: _Periodic,
        blk: TickBlock,
        idx: np.ndarray,
        j: np.ndarray,
        counter: np.ndarray,
        extra: dict[str, Any],
    ) -> np.ndarray:
        """Payloads of message ``p`` (or its motor family) at block ticks ``idx``, motors ``j``."""
        n = len(idx)
        name = p.name
        if name == "Boom":
            return self.codec.encode_raw(
                name,
                n,
                yaw=self._raw(name, "yaw", extra["yaw"][idx], modular=True),
                elevation=self._raw(name, "elevation", extra["elev"][idx]),
                pitch=self._raw(name, "pitch", extra["pitch"][idx]),
                counter=counter,
            )
        if p.kind == "MotorStatus":
            return self.codec.encode_raw(
                name,
                n,
                position=self._raw(name, "position", extra["pos"][idx, j], modular=True),
                velocity=self._raw(name, "velocity", extra["vel"][idx, j]),
                current=self._raw(name, "current", extra["cur"][idx, j]),
                temperature=self._raw(name, "temperature", extra["temp"][idx, j]),
                counter=counter,
            )
        if p.kind == "MotorCommand":
            on = extra["on"][idx]
            return self.codec.encode_raw(
                name,
                n,
                torque=self._raw(name, "torque", np.where(on, blk.command_nm[idx, j], 0.0)),
                mode=on.astype(np.int64),
                counter=counter,
            )
        if name == "ControllerState":
            return self.codec.encode_raw(
                name,
                n,
                mode=blk.mode[idx],
                body=np.full(n, int(self.body)),
                stride=blk.stride[idx] % 65536,
                armed=(blk.armed[idx] != 0).astype(np.int64),
                counter=counter,
            )
        if name == "ControllerTargets":
            return self.codec.encode_raw(
                name,
                n,
                td_angle=self._raw(name, "td_angle", blk.td_angle_rad[idx]),
                pump_accel=self._raw(name, "pump_accel", blk.pump_accel_mps2[idx]),
                target_speed=self._raw(name, "target_speed", blk.target_speed_mps[idx]),
                counter=counter,
            )
        if name == "Health":
            amps = np.abs(blk.motor_current_a[idx]).sum(axis=1)
            volts = self.options.battery_nominal_v - self.options.battery_internal_ohm * amps
            return self.codec.encode_raw(
                name,
                n,
                battery=self._raw(name, "battery", volts),
                faults=blk.faults[idx] & 0xFFFF,
                counter=counter,
            )
        if name == "GainReport":
            specs = sorted(self.profile.gains.values(), key=lambda g: g.id)
            which = (self._gain_report_next + np.arange(n)) % len(specs)
            self._gain_report_next = int((self._gain_report_next + n) % len(specs))
            gains = extra["gains"]
            value = np.array([gains[specs[w].name][i] for w, i in zip(which, idx, strict=True)])
            return self.codec.encode_raw(
                name, n, param=np.array([specs[w].id for w in which]), value=value
            )
        raise KeyError(f"no payload rule for periodic message {name!r}")

    def _gain_change_reports(
        self, t: np.ndarray, gains: Mapping[str, np.ndarray]
    ) -> list[tuple[float, str, dict[str, float]]]:
        """A GainReport at each tick where a gain in force changed (the firmware reports every
        change at once, besides the round-robin), found from the per-tick gain arrays."""
        out: list[tuple[float, str, dict[str, float]]] = []
        for name, values in gains.items():
            spec = self.profile.gains.get(name)
            if spec is None:
                continue
            prev = self._last_gains.get(name, float(values[0]))
            changed = np.flatnonzero(np.diff(np.concatenate(([prev], values))) != 0)
            for i in changed.tolist():
                out.append((float(t[i]), "GainReport", {"param": spec.id, "value": values[i]}))
            self._last_gains[name] = float(values[-1])
        return sorted(out, key=lambda r: r[0])

    def _encode_replies(self, name: str, signals: Sequence[Mapping[str, float]]) -> np.ndarray:
        """Payloads of event frames of one message, encoded together; counters added if absent."""
        lay = self.codec.messages[name]
        n = len(signals)
        present = set().union(*signals)
        raw: dict[str, Any] = {}
        for sig in lay.signals:
            if sig in present:
                vals = np.array([float(s.get(sig, 0.0)) for s in signals])
                raw[sig] = self._raw(name, sig, vals)
        if "counter" in lay.signals and "counter" not in raw:
            raw["counter"] = self._next_counters(name, n)
        return self.codec.encode_raw(name, n, **raw)

    # ------------------------------------------------------------------------------ frames
    def frames(
        self,
        block: TickBlock,
        gains: Mapping[str, Any] | None = None,
        replies: Sequence[tuple[float, str, Mapping[str, float]]] = (),
    ) -> FrameBatch:
        """Every frame of the next ``len(block)`` ticks, time-ordered, drops removed."""
        n = len(block)
        if n == 0 and not replies:
            return FrameBatch.empty()
        if self._generic is not None:
            return self._generic.frames(block, replies)
        k = self._tick + np.arange(n)
        self._tick += n
        nz = SensorNoise.none() if block.noise_applied else self.options.noise
        g_in = dict(self.profile.default_gains())
        g_in.update(gains or {})
        extra = {
            "yaw": self._noisy(block.boom_yaw_rad, nz.boom_yaw_rad),
            "elev": self._noisy(block.boom_elevation_rad, nz.boom_elevation_rad),
            "pitch": self._noisy(block.body_pitch_rad, nz.body_pitch_rad),
            "pos": self._noisy(block.motor_pos_rad, nz.motor_pos_rad),
            "vel": self._noisy(block.motor_vel_radps, nz.motor_vel_radps),
            "cur": self._noisy(block.motor_current_a, nz.motor_current_a),
            "temp": self._temperatures(block.motor_current_a) if n else np.zeros((0, 4)),
            "gains": {g: np.broadcast_to(np.asarray(g_in[g], np.float64), (n,)) for g in g_in},
            "on": (block.armed != 0) & (block.mode != Mode.ESTOPPED) & (block.mode != Mode.FAULT),
        }

        if not self.firmware_status and n:
            replies = [*replies, *self._gain_change_reports(block.t, extra["gains"])]
        ids, dlcs, ticks, groups, datas = [], [], [], [], []
        for fam in self._families:
            p = fam[0]
            idx = np.flatnonzero(k % p.period_ticks == 0)
            if not len(idx):
                continue
            m = len(fam)
            rows = np.repeat(idx, m)
            j = np.tile(np.array([q.motor for q in fam]), len(idx))
            counter = np.empty(len(rows), np.int64)
            for i, q in enumerate(fam):
                counter[i::m] = self._next_counters(q.name, len(idx))
            datas.append(self._payloads(p, block, rows, j, counter, extra))
            ids.append(np.tile(np.array([q.frame_id for q in fam], np.uint32), len(idx)))
            dlcs.append(np.tile(np.array([q.dlc for q in fam], np.uint8), len(idx)))
            ticks.append(rows)
            groups.append(np.full(len(rows), p.group, np.int64))
        if replies:
            t_first = float(block.t[0]) if n else float(replies[0][0])
            by_name: dict[str, list[int]] = {}
            for i, r in enumerate(replies):
                by_name.setdefault(r[1], []).append(i)
            for name, members in by_name.items():
                lay = self.codec.messages[name]
                tr = np.array([replies[i][0] for i in members], np.float64)
                ti = np.clip(np.floor((tr - t_first) / self.dt + 1e-9), 0, max(n - 1, 0))
                datas.append(self._encode_replies(name, [replies[i][2] for i in members]))
                ids.append(np.full(len(members), lay.frame_id, np.uint32))
                dlcs.append(np.full(len(members), lay.length, np.uint8))
                ticks.append(ti.astype(np.int64))
                groups.append(np.ones(len(members), np.int64))
        arb = np.concatenate(ids)
        dlc = np.concatenate(dlcs)
        tick = np.concatenate(ticks)
        group = np.concatenate(groups)
        data = np.concatenate(datas)
        t_tick = block.t if n else np.array([replies[0][0]])
        t = self._timestamps(t_tick, tick, group, arb, dlc)
        order = np.argsort(t, kind="stable")
        fb = FrameBatch(t[order], arb[order], dlc[order], data[order], np.zeros(len(t), np.uint8))
        return self._count_and_drop(fb)

    def _count_and_drop(self, fb: FrameBatch) -> FrameBatch:
        """Count the frames sent per ID, then drop the configured random fraction (counted)."""
        u, c = np.unique(fb.arb_id, return_counts=True)
        for a, b in zip(u.tolist(), c.tolist(), strict=True):
            self.sent_per_id[a] = self.sent_per_id.get(a, 0) + b
        if self.options.drop_fraction > 0:
            drop = self._rng_drop.random(len(fb)) < self.options.drop_fraction
            if drop.any():
                u, c = np.unique(fb.arb_id[drop], return_counts=True)
                for a, b in zip(u.tolist(), c.tolist(), strict=True):
                    self.dropped_per_id[a] = self.dropped_per_id.get(a, 0) + b
                fb = fb.take(~drop)
        return fb

    def _timestamps(
        self,
        t_tick: np.ndarray,
        tick: np.ndarray,
        group: np.ndarray,
        arb: np.ndarray,
        dlc: np.ndarray,
    ) -> np.ndarray:
        """End-of-frame times: each (tick, group) goes out back to back in ID order."""
        o = self.options
        m = len(tick)
        dur = frame_bits(dlc, "typical") / self.bitrate
        order = np.lexsort((arb, group, tick))
        key = tick[order] * 2 + group[order]
        d = dur[order]
        csum = np.cumsum(d)
        first = np.r_[True, key[1:] != key[:-1]]
        start_of_run = np.maximum.accumulate(np.where(first, np.arange(m), 0))
        before = np.r_[0.0, csum][start_of_run]
        end_in_group = csum - before  # cumulative end time within its (tick, group) run

        nt = len(t_tick)
        jit = np.clip(self._rng_timing.normal(0.0, o.tick_jitter_s, nt), -4 * o.tick_jitter_s, None)
        jit = np.maximum(jit, -0.25 * self.dt)
        g0 = group[order] == 0
        sensor_busy = np.bincount(tick[order][g0], weights=d[g0], minlength=nt)
        ready = np.where(
            group[order] == 0,
            0.0,
            sensor_busy[tick[order]] + o.compute_latency_s,
        )
        stamp = self._rng_timing.uniform(0.0, o.stamp_jitter_s, m) if o.stamp_jitter_s > 0 else 0.0
        t_sorted = self.t0_unix + t_tick[tick[order]] + jit[tick[order]] + ready + end_in_group
        t = np.empty(m)
        t[order] = t_sorted + stamp
        return t


# ------------------------------------------------------------------------------ any profile


def simulated_body(profile: Profile) -> Profile:
    """The profile the simulator runs: the robot's body, boom and gains on the Jerboa's
    electronics (its four motors and its bus), whatever bus the robot itself has.

    The physics and the emulated firmware are written for the Jerboa's four motors and frames;
    :class:`FrameGenerator` then re-encodes their joint values onto ``profile``'s own bus, so any
    profile can be exercised without hardware. A Jerboa-bus profile is returned unchanged."""
    import dataclasses

    from jerboa_lab.model.profile import DEFAULT_PROFILE, load_profile

    if profile.is_jerboa_bus:
        return profile
    jer = load_profile(DEFAULT_PROFILE)
    body = dataclasses.replace(
        jer,
        name=profile.name,
        boom=dataclasses.replace(
            profile.boom, yaw=jer.boom.yaw, elevation=jer.boom.elevation, pitch=jer.boom.pitch
        ),
        torque=profile.torque,
        robot=profile.robot,
        leg=profile.leg,
        gains=dict(profile.gains) or dict(jer.gains),
        hash=profile.hash,
    )
    body.__dict__["db"] = jer.db
    return body


class _ProfileEmitter:
    """The generic half of :class:`FrameGenerator`, for a profile that is not the Jerboa's bus.

    The simulator's ticks (Jerboa motors, see :func:`simulated_body`) become joint values (leg
    and tail angle, velocity, torque, command), which are split onto the profile's motors through
    its ``[joints]``, gear ratios, directions and zeros, then encoded into every periodic message
    of its DBC: mapped signals carry their quantity, a ``counter`` signal its rolling count, the
    others 0."""

    def __init__(self, gen: FrameGenerator) -> None:
        self.gen = gen
        prof = gen.profile
        self.body = simulated_body(prof)
        self.by_msg: dict[str, list[tuple[str, Any]]] = {}
        for key, sm in prof.quantities().items():
            self.by_msg.setdefault(sm.message, []).append((key, sm))
        lab = {getattr(prof.lab, r) for r in ("estop", "arm", "heartbeat", "gain_set", "gain_ack")}
        out: list[_Periodic] = []
        for m in prof.db.messages:
            senders = set(m.senders or ())
            if m.name in lab or LAB_NODE in senders or not m.cycle_time:
                continue
            keys = [k for k, _ in self.by_msg.get(m.name, [])]
            ctl = any(k.startswith("controller.") or k.endswith(".command") for k in keys)
            period = max(1, round(m.cycle_time / 1000.0 / gen.dt))
            out.append(_Periodic(m.name, int(m.frame_id), int(m.length), period, 1 if ctl else 0))
        self.schedule = sorted(out, key=lambda p: (p.group, p.frame_id))
        self.motors = list(prof.motors)
        gen._temp_c = np.full(len(self.motors), gen.options.ambient_temp_c)

    def _values(self, blk: TickBlock, nz: SensorNoise) -> dict[str, np.ndarray]:
        """SI value of every mapped quantity at every tick of ``blk``, as its sensor reads it."""
        g, prof, body = self.gen, self.gen.profile, self.body
        n = len(blk)
        cal = [body.motors[m] for m in MOTORS]
        d = np.array([c.direction for c in cal], np.float64)
        z = np.array([c.zero_rad for c in cal], np.float64)
        vals: dict[str, np.ndarray] = {  # noise drawn in the Jerboa path's order (same seed)
            "boom.yaw": g._noisy(blk.boom_yaw_rad, nz.boom_yaw_rad),
            "boom.elevation": g._noisy(blk.boom_elevation_rad, nz.boom_elevation_rad),
            "boom.pitch": g._noisy(blk.body_pitch_rad, nz.body_pitch_rad),
        }
        jp = d * (g._noisy(blk.motor_pos_rad, nz.motor_pos_rad) - z)
        jv = d * g._noisy(blk.motor_vel_radps, nz.motor_vel_radps)
        jt = body.torque.torque(d * g._noisy(blk.motor_current_a, nz.motor_current_a))
        on = (blk.armed != 0) & (blk.mode != Mode.ESTOPPED) & (blk.mode != Mode.FAULT)
        jc = np.where(on[:, None], d * blk.command_nm, 0.0)
        joint = {  # angle, velocity, torque, command on each joint
            "leg_angle": (
                0.5 * (jp[:, 0] + jp[:, 1]),
                0.5 * (jv[:, 0] + jv[:, 1]),
                jt[:, 0] + jt[:, 1],
                jc[:, 0] + jc[:, 1],
            ),
            "tail_angle": (
                0.5 * (jp[:, 2] + jp[:, 3]),
                0.5 * (jv[:, 2] + jv[:, 3]),
                jt[:, 2] + jt[:, 3],
                jc[:, 2] + jc[:, 3],
            ),
        }
        yaw, yaw_v = 0.5 * (jp[:, 2] - jp[:, 3]), 0.5 * (jv[:, 2] - jv[:, 3])
        currents = np.zeros((n, len(self.motors)))
        for i, m in enumerate(self.motors):
            mc = prof.motors[m]
            jn = next(
                (
                    j
                    for j in ("leg_angle", "tail_angle")
                    if j in prof.joints and m in prof.joints[j].motors
                ),
                None,
            )
            if jn is None:
                continue
            share = len(prof.joints[jn].motors) * mc.gear_ratio
            q, qd, tau, cmd = joint[jn]
            ty = prof.joints.get("tail_yaw")
            if ty is not None and m in ty.motors and ty.combine == "halfdiff":
                sign = 1.0 if ty.motors[0] == m else -1.0
                q, qd = q + sign * yaw, qd + sign * yaw_v
            dm, gr = float(mc.direction), mc.gear_ratio
            cur = prof.torque.current(tau / share)  # each motor's share, before the gear
            currents[:, i] = cur
            vals[f"motors.{m}.position"] = dm * q * gr + mc.zero_rad
            vals[f"motors.{m}.velocity"] = dm * qd * gr
            vals[f"motors.{m}.current"] = dm * cur
            vals[f"motors.{m}.torque"] = dm * tau / share
            vals[f"motors.{m}.command"] = dm * cmd / share
        temps = g._temperatures(currents) if n else np.zeros((0, len(self.motors)))
        for i, m in enumerate(self.motors):
            vals[f"motors.{m}.temperature"] = temps[:, i]
        amps = np.abs(blk.motor_current_a).sum(axis=1)
        vals.update(
            {
                "controller.mode": blk.mode,
                "controller.body": np.full(n, int(g.body)),
                "controller.stride": blk.stride,
                "controller.armed": (blk.armed != 0).astype(np.int64),
                "controller.td_angle": blk.td_angle_rad,
                "controller.pump_accel": blk.pump_accel_mps2,
                "controller.target_speed": blk.target_speed_mps,
                "controller.faults": blk.faults,
                "controller.battery": g.options.battery_nominal_v
                - g.options.battery_internal_ohm * amps,
            }
        )
        return vals

    def frames(
        self,
        block: TickBlock,
        replies: Sequence[tuple[float, str, Mapping[str, float]]] = (),
    ) -> FrameBatch:
        g = self.gen
        n = len(block)
        k = g._tick + np.arange(n)
        g._tick += n
        nz = SensorNoise.none() if block.noise_applied else g.options.noise
        vals = self._values(block, nz) if n else {}
        ids, dlcs, ticks, groups, datas = [], [], [], [], []
        for p in self.schedule:
            idx = np.flatnonzero(k % p.period_ticks == 0)
            if not len(idx):
                continue
            raw: dict[str, Any] = {}
            for key, sm in self.by_msg.get(p.name, []):
                si = np.asarray(vals[key], np.float64)[idx]
                dbc = (si - sm.offset) / sm.factor if (sm.offset or sm.factor != 1.0) else si
                raw[sm.signal] = g._raw(p.name, sm.signal, dbc, modular=sm.wrap)
            lay = g.codec.messages[p.name]
            if "counter" in lay.signals and "counter" not in raw:
                raw["counter"] = g._next_counters(p.name, len(idx))
            datas.append(g.codec.encode_raw(p.name, len(idx), **raw))
            ids.append(np.full(len(idx), p.frame_id, np.uint32))
            dlcs.append(np.full(len(idx), p.dlc, np.uint8))
            ticks.append(idx)
            groups.append(np.full(len(idx), p.group, np.int64))
        replies = [r for r in replies if r[1] in g.codec.messages]
        if replies:
            t_first = float(block.t[0]) if n else float(replies[0][0])
            for name in dict.fromkeys(r[1] for r in replies):
                mine = [r for r in replies if r[1] == name]
                lay = g.codec.messages[name]
                tr = np.array([r[0] for r in mine], np.float64)
                ti = np.clip(np.floor((tr - t_first) / g.dt + 1e-9), 0, max(n - 1, 0))
                datas.append(g._encode_replies(name, [r[2] for r in mine]))
                ids.append(np.full(len(mine), lay.frame_id, np.uint32))
                dlcs.append(np.full(len(mine), lay.length, np.uint8))
                ticks.append(ti.astype(np.int64))
                groups.append(np.ones(len(mine), np.int64))
        if not datas:
            return FrameBatch.empty()
        arb, dlc = np.concatenate(ids), np.concatenate(dlcs)
        tick, group, data = np.concatenate(ticks), np.concatenate(groups), np.concatenate(datas)
        t_tick = block.t if n else np.array([replies[0][0]])
        t = g._timestamps(t_tick, tick, group, arb, dlc)
        order = np.argsort(t, kind="stable")
        fb = FrameBatch(t[order], arb[order], dlc[order], data[order], np.zeros(len(t), np.uint8))
        return g._count_and_drop(fb)
