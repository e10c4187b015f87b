"""The stride table contract: one row per stride, SI units and radians.

Both the analysis (strides measured from telemetry) and the simulator's ground truth write these
column names, so scoring an analysis against ground truth is a join on ``stride``/``t_td``.
Documented in docs/strides.md.
"""

from __future__ import annotations

from jerboa_lab.model.profile import GAIN_NAMES

STRIDE_COLUMNS: dict[str, str] = {
    "file": "source file (or run label)",
    "stride": "stride index in the file, from 0",
    "t_td": "touchdown time, s from log start",
    "t_lo": "liftoff time, s",
    "t_next_td": "next touchdown time, s (end of this stride)",
    "stance_s": "t_lo - t_td, s",
    "flight_s": "t_next_td - t_lo, s",
    "body": "body configuration label (vertical, point-mass, planar, unknown)",
    "beta_td": "absolute leg angle theta1 + phi1 at TD, rad (positive: toe ahead)",
    "beta_lo": "absolute leg angle at LO, rad",
    "gamma": "sweep beta_td - beta_lo, rad (positive running forward)",
    "beta_neutral": "measured neutral angle gamma / 2, rad",
    "beta_neutral_pred": "predicted neutral angle v1 T_s / (2 rho_l), rad",
    "beta_cmd": "controller's commanded TD angle for this stride, rad (NaN if not reported)",
    "xdot_td": "forward hip velocity at TD, m/s",
    "zdot_td": "vertical hip velocity at TD, m/s (negative: falling)",
    "w_tan": "TD velocity in the leg frame, tangential component, m/s",
    "w_rad": "TD velocity in the leg frame, radial component (rate of change of leg length), m/s",
    "w_rad_lo": "LO velocity radial component in the leg frame at LO, m/s",
    "kappa": "velocity gain -w_rad(LO) / w_rad(TD)",
    "a1_td": "pitch attitude coordinate a1 at TD, kg*m^2*rad",
    "a2_td": "shape attitude coordinate a2 at TD, kg*m^2*rad",
    "a1_lo": "a1 at LO",
    "a2_lo": "a2 at LO",
    "apex_z": "highest hip height in the flight after LO, m",
    "speed_mean": "mean forward speed over the stride, m/s",
    "stride_length": "x(t_next_td) - x(t_td), m",
    "peak_tau_tail": "largest |tail torque| in the stride, N*m",
    "valid": "stride usable for statistics",
    "reason": "why not valid (gap, fall, estop, gain_change, ...), empty when valid",
    **{f"gain_{g}": f"gain {g} in force at TD" for g in GAIN_NAMES},
}
"""Required columns and their meaning. Producers may add more."""
