"""A page short of CPU stays current (flow control, webui/pacing.py), in headless chromium.

Chromium's own CPU throttling (4x, the DevTools setting) slows the page's main thread the way a
loaded laptop does. Before the pacer, such a page fell behind by about half a second every second
(11 s behind 20 s after load, 28 s at 50 s: ``bench/page_lag.py``), and every read of the page
waited behind the backlog. Paced, the server sends an update only when the page has drawn all
but the last few, so the page keeps showing frames well under a second old.
"""

from __future__ import annotations

import re
import time

import pytest

from jerboa_lab.webui.server import free_port

from .browser import browser_page, have_browser, jerboa_lab, open_page, screenshot

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not have_browser(), reason="needs playwright and /usr/bin/chromium"),
]

THROTTLE = 4.0  # the page's CPU runs 4x slower than the machine's
BOUND_S = 5.0  # far below the lag it had (27 s and growing at 45 s), far above a frame


def page_lag(page) -> tuple[float, float, int]:
    """(how old the page's newest frame is now, how long the read took, its update number)."""
    t = time.monotonic()
    body = page.evaluate("document.body.innerText")
    read_s = time.monotonic() - t
    m = re.search(r"newest frame: (\d+\.\d+) \(unix s\) · page update (\d+)", body)
    assert m, "the page shows no clock line"
    return time.time() - float(m.group(1)), read_s, int(m.group(2))


@pytest.mark.exclusive  # a real-time demo under a slowed page: not beside the --help demos
def test_a_page_that_loses_cpu_stays_with_the_live_robot(tmp_path):
    """The page loads at full speed and catches up; then its CPU is cut to a quarter. Paced, it
    draws fewer updates and stays current; unpaced, its lag grew by half a second a second.
    (A page that starts short of CPU starts behind by what came while it loaded: docs/webui.md,
    Performance, step 7.)"""
    port = free_port()
    with (
        jerboa_lab(["demo", "--no-record", "--duration", "240"], port, tmp_path) as run,
        browser_page() as page,
    ):
        open_page(page, run.url)
        # the report box is the page's own business: hidden, never a field a person sees
        assert not page.get_by_text("page drawn (automatic)").first.is_visible()
        seen = [page_lag(page)]
        end = time.monotonic() + 120.0
        while seen[-1][0] >= BOUND_S and time.monotonic() < end:
            time.sleep(2.0)
            seen.append(page_lag(page))
        said = [f"{lag:.1f}/{read:.1f} s (update {n})" for lag, read, n in seen]
        assert seen[-1][0] < BOUND_S, "never caught up; age/read of the page: " + ", ".join(said)
        cdp = page.context.new_cdp_session(page)
        cdp.send("Emulation.setCPUThrottlingRate", {"rate": THROTTLE})
        samples = []
        end = time.monotonic() + 40.0
        while time.monotonic() < end:
            time.sleep(2.0)
            samples.append(page_lag(page))
        said = [f"{lag:.1f}/{read:.1f} s (update {n})" for lag, read, n in samples]
        if max(lag for lag, _, _ in samples) >= BOUND_S:
            screenshot(page, "pacing-behind")
        assert max(lag for lag, _, _ in samples) < BOUND_S, "fell behind: " + ", ".join(said)
        assert max(read for _, read, _ in samples) < BOUND_S, said
        updates = [n for _, _, n in samples]
        assert updates[-1] - updates[0] >= 38, said  # and it kept drawing (>= 1 update a second)
