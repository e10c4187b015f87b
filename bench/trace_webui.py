"""Where the dashboard page's main thread goes: a Chrome trace of the demo page, summed by event.

Starts ``jerboa-lab demo`` on a free port, opens the page in headless chromium (the flags of the
browser tests), waits ``--after`` seconds, records a trace (``devtools.timeline``, ``blink``,
``gpu``, ``cc``) for ``--seconds`` and prints the renderer main thread's time per event name,
largest first: ``GLES2::ReadPixels`` (the 3-D view read back), ``HandlePostMessage`` (viser's
batches from its websocket worker), ``CanvasRenderingContext2D::FinalizeFrame`` (the charts),
``Commit``, layout and style. The numbers are totals of nested events (a ``RunTask`` contains
the rest), so compare a name with itself across runs, e.g. with and without ``--3d-view``.

    python bench/trace_webui.py                  # the default page, 20 s, 30 s after load
    python bench/trace_webui.py --3d-view        # with the 3-D view shown
    python bench/trace_webui.py --json trace.json --top 40
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import start_demo  # noqa: E402

from jerboa_lab.webui.headless_browser import CHROMIUM, CHROMIUM_ARGS, stop_process  # noqa: E402
from jerboa_lab.webui.server import free_port  # noqa: E402

CATEGORIES = ["devtools.timeline", "disabled-by-default-devtools.timeline", "blink", "gpu", "cc"]


def main_thread_totals(trace_path: Path) -> tuple[collections.Counter, collections.Counter]:
    """(microseconds, count) per event name on the renderer's main thread(s)."""
    doc = json.loads(trace_path.read_text())
    events = doc["traceEvents"] if isinstance(doc, dict) else doc
    main = {
        (e["pid"], e["tid"])
        for e in events
        if e.get("ph") == "M"
        and e.get("name") == "thread_name"
        and e["args"].get("name") == "CrRendererMain"
    }
    total: collections.Counter = collections.Counter()
    count: collections.Counter = collections.Counter()
    for e in events:
        if e.get("ph") == "X" and "dur" in e and (e.get("pid"), e.get("tid")) in main:
            total[e["name"]] += e["dur"]
            count[e["name"]] += 1
    return total, count


def run(seconds: float, after: float, view_3d: bool, out: Path) -> None:
    from playwright.sync_api import sync_playwright

    port = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="trace-webui-"))
    args = ["--port", str(port), "--no-record", "--duration", str(after + seconds + 60)]
    proc = start_demo(args + (["--3d-view"] if view_3d else []), tmp)
    try:
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = b.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(f"http://127.0.0.1:{port}")
            page.get_by_text("newest frame:").first.wait_for(timeout=60_000)
            time.sleep(after)
            b.start_tracing(page=page, path=str(out), categories=CATEGORIES)
            time.sleep(seconds)
            b.stop_tracing()
            b.close()
    finally:
        stop_process(proc)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="trace length (default 20)")
    ap.add_argument("--after", type=float, default=30.0, help="wait after load (default 30)")
    ap.add_argument("--3d-view", dest="view_3d", action="store_true", help="3-D view shown")
    ap.add_argument("--json", type=Path, help="keep the trace here (chrome://tracing, Perfetto)")
    ap.add_argument("--top", type=int, default=25, help="event names to print (default 25)")
    args = ap.parse_args()
    out = args.json or Path(tempfile.mkdtemp(prefix="trace-webui-")) / "trace.json"
    run(args.seconds, args.after, args.view_3d, out)
    total, count = main_thread_totals(out)
    print(
        f"renderer main thread, {args.seconds:g} s traced, 3-D view {'on' if args.view_3d else 'off'}"
    )
    for name, us in total.most_common(args.top):
        print(f"{us / 1000:9.1f} ms  {count[name]:6d}x  {name}")


if __name__ == "__main__":
    main()
