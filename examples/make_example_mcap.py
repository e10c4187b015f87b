"""Write examples/decoded-signals.mcap: a small third-party MCAP of decoded physical signals.

It imitates a lab whose own logger already publishes physical values as JSON (with jsonschema
schemas), in units that differ from ours (millimetres, degrees), with ROS-style ``stamp`` times.
``examples/mapping-decoded.toml`` maps it onto the telemetry table::

    python examples/make_example_mcap.py            # rewrites examples/decoded-signals.mcap
    jerboa-lab info examples/decoded-signals.mcap --mapping examples/mapping-decoded.toml

The signals are analytic (see :func:`truth`), so tests can check the mapped telemetry exactly.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

T0 = 1_765_000_000.0  # Unix time of the first sample
DURATION_S = 4.0
RATE_HZ = 100.0
HOP_HZ = 2.0


def truth(t_rel: np.ndarray) -> dict[str, np.ndarray]:
    """The physical signals (SI, radians) at times since T0."""
    w = 2 * np.pi * HOP_HZ
    return {
        "z_m": 0.28 + 0.04 * np.sin(w * t_rel),
        "x_m": 0.5 * t_rel,
        "phi1_rad": 0.05 * np.sin(w * t_rel + 0.3),
        "theta1_rad": -0.2 * np.cos(w * t_rel),
        "phi2_rad": 0.6 * np.sin(w * t_rel),
        "mode": np.where(np.sin(w * t_rel) < 0, 1, 2),
    }


def _stamp(t: float) -> dict[str, int]:
    sec = int(np.floor(t))
    return {"sec": sec, "nanosec": int(round((t - sec) * 1e9))}


def write(path: Path) -> None:
    from mcap.writer import Writer

    t_rel = np.arange(int(DURATION_S * RATE_HZ)) / RATE_HZ
    v = truth(t_rel)
    stamp = {
        "type": "object",
        "properties": {"sec": {"type": "integer"}, "nanosec": {"type": "integer"}},
    }
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="make_example_mcap.py")
        boom_schema = w.register_schema(
            "lab.BoomState",
            "jsonschema",
            json.dumps(
                {
                    "type": "object",
                    "properties": {
                        "stamp": stamp,
                        "height_mm": {"type": "number"},
                        "forward_m": {"type": "number"},
                        "pitch_deg": {"type": "number"},
                    },
                }
            ).encode(),
        )
        joint_schema = w.register_schema(
            "lab.Joints",
            "jsonschema",
            json.dumps(
                {
                    "type": "object",
                    "properties": {
                        "stamp": stamp,
                        "joints": {"type": "array", "items": {"type": "object"}},
                    },
                }
            ).encode(),
        )
        state_schema = w.register_schema(
            "lab.State",
            "jsonschema",
            json.dumps(
                {
                    "type": "object",
                    "properties": {"t": {"type": "number"}, "mode": {"type": "integer"}},
                }
            ).encode(),
        )
        boom = w.register_channel("/robot/boom", "json", boom_schema)
        joints = w.register_channel("/robot/joints", "json", joint_schema)
        state = w.register_channel("/robot/state", "json", state_schema)
        for i, tr in enumerate(t_rel):
            t = T0 + float(tr)
            ns = int(round(t * 1e9)) + 3_000_000  # logged 3 ms after the sample was taken
            w.add_message(
                boom,
                ns,
                json.dumps(
                    {
                        "stamp": _stamp(t),
                        "height_mm": round(float(v["z_m"][i]) * 1000.0, 6),
                        "forward_m": float(v["x_m"][i]),
                        "pitch_deg": float(np.degrees(v["phi1_rad"][i])),
                    }
                ).encode(),
                ns,
            )
            w.add_message(
                joints,
                ns,
                json.dumps(
                    {
                        "stamp": _stamp(t),
                        "joints": [
                            {"name": "leg", "angle_rad": float(v["theta1_rad"][i])},
                            {"name": "tail", "angle_rad": float(v["phi2_rad"][i])},
                        ],
                    }
                ).encode(),
                ns,
            )
            if i % 10 == 0:
                w.add_message(
                    state, ns, json.dumps({"t": t, "mode": int(v["mode"][i])}).encode(), ns
                )
        w.finish()


if __name__ == "__main__":
    out = (
        Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("decoded-signals.mcap")
    )
    write(out)
    print(f"wrote {out} ({out.stat().st_size} bytes)")
