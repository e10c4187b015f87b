"""A simulated robot on a machine too slow for real time skips ahead instead of falling behind.

Regression of the demo's "after E-STOP the page showed no data": on a loaded machine the robot's
loop ran at a fraction of real time, so its frames were stamped ever further in the past (a
minute behind after a few minutes) and the lab's E-STOP, handed to the firmware at its arrival in
simulated time, was obeyed that much later. Here each tick is made to cost twice its period.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from jerboa_lab.errors import ConfigError
from jerboa_lab.model.frames import ESTOP_MAGIC, FrameBatch, Mode
from jerboa_lab.sim2d.robot import MAX_LAG_S, SimulatedRobot

RUN_S = 5.0


def test_a_robot_slower_than_real_time_stays_within_max_lag_and_obeys_the_estop(profile):
    robot = SimulatedRobot(profile, "point-mass", None, armed=True, require_heartbeat=False)
    tick = robot.loop.tick
    period = robot.dt

    def slow_tick():  # every tick costs at least two periods: half of real time at best
        out = tick()
        time.sleep(2 * period)
        return out

    robot.loop.tick = slow_tick
    ages: list[tuple[float, float]] = []  # (wall time, wall time - newest frame's stamp)
    newest: list[float] = []

    def sent(fb: FrameBatch) -> None:
        now = time.time()
        newest.append(float(fb.t.max()))
        ages.append((now, now - newest[-1]))

    robot.add_listener(sent)
    estop = profile.db.encode_message("EStop", {"magic": ESTOP_MAGIC, "reason": 1})
    fb = FrameBatch.from_arrays([0.0], profile.frame_id("EStop"), [list(estop)], dlc=len(estop))
    robot.start()
    try:
        t_start = time.time()
        threading.Event().wait(RUN_S - 2.0)
        assert robot.firmware.mode != Mode.ESTOPPED
        robot._rx.put((time.monotonic(), fb))  # the lab's E-STOP arrives now
        threading.Event().wait(2.0)
    finally:
        robot.stop()
    st = robot.stats
    # without skipping, the robot would be about RUN_S / 2 behind by now, and e-stopped only
    # when its simulated time reached the E-STOP's arrival, well after the end of the run
    assert st.skips >= 1 and st.skipped_s > 0.5
    late = np.array([a for w, a in ages if w > t_start + RUN_S - 1.5])
    assert late.size and float(np.median(late)) < MAX_LAG_S + 0.25
    assert robot.firmware.mode == Mode.ESTOPPED and not robot.firmware.armed
    # the frames' stamps only move forward (a skip is a gap, never a step back)
    assert len(newest) > 10 and np.all(np.diff(newest) > 0)


def test_max_lag_must_be_positive(profile):
    with pytest.raises(ConfigError):
        SimulatedRobot(profile, "point-mass", None, max_lag_s=0.0)
