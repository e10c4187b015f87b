"""How far behind the live robot a page short of CPU falls, paced (webui/pacing.py) and not.

Starts ``jerboa-lab demo`` on a free port, opens its page in headless chromium with the page's
CPU throttled (``--throttle``, the DevTools setting: 4 = four times slower), and every
``--every`` seconds reads the page's clock line: how old its newest frame is now (the lag), how
long that read took (a page behind its backlog answers late), which page update it shows, and
the websocket bytes received. ``--no-pacing`` runs the demo with the pacer switched off (an
instrumented entry point: its pages are never waited for), the way the dashboard was before.

    python bench/page_lag.py                         # paced, 4x throttle, 90 s
    python bench/page_lag.py --no-pacing             # the same, unpaced
    python bench/page_lag.py --throttle 8 --busy 2   # slower page, both cores busy as well
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import busy_loops, start_demo  # noqa: E402

from jerboa_lab.webui.headless_browser import CHROMIUM, CHROMIUM_ARGS, stop_process  # noqa: E402
from jerboa_lab.webui.server import free_port  # noqa: E402

CLOCK = re.compile(r"newest frame: (\d+\.\d+) \(unix s\) · page update (\d+)")


def _unpaced_child() -> int:
    """The demo with no page ever waited for (``--child`` entry)."""
    from jerboa_lab.cli import main as cli_main
    from jerboa_lab.webui import pacing

    pacing.PagePacer.holding = lambda self: []  # type: ignore[method-assign]
    pacing.PagePacer.wait = lambda self, timeout_s: True  # type: ignore[method-assign]
    return cli_main(sys.argv[1:])


def run(throttle: float, seconds: float, every: float, busy: int, paced: bool) -> None:
    from playwright.sync_api import sync_playwright

    port = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="page-lag-"))
    args = ["--port", str(port), "--no-record", "--duration", str(seconds + 60)]
    entry = None if paced else [str(Path(__file__).resolve()), "--child"]
    proc = start_demo(args, tmp, entry=entry)
    received = {"bytes": 0}

    def on_ws(ws) -> None:  # type: ignore[no-untyped-def]
        ws.on("framereceived", lambda p: received.__setitem__("bytes", received["bytes"] + len(p)))

    print(f"pacing {'on' if paced else 'off'}, page CPU throttled {throttle:g}x, busy loops {busy}")
    print("  t (s)   lag (s)   read (s)   update   MB received")
    try:
        with busy_loops(busy), sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = b.new_page(viewport={"width": 1600, "height": 1000})
            if throttle > 1:
                cdp = page.context.new_cdp_session(page)
                cdp.send("Emulation.setCPUThrottlingRate", {"rate": throttle})
            page.on("websocket", on_ws)
            t0 = time.monotonic()
            page.goto(f"http://127.0.0.1:{port}")
            while time.monotonic() - t0 < seconds:
                time.sleep(every)
                t = time.monotonic()
                m = CLOCK.search(page.evaluate("document.body.innerText"))
                read = time.monotonic() - t
                lag = f"{time.time() - float(m.group(1)):9.2f}" if m else "        —"
                n = m.group(2) if m else "—"
                mb = received["bytes"] / 1e6
                print(f"{t - t0:7.1f} {lag} {read:10.2f} {n:>8} {mb:13.1f}", flush=True)
            b.close()
    finally:
        stop_process(proc)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--throttle", type=float, default=4.0, help="page CPU slowdown (default 4)")
    ap.add_argument("--seconds", type=float, default=90.0, help="how long (default 90)")
    ap.add_argument("--every", type=float, default=5.0, help="read period, s (default 5)")
    ap.add_argument("--busy", type=int, default=0, help="busy loops beside it (default 0)")
    ap.add_argument("--no-pacing", action="store_true", help="the dashboard without its pacer")
    a = ap.parse_args()
    run(a.throttle, a.seconds, a.every, a.busy, paced=not a.no_pacing)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        sys.argv = [sys.argv[0], *sys.argv[2:]]
        sys.exit(_unpaced_child())
    main()
