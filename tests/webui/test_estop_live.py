"""After an E-STOP in the demo the robot lying on the ground is still drawn and charted.

Regression: the demo's page showed "Robot: no data" and empty charts after the E-STOP. The
simulated robot, on a machine too busy for real time, stamped its frames ever further behind
the wall clock while the lab's own frames (the 10 Hz EStop, the heartbeat) carried the host's
clock; those pushed the live grid past the robot's data and every row was finalised invalid
(``LiveTelemetry`` now follows received frames only), and the E-STOP reached the firmware as
late as the robot lagged (the robot now skips ahead past ``MAX_LAG_S``). Here the robot is
made slower than real time on purpose; the demo's pieces are the real ones (virtual CAN bus,
live source, dashboard session with its control path), without a browser.
"""

from __future__ import annotations

import os
import time
import xml.etree.ElementTree as ET

import numpy as np

from jerboa_lab.model.frames import Mode


def wait_until(cond, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def test_estop_on_a_lagging_robot_leaves_it_drawn_and_charted(profile):
    from jerboa_lab.ingest.livebus import LiveBusSource
    from jerboa_lab.sim2d.robot import SimulatedRobot
    from jerboa_lab.webui.control import Caller
    from jerboa_lab.webui.dashboard import PLOTS
    from jerboa_lab.webui.server import free_port
    from jerboa_lab.webui.session import DashboardSession

    channel = f"virtual:jerboa-estop-test-{os.getpid()}"
    src = LiveBusSource(channel, profile, record_path=None).start()
    session = robot = None
    try:
        session = DashboardSession(profile, src, control_bus=src, port=free_port()).start()
        robot = SimulatedRobot(profile, "point-mass", channel, armed=True)
        tick, period = robot.loop.tick, robot.dt

        def slow_tick():  # a machine too busy for real time: each tick costs 1.5 periods
            out = tick()
            time.sleep(1.5 * period)
            return out

        robot.loop.tick = slow_tick
        robot.start()
        session.arm_locally()
        dash = session.dashboard
        wait_until(lambda: dash.status()[0] in (Mode.STANCE, Mode.FLIGHT), 30.0, "hopping")
        session.control.estop(Caller.local(session.web.token))
        wait_until(lambda: dash.status()[0] == Mode.ESTOPPED, 30.0, "the robot e-stopped")
        # three more seconds of simulated time (not of telemetry time, which includes the
        # skips): the robot has fallen and lies still
        t_sim = robot.loop.t
        wait_until(lambda: robot.loop.t > t_sim + 3.0, 60.0, "the robot to come to rest")
        time.sleep(0.3)  # (its newest frames on their way through the live source)
        dash.update()
        # the robot's data, with gaps where the too-slow robot skipped ahead (no empty window)
        tel = src.telemetry_window(1.0)
        ok = tel["valid"]
        mode = tel["mode"][tel["mode"] >= 0]  # (-1: ControllerState not bracketed there)
        assert ok.sum() > 50 and mode.size > 50 and np.all(mode == Mode.ESTOPPED)
        z = tel["z_m"][ok]
        assert np.ptp(z) < 0.01 and z.min() > -0.05  # lying still on the ground
        # charted: the height chart holds that height, and its newest point is the newest row
        d = dash.plots["height"].data
        x, zc = d[0], d[1]
        assert len(PLOTS["height"][1]) == 1 and np.isfinite(zc[x > -1.0]).sum() > 20
        assert np.nanmax(np.abs(zc[x > -1.0] - z[-1])) < 0.01
        # drawn: the robot (its leg from the hip) with the E-STOPPED label, and the banner
        root = ET.fromstring(dash.robot_html.content)
        assert root.find(".//*[@id='leg']") is not None
        assert root.find(".//*[@id='phase']").text == "E-STOPPED"
        assert "STALE" not in dash.stale_md.content
        assert any("E-STOP" in line for line in dash.alarm_lines)
    finally:
        if session is not None:
            session.stop()
        src.stop()
        if robot is not None:
            robot.stop()
