"""``jerboa-lab profile``: show and validate a robot profile."""

from __future__ import annotations

import argparse

HELP = "show or check a robot profile (DBC + calibration)"
DESCRIPTION = """\
Load a robot profile, validate it, and print what it says: frames, rates, calibration, gains.

A profile is a DBC file plus a TOML calibration file. The default, jerboa-boom-v1, ships with
Jerboa Lab; copy it to start your own:

  jerboa-lab profile                          # show the default
  jerboa-lab profile --profile my-robot.toml  # check your own (errors name file and key)
  jerboa-lab profile --export DIR             # copy the default DBC + TOML into DIR to edit
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default=None, help="profile TOML path or built-in name")
    p.add_argument("--export", metavar="DIR", help="write the profile's TOML and DBC into DIR")


def run(args: argparse.Namespace) -> int:
    import shutil
    from pathlib import Path

    from jerboa_lab.model.profile import load_profile

    prof = load_profile(args.profile)
    if args.export:
        out = Path(args.export)
        out.mkdir(parents=True, exist_ok=True)
        shutil.copy(prof.path, out / prof.path.name)
        shutil.copy(prof.dbc_path, out / prof.dbc_path.name)
        print(f"wrote {out / prof.path.name} and {out / prof.dbc_path.name}")
        return 0
    print(f"profile {prof.name}  (hash {prof.hash})")
    print(f"  calibration {prof.path}")
    print(f"  dbc         {prof.dbc_path}")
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
    print("  gains:")
    for g in prof.gains.values():
        print(
            f"    {g.id} {g.name:<10} {g.default:>8g} {g.unit:<8} [{g.min:g}, {g.max:g}]  {g.description}"
        )
    return 0
