"""The hanging-at-CoM test through the CLI: a log whose a1 is still gives back its i_b/i_t, and
a log on which the estimate cannot hold is refused, naming the figure that failed."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.ingest.canlog import write_log
from jerboa_lab.model.frames import FrameBatch
from jerboa_lab.model.profile import MOTORS, load_profile, motor_message

COUNT = 2 * math.pi / 16384


def hang_log(
    path: Path, ratio: float = 0.9, amp: float = 0.6, seconds: float = 10.0, slip: float = 0.0
) -> Path:
    """Frames of a robot hung at its CoM, tail driven at 1.5 Hz with amplitude ``amp``; a1 is
    still (angular momentum about the pivot conserved) unless ``slip`` lets the body turn too."""
    prof = load_profile()
    c = prof.codec
    n = int(seconds * 500)
    t = 1_700_000_000.0 + np.arange(n) * 0.002
    tt = t - t[0]
    phi2 = amp * np.sin(2 * np.pi * 1.5 * tt)
    phi1 = -phi2 / (ratio + 1.0) + slip * np.sin(2 * np.pi * 0.7 * tt)
    cnt = np.arange(n) % 256
    parts = [c.batch("Boom", t, c.encode("Boom", n, pitch=phi1, counter=cnt))]
    for k, m in enumerate(MOTORS):
        name = motor_message("MotorStatus", m)
        angle = phi2 if m.startswith("tail") else np.zeros(n)
        raw = prof.motors[m].direction * angle
        parts.append(
            c.batch(name, t + 1e-4 * (k + 1), c.encode(name, n, position=raw, counter=cnt))
        )
    write_log(path, FrameBatch.concat(parts).sorted_by_time())
    return path


def _inertia(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "jerboa_lab", "inertia", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_inertia_cli_recovers_the_ratio(tmp_path):
    ratio = 0.9  # i_b / i_t of this imaginary robot
    r = _inertia(hang_log(tmp_path / "hang.log", ratio))
    assert r.returncode == 0, r.stderr
    got = float(re.search(r"i_b/i_t = ([0-9.]+)", r.stdout).group(1))
    assert abs(got - ratio) / ratio < 0.01


@pytest.mark.slow
@pytest.mark.parametrize(
    ("kw", "figure"),
    [
        ({"amp": 0.01}, "tail swing rms = 0.007"),  # 0.01/sqrt(2): barely driven
        ({"seconds": 1.0}, "over 1.00 s"),  # too short for a few swings
        ({"slip": 0.3}, "stillness = "),  # a1 moves: not hanging at the CoM
    ],
)
def test_inertia_refuses_a_log_it_cannot_trust(tmp_path, kw, figure):
    """Today each of these prints a ratio with exit 0."""
    r = _inertia(hang_log(tmp_path / "bad.log", **kw))
    assert r.returncode == 1, r.stdout
    assert "i_b/i_t" not in r.stdout  # no number to copy into a profile
    assert figure in r.stderr and "needs" in r.stderr and "Traceback" not in r.stderr
    assert r.stderr.count("bad.log") == 1
