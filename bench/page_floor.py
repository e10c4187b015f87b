"""The floor under the dashboard's frame-to-browser latency: viser and chromium alone.

A bare viser page (the dashboard's server settings, ``open_server``) with the dashboard's clock
line and ``--charts`` uPlot charts of ``--points`` points and two series each, updated at the
dashboard's page rate in one batch (``webui/server.one_batch``). T on the clock line is the moment
the batch is built, so the figure is the path from the server's batch to the rendered browser
frame, measured as ``bench/bench_webui.py`` measures it (its page observer; the same headless
chromium). ``--demo`` runs ``jerboa-lab demo`` beside it (its dashboard serving no page): the
robot, the ingest and the recorder load the same 2 cores as in the benchmark of the real page.

What the real page adds to this floor is the dashboard's own cost: its data path (the sample's
age when the batch is built) and its heavier page.

    python bench/page_floor.py                       # clock line and 4 charts, 3 windows of 8 s
    python bench/page_floor.py --charts 0            # the clock line alone
    python bench/page_floor.py --demo                # with the demo's load beside it
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_webui import OBSERVER, VIEW, _window  # noqa: E402
from common import start_demo  # noqa: E402

from jerboa_lab.webui import views  # noqa: E402
from jerboa_lab.webui.dashboard import _clock_html  # noqa: E402
from jerboa_lab.webui.headless_browser import CHROMIUM, CHROMIUM_ARGS, stop_process  # noqa: E402
from jerboa_lab.webui.pacing import PAGE_RATE_HZ  # noqa: E402
from jerboa_lab.webui.server import free_port, one_batch, open_server  # noqa: E402


def _serve(charts: int, points: int, rate_hz: float, stop: threading.Event) -> Any:
    web = open_server(port=free_port())
    srv = web.viser
    clock = srv.gui.add_html(_clock_html("..."))
    x = np.linspace(-5.0, 0.0, points)
    series = (
        {"label": "t"},
        {"label": "a", "stroke": "#1f77b4"},
        {"label": "b", "stroke": "#d62728"},
    )
    plots = [
        srv.gui.add_uplot(data=(x, np.sin(x), np.cos(x)), series=series, aspect=2.4)
        for _ in range(charts)
    ]

    def loop() -> None:
        n, due = 0, time.monotonic()
        while not stop.is_set():
            n += 1
            now = time.time()
            with one_batch(srv):
                for p in plots:
                    ph = 20.0 * (x + now)
                    p.data = (x, np.sin(ph), np.cos(ph))
                age_ms = 1000.0 * (time.time() - now)
                clock.content = _clock_html(views.clock_text(now, now, n, age_ms), n)
            srv.flush()
            due += 1.0 / rate_hz
            stop.wait(max(0.0, due - time.monotonic()))

    threading.Thread(target=loop, name="floor-updates", daemon=True).start()
    return web


def run(charts: int, points: int, repeats: int, seconds: float, demo: bool) -> list[dict]:
    from playwright.sync_api import sync_playwright

    stop = threading.Event()
    proc = None
    if demo:
        tmp = Path(tempfile.mkdtemp(prefix="page-floor-"))
        args = ["--port", str(free_port()), "--no-record", "--duration", "600"]
        proc = start_demo(args, tmp)
    web = _serve(charts, points, PAGE_RATE_HZ, stop)
    wins = []
    try:
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = b.new_page(viewport={"width": VIEW[0], "height": VIEW[1]})
            page.goto(f"http://127.0.0.1:{web.port}")
            page.get_by_text("newest frame:").first.wait_for(timeout=60_000)
            time.sleep(8.0)  # the page's start
            page.evaluate(OBSERVER)
            for _ in range(repeats):
                page.evaluate("() => { window.__marks = []; }")
                w0 = time.monotonic()
                time.sleep(seconds)
                w1 = time.monotonic()
                wins.append(_window(page.evaluate("() => window.__marks"), 0.0, 0.0, w0, w1))
            b.close()
    finally:
        stop.set()
        web.viser.stop()
        if proc is not None:
            stop_process(proc)
    return wins


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--charts", type=int, default=4, help="uPlot charts on the page (default 4)")
    ap.add_argument("--points", type=int, default=440, help="points per series (default 440)")
    ap.add_argument("--repeats", type=int, default=3, help="windows (default 3)")
    ap.add_argument("--seconds", type=float, default=8.0, help="length of a window (default 8)")
    ap.add_argument("--demo", action="store_true", help="jerboa-lab demo running beside it")
    a = ap.parse_args()
    wins = run(a.charts, a.points, a.repeats, a.seconds, a.demo)

    def med(k: str) -> float:
        return statistics.median(w[k] for w in wins)

    spread = ", ".join(f"{w['p95']:.0f}" for w in wins)
    print(
        f"page floor ({a.charts} charts of {a.points} points{', demo beside it' if a.demo else ''}):"
        f" {med('rate'):.1f} updates/s rendered, frame-to-browser p50 {med('p50'):.0f} ms,"
        f" p95 {med('p95'):.0f} ms (windows: {spread}), to the DOM change p95"
        f" {med('dom_p95'):.0f} ms"
    )


if __name__ == "__main__":
    main()
