"""``jerboa-lab profile``: show and validate a robot profile."""

from __future__ import annotations

import argparse

HELP = "show or check a robot profile (DBC + calibration)"
DESCRIPTION = """\
Load a robot profile, validate it, and print what it says: frames, rates, calibration, gains.

A profile is a DBC file plus a TOML calibration file. The default, jerboa-boom-v1, ships with
Jerboa Lab; copy it to start your own:

  jerboa-lab profile                          # show the default
  jerboa-lab profile --profile my-robot.toml  # check your own (every error, with file and key)
  jerboa-lab profile --export DIR             # copy the default DBC + TOML into DIR to edit
  jerboa-lab profile --profile odrive-hopper-v1  # the built-in ODrive hopper (read-only robot)

Built-in profiles: jerboa-boom-v1 (the Penn Jerboa) and odrive-hopper-v1 (a hopper on ODrive
CANSimple controllers, the worked example of docs/describe-your-robot.md).

  jerboa-lab profile --check my-robot.toml run.log
      which of the profile's quantities the log delivers, at what rate, and which it lacks
      (exit 1 when a quantity the analysis needs never arrives)
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default=None, help="profile TOML path or built-in name")
    p.add_argument("--export", metavar="DIR", help="write the profile's TOML and DBC into DIR")
    p.add_argument(
        "--check",
        nargs=2,
        metavar=("PROFILE", "LOG"),
        help="show which of PROFILE's quantities LOG delivers, at what rate, and which it lacks",
    )


def run(args: argparse.Namespace) -> int:
    import shutil
    from pathlib import Path

    from jerboa_lab.model.profile import load_profile

    if args.check:
        return _check(*args.check)
    prof = load_profile(args.profile)
    if args.export:
        out = Path(args.export)
        out.mkdir(parents=True, exist_ok=True)
        shutil.copy(prof.path, out / prof.path.name)
        for dbc in prof.dbc_paths:
            shutil.copy(dbc, out / dbc.name)
        names = " and ".join(str(out / p.name) for p in (prof.path, *prof.dbc_paths))
        print(f"wrote {names}")
        return 0
    print(f"profile {prof.name}  (hash {prof.hash})")
    print(f"  calibration {prof.path}")
    for dbc in prof.dbc_paths:
        print(f"  dbc         {dbc}")
    if prof.read_only:
        print("  read-only   the lab listens only: no controller-state or gain messages")
    print(
        f"  bus         {prof.bus.bitrate_bps / 1e6:g} Mbit/s, telemetry {prof.bus.telemetry_rate_hz:g} Hz"
    )
    print("  frames:")
    total = 0.0
    for lay in sorted(prof.codec.messages.values(), key=lambda m: m.frame_id):
        hz = 1.0 / lay.cycle_time_s if lay.cycle_time_s else 0.0
        total += hz
        rate = f"{hz:7.1f} Hz" if hz else "  on demand"
        print(
            f"    0x{lay.frame_id:03X} {lay.name:<22} dlc {lay.length}  {rate}  {', '.join(lay.signals)}"
        )
    print(f"    total {total:.0f} frames/s")
    r = prof.robot
    print(
        f"  robot: body {r.body_mass_kg} kg, tail {r.tail_mass_kg} kg at {r.tail_length_m} m, "
        f"leg {r.leg_length_m} m, i_b/i_t {r.inertia_ratio}"
    )
    print(f"  leg: omega {prof.leg.omega_radps} rad/s, damping ratio {prof.leg.damping_ratio}")
    print("  quantities:")
    req = set(prof.required_quantities())
    for key, sm in prof.quantities().items():
        need = "required" if key in req else "optional"
        print(f"    {key:<26} {need:<8} {sm.ref}  ({sm.unit or 'count'})")
    for name, j in prof.joints.items():
        print(f"    joints.{name:<19} {j.combine} of {', '.join(j.motors)}")
    print("  gains:")
    for g in prof.gains.values():
        print(
            f"    {g.id} {g.name:<10} {g.default:>8g} {g.unit:<8} [{g.min:g}, {g.max:g}]  {g.description}"
        )
    return 0


def _check(profile_spec: str, log: str) -> int:
    """``--check PROFILE LOG``: the coverage table; 1 when a required quantity is missing."""
    import sys

    from jerboa_lab.ingest import read_frames
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.model.profile_check import coverage, format_coverage

    prof = load_profile(profile_spec)
    frames, _ = read_frames(log, profile=prof)
    cov = coverage(prof, frames)
    print(format_coverage(cov, prof, log))
    if cov.missing_required:
        print(
            "jerboa-lab: error: the log lacks what the analysis needs: "
            + ", ".join(f"{q.key} ({q.message} 0x{q.frame_id:03X})" for q in cov.missing_required),
            file=sys.stderr,
        )
        return 1
    return 0
