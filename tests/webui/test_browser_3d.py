"""The 3-D view's switch in headless chromium, clicked as a user would.

viser renders its WebGL view once a second whether or not anything changed, and a browser without a
GPU reads each of those frames back (docs/webui.md, Performance), so the dashboard starts with the
3-D view off. Off, the page's WebGL canvas is one hidden pixel (its drawing buffer too: the frames
viser still draws cost nothing) while the charts go on updating (a hidden view must not hold up the
GUI's messages, which viser applies in its render loop); the "3-D view" checkbox turns it on (a
full-size canvas that renders frames, and the Refresh button enabled) and off again.
"""

from __future__ import annotations

import pytest

from jerboa_lab.webui.headless_browser import GL_COUNTER

from .browser import button, field, have_browser, screenshot, wait_until
from .test_browser_timeline import drawn_t, live_like_page

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(not have_browser(), reason="needs playwright and /usr/bin/chromium"),
]

CANVAS = """() => {
  const c = document.querySelector('canvas[data-engine]');
  if (!c) return null;
  const r = c.getBoundingClientRect();
  return [r.width, r.height, c.width, c.height];
}"""


HIDDEN = """() => getComputedStyle(document.querySelector('canvas[data-engine]')).visibility"""


def gl_frames(page) -> int:
    return int(page.evaluate("() => window.__gl"))


def test_3d_view_starts_off_and_its_checkbox_turns_it_on_and_off(profile, tmp_path):
    with live_like_page(profile, tmp_path, speed=1.0, init_script=GL_COUNTER) as (dash, _, page):
        # Off: one hidden pixel, drawing buffer included, and the charts still advance.
        assert page.evaluate(CANVAS) == [1, 1, 1, 1]
        assert page.evaluate(HIDDEN) == "hidden"
        t0 = drawn_t(page)  # (the replay loops: "advancing" is "drawn at another time")
        wait_until(lambda: drawn_t(page) != t0, what="the charts advancing", page=page)
        assert button(page, "Refresh 3-D view").is_disabled()
        screenshot(page, "3d-01-off")

        n0 = gl_frames(page)
        field(page, "3-D view").check()
        wait_until(lambda: page.evaluate(CANVAS)[2] > 300, what="a full-size view", page=page)
        assert page.evaluate(HIDDEN) == "visible"
        wait_until(lambda: gl_frames(page) > n0, what="a 3-D frame", page=page)
        assert dash.show_3d
        wait_until(lambda: not button(page, "Refresh 3-D view").is_disabled(), page=page)
        t1 = drawn_t(page)
        wait_until(lambda: drawn_t(page) != t1, what="the charts advancing", page=page)
        screenshot(page, "3d-02-on")

        field(page, "3-D view").uncheck()
        wait_until(lambda: page.evaluate(CANVAS) == [1, 1, 1, 1], what="hidden", page=page)
        assert not dash.show_3d
        assert button(page, "Refresh 3-D view").is_disabled()
