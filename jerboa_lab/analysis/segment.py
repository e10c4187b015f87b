"""Touchdown / liftoff segmentation from kinematics (and from the robot's reported mode).

Pure array-in/array-out functions in the style of :mod:`scipy.signal` (``(indices, properties)``).

- **TD**: the toe, at rest length ``rho_l`` below the hip along ``theta_s = theta1 + phi1``, reaches the
  ground: ``h = z - rho_l cos(theta_s)`` crosses zero downwards.
- **LO**: the leg's ground force (spring + damper, ``omega^2 chi + 2 beta omega chidot`` per unit mass)
  reaches zero, with ``chi = rho_l - |hip - toe|`` and the toe pinned where it touched down.

Raw contact is found on ``h`` with hysteresis and minimum phase durations. Events are then refined
to sub-sample precision with the flight phases, which are ballistic: the *system* centre of mass
(body + tail point mass) follows a parabola in ``z`` and a line in ``x``; the hip is that CoM plus
the measured tail/body offset. Each flight gets a closed-form least-squares fit (vectorised over all
flights with segment sums); TD is the root of ``h`` on the flight before it, LO the root of the leg
force evaluated on the flight after it (the hip path is C2 at LO, so the back-extrapolation is exact
to third order).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "SegmentParams",
    "FlightFits",
    "Events",
    "toe_height",
    "contact_hysteresis",
    "find_contacts",
    "find_touchdowns",
    "robot_contacts",
    "com_offset",
    "fit_flights",
    "flight_state",
    "refine_touchdowns",
    "refine_liftoffs",
    "segment",
]


@dataclass(frozen=True)
class SegmentParams:
    """Geometry, leg model and detection thresholds (SI units).

    The robot's constants (the first eight fields) come from its profile, the one home of them:
    :meth:`from_profile` reads them; any left ``None`` (``SegmentParams()``, or
    ``SegmentParams(omega=26.0)``) are the default profile's. The rest are the detector's own.
    """

    rho_l: float = None  # type: ignore[assignment]  # leg rest length, m
    omega: float = None  # type: ignore[assignment]  # leg natural frequency, rad/s
    damping_ratio: float = None  # type: ignore[assignment]  # beta-bar
    g: float = None  # type: ignore[assignment]  # gravity, m/s^2
    m_body: float = None  # type: ignore[assignment]  # everything but the tail, kg
    m_tail: float = None  # type: ignore[assignment]  # kg
    rho_t: float = None  # type: ignore[assignment]  # tail length, m
    com_body: tuple[float, float] = None  # type: ignore[assignment]  # body CoM from the hip (fwd, up)
    on_m: float = 0.0015  # contact when h < -on_m
    off_m: float = 0.003  # flight again when h > +off_m
    min_stance_s: float = 0.02
    min_flight_s: float = 0.02
    max_stance_s: float = 0.4  # longer: a fall (the robot sat down)
    max_flight_fit_s: float = 0.6  # flight samples further from an event are not fitted
    guard_samples: int = 4  # samples next to a raw TD left out of the flight fit
    lo_search_s: float = 0.06  # LO is searched this far back from the raw contact end
    com_model: bool = True  # fit the system CoM (True) or the hip itself (False) as ballistic
    x_locked_ptp_m: float = 0.005  # x spanning less than this over the log: x is locked
    leg_geometry: str = "angle"  # leg length from z / cos(beta) ("angle") or |hip - pinned toe|

    def __post_init__(self) -> None:
        missing = [f for f in _PROFILE_FIELDS if getattr(self, f) is None]
        if missing:
            have = _default_constants()
            for f in missing:
                object.__setattr__(self, f, have[f])

    @classmethod
    def from_profile(cls, profile: object, **overrides: object) -> SegmentParams:
        """The profile's robot constants, then ``overrides`` by field name."""
        kw: dict[str, object] = dict(_profile_constants(profile))
        kw.update(overrides)
        return cls(**kw)  # type: ignore[arg-type]


_PROFILE_FIELDS = ("rho_l", "omega", "damping_ratio", "g", "m_body", "m_tail", "rho_t", "com_body")


