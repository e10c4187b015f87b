"""``jerboa-lab inertia``: estimate i_b/i_t from the paper's hanging-at-CoM test."""

from __future__ import annotations

import argparse

from jerboa_lab.cli._common import add_log_inputs, add_no_progress

HELP = "estimate the inertia ratio i_b/i_t from a hanging-at-CoM tail-swing log"
DESCRIPTION = """\
Estimate the attitude inertia ratio i_b/i_t, the one scalar that fixes M2 (and so the pitch and
shape coordinates a = M2 (phi1, phi2)) up to scale, from the paper's test: hang the robot at its
centre of mass and drive a sinusoidal feed-forward tail torque. Angular momentum about the pivot is
conserved, so the pitch coordinate a1 stays still while the shape a2 oscillates; the ratio that
makes a1 stillest is reported, with how still it got (0 = perfectly, 1 = as much as the tail).

  jerboa-lab inertia hang.mcap
  jerboa-lab inertia hang.log --start 2 --stop 12      # only this window (s from log start)

The estimate is refused (exit 1, nothing printed on stdout) when it cannot hold: fewer than
2 s of valid samples, a tail swing under 0.05 rad rms, or a1 stillness over 0.3; the message
names the figure that failed.

Put the result in your calibration TOML as robot.inertia_ratio.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="the hanging test log (any format jerboa-lab reads)")
    p.add_argument("--start", type=float, default=0.0, help="window start, s from log start")
    p.add_argument("--stop", type=float, default=float("inf"), help="window end, s")
    p.add_argument("--profile", default=None, help="profile TOML path or built-in name")
    add_log_inputs(p)
    add_no_progress(p)


def run(args: argparse.Namespace) -> int:
    from jerboa_lab.analysis.inertia import check_hanging_test, inertia_ratio_from_telemetry
    from jerboa_lab.cli._common import Stages, load_log, log_profile
    from jerboa_lab.errors import PreconditionError

    with Stages(["reading", "estimating"], "inertia", not args.no_progress) as st:
        with st.step("reading"):
            tel = load_log(args, args.log, require=("phi1_rad", "phi2_rad"))
        with st.step("estimating"):
            ratio, props = inertia_ratio_from_telemetry(tel, args.start, args.stop)
    try:
        check_hanging_test(ratio, props)
    except PreconditionError as e:
        raise PreconditionError(f"{args.log}: {e}", e.figure, e.value, e.limit) from None
    prof = log_profile(args, args.log)
    print(f"i_b/i_t = {ratio:.4f}   (profile {prof.name}: {prof.robot.inertia_ratio:g})")
    print(
        f"a1 stillness = {props['stillness']:.3f}   tail swing rms = {props['phi2_rms_rad']:.3f} rad   samples = {props['n']}"
    )
    return 0
