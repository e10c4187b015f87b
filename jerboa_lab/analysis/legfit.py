"""``--fit-leg``: estimate the leg's natural frequency and damping ratio from the log's stances.

In stance the only external forces on the system CoM are gravity and the ground force through
the pinned toe; projected on the leg axis ``u`` (toe -> hip) the ground force per unit mass is
``omega^2 chi + 2 beta omega chidot`` (the hip torque's tangential force drops out, the tail's
internal forces do not move the CoM). So ``a_com . u + g u_z`` regressed on ``(chi, chidot)`` gives
``omega^2`` and ``2 beta omega``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from jerboa_lab.analysis.segment import Events, _gather, com_offset

__all__ = ["fit_leg"]


def fit_leg(
    columns: Mapping[str, np.ndarray], ev: Events, *, window: int = 9, margin_samples: int = 6
) -> dict[str, float]:
    """Least-squares leg model from every stance of ``ev``.

    Returns ``omega_radps``, ``damping_ratio``, ``n_samples`` and ``rms_mps2`` (fit residual). Samples
    within ``margin_samples`` of TD (the force jumps there) or LO are left out.
    """
    from scipy.signal import savgol_filter

    p = ev.params
    c = columns
    t = c["t_s"]
    dt = float(t[1] - t[0])
    ox, oz, _, _ = com_offset(
        np.nan_to_num(c["phi1_rad"]),
        np.nan_to_num(c["phi2_rad"]),
        np.zeros(t.size),
        np.zeros(t.size),
        p,
    )
    xc, zc = c["x_m"] - ox, c["z_m"] - oz
    # NaN (gap) samples would poison the filter: bridge them, filter, then drop their neighbourhood
    bad = ~(np.isfinite(xc) & np.isfinite(zc))
    if bad.all():
        bad[:] = True
        xc = zc = np.zeros(t.size)
    elif bad.any():
        good = np.flatnonzero(~bad)
        xc = np.interp(t, t[good], xc[good])
        zc = np.interp(t, t[good], zc[good])
    axc = savgol_filter(xc, window, 3, deriv=2, delta=dt, mode="nearest")
    azc = savgol_filter(zc, window, 3, deriv=2, delta=dt, mode="nearest")
    near_bad = np.convolve(bad.astype(float), np.ones(window), mode="same") > 0
    axc[near_bad] = np.nan
    ok = np.isfinite(ev.td["t"]) & np.isfinite(ev.lo["t"])
    start = ev.td["k"][ok] + 1 + margin_samples
    stop = ev.lo["k"][ok] + 1 - margin_samples // 2
    toe = (ev.td["x"] + p.rho_l * np.sin(ev.td["beta"]))[ok]
    idx, rid = _gather(start, np.maximum(stop, start))
    ux, uz = c["x_m"][idx] - toe[rid], c["z_m"][idx]
    r = np.hypot(ux, uz)
    ux, uz = ux / r, uz / r
    chi = p.rho_l - r
    chid = -(ux * c["xdot_mps"][idx] + uz * c["zdot_mps"][idx])
    y = axc[idx] * ux + azc[idx] * uz + p.g * uz
    a = np.stack([chi, chid], axis=1)
    good = np.isfinite(y) & np.isfinite(a).all(axis=1)
    if good.sum() < 10:
        return {
            "omega_radps": np.nan,
            "damping_ratio": np.nan,
            "n_samples": int(good.sum()),
            "rms_mps2": np.nan,
        }
    coef, *_ = np.linalg.lstsq(a[good], y[good], rcond=None)
    w2, two_bw = float(coef[0]), float(coef[1])
    omega = float(np.sqrt(w2)) if w2 > 0 else float("nan")
    res = y[good] - a[good] @ coef
    return {
        "omega_radps": omega,
        "damping_ratio": two_bw / (2.0 * omega),
        "n_samples": int(good.sum()),
        "rms_mps2": float(np.sqrt(np.mean(res**2))),
    }
