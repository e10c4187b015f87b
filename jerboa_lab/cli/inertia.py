"""``jerboa-lab inertia``: estimate i_b/i_t from the paper's hanging-at-CoM test."""

from __future__ import annotations

import argparse

HELP = "estimate the inertia ratio i_b/i_t from a hanging-at-CoM tail-swing log"
DESCRIPTION = """\
Estimate the attitude inertia ratio i_b/i_t, the one scalar that fixes M2 (and so the pitch and
shape coordinates a = M2 (phi1, phi2)) up to scale, from the paper's test: hang the robot at its
centre of mass and drive a sinusoidal feed-forward tail torque. Angular momentum about the pivot is
conserved, so the pitch coordinate a1 stays still while the shape a2 oscillates; the ratio that
makes a1 stillest is reported, with how still it got (0 = perfectly, 1 = as much as the tail).

  jerboa-lab inertia hang.mcap
  jerboa-lab inertia hang.log --start 2 --stop 12      # only this window (s from log start)

Put the result in your calibration TOML as robot.inertia_ratio.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="the hanging test log (any format jerboa-lab reads)")
    p.add_argument("--start", type=float, default=0.0, help="window start, s from log start")
    p.add_argument("--stop", type=float, default=float("inf"), help="window end, s")
    p.add_argument("--profile", default=None, help="profile TOML path or built-in name")


def run(args: argparse.Namespace) -> int:
    import math

    import jerboa_lab
    from jerboa_lab.analysis.inertia import inertia_ratio_from_telemetry
    from jerboa_lab.errors import InputFormatError
    from jerboa_lab.model.profile import load_profile

    tel = jerboa_lab.load(args.log, profile=args.profile)
    ratio, props = inertia_ratio_from_telemetry(tel, args.start, args.stop)
    if not math.isfinite(ratio):
        raise InputFormatError(
            f"{args.log}: no usable pitch and tail angles in the window "
            f"({props.get('n', 0)} valid samples): is this a hanging test with the tail driven?"
        )
    prof = load_profile(args.profile)
    print(f"i_b/i_t = {ratio:.4f}   (profile {prof.name}: {prof.robot.inertia_ratio:g})")
    print(
        f"a1 stillness = {props['stillness']:.3f}   tail swing rms = {props['phi2_rms_rad']:.3f} rad   samples = {props['n']}"
    )
    if props["stillness"] > 0.3:
        print(
            "warning: a1 is far from still: the robot may not hang at its CoM, or the tail was barely driven"
        )
    return 0