@functools.lru_cache(maxsize=1)
def _default_constants() -> dict[str, object]:
    """The default profile's constants, read once (SegmentParams() is made per call)."""
    from jerboa_lab.model.profile import load_profile

    return _profile_constants(load_profile())


def _profile_constants(profile: object) -> dict[str, object]:
    """SegmentParams' profile fields, from a loaded profile (its robot and leg tables)."""
    r = profile.robot  # type: ignore[attr-defined]
    leg = profile.leg  # type: ignore[attr-defined]
    return dict(
        rho_l=r.leg_length_m,
        omega=leg.omega_radps,
        damping_ratio=leg.damping_ratio,
        g=r.gravity_mps2,
        m_body=r.body_mass_kg,
        m_tail=r.tail_mass_kg,
        rho_t=r.tail_length_m,
        com_body=tuple(r.com_offset_m),
    )


# ------------------------------------------------------------------------------------ raw contact


def toe_height(z: np.ndarray, theta_s: np.ndarray, rho_l: float) -> np.ndarray:
    """Height of the rest-length toe: ``z - rho_l cos(theta_s)`` (negative: leg compressed)."""
    return z - rho_l * np.cos(theta_s)


def contact_hysteresis(h: np.ndarray, on: float, off: float) -> np.ndarray:
    """Contact state per sample: enters when ``h < -on``, leaves when ``h > off``; NaN holds state.

    Returns int8: 1 contact, 0 flight, -1 unknown (before the first decisive sample).
    """
    decided = np.full(h.shape, -1, dtype=np.int8)
    decided[h < -on] = 1
    decided[h > off] = 0
    idx = np.where(decided >= 0, np.arange(h.size), -1)
    np.maximum.accumulate(idx, out=idx)
    out = np.where(idx >= 0, decided[np.maximum(idx, 0)], -1).astype(np.int8)
    return out


def _runs(state: np.ndarray, value: int) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of runs where ``state == value``."""
    m = np.concatenate(([False], state == value, [False]))
    d = np.diff(m.astype(np.int8))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def find_contacts(
    h: np.ndarray, dt: float, params: SegmentParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Raw contact runs ``(starts, ends)`` from toe height, with hysteresis and minimum durations.

    Flights shorter than ``min_flight_s`` are chatter and merge the contacts around them; contacts
    shorter than ``min_stance_s`` are dropped. A contact at the very start of the log (not preceded
    by a flight) has no touchdown and is dropped. ``params`` None: the default profile's.
    """
    params = params if params is not None else SegmentParams()
    state = contact_hysteresis(h, params.on_m, params.off_m)
    n = h.size
    fin = np.flatnonzero(np.isfinite(h))
    last = int(fin[-1]) if fin.size else -1
    if last > 1 and state[last] == 0 and h[last] < 0:
        # the log ends within a few samples of a touchdown, before h passes the threshold
        up = np.flatnonzero(h[: last + 1] >= 0)
        first = int(up[-1]) + 1 if up.size else 0
        if first > 0 and last - first < max(2, int(round(params.min_stance_s / dt))):
            state = state.copy()
            state[first:] = 1
    s, e = _runs(state, 1)
    if s.size == 0:
        return s, e
    # merge across short flights
    short_f = (s[1:] - e[:-1]) * dt < params.min_flight_s
    if short_f.any():
        keep_s = np.concatenate(([True], ~short_f))
        keep_e = np.concatenate((~short_f, [True]))
        s, e = s[keep_s], e[keep_e]
    long_enough = ((e - s) * dt >= params.min_stance_s) | (e == n)  # cut by the log's end
    s, e = s[long_enough], e[long_enough]
    # a touchdown needs a known flight sample before it
    if s.size and (s[0] == 0 or state[s[0] - 1] != 0):
        s, e = s[1:], e[1:]
    return s, e


