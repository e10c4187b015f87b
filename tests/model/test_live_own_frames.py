"""The live grid follows the robot's frames, not the frames this host sends.

Regression of "after E-STOP the demo showed 'Robot: no data' and empty charts": the simulated
robot stamps its frames with its own (simulated) bus time, which on a loaded machine runs up to
a second behind the wall clock, while the lab's own frames (the 10 Hz EStop after an e-stop, the
heartbeat while armed) are stamped with the host's clock. Those pushed the live grid ahead of the
robot's data, and the rows in between were finalised invalid for good: every row of the window
invalid, mode unknown, the robot and the charts empty.
"""

from __future__ import annotations

import numpy as np

from jerboa_lab.model.convert import LiveTelemetry, frames_to_telemetry
from jerboa_lab.model.frames import FrameBatch, FrameFlags
from jerboa_lab.model.profile import MOTORS, motor_message

T0 = 1_700_000_000.0
LAG_S = 0.5  # the robot's clock behind the host's


def robot_frames(profile, n: int) -> FrameBatch:
    """Boom (a yaw ramp) and the four motor status frames at 500 Hz, robot-stamped."""
    c = profile.codec
    t = T0 + np.arange(n) * 0.002
    cnt = np.arange(n) % 256
    yaw = (np.arange(n) * 9000 + 2**23) % 2**24 - 2**23
    parts = [c.batch("Boom", t, c.encode_raw("Boom", n, counter=cnt, yaw=yaw))]
    for k, m in enumerate(MOTORS):
        name = motor_message("MotorStatus", m)
        parts.append(c.batch(name, t + 1e-4 * (k + 1), c.encode_raw(name, n, counter=cnt)))
    return FrameBatch.concat(parts)


def estop_frames(profile, t_from: float, t_to: float) -> FrameBatch:
    """The lab's EStop at 10 Hz as a live source records them: sent by this host (TX)."""
    c = profile.codec
    t = np.arange(t_from, t_to, 0.1)
    data = c.encode_raw("EStop", len(t), magic=0xA5, reason=1)
    return c.batch("EStop", t, data, flags=int(FrameFlags.TX))


def test_own_frames_stamped_ahead_of_a_lagging_robot_leave_the_rows_valid(profile):
    n = 2000  # 4 s of robot data
    robot = robot_frames(profile, n)
    own = estop_frames(profile, T0 + LAG_S, T0 + LAG_S + n * 0.002)
    batch = frames_to_telemetry(robot, profile)
    assert batch["valid"][5:-5].all()  # the robot's frames alone: every row valid

    live = LiveTelemetry(profile, t0_unix=T0)
    # arrival in wall time: a robot frame LAG_S after its stamp, an own frame at its stamp
    arrival = np.concatenate([robot.t + LAG_S, own.t])
    both = FrameBatch.concat([robot, own])
    order = np.argsort(arrival, kind="stable")
    edges = np.searchsorted(arrival[order], np.arange(T0, arrival.max() + 0.02, 0.02))
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b > a:
            live.feed(both.take(np.sort(order[a:b])))
            live.update()
    w = live.window()
    assert len(w) > n - 20  # the grid reached the robot's newest data...
    assert float(w.t[-1]) <= float(robot.t[-1] - T0) + 1e-9  # ...and went no further
    # final rows are never redone: each is as valid as the robot's frames alone make it
    i0 = int(np.searchsorted(batch.t, w.t[0] - 1e-9))
    assert np.array_equal(w["valid"], batch["valid"][i0 : i0 + len(w)])
    assert w["valid"][5:].all()
    assert np.allclose(w["x_m"], batch["x_m"][i0 : i0 + len(w)])  # the robot's own values


def test_own_frames_alone_make_no_rows(profile):
    live = LiveTelemetry(profile, t0_unix=T0)
    live.feed(estop_frames(profile, T0, T0 + 2.0))
    assert live.update() == 0 and len(live.window()) == 0  # no robot: no data, not invalid rows
