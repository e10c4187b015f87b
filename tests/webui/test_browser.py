"""End to end in headless chromium against the real ``jerboa-lab demo`` and ``dashboard --compare``.

What the browser shows is checked in the page; what reached the bus is checked in the session's
MCAP recording (the live source records every frame it sends), which is the ground truth of
"did a CAN frame go out". Screenshots go to artifacts/.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jerboa_lab.webui.server import free_port

from .browser import (
    browser_page,
    button,
    dismiss_notifications,
    field,
    have_browser,
    jerboa_lab,
    mouse_click,
    open_page,
    screenshot,
    text_of,
)

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not have_browser(), reason="needs playwright and /usr/bin/chromium"),
]


def newest_frame(page) -> float:
    return float(text_of(page, r"newest frame: (\d+\.\d+)").split()[-1])


def recorded(path):
    from jerboa_lab.ingest.mcap import read_recording
    from jerboa_lab.model.frames import FrameFlags

    rec = read_recording(path)
    fr = rec.frames
    tx = (fr.flags & FrameFlags.TX) != 0
    return rec, fr, tx


class RobotFaulted(Exception):
    """The simulated robot disarmed itself (lab heartbeat starved on an overloaded machine)."""


def check_not_faulted(page) -> None:
    if re.search(r"Robot: \**FAULT", page.inner_text("body")):
        screenshot(page, "demo-faulted")
        raise RobotFaulted


def k_t_target(profile) -> float:
    """The bound of k_t farthest from its default (the bounds are the stability envelope)."""
    spec = profile.gains["k_t"]
    return spec.max if spec.max - spec.default >= spec.default - spec.min else spec.min


def demo_scenario(tmp_path, profile) -> tuple[Path, dict[str, float]]:
    """Drive the demo; returns its recording and the wall times of the steps."""
    raised = f"{k_t_target(profile):g}"  # the safe bound farthest from the default
    default = f"{profile.gains['k_t'].default:g}"
    rec_path = tmp_path / f"demo-{time.time_ns()}.mcap"
    port = free_port()
    marks: dict[str, float] = {}
    with (
        jerboa_lab(["demo", "--record", str(rec_path), "--duration", "150"], port, tmp_path) as run,
        browser_page() as page,
    ):
        token = run.token()
        started = open_page(page, run.url)
        print(f"E-STOP shown {time.monotonic() - started.t0:.1f} s after goto")
        text_of(page, "does not replace the robot's hardware kill switch")
        assert page.locator("canvas").count() >= 5  # the 3-D scene and the uPlot charts
        # Each chart scrolls with its panel on a compositor layer of its own (the style sheet
        # dashboard.SCROLL_LAYER_STYLE on viser's scroll areas): without it the page redid its
        # layers after every update, 4 ms of its main thread (docs/webui.md, Performance).
        layers = page.evaluate(
            """() => [...document.querySelectorAll('.uplot')].map((u) => {
              const v = u.closest('.mantine-ScrollArea-viewport');
              return v ? getComputedStyle(v).willChange : 'no scroll area';
            })"""
        )
        assert len(layers) >= 4 and set(layers) == {"scroll-position"}, layers
        if "FAULT" in text_of(page, r"Robot: \**(stance|flight|FAULT)"):
            screenshot(page, "demo-faulted")  # it faulted while the page loaded
            raise RobotFaulted
        # The plots advance with the robot's frames. A page starting on a loaded 2-core machine
        # without a GPU can hold its main thread for seconds at a time (docs/webui.md,
        # Performance), hence the long wait; a page that keeps up passes at once.
        t1 = newest_frame(page)
        t2 = t1
        end = time.monotonic() + 120
        while t2 <= t1 and time.monotonic() < end:
            time.sleep(0.5)
            t2 = newest_frame(page)
        if t2 <= t1:
            shot = screenshot(page, "demo-frozen")
            said = [ln for ln in page.inner_text("body").splitlines() if ln.strip()][:40]
            alive = "running" if run.proc.poll() is None else f"exited {run.proc.returncode}"
            raise AssertionError(
                f"no frame newer than {t1} in 120 s (demo {alive}; {shot}); {started.report()}"
                "\nthe page:\n" + "\n".join(said)
            )
        screenshot(page, "demo-01-loaded")

        # Locked without the token: the buttons are disabled and clicking does nothing.
        assert button(page, "Apply k_t").is_disabled()
        assert button(page, "Arm").is_disabled()
        field(page, "k_t exact").fill(raised, force=True)
        button(page, "Apply k_t").click(force=True)
        button(page, "Disarm").click(force=True)
        time.sleep(1.0)
        assert f"in force: {default} m/s^2" in page.inner_text("body")
        field(page, "Token").fill("not-the-token")
        button(page, "Unlock").click()
        text_of(page, "Wrong token")
        assert button(page, "Apply k_t").is_disabled()
        marks["locked_until"] = time.time()

        # Unlock, let the robot settle at the default k_t, then change k_t.
        field(page, "Token").fill(token)
        button(page, "Unlock").click()
        text_of(page, "unlocked")
        time.sleep(6.0)
        check_not_faulted(page)
        field(page, "k_t exact").fill(raised)
        field(page, "k_t exact").press("Enter")
        time.sleep(0.5)
        marks["change"] = time.time()
        button(page, "Apply k_t").click()
        outcome = text_of(page, rf"k_t = {re.escape(raised)}: \*?\*?(applied|no answer|rejected)")
        check_not_faulted(page)  # a robot that disarmed itself rejects (or misses) the change
        assert "rejected" not in outcome
        text_of(page, rf"in force: {re.escape(raised)} m/s\^2")  # the robot's report, even late
        time.sleep(8.0)
        check_not_faulted(page)
        screenshot(page, "demo-02-k_t-raised")

        # E-stop: no token needed (a fresh tab), and the page shows the robot's mode.
        page2 = page.context.browser.new_page(viewport={"width": 1600, "height": 1000})
        open_page(page2, run.url)
        marks["estop"] = time.time()
        mouse_click(page2, button(page2, "E-STOP"))
        text_of(page2, "E-STOPPED")
        time.sleep(2.0)
        screenshot(page2, "demo-03-estopped")
        page2.close()
    return rec_path, marks


@pytest.mark.exclusive
def test_demo_in_browser(tmp_path):
    from jerboa_lab.analysis.strides import analyze
    from jerboa_lab.model.convert import frames_to_telemetry
    from jerboa_lab.model.profile import load_profile

    profile = load_profile()
    for attempt in range(3):  # a starved heartbeat faults the robot: that run proves nothing
        try:
            rec_path, marks = demo_scenario(tmp_path, profile)
            break
        except RobotFaulted:
            if attempt == 2:
                raise
    rec, fr, tx = recorded(rec_path)
    gain_id = profile.frame_id("GainSet")
    estop_id = profile.frame_id("EStop")
    sent_gainset = np.flatnonzero(tx & (fr.arb_id == gain_id))
    assert sent_gainset.size == 1  # the locked attempts sent nothing
    assert fr.t[sent_gainset[0]] > marks["locked_until"]
    value = profile.codec.decode("GainSet", fr.data[sent_gainset])["value"][0]
    assert value == pytest.approx(k_t_target(profile))
    acks = np.flatnonzero(fr.arb_id == profile.frame_id("GainAck"))
    ack = profile.codec.decode("GainAck", fr.data[acks])
    assert ack["status"][0] == 0 and ack["value"][0] == pytest.approx(value)  # applied
    estops = fr.t[tx & (fr.arb_id == estop_id)]
    assert estops.size >= 10 and estops.min() >= marks["estop"] - 0.5
    assert np.all(np.diff(estops) < 0.5)  # repeated (10 Hz) while held

    tel = frames_to_telemetry(fr, profile)
    t0 = tel.meta.t0_unix
    table = analyze(tel, profile, events="robot").table
    table = table[table["valid"].astype(bool)]
    change = marks["change"] - t0
    before = table[(table["t_td"] < change) & (table["t_td"] > change - 6.0)]
    t_estop = float(estops.min()) - t0  # the first EStop frame on the bus
    after = table[(table["t_td"] > change + 3.0) & (table["t_td"] < t_estop)]
    assert len(before) >= 5 and len(after) >= 5
    # a stronger tail pump hops higher: the vertical template's limit cycle radius
    # |x|* = k_t / (2 beta omega^2) - eps changes by dk_t / (2 beta omega^2); the apex moves
    # the same way by at least half of that
    leg = profile.leg
    dk = k_t_target(profile) - profile.gains["k_t"].default
    d_radius = dk / (2 * leg.damping_ratio * leg.omega_radps**2)
    assert abs(d_radius) > 0.002
    d_apex = after["apex_z"].mean() - before["apex_z"].mean()
    assert d_apex * np.sign(dk) > 0.5 * abs(d_radius)
    mode = tel.columns["mode"]
    late = tel.t > t_estop + 0.5
    assert np.all(mode[late & (mode >= 0)] == 4)  # e-stopped, and it stays there


def test_compare_view_renders_two_groups(tmp_path):
    recs = []
    for body in ("point-mass", "vertical"):
        out = tmp_path / f"{body}.mcap"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "jerboa_lab",
                "sim",
                "--body",
                body,
                "--duration",
                "6",
                "-o",
                str(out),
            ],
            check=True,
            capture_output=True,
            timeout=180,
        )
        recs.append(str(out))
    port = free_port()
    with (
        jerboa_lab(["dashboard", "--compare", *recs, "--duration", "120"], port, tmp_path) as run,
        browser_page() as page,
    ):
        page.goto(run.url)
        page.get_by_role("tab", name="Compare").wait_for(timeout=120_000)
        dismiss_notifications(page)  # the WebGL notice covers the floating Compare panel's tabs
        page.get_by_role("tab", name="Compare").click()
        text_of(page, r"2 runs in 2 groups", timeout_s=90)
        body = page.inner_text("body")
        assert re.search(r"\|?\s*point-mass\s*\|?\s*1\s", body) or "point-mass" in body
        rows = [ln for ln in body.splitlines() if ln.startswith(("point-mass", "vertical"))]
        assert {r.split()[0] for r in rows} >= {"point-mass", "vertical"}
        time.sleep(1.0)
        screenshot(page, "compare-two-groups")