def find_touchdowns(
    h: np.ndarray, dt: float, params: SegmentParams | None = None
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Sample indices of raw touchdowns (first contact sample), scipy.signal style.

    ``properties`` holds ``contact_end`` (first sample back in flight, by toe height).
    """
    s, e = find_contacts(h, dt, params)
    return s, {"contact_end": e}


def robot_contacts(
    mode: np.ndarray, dt: float, min_s: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """Stance runs reported by the robot (``mode == 1``) as ``(starts, ends)``; ends = first flight
    sample (``mode == 2``). Runs not bracketed by flight, or shorter than ``min_s``, are dropped."""
    s, e = _runs(mode.astype(np.int8), 1)
    if s.size == 0:
        return s, e
    ok = (e - s) * dt >= min_s
    ok &= s > 0
    ok &= np.where(s > 0, mode[np.maximum(s - 1, 0)] == 2, False)
    ok &= np.where(e < mode.size, mode[np.minimum(e, mode.size - 1)] == 2, False)
    return s[ok], e[ok]


# ------------------------------------------------------------------------------------ flight fits


def com_offset(
    phi1: np.ndarray,
    phi2: np.ndarray,
    phi1dot: np.ndarray,
    phi2dot: np.ndarray,
    params: SegmentParams,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Hip minus system CoM, and its rate: ``(ox, oz, oxdot, ozdot)``.

    The tail point mass sits at ``hip + rho_t (-cos a, -sin a)`` with ``a = phi1 + phi2``; the body
    CoM at ``hip + R(phi1) com_body``. The leg is massless.
    """
    if not params.com_model:
        z0 = np.zeros_like(phi1)
        return z0, z0, z0, z0
    m = params.m_body + params.m_tail
    ct = params.m_tail * params.rho_t / m
    a = phi1 + phi2
    adot = phi1dot + phi2dot
    ca, sa = np.cos(a), np.sin(a)
    ox, oz = ct * ca, ct * sa
    oxd, ozd = -ct * adot * sa, ct * adot * ca
    bx, bz = params.com_body
    if bx or bz:
        cb = params.m_body / m
        c1, s1 = np.cos(phi1), np.sin(phi1)
        ox = ox - cb * (c1 * bx - s1 * bz)
        oz = oz - cb * (s1 * bx + c1 * bz)
        oxd = oxd - cb * phi1dot * (-s1 * bx - c1 * bz)
        ozd = ozd - cb * phi1dot * (c1 * bx - s1 * bz)
    return ox, oz, np.nan_to_num(oxd), np.nan_to_num(ozd)


@dataclass
class FlightFits:
    """Per-flight ballistic fits of the CoM: ``z = az + bz tau - g tau^2 / 2``, ``x = ax + bx tau``,
    ``tau = t - t_ref``, fitted on samples ``[start, stop)``."""

    start: np.ndarray
    stop: np.ndarray
    t_ref: np.ndarray
    az: np.ndarray
    bz: np.ndarray
    ax: np.ndarray
    bx: np.ndarray
    n: np.ndarray  # samples used
    rms_z: np.ndarray  # fit residual, m
    g: float = 9.81

    def __len__(self) -> int:
        return self.start.size


def _gather(starts: np.ndarray, stops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Concatenated sample indices of the ranges and the range id of each."""
    lens = np.maximum(stops - starts, 0)
    total = int(lens.sum())
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    rid = np.repeat(np.arange(starts.size), lens)
    offs = np.arange(total) - np.repeat(np.cumsum(lens) - lens, lens)
    return starts[rid] + offs, rid


def fit_flights(
    t: np.ndarray,
    x_com: np.ndarray,
    z_com: np.ndarray,
    starts: np.ndarray,
    stops: np.ndarray,
    g: float = 9.81,
) -> FlightFits:
    """Closed-form weighted least squares of every flight at once (NaN samples ignored)."""
    k = starts.size
    idx, rid = _gather(starts, stops)
    t_ref = t[np.clip(starts, 0, t.size - 1)] if t.size else np.zeros(k)
    tau = t[idx] - t_ref[rid]
    zc, xc = z_com[idx], x_com[idx]
    w = (np.isfinite(zc) & np.isfinite(xc)).astype(np.float64)
    zc = np.where(w > 0, zc, 0.0) + 0.5 * g * tau * tau * w
    xc = np.where(w > 0, xc, 0.0)
    tw = tau * w

    def seg(v: np.ndarray) -> np.ndarray:
        return np.bincount(rid, weights=v, minlength=k)

    s0, s1, s2 = seg(w), seg(tw), seg(tw * tau)
    szy, szty, szz = seg(zc), seg(tw * zc), seg(zc * zc)
    sxy, sxty = seg(xc), seg(tw * xc)
    det = s0 * s2 - s1 * s1
    with np.errstate(invalid="ignore", divide="ignore"):
        bz = (s0 * szty - s1 * szy) / det
        az = (szy - bz * s1) / s0
        bx = (s0 * sxty - s1 * sxy) / det
        ax = (sxy - bx * s1) / s0
        sse = szz - az * szy - bz * szty
        rms = np.sqrt(np.maximum(sse, 0.0) / np.maximum(s0 - 2, 1))
    bad = (s0 < 5) | ~(np.abs(det) > 0)
    for a in (az, bz, ax, bx, rms):
        a[bad] = np.nan
    return FlightFits(starts, stops, t_ref, az, bz, ax, bx, s0.astype(np.int64), rms, g)


def flight_state(
    fits: FlightFits, j: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """CoM ``(x, z, xdot, zdot)`` of flight(s) ``j`` at time(s) ``t`` (broadcast)."""
    tau = t - fits.t_ref[j]
    g = fits.g
    z = fits.az[j] + fits.bz[j] * tau - 0.5 * g * tau * tau
    x = fits.ax[j] + fits.bx[j] * tau
    zd = fits.bz[j] - g * tau
    xd = fits.bx[j] + 0.0 * tau
    return x, z, xd, zd


# ------------------------------------------------------------------------------------ refinement


def _interp_rows(arr: np.ndarray, k: np.ndarray, frac: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``arr`` between samples ``k`` and ``k + 1``."""
    k1 = np.minimum(k + 1, arr.size - 1)
    return arr[k] + frac * (arr[k1] - arr[k])


def _last_down_crossing(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row: last column ``m`` with ``f[m] > 0 >= f[m+1]``, and the linear fraction; -1 if none."""
    pos = f[:, :-1] > 0
    neg = f[:, 1:] <= 0
    c = pos & neg
    any_c = c.any(axis=1)
    m = f.shape[1] - 2 - np.argmax(c[:, ::-1], axis=1)
    rows = np.arange(f.shape[0])
    f0, f1 = f[rows, m], f[rows, m + 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.clip(f0 / (f0 - f1), 0.0, 1.0)
    return np.where(any_c, m, -1), np.where(any_c, frac, np.nan)


@dataclass
class _Series:
    """The per-sample arrays segmentation needs."""

    t: np.ndarray
    dt: float
    x: np.ndarray
    z: np.ndarray
    theta_s: np.ndarray
    ox: np.ndarray
    oz: np.ndarray
    oxd: np.ndarray
    ozd: np.ndarray
    theta_s_dot: np.ndarray


def refine_touchdowns(
    s: _Series,
    fits: FlightFits,
    td_raw: np.ndarray,
    flight_of_td: np.ndarray,
    params: SegmentParams,
) -> dict[str, np.ndarray]:
    """Sub-sample TD on the root of ``h`` along the flight before each TD."""
    n = s.t.size
    back = params.guard_samples + 6
    cols = np.arange(-back, 2)
    kk = np.clip(td_raw[:, None] + cols[None, :], 0, n - 1)
    j = flight_of_td[:, None]
    _, zc, _, _ = flight_state(fits, j, s.t[kk])
    hz = zc + s.oz[kk] - params.rho_l * np.cos(s.theta_s[kk])
    m, frac = _last_down_crossing(np.nan_to_num(hz, nan=1.0))
    ok = m >= 0
    k = np.where(ok, kk[np.arange(kk.shape[0]), np.maximum(m, 0)], td_raw)
    frac = np.where(ok, frac, 0.0)
    return _state_at(s, fits, flight_of_td, k, frac, ok)


def _state_at(
    s: _Series, fits: FlightFits, j: np.ndarray, k: np.ndarray, frac: np.ndarray, ok: np.ndarray
) -> dict[str, np.ndarray]:
    """Hip state from flight fit ``j`` at sample ``k`` + ``frac`` (NaN where not ``ok``)."""
    tt = s.t[k] + frac * s.dt
    xc, zc, xdc, zdc = flight_state(fits, j, tt)
    out = {
        "t": tt,
        "k": k,
        "x": xc + _interp_rows(s.ox, k, frac),
        "z": zc + _interp_rows(s.oz, k, frac),
        "xdot": xdc + _interp_rows(s.oxd, k, frac),
        "zdot": zdc + _interp_rows(s.ozd, k, frac),
        "beta": _interp_rows(s.theta_s, k, frac),
    }
    for v in out.values():
        if v.dtype.kind == "f":
            v[~ok] = np.nan
    return out


def leg_force(
    hip_x: np.ndarray,
    hip_z: np.ndarray,
    hip_xd: np.ndarray,
    hip_zd: np.ndarray,
    toe_x: np.ndarray,
    params: SegmentParams,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground force per unit mass along the leg with the toe pinned at ``(toe_x, 0)``.

    Returns ``(force_per_kg, chi, chidot)``: ``omega^2 chi + 2 beta omega chidot``.
    """
    ux, uz = hip_x - toe_x, hip_z
    r = np.hypot(ux, uz)
    chi = params.rho_l - r
    chid = -(ux * hip_xd + uz * hip_zd) / r
    w = params.omega
    return w * w * chi + 2.0 * params.damping_ratio * w * chid, chi, chid


def leg_force_angle(
    hip_z: np.ndarray,
    hip_zd: np.ndarray,
    beta: np.ndarray,
    beta_dot: np.ndarray,
    params: SegmentParams,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground force per unit mass with the leg length from the leg angle: ``theta2 = z / cos(beta)``.

    Holds whenever the toe is on the ground, pinned or sliding, and needs no forward position.
    Returns ``(force_per_kg, chi, chidot)``.
    """
    c, s = np.cos(beta), np.sin(beta)
    chi = params.rho_l - hip_z / c
    chid = -(hip_zd * c + hip_z * s * beta_dot) / (c * c)
    w = params.omega
    return w * w * chi + 2.0 * params.damping_ratio * w * chid, chi, chid


def _down_crossing_state(
    s: _Series,
    fits: FlightFits,
    f: np.ndarray,
    kk: np.ndarray,
    fallback_k: np.ndarray,
    flight_after: np.ndarray,
) -> dict[str, np.ndarray]:
    m, frac = _last_down_crossing(np.nan_to_num(f, nan=-1.0))  # unknown counts as 'no force'
    ok = m >= 0
    k = np.where(ok, kk[np.arange(kk.shape[0]), np.maximum(m, 0)], fallback_k)
    return _state_at(s, fits, flight_after, k, np.where(ok, frac, 0.0), ok)


def refine_liftoffs(
    s: _Series,
    fits: FlightFits,
    contact_end: np.ndarray,
    td_k: np.ndarray,
    toe_x: np.ndarray,
    flight_after: np.ndarray,
    params: SegmentParams,
) -> dict[str, np.ndarray]:
    """Sub-sample LO: last zero crossing of the leg force evaluated on the flight after stance.

    First pass: toe pinned where it touched down. Second pass (``leg_geometry="angle"``): leg
    length ``z / cos(beta)``, which stays right if the toe slides as the force fades, with beta
    extrapolated from a quadratic fit of the stance samples just before the first estimate (the
    hip servo may start swinging the leg at LO, which would otherwise leak into ``chidot``).
    """
    n = s.t.size
    back = max(int(round(params.lo_search_s / s.dt)), 4)
    cols = np.arange(-back, 1)
    kk = np.clip(contact_end[:, None] + cols[None, :], 0, n - 1)
    j = flight_after[:, None]
    min_k = (td_k + int(round(params.min_stance_s / s.dt)))[:, None]
    xc, zc, xdc, zdc = flight_state(fits, j, s.t[kk])
    f, _, _ = leg_force(
        xc + s.ox[kk], zc + s.oz[kk], xdc + s.oxd[kk], zdc + s.ozd[kk], toe_x[:, None], params
    )
    fallback = np.minimum(contact_end, n - 1)
    lo = _down_crossing_state(s, fits, np.where(kk >= min_k, f, np.nan), kk, fallback, flight_after)
    if params.leg_geometry != "angle":
        return lo
    # beta on the stance side of the first estimate: quadratic in sample offset u (u = 0 at k1)
    k1 = lo["k"]
    fit_u = np.arange(-10, 0)
    kb = np.clip(k1[:, None] + fit_u[None, :], 0, n - 1)
    vand = np.stack([np.ones(fit_u.size), fit_u, fit_u**2], axis=1).astype(float)
    coef = np.nan_to_num(s.theta_s[kb]) @ np.linalg.pinv(vand).T  # (n_lo, 3)
    u2 = np.arange(-6, 7)
    kk2 = np.clip(k1[:, None] + u2[None, :], 0, n - 1)
    uu = (kk2 - k1[:, None]).astype(float)
    beta = coef[:, :1] + coef[:, 1:2] * uu + coef[:, 2:3] * uu * uu
    beta_dot = (coef[:, 1:2] + 2 * coef[:, 2:3] * uu) / s.dt
    _, zc2, _, zdc2 = flight_state(fits, j, s.t[kk2])
    f2, _, _ = leg_force_angle(zc2 + s.oz[kk2], zdc2 + s.ozd[kk2], beta, beta_dot, params)
    f2 = np.where(kk2 >= min_k, f2, np.nan)
    lo2 = _down_crossing_state(s, fits, f2, kk2, k1, flight_after)
    good = np.isfinite(lo2["t"])
    for key in lo:
        lo[key] = np.where(good, lo2[key], lo[key])
    return lo


# ------------------------------------------------------------------------------------ top level


@dataclass
class Events:
    """Touchdowns and liftoffs of one log. Stance ``i`` is ``td[i] -> lo[i]``; stride ``i`` is
    ``td[i] -> lo[i] -> td[i + 1]``. ``td``/``lo`` hold hip state at the event (from the flight
    fits): keys ``t, k, x, z, xdot, zdot, beta``; ``k`` is the sample at or before the event."""

    td: dict[str, np.ndarray]
    lo: dict[str, np.ndarray]
    contact_start: np.ndarray  # raw contact runs used (samples)
    contact_end: np.ndarray
    fits: FlightFits  # flight j precedes stance j; flight len(td) follows the last stance
    source: str = "kinematic"  # or "robot"
    params: SegmentParams = field(default_factory=SegmentParams)
    robot_td_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    robot_lo_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    oz: np.ndarray = field(default_factory=lambda: np.zeros(0))  # hip z minus CoM z, per sample

    def __len__(self) -> int:
        return self.td["t"].size

    @property
    def n_strides(self) -> int:
        return max(len(self) - 1, 0)


def _flight_windows(
    cs: np.ndarray, ce: np.ndarray, h: np.ndarray, n: int, dt: float, params: SegmentParams
) -> tuple[np.ndarray, np.ndarray]:
    """Flight fit windows: flight j ends a guard before contact j, starts after contact j-1."""
    nc = cs.size
    maxlen = int(round(params.max_flight_fit_s / dt))
    starts = np.empty(nc + 1, np.int64)
    stops = np.empty(nc + 1, np.int64)
    starts[1:] = ce
    stops[:nc] = cs - params.guard_samples
    starts[0] = max(0, (cs[0] if nc else n) - maxlen)
    stops[nc] = min(n, (ce[-1] if nc else 0) + maxlen)
    starts[1:nc] = np.maximum(starts[1:nc], stops[1:nc] - maxlen)
    stops[nc] = min(stops[nc], starts[nc] + maxlen)
    stops = np.maximum(stops, starts)
    return starts, stops


def _rate(a: np.ndarray, a_dot: np.ndarray | None, dt: float) -> np.ndarray:
    """A measured rate where finite, else the central difference of ``a``; NaN-free."""
    fd = np.gradient(a, dt) if a.size > 1 else np.zeros_like(a)
    if a_dot is None:
        return np.nan_to_num(fd)
    return np.nan_to_num(np.where(np.isfinite(a_dot), a_dot, fd))


def segment(
    t: np.ndarray,
    x: np.ndarray,
    z: np.ndarray,
    theta1: np.ndarray,
    phi1: np.ndarray,
    phi2: np.ndarray,
    phi1dot: np.ndarray,
    phi2dot: np.ndarray,
    mode: np.ndarray | None = None,
    *,
    theta_s_dot: np.ndarray | None = None,
    x_locked: bool | None = None,
    params: SegmentParams | None = None,
    events: str = "kinematic",
) -> Events:
    """Find every TD and LO of a log to sub-sample precision.

    ``events="kinematic"`` uses toe height and leg force; ``"robot"`` uses the robot's reported
    mode transitions for the event times (the kinematic fits still give the velocities). Either
    way the robot's own event times are kept in ``robot_td_t``/``robot_lo_t`` for comparison.
    ``x_locked`` (default: detected from the span of x) fits the hip's x itself, not the CoM's.
    """
    params = params if params is not None else SegmentParams()
    n = t.size
    dt = float(t[1] - t[0]) if n > 1 else 0.002
    phi1 = np.nan_to_num(phi1) if np.isnan(phi1).all() else phi1
    phi2 = np.nan_to_num(phi2) if np.isnan(phi2).all() else phi2
    theta_s = theta1 + phi1
    h = toe_height(z, theta_s, params.rho_l)
    ox, oz, oxd, ozd = com_offset(
        phi1, phi2, np.nan_to_num(phi1dot), np.nan_to_num(phi2dot), params
    )
    if x_locked is None:
        fx = x[np.isfinite(x)]
        x_locked = bool(fx.size and np.ptp(fx) < params.x_locked_ptp_m)
    if x_locked:  # the boom holds x: constraint forces, so x of the CoM is not ballistic
        ox = np.zeros_like(ox)
        oxd = np.zeros_like(oxd)
    s = _Series(t, dt, x, z, theta_s, ox, oz, oxd, ozd, _rate(theta_s, theta_s_dot, dt))

    cs, ce = find_contacts(h, dt, params)
    rtd = rlo = np.zeros(0)
    if mode is not None and (mode >= 0).any():
        rs, re_ = robot_contacts(mode, dt)
        rtd, rlo = t[rs], t[np.minimum(re_, n - 1)]
    else:
        rs = re_ = np.zeros(0, np.int64)

    if events == "robot":
        if mode is None or not (mode >= 0).any():
            from jerboa_lab.errors import ConfigError

            raise ConfigError(
                "robot events need the robot's ControllerState mode, which this log lacks; "
                "segment it with the kinematic events instead"
            )
        # fit windows still end before the kinematic contact (the robot may detect TD late)
        k_contact = cs
        starts, stops = _flight_windows(rs, re_, h, n, dt, params)
        if rs.size:
            first_kin = np.searchsorted(k_contact, starts[:-1])
            kin_next = np.where(
                first_kin < k_contact.size, k_contact[np.minimum(first_kin, k_contact.size - 1)], n
            )
            stops[:-1] = np.minimum(stops[:-1], kin_next - params.guard_samples)
            starts[1:] = starts[1:] + 2
        stops = np.maximum(stops, starts)
        cs, ce = rs, re_
    elif events == "kinematic":
        starts, stops = _flight_windows(cs, ce, h, n, dt, params)
    else:
        from jerboa_lab.errors import ConfigError

        raise ConfigError(f"events must be 'kinematic' or 'robot', not {events!r}")

    fits = fit_flights(t, x - ox, z - oz, starts, stops, params.g)
    j = np.arange(cs.size)
    if events == "robot":
        ones = np.ones(cs.size, bool)
        td = _state_at(s, fits, j, cs, np.zeros(cs.size), ones)
        lo = _state_at(s, fits, j + 1, np.minimum(ce, n - 1), np.zeros(cs.size), ones)
    else:
        td = refine_touchdowns(s, fits, cs, j, params)
        toe_x = td["x"] + params.rho_l * np.sin(td["beta"])
        lo = refine_liftoffs(s, fits, ce, td["k"], toe_x, j + 1, params)
    return Events(td, lo, cs, ce, fits, events, params, rtd, rlo, oz)
