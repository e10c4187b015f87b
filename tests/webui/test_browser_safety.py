"""The control panel's safety in headless chromium, typed and clicked as a user would.

An in-process dashboard over a replayed simulator run, with the control path on a fake robot
bus that records every frame sent (the ground truth of "did a CAN frame go out"):

- a gain box keeps exactly what was typed; 50 (above the bound), -3 (below), empty, "nan" and
  "inf" are refused with the reason beside the box, and no GainSet goes out (a browser number
  input would have clamped 50 to the bound and sent that); a valid value is sent exactly;
- the E-STOP stays inside the window however the panel is scrolled, at 800x600 and 1280x720,
  and a click on it (no token) latches the e-stop; the alarm banner then shows over every tab,
  and the buttons that cannot succeed while latched are disabled;
- the Health tab's per-ID accounting is a real table, with no negative "last seen" and no
  drop count for the lab's own, intentionally paused, heartbeat.
"""

from __future__ import annotations

import re
import time

import pytest

from .browser import browser_page, button, field, have_browser, screenshot, wait_text, wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not have_browser(), reason="needs playwright and /usr/bin/chromium"),
]

TOKEN = "browser-safety-token"


class FeedWithStats:
    """A replay with a live source's bus statistics: the Boom lost 3 frames; the lab
    heartbeat's counter resumed after a pause (the accounting counts 256 'drops'), and its last
    frame is stamped 15 ms after the snapshot's clock."""

    def __init__(self, inner, profile) -> None:
        self.inner = inner
        self.profile = profile

    def telemetry_window(self, seconds=None):
        return self.inner.telemetry_window(seconds)

    def stats(self):
        from jerboa_lab.ingest.accounting import BusStats, IdStats

        now = time.time()
        boom, hb = self.profile.frame_id("Boom"), self.profile.frame_id("LabHeartbeat")
        return BusStats(
            frames_per_s=4500.0,
            per_id={
                boom: IdStats(boom, "Boom", last_t=now - 0.009, dropped=3),
                hb: IdStats(hb, "LabHeartbeat", last_t=now + 0.015, dropped=256),
            },
        )


@pytest.fixture(scope="module")
def lab():
    from jerboa_lab.cli.simbridge import run_simulation
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.compare import SimRequest
    from jerboa_lab.webui.control import ControlPath
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.replay import ReplayFeed
    from jerboa_lab.webui.server import free_port, open_server

    from .fakes import FakeRobotBus

    profile = load_profile()
    tel = run_simulation(SimRequest(body="point-mass", n_strides=80), profile)
    # slow motion, ~6 min of replay: the page must not run out of data on a loaded machine
    feed = FeedWithStats(ReplayFeed(tel, speed=0.05), profile)
    web = open_server(port=free_port(), token=TOKEN)
    bus = FakeRobotBus(profile)
    ctl = ControlPath(bus, profile, web.token).start()
    holder: list = []
    app = LabApp(web, profile, ctl, status=lambda: holder[0].status() if holder else (None, None))
    # 5 page updates a second, not 25: this is about the controls, and a CPU-starved browser
    # (software WebGL on two busy cores) then keeps up
    dash = Dashboard(app, feed, profile, overlay=None, rate_hz=5.0).start()
    holder.append(dash)
    try:
        yield profile, web, bus, ctl
    finally:
        dash.stop()
        app.stop()
        ctl.close()
        web.stop()


def open_page(page, web) -> None:
    # a page starved of CPU (software WebGL, 2 loaded cores) may stall for seconds at a time
    page.set_default_timeout(120_000)
    page.goto(f"http://127.0.0.1:{web.port}")
    button(page, "E-STOP").wait_for()
    wait_text(page, r"Robot: (stance|flight)")


def check_line(page, name: str) -> str:
    """The verdict line beside a gain's entry."""
    box = field(page, f"{name} exact")
    return box.locator("xpath=following::div[contains(@class,'gain-check')][1]").inner_text()


