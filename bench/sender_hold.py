"""How long the dashboard holds viser's sender: the share of time an ``atomic()`` block is open.

viser sends nothing to any page while an atomic block on its broadcast buffer is open (its
sender polls every 16 ms and skips while one is). This starts ``jerboa-lab demo`` with that
buffer's ``atomic_start``/``atomic_end`` timed, opens the page in headless chromium (the flags
of the browser tests), and prints the median share of 5-s windows the block was open, after the
page's first 10 s: for the dashboard's batch (``one_batch``) and, as the reference in the same
run, for each whole page update inside ``atomic()`` (the code before it). ``--busy N`` runs N
busy loops beside it.

    python bench/sender_hold.py                 # 40 s a run, one page
    python bench/sender_hold.py --busy 3 --pairs 2
"""

from __future__ import annotations

import argparse
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

WINDOW_S = 5.0


def _instrumented_child() -> int:
    """The demo with the broadcast buffer's atomic blocks timed (``--child`` entry)."""
    from viser.infra import _async_message_buffer as amb

    held = {"t": 0.0, "since": None}
    start, end = amb.AsyncMessageBuffer.atomic_start, amb.AsyncMessageBuffer.atomic_end

    def timed_start(self):  # type: ignore[no-untyped-def]
        if self.persistent_messages and self.atomic_counter == 0:
            held["since"] = time.perf_counter()
        start(self)

    def timed_end(self):  # type: ignore[no-untyped-def]
        end(self)
        if self.persistent_messages and self.atomic_counter == 0 and held["since"] is not None:
            held["t"] += time.perf_counter() - held["since"]
            held["since"] = None

    amb.AsyncMessageBuffer.atomic_start = timed_start
    amb.AsyncMessageBuffer.atomic_end = timed_end

    def report() -> None:
        last_t, last_wall = 0.0, time.perf_counter()
        while True:
            time.sleep(WINDOW_S)
            now, t = time.perf_counter(), held["t"]
            print(f"SENDER HELD {100 * (t - last_t) / (now - last_wall):.1f} %", flush=True)
            last_t, last_wall = t, now

    threading.Thread(target=report, daemon=True).start()
    if os.environ.get("JERBOA_BENCH_PLAIN_ATOMIC") == "1":  # the reference: the old batch
        from jerboa_lab.webui import dashboard

        dashboard.one_batch = lambda srv: srv.atomic()
    from jerboa_lab.cli import main

    return main()


def measure(seconds: float, plain_atomic: bool) -> list[float]:
    """The shares (%) of the windows after the page's first 10 s, with the dashboard's batch
    (``one_batch``) or, ``plain_atomic``, with each whole page update inside ``atomic()``."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from common import start_demo
    from playwright.sync_api import sync_playwright

    from jerboa_lab.webui.headless_browser import CHROMIUM, CHROMIUM_ARGS, stop_process
    from jerboa_lab.webui.server import free_port

    port = free_port()
    os.environ["JERBOA_BENCH_PLAIN_ATOMIC"] = "1" if plain_atomic else "0"
    with tempfile.TemporaryDirectory() as tmp:
        t_demo = time.monotonic()  # the child's windows start about here
        demo = start_demo(
            ["--port", str(port), "--duration", f"{seconds + 30:g}"],
            Path(tmp),
            entry=[str(Path(__file__).resolve()), "--child"],
        )
        try:
            t_open = time.monotonic()
            with sync_playwright() as pw:
                b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
                page = b.new_page(viewport={"width": 1600, "height": 1000})
                page.goto(f"http://127.0.0.1:{port}")
                time.sleep(seconds)
                b.close()
            log = (Path(tmp) / "demo.log").read_text()
        finally:
            stop_process(demo)
    shares = [float(v) for v in re.findall(r"SENDER HELD ([\d.]+) %", log)]
    skip = math.ceil((t_open - t_demo + 10.0) / WINDOW_S)  # windows before the page's 10th s
    return shares[skip:] or shares


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=40.0, help="page open this long (s)")
    ap.add_argument("--busy", type=int, default=0, help="busy loops beside it")
    ap.add_argument("--pairs", type=int, default=1, help="ours/reference runs, alternating")
    args = ap.parse_args()
    busy = [subprocess.Popen(["bash", "-c", "while :; do :; done"]) for _ in range(args.busy)]
    try:
        for _ in range(args.pairs):
            for plain in (False, True):
                shares = measure(args.seconds, plain)
                name = "whole update in atomic() (reference)" if plain else "one_batch (ours)"
                print(
                    f"{name:38s} sender held {statistics.median(shares):5.1f} % "
                    f"(median of {len(shares)} windows: {' '.join(f'{v:.0f}' for v in shares)})",
                    flush=True,
                )
    finally:
        for p in busy:
            p.kill()


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        sys.argv = [sys.argv[0], *sys.argv[2:]]
        sys.exit(_instrumented_child())
    main()
