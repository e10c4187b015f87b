"""Per-ID bus accounting: frames, rates, jitter, drops, malformed frames and bus load.

Works the same on a whole log (one call) and on a live bus (one call per received batch):
:class:`FrameAccounting` keeps a few running sums per arbitration ID, so the cost per batch is a
handful of numpy operations per ID present, never a Python loop over frames.

Drops come from the rolling 8-bit ``counter`` signal of the profile's messages. A uint8 counter
aliases after 256 periods (0.512 s at 500 Hz), so the counter step alone cannot tell a 1-frame
gap from a 257-frame gap: the number of frames elapsed is the value congruent to the counter step
(mod 256) that is closest to the gap measured in nominal periods from the timestamps
(:func:`jerboa_lab.model.convert.frames_elapsed`). 0 frames elapsed is a duplicate; a negative
count is a frame received out of order.

Messages the lab application itself sends (their DBC sender is ``LabApp``: EStop, Arm,
LabHeartbeat, GainSet) are silent on purpose: the heartbeat only while armed, the e-stop only
while latched, the others on demand. Their counter resumes where it stopped, so a pause of 25.6 s
of the 10 Hz heartbeat would read as 256 lost frames; their drops and gaps are not counted
(``has_counter`` is False for them, and :attr:`IdStats.on_demand` True).

Bus load is the bits on the wire over the elapsed time at the bus bitrate, for classic CAN frames:
an 11-bit data frame of n bytes is 47 + 8n bits (SOF to the 3-bit interframe space), a 29-bit one
67 + 8n; worst-case bit stuffing adds one bit per 4 bits of the stuffed region (SOF to CRC:
34 + 8n or 54 + 8n bits), i.e. ``(33 + 8n) // 4`` or ``(53 + 8n) // 4``. Error frames count 17
bits (6 flag + 8 delimiter + 3 interframe) or 23 with a superposed flag. CAN FD frames are counted
as classic frames of at most 8 bytes at the nominal bitrate (an approximation, noted in the output).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from jerboa_lab.model.convert import elapsed_from_steps
from jerboa_lab.model.frames import FrameBatch, FrameFlags

COUNTER_SIGNAL = "counter"
COUNTER_MODULUS = 256
LAB_SENDER = "LabApp"  # the DBC node of this application


def lab_sent_messages(profile: Any) -> frozenset[str]:
    """Messages the profile's DBC says the lab application sends, and those its ``[lab]``
    table names for a role the lab sends (silent on purpose between uses, so their counter gaps
    are not drops); empty without a loadable DBC."""
    if profile is None:
        return frozenset()
    cached = _LAB_SENT.get(profile.hash)
    if cached is None:
        try:
            lab = getattr(profile, "lab", None)
            cached = frozenset(
                m.name for m in profile.db.messages if LAB_SENDER in (m.senders or [])
            ) | (lab.sent() if lab is not None else frozenset())
        except Exception:  # a profile without a loadable DBC: count everything
            cached = frozenset()
        _LAB_SENT[profile.hash] = cached
    return cached


_LAB_SENT: dict[str, frozenset[str]] = {}


# ------------------------------------------------------------------------------------- bit timing


def frame_bits(frames: FrameBatch) -> tuple[np.ndarray, np.ndarray]:
    """Bits on the wire per frame: (without stuffing, with worst-case stuffing)."""
    fl = frames.flags
    ext = (fl & FrameFlags.EXTENDED) != 0
    err = (fl & FrameFlags.ERROR) != 0
    rtr = (fl & FrameFlags.REMOTE) != 0
    n = np.minimum(frames.dlc.astype(np.int64), 8)
    n = np.where(rtr, 0, n)
    base = np.where(ext, 67, 47) + 8 * n
    stuffed = base + (np.where(ext, 53, 33) + 8 * n) // 4
    base = np.where(err, 17, base)
    stuffed = np.where(err, 23, stuffed)
    return base, stuffed


elapsed_frames = elapsed_from_steps  # the one counter arithmetic, shared with the telemetry


# ------------------------------------------------------------------------------------- results


@dataclass
class IdStats:
    """Accounting of one arbitration ID."""

    arb_id: int
    name: str | None  # DBC message name; None for an ID the profile does not know
    frames: int = 0
    first_t: float = float("nan")
    last_t: float = float("nan")
    rate_hz: float = 0.0  # measured: (frames - 1) / (last_t - first_t)
    nominal_rate_hz: float | None = None  # from the DBC cycle time
    jitter_s: float = 0.0  # standard deviation of the intervals between consecutive frames
    max_interval_s: float = 0.0
    dropped: int = 0  # from the rolling counter (IDs with a counter signal only)
    duplicates: int = 0
    out_of_order: int = 0
    gaps: int = 0  # intervals longer than the gap threshold
    wrong_dlc: int = 0
    extended: bool = False
    has_counter: bool = False
    on_demand: bool = False  # sent by the lab application, silent on purpose: no drops, gaps

    @property
    def label(self) -> str:
        ident = f"0x{self.arb_id:08X}" if self.extended else f"0x{self.arb_id:03X}"
        return f"{ident} {self.name}" if self.name else f"{ident} (unknown)"


@dataclass
class BusStats:
    """A snapshot of bus accounting (a whole log, or a live bus so far)."""

    frames: int = 0
    t_first: float = float("nan")
    t_last: float = float("nan")
    bitrate_bps: int = 1_000_000
    per_id: dict[int, IdStats] = field(default_factory=dict)
    unknown_ids: dict[int, int] = field(default_factory=dict)  # ID -> frames
    wrong_dlc: dict[int, int] = field(default_factory=dict)  # known ID -> frames with a bad DLC
    error_frames: int = 0
    remote_frames: int = 0
    fd_frames: int = 0
    bus_load_pct: float = 0.0  # without bit stuffing (a lower bound)
    bus_load_max_pct: float = 0.0  # with worst-case bit stuffing (an upper bound)
    frames_per_s: float = 0.0  # over the load window (live) or the whole span (logs)
    # live sources only
    received: int = 0  # frames taken off the bus
    overflow: int = 0  # frames lost because the consumer fell behind the receive buffer
    recorded_frames: int = 0
    recording_path: str | None = None
    recording_bytes: int = 0
    recorder_error: str | None = None
    source_error: str | None = None
    wall_time: float = 0.0  # time.time() of the snapshot

    @property
    def duration_s(self) -> float:
        return float(self.t_last - self.t_first) if self.frames > 1 else 0.0

    @property
    def dropped(self) -> int:
        return sum(s.dropped for s in self.per_id.values())

    @property
    def decodable_frames(self) -> int:
        """Frames of IDs the profile knows, with the right DLC (what the codec decodes)."""
        return sum(s.frames - s.wrong_dlc for s in self.per_id.values() if s.name)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["per_id"] = {s.label: asdict(s) for s in self.per_id.values()}
        d["unknown_ids"] = {f"0x{k:03X}": v for k, v in self.unknown_ids.items()}
        d["wrong_dlc"] = {f"0x{k:03X}": v for k, v in self.wrong_dlc.items()}
        d["duration_s"] = self.duration_s
        d["dropped"] = self.dropped
        return d

    def table(self) -> str:
        """A fixed-width per-ID table for terminals."""
        head = (
            f"{'ID':<28} {'frames':>9} {'rate Hz':>9} {'nominal':>8} {'jitter ms':>9} "
            f"{'max gap ms':>10} {'dropped':>8} {'dup':>5} {'bad DLC':>7}"
        )
        lines = [head, "-" * len(head)]
        for s in sorted(self.per_id.values(), key=lambda s: (s.extended, s.arb_id)):
            nom = f"{s.nominal_rate_hz:.0f}" if s.nominal_rate_hz else "-"
            drop = str(s.dropped) if s.has_counter else "-"
            lines.append(
                f"{s.label:<28.28} {s.frames:>9} {s.rate_hz:>9.1f} {nom:>8} "
                f"{s.jitter_s * 1e3:>9.3f} {s.max_interval_s * 1e3:>10.1f} {drop:>8} "
                f"{s.duplicates:>5} {s.wrong_dlc:>7}"
            )
        return "\n".join(lines)


# ------------------------------------------------------------------------------------- running


@dataclass
class _IdState:
    stats: IdStats
    period_s: float | None  # nominal (DBC) period, or estimated from the first frames
    ref_s: float = 0.0  # interval reference for numerically stable jitter sums
    n_dt: int = 0
    sum_dt: float = 0.0
    sum_dt2: float = 0.0
    last_counter: int = -1
    counter_lay: Any = None  # SignalLayout of the counter, or None


class FrameAccounting:
    """Incremental per-ID accounting over batches of frames (see the module docstring)."""

    def __init__(
        self,
        profile: Any = None,
        *,
        bitrate_bps: int | None = None,
        gap_threshold_s: float | None = None,
        load_window_s: float | None = None,
    ):
        """``load_window_s``: bus load and frames/s over the newest seconds (live); None = all."""
        self.profile = profile
        codec = profile.codec if profile is not None else None
        self._by_id: Mapping[int, Any] = codec.by_id if codec is not None else {}
        self._on_demand = lab_sent_messages(profile)
        self.bitrate_bps = int(bitrate_bps or (profile.bus.bitrate_bps if profile else 1_000_000))
        self.gap_threshold_s = float(
            gap_threshold_s or (profile.bus.gap_threshold_s if profile else 0.010)
        )
        self.load_window_s = load_window_s
        self._ids: dict[int, _IdState] = {}
        self._unknown: dict[int, int] = {}
        self.frames = 0
        self.t_first = float("nan")
        self.t_last = float("nan")
        self.error_frames = 0
        self.remote_frames = 0
        self.fd_frames = 0
        self._bits = np.zeros(2)
        self._recent: deque[tuple[float, float, int, float, float]] = deque()

    # ------------------------------------------------------------------------------ update
    def update(self, frames: FrameBatch) -> None:
        """Account one batch (frames in receive order; batches in time order)."""
        n = len(frames)
        if n == 0:
            return
        t = frames.t
        self.frames += n
        tmin, tmax = float(t.min()), float(t.max())
        self.t_first = tmin if np.isnan(self.t_first) else min(self.t_first, tmin)
        self.t_last = tmax if np.isnan(self.t_last) else max(self.t_last, tmax)
        fl = frames.flags
        err = (fl & FrameFlags.ERROR) != 0
        self.error_frames += int(np.count_nonzero(err))
        self.remote_frames += int(np.count_nonzero((fl & FrameFlags.REMOTE) != 0))
        self.fd_frames += int(np.count_nonzero((fl & FrameFlags.FD) != 0))
        b0, b1 = frame_bits(frames)
        bits = (float(b0.sum()), float(b1.sum()))
        self._bits += bits
        if self.load_window_s is not None:
            self._recent.append((tmin, tmax, n, *bits))
            while len(self._recent) > 1 and self._recent[0][1] < tmax - self.load_window_s:
                self._recent.popleft()

        ext = (fl & FrameFlags.EXTENDED) != 0
        data_frames = ~err
        # Group by (extended, id) with one stable sort; 11-bit IDs sort as uint16 (radix sort).
        ids = frames.arb_id
        key = ids.astype(np.int64) | (ext.astype(np.int64) << 32)
        key = np.where(data_frames, key, -1)
        if ids.size and int(ids.max()) < 1 << 16 and not ext.any():
            key16 = np.where(data_frames, ids, 0xFFFF).astype(np.uint16)
            order = np.argsort(key16, kind="stable")
            sk = key16[order].astype(np.int64)
            sk[sk == 0xFFFF] = -1
        else:
            order = np.argsort(key, kind="stable")
            sk = key[order]
        starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
        ends = np.r_[starts[1:], len(sk)]
        for a, b in zip(starts, ends, strict=True):
            k = int(sk[a])
            if k < 0:
                continue  # error frames
            idx = order[a:b]
            self._update_id(k & 0xFFFFFFFF, bool(k >> 32), frames, idx)

    def _state(self, arb_id: int, extended: bool) -> _IdState:
        key = arb_id | (int(extended) << 32)
        st = self._ids.get(key)
        if st is not None:
            return st
        lay = None if extended else self._by_id.get(arb_id)
        s = IdStats(arb_id=arb_id, name=lay.name if lay else None, extended=extended)
        period = lay.cycle_time_s if lay else None
        s.nominal_rate_hz = 1.0 / period if period else None
        counter = lay.signals.get(COUNTER_SIGNAL) if lay else None
        if counter is not None and (counter.length != 8 or counter.signed or counter.is_float):
            counter = None
        s.on_demand = lay is not None and lay.name in self._on_demand
        s.has_counter = counter is not None and period is not None and not s.on_demand
        st = _IdState(stats=s, period_s=period, ref_s=period or 0.0, counter_lay=counter)
        self._ids[key] = st
        return st

    def _update_id(self, arb_id: int, extended: bool, frames: FrameBatch, idx: np.ndarray) -> None:
        st = self._state(arb_id, extended)
        s = st.stats
        t = frames.t[idx]
        lay = None if extended else self._by_id.get(arb_id)
        remote = (frames.flags[idx] & FrameFlags.REMOTE) != 0
        if lay is None:  # like Codec.split: remote frames are counted apart, not as unknown
            n_data = len(idx) - int(np.count_nonzero(remote))
            if n_data:
                self._unknown[arb_id] = self._unknown.get(arb_id, 0) + n_data
        else:
            bad = (frames.dlc[idx] != lay.length) & ~remote
            s.wrong_dlc += int(np.count_nonzero(bad))
        had = s.frames > 0
        tt = np.concatenate(([s.last_t], t)) if had else t
        if not had:
            s.first_t = float(t[0])
        s.frames += len(idx)
        s.last_t = float(max(t[-1], s.last_t)) if had else float(t[-1])
        if len(tt) < 2:
            return
        dt = np.diff(tt)
        if st.period_s is None and not had and len(dt) >= 8:
            st.ref_s = float(np.median(dt))
        ok = np.ones(len(dt), bool)
        if s.has_counter and st.counter_lay is not None and lay is not None:
            good = (frames.dlc[idx] == lay.length) & ~remote
            c = self._counter(frames.data[idx], st.counter_lay)
            c = np.where(good, c, -1)
            cc = np.concatenate(([st.last_counter], c)) if had else c
            # only intervals between two frames with a readable counter count
            pair = (cc[1:] >= 0) & (cc[:-1] >= 0)
            if pair.any():
                k = elapsed_frames(dt[pair], (cc[1:] - cc[:-1])[pair], float(st.period_s or 1.0))
                s.dropped += int(np.clip(k - 1, 0, None).sum())
                s.duplicates += int(np.count_nonzero(k == 0))
                s.out_of_order += int(np.count_nonzero(k < 0))
                okp = np.zeros(len(dt), bool)
                okp[np.flatnonzero(pair)[k == 1]] = True
                ok = okp
            readable = c[c >= 0]
            if len(readable):
                st.last_counter = int(readable[-1])
        thr = max(self.gap_threshold_s, 2.5 * st.period_s) if st.period_s else None
        if s.on_demand:
            thr = None  # a pause is what these messages do
        if thr is not None:
            s.gaps += int(np.count_nonzero(dt > thr))
            if not s.has_counter:
                ok &= dt <= thr
        s.max_interval_s = max(s.max_interval_s, float(dt.max()))
        d = dt[ok] - st.ref_s
        st.n_dt += len(d)
        st.sum_dt += float(d.sum())
        st.sum_dt2 += float((d * d).sum())

    @staticmethod
    def _counter(data: np.ndarray, lay: Any) -> np.ndarray:
        word = np.ascontiguousarray(data).view("<u8").reshape(-1)
        if lay.big_endian:
            word = np.ascontiguousarray(data).view(">u8").reshape(-1).astype(np.uint64)
        return ((word >> np.uint64(lay.shift)) & np.uint64(lay.mask)).astype(np.int64)

    # ------------------------------------------------------------------------------ results
    def snapshot(self) -> BusStats:
        """The accounting so far, as plain numbers."""
        per_id: dict[int, IdStats] = {}
        wrong: dict[int, int] = {}
        for key, st in self._ids.items():
            s = IdStats(**asdict(st.stats))
            span = s.last_t - s.first_t
            s.rate_hz = (s.frames - 1) / span if s.frames > 1 and span > 0 else 0.0
            if st.n_dt > 1:
                mean = st.sum_dt / st.n_dt
                var = max(st.sum_dt2 / st.n_dt - mean * mean, 0.0)
                s.jitter_s = float(np.sqrt(var * st.n_dt / (st.n_dt - 1)))
            per_id[key] = s
            if s.wrong_dlc:
                wrong[s.arb_id] = s.wrong_dlc
        out = BusStats(
            frames=self.frames,
            t_first=self.t_first,
            t_last=self.t_last,
            bitrate_bps=self.bitrate_bps,
            per_id=per_id,
            unknown_ids=dict(sorted(self._unknown.items())),
            wrong_dlc=wrong,
            error_frames=self.error_frames,
            remote_frames=self.remote_frames,
            fd_frames=self.fd_frames,
            wall_time=time.time(),
        )
        if self.load_window_s is not None and self._recent:
            n = sum(r[2] for r in self._recent)
            bits = np.array([sum(r[3] for r in self._recent), sum(r[4] for r in self._recent)])
            span = max(self._recent[-1][1] - self._recent[0][0], 1e-3)
            fps = n / span
        else:
            n, bits, span = self.frames, self._bits, out.duration_s
            fps = (n - 1) / span if span > 0 else 0.0
        if span > 0:
            out.bus_load_pct = float(100.0 * bits[0] / (span * self.bitrate_bps))
            out.bus_load_max_pct = float(100.0 * bits[1] / (span * self.bitrate_bps))
            out.frames_per_s = float(fps)
        return out


def account(frames: FrameBatch, profile: Any = None, *, bitrate_bps: int | None = None) -> BusStats:
    """Accounting of a whole log in one call."""
    acc = FrameAccounting(profile, bitrate_bps=bitrate_bps)
    acc.update(frames.sorted_by_time())
    return acc.snapshot()
