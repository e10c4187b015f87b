"""The hanging-at-CoM test through the CLI: a log whose a1 is still gives back its i_b/i_t."""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np

from jerboa_lab.ingest.canlog import write_log
from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import MOTORS, load_profile, motor_message

COUNT = 2 * math.pi / 16384


def test_inertia_cli_recovers_the_ratio(tmp_path):
    prof = load_profile()
    c = prof.codec
    ratio = 0.9  # i_b / i_t of this imaginary robot
    n = 5000
    t = 1_700_000_000.0 + np.arange(n) * 0.002
    tt = t - t[0]
    phi2 = 0.6 * np.sin(2 * np.pi * 1.5 * tt)
    phi1 = -phi2 / (ratio + 1.0)  # angular momentum about the CoM pivot conserved: a1 = 0
    cnt = np.arange(n) % 256
    parts = [c.batch("Boom", t, c.encode("Boom", n, pitch=phi1, counter=cnt))]
    for k, m in enumerate(MOTORS):
        name = motor_message("MotorStatus", m)
        angle = phi2 if m.startswith("tail") else np.zeros(n)
        raw = prof.motors[m].direction * angle
        parts.append(
            c.batch(name, t + 1e-4 * (k + 1), c.encode(name, n, position=raw, counter=cnt))
        )
    path = tmp_path / "hang.log"
    write_log(path, FrameBatch.concat(parts).sorted_by_time())
    r = subprocess.run(
        [sys.executable, "-m", "jerboa_lab", "inertia", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    got = float(re.search(r"i_b/i_t = ([0-9.]+)", r.stdout).group(1))
    assert abs(got - ratio) / ratio < 0.01
    assert "warning" not in r.stdout