def test_typed_gains_are_kept_and_refused_values_send_nothing(lab):
    profile, web, bus, ctl = lab
    spec = profile.gains["k_t"]
    with browser_page(1280, 900) as page:
        open_page(page, web)
        field(page, "Token").fill(TOKEN)
        button(page, "Unlock").click()
        wait_text(page, "unlocked")
        wait_until(lambda: button(page, "Apply k_t").is_enabled(), what="Apply enabled", page=page)
        # the slider shows the range: its two ends are marked with the bounds
        marks = page.locator("[class*='Slider-markLabel']").all_inner_texts()
        assert f"{spec.min:g}" in marks and f"{spec.max:g}" in marks
        # ...and has no number box of its own (viser's clamps what is typed into it)
        label = re.compile(rf"^k_t \[{re.escape(spec.unit)}\]$")
        slider_row = page.locator("label", has_text=label).first.locator("xpath=../../..")
        assert slider_row.locator("input:visible").count() == 0
        box = field(page, "k_t exact")
        above = f"{spec.max + 38:g}"  # 50 with the bounds of the issue (0..12)
        below = f"{spec.min - 3 - spec.max:g}"
        reasons = {
            above: f"outside [{spec.min:g}, {spec.max:g}]",
            below: f"outside [{spec.min:g}, {spec.max:g}]",
            "": "is not a number",
            "nan": "is not finite",
            "inf": "is not finite",
        }
        for typed, why in reasons.items():
            box.fill(typed)
            wait_until(
                lambda why=why: (
                    "not sent" in check_line(page, "k_t") and why in check_line(page, "k_t")
                ),
                what=f"verdict on {typed!r}",
                page=page,
            )
            assert box.input_value() == typed  # the box keeps exactly what was typed
            button(page, "Apply k_t").click()
            shown = re.escape(typed or "(empty)")
            msg = wait_text(page, rf"k_t = {shown}: refused, nothing sent — [^\n]*")
            assert why in msg
            assert box.input_value() == typed
        assert bus.count("GainSet") == 0  # nothing reached the robot
        assert "k_t" not in ctl.confirmed_gains()
        screenshot(page, "safety-01-refused")

        # positive control: a value inside the bounds is sent, exactly as typed
        good = f"{spec.min + 0.25 * (spec.max - spec.min):g}"
        box.fill(good)
        wait_until(lambda: "Apply sends" in check_line(page, "k_t"), what="verdict", page=page)
        button(page, "Apply k_t").click()
        wait_text(page, rf"k_t = {re.escape(good)}: applied")
        sent = [s for _, n, s in bus.sent if n == "GainSet"]
        assert len(sent) == 1 and sent[0]["value"] == float(good)

        # while the e-stop is latched only Release (and the E-STOP) can succeed
        button(page, "E-STOP").click()
        wait_until(lambda: button(page, "Release e-stop").is_enabled(), what="Release", page=page)
        assert button(page, "Apply k_t").is_disabled() and button(page, "Arm").is_disabled()
        button(page, "Release e-stop").click()
        wait_until(lambda: button(page, "Apply k_t").is_enabled(), what="Apply again", page=page)
        assert button(page, "Release e-stop").is_disabled() and not ctl.estop_latched


@pytest.mark.parametrize("size", [(800, 600), (1280, 720)], ids=["800x600", "1280x720"])
def test_estop_stays_on_screen_and_works_without_the_token(lab, size):
    from jerboa_lab.webui.control import Caller

    profile, web, bus, ctl = lab
    w, h = size
    n_before = bus.count("EStop")
    try:
        with browser_page(w, h) as page:
            open_page(page, web)
            estop = button(page, "E-STOP")
            # scroll the control panel (and the page) as far as they go
            for x in (w - 60, 60):
                page.mouse.move(x, h // 2)
                page.mouse.wheel(0, 20_000)
            page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
            wait_until(lambda: estop.bounding_box() is not None, what="E-STOP laid out", page=page)
            box = estop.bounding_box()
            assert box["x"] >= 0 and box["y"] >= 0
            assert box["x"] + box["width"] <= w and box["y"] + box["height"] <= h
            # nothing covers it: the topmost element at its centre is the button
            cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            on_top = page.evaluate(
                "([x, y]) => !!document.elementFromPoint(x, y).closest('button')"
                "  && document.elementFromPoint(x, y).closest('button').innerText.trim()",
                [cx, cy],
            )
            assert on_top == "E-STOP"
            screenshot(page, f"safety-estop-{w}x{h}")
            estop.click()  # a real click at its place on screen; this tab has no token
            wait_until(lambda: bus.count("EStop") > n_before, what="EStop sent", page=page)
            assert ctl.estop_latched
            # the banner shows it, over every tab
            banner = page.locator("#jerboa-alarm")
            for tab in ("Health", "Template", "Live"):
                page.get_by_role("tab", name=tab).click()
                wait_until(
                    lambda: "E-STOP latched" in banner.inner_text(), what="banner", page=page
                )
                b = banner.bounding_box()
                assert b is not None and b["y"] >= 0 and b["y"] + b["height"] <= h
    finally:
        ctl.release_estop(Caller.local(TOKEN))


def test_health_table_is_a_table(lab):
    profile, web, bus, ctl = lab
    with browser_page(1280, 900) as page:
        open_page(page, web)
        page.get_by_role("tab", name="Health").click()
        table = page.locator("table", has_text="0x100")
        table.wait_for()
        header = [c.strip() for c in table.locator("th").all_inner_texts()]
        assert header == ["ID", "message", "drops", "last seen"]
        rows = {
            cells[1]: cells
            for cells in (
                [c.strip() for c in r.locator("td").all_inner_texts()]
                for r in table.locator("tbody tr").all()
            )
        }
        assert rows["Boom"][2] == "3"
        assert rows["LabHeartbeat"][2].startswith("—")  # paused on purpose: not 256 drops
        for cells in rows.values():
            assert re.fullmatch(r"\d+ (ms|s)|never", cells[3]), cells  # never negative
        assert "| 0x" not in page.inner_text("body")  # no raw markdown left
        screenshot(page, "safety-health-table")
