"""Flow control between the dashboard and its pages: page updates go no faster than pages draw.

viser sends each message as soon as it is queued, and its page queues every batch it has not
drawn yet. A page short of CPU (a loaded laptop; a 2-core machine that also runs the robot and
its simulator) then falls further behind every second. Measured with ``bench/page_lag.py`` at
4x CPU throttling, before this module: 11 s behind 20 s after load, 28 s at 50 s, 98 s at 200 s.
Meanwhile its clock line still said "12 ms old when sent", and every click and every read of the
page waited behind the backlog.

So each page reports the newest update it has drawn. A script that viser runs in the page
(:data:`PAGE_SCRIPT`) reads the update number off the clock line (``data-update``) and types it
into a hidden per-page text box (``REPORT_LABEL``) in a panel of its own, never within 150 ms
of a person's input (viser's page would drop one or the other). viser's page sends such a change at most every
50 ms. The dashboard sends update *k* only when every reporting page has drawn update
*k - in_flight* or newer, so a page is never more than ``in_flight`` updates behind.

Three kinds of page are not waited for:
- one that never reported: no script, or a Python client in a test;
- one that says it is hidden: a background tab draws nothing, and its timers run once a second;
- one that has said nothing for ``stall_s`` while an update it has not drawn is ``stall_s`` old:
  a hung tab, a sleeping laptop. It is waited for again once it reports. A page that is slow
  but drawing reports as it goes, so it is waited for however far behind it started (a page
  that loads on a starved machine starts behind: what was sent before its first report).
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

PAGE_RATE_HZ = 32.0
"""Page updates a second by default (``--page-rate``). The page draws about 30 of them: an
update that comes within a frame of the one before is drawn with it (docs/webui.md, Performance,
step 3)."""
PAGE_RATE_RANGE = (1.0, 60.0)
"""The page rates a user may choose: one a second to one a frame at 60 Hz."""

REPORT_LABEL = "page drawn (automatic)"

# Runs once per page (window.jerboaPacer guards a reconnect). Every 20 ms: find the report box by
# its label and hide its panel (a floating window of its own), and read the clock line's update
# number. If it changed, or the tab was hidden or shown, or 250 ms passed (a report can be lost,
# below), set the box the way typing does (the native value setter, then an input event, which
# React's onChange hears), with a serial number so that each report is a change.
#
# A person's input comes first. viser's page sends every input of a panel through one sender
# that keeps only the newest message of each 50 ms (and ends that window with a timer, which a
# busy page runs late): in the panel a person types in, a report could replace a keystroke, or
# open a window in which the typed token and the click on Unlock meet and the token is lost. So
# the box has a panel, and a sender, of its own (a per-page floating panel the script hides),
# and no report goes out within QUIET_MS of a person's keyboard, pointer or input event.
PAGE_SCRIPT = """
(() => {
  if (window.jerboaPacer) return;
  const LABEL = %(label)s;
  const QUIET_MS = 150, AGAIN_MS = 250;
  const setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
  let box = null, said = null, saidAt = -1e9, serial = 0, touched = -1e9, own = false;
  const person = (e) => {
    if (own || (e.type === "pointermove" && !e.buttons)) return;
    touched = performance.now();
  };
  for (const type of ["keydown", "keyup", "input", "change", "paste", "pointerdown",
                      "pointermove", "pointerup", "click", "wheel"]) {
    document.addEventListener(type, person, true);
  }
  let shell = null;
  const find = () => {
    for (const l of document.querySelectorAll("label")) {
      if (l.textContent.trim() !== LABEL) continue;
      const row = l.parentElement && l.parentElement.parentElement
        && l.parentElement.parentElement.parentElement;
      if (!row) return null;
      shell = l.closest("[data-floating-window]") || row;
      return row.querySelector("input");
    }
    return null;
  };
  const tick = () => {
    if (!box || !box.isConnected) { box = find(); said = null; }
    if (shell && shell.style.display !== "none") shell.style.display = "none";
    const clock = document.getElementById("jerboa-clock");
    if (!box || !clock || clock.dataset.update === undefined) return;
    const now = performance.now();
    if (now - touched < QUIET_MS) return;
    const v = clock.dataset.update + (document.hidden ? " hidden" : "");
    if (v === said && now - saidAt < AGAIN_MS) return;
    said = v; saidAt = now; serial += 1;
    own = true;
    try {
      setter.call(box, v + " #" + serial);
      box.dispatchEvent(new Event("input", { bubbles: true }));
    } finally { own = false; }
  };
  window.jerboaPacer = setInterval(tick, 20);
  document.addEventListener("visibilitychange", tick);
})();
"""


def page_script() -> str:
    """The page's script, with the report box's label filled in."""
    import json

    return PAGE_SCRIPT % {"label": json.dumps(REPORT_LABEL)}


def parse_report(text: str) -> tuple[int, bool] | None:
    """``"12 #5"`` -> (12, False); ``"12 hidden #6"`` -> (12, True) (``#k``: the report's serial
    number, optional); anything else -> None."""
    parts = text.split()
    if parts and parts[-1].startswith("#") and parts[-1][1:].isdigit():
        parts = parts[:-1]
    if not parts or len(parts) > 2 or (len(parts) == 2 and parts[1] != "hidden"):
        return None
    try:
        n = int(parts[0])
    except ValueError:
        return None
    return (n, len(parts) == 2) if n >= 0 else None


@dataclass
class PageState:
    drawn: int  # the newest update the page says it drew
    hidden: bool
    heard: float  # the pacer's clock when the page last drew something new (or hid, or showed)


class PagePacer:
    """Which pages hold the next update back, and a wait for them (thread-safe)."""

    def __init__(
        self,
        *,
        in_flight: int = 3,
        stall_s: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if in_flight < 1 or not stall_s > 0:
            raise ValueError("in_flight must be >= 1 and stall_s > 0")
        self.in_flight = in_flight
        self.stall_s = stall_s
        self._clock = clock
        self._pages: dict[int, PageState] = {}
        self._sent = 0  # the newest update number sent
        self._sent_at: collections.OrderedDict[int, float] = collections.OrderedDict()
        self._cond = threading.Condition()
        self.held = 0  # page updates given up while a page was behind (benchmarks read it)

    def report(self, page: int, text: str) -> bool:
        """A page's report (the text of its box); False, and ignored, if it is not one."""
        parsed = parse_report(text)
        if parsed is None:
            return False
        drawn, hidden = parsed
        with self._cond:
            old = self._pages.get(page)
            if old is None or drawn > old.drawn or hidden != old.hidden:
                self._pages[page] = PageState(drawn, hidden, heard=self._clock())
            # else the same number again (the page repeats itself every 250 ms, or a report
            # went backwards): no progress, so its stall clock runs on
            self._cond.notify_all()
        return True

    def forget(self, page: int) -> None:
        """The page closed."""
        with self._cond:
            self._pages.pop(page, None)
            self._cond.notify_all()

    def sent(self, update: int) -> None:
        """Update number ``update`` went to the pages."""
        with self._cond:
            self._sent = update
            self._sent_at[update] = self._clock()
            while len(self._sent_at) > 4096:
                self._sent_at.popitem(last=False)

    def holding(self) -> list[int]:
        """The pages the next update waits for (empty: send it)."""
        with self._cond:
            return self._holding()

    def _holding(self) -> list[int]:
        now = self._clock()
        out = []
        for page, s in self._pages.items():
            if s.hidden or self._sent - s.drawn < self.in_flight:
                continue
            first_undrawn = self._sent_at.get(s.drawn + 1, -math.inf)
            if now - max(s.heard, first_undrawn) > self.stall_s:
                continue  # stalled: not waited for until it reports again
            out.append(page)
        return out

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for no page to hold the next update; True if none does."""
        end = self._clock() + timeout_s
        with self._cond:
            while self._holding():
                left = end - self._clock()
                if left <= 0:
                    return False
                # woken by a report; re-checked at least every 50 ms, as a stall comes by time
                self._cond.wait(min(left, 0.05))
            return True

    def pages(self) -> dict[int, PageState]:
        with self._cond:
            return dict(self._pages)
