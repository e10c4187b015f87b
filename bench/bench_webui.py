"""Web dashboard benchmark: page update rate, frame-to-browser latency, demo CPU.

Starts ``jerboa-lab demo`` (simulated robot at the profile's ~5,000 frames/s in a child process,
live ingest, recorder, dashboard) on a free port, opens the page in headless chromium (the launch flags of
tests/webui/browser.py) and measures ``repeats`` consecutive windows of ``--seconds`` each. The
dashboard writes "newest frame: T" in the same atomic batch as the charts and the robot, where T is
the time stamp of the newest telemetry sample it drew (sample times are the frames' time stamps:
the simulated robot's clock, in its own process on this machine). In the page, a MutationObserver notes each new T, and the first animation frame
after it stamps the moment that frame has been rendered (a task posted from requestAnimationFrame
runs after the frame's style, layout, paint and commit). Per window:

- **page update rate**: rendered frames that showed a new T, per second (target >= 30 Hz, issue 15);
  updates the browser coalesced into one frame count once;
- **frame-to-browser latency**: render time minus T, p50/p95 (target p95 <= 60 ms, issue 15); both clocks
  are this machine's; the server side (T's age when the batch was built) is reported beside it;
- **page main thread**: the share of the window the page's main thread spent in tasks (Chrome's
  ``Performance.getMetrics`` TaskDuration) and that time per rendered update: a figure of the
  page's own cost, less dependent on other load than the rates;
- **demo CPU**: CPU seconds of the demo process and its children (the figure worker) from
  /proc over the same interval, in cores (target <= 1, the browser not counted).

The figures are the median over the windows (min/max in the spread).

    python bench/bench_webui.py                      # 5 windows of 8 s
    python bench/bench_webui.py --repeats 3 --seconds 20 --json out.json
    python bench/bench_webui.py --repeats 4 --tree /tmp/old   # the demo of another checkout
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import Result, percentile, start_demo  # noqa: E402

from jerboa_lab.webui.headless_browser import CHROMIUM, GL_COUNTER  # noqa: E402
from jerboa_lab.webui.headless_browser import CHROMIUM_ARGS as ARGS  # noqa: E402
from jerboa_lab.webui.server import free_port  # noqa: E402

VIEW = (1600, 1000)
OBSERVER = """
() => {
  window.__marks = [];
  const rx = /newest frame: (\\d+\\.\\d+) \\(unix s\\) · page update (\\d+) · (\\d+) ms old/;
  const hits = [...document.querySelectorAll('div,p,span')]
    .filter(e => e.textContent.includes('newest frame:'))
    .sort((a, b) => a.textContent.length - b.textContent.length);
  const box = hits[0].parentElement.parentElement;  // survives re-renders of the markdown
  let seen = null, drawn = null, asked = false;
  const chan = new MessageChannel();
  const pending = [];  // one stamp per posted message, in order (frames can outrun the tasks)
  chan.port1.onmessage = () => {
    const stamp = pending.shift();
    stamp.push(Date.now() / 1000);
    window.__marks.push(stamp);
  };
  const onFrame = () => {
    asked = false;
    if (seen === null || seen[0] === drawn) return;
    drawn = seen[0];
    // [T, page update no., server-side age ms, DOM change time, rendered time (pushed below)]
    pending.push([seen[0], seen[1], seen[2], seen[3]]);
    chan.port2.postMessage(0);  // runs once this frame is rendered and committed
  };
  const obs = new MutationObserver(() => {
    const m = rx.exec(box.textContent);
    if (!m || (seen !== null && parseFloat(m[1]) === seen[0])) return;
    seen = [parseFloat(m[1]), parseInt(m[2]), parseInt(m[3]), Date.now() / 1000];
    if (!asked) { asked = true; requestAnimationFrame(onFrame); }
  });
  obs.observe(box, {subtree: true, childList: true, characterData: true});
}
"""


ARRIVAL_HOOK = """
(() => {
  // when each "newest frame: T" update reaches the page's main thread from viser's websocket
  // worker (before React applies it): splits the latency into transport and page work
  window.__arrivals = {};
  const rx = /newest frame: (\\d+\\.\\d+) \\(unix s\\)/;
  const W = window.Worker;
  const Hooked = function (...args) {
    const w = new W(...args);
    // registered before viser's own onmessage handler, so it runs first
    w.addEventListener('message', (ev) => {
      const now = Date.now() / 1000;
      const msgs = (ev.data && ev.data.messages) || [];
      for (const m of msgs) {
        const c = m && m.updates && m.updates.content;  // the clock is an HTML element
        if (typeof c === 'string') {
          const r = rx.exec(c);
          if (r) window.__arrivals[r[1]] = now;
        }
      }
    });
    return w;
  };
  Hooked.prototype = W.prototype;
  window.Worker = Hooked;
})();
"""


def tree_cpu_s(pid: int) -> float:
    """utime + stime of a process and its live children (seconds)."""
    tick = os.sysconf("SC_CLK_TCK")
    pids = [pid]
    try:
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        pids += [int(k) for k in kids]
    except OSError:
        pass
    total = 0
    for p in pids:
        try:
            f = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            total += int(f[11]) + int(f[12])
        except (OSError, IndexError):
            pass
    return total / tick


def main_thread_s(cdp: Any) -> float:
    """CPU time the page's main thread has spent in tasks so far (Chrome's TaskDuration, s)."""
    metrics = cdp.send("Performance.getMetrics")["metrics"]
    return next(m["value"] for m in metrics if m["name"] == "TaskDuration")


def _window(marks: list, c0: float, c1: float, w0: float, w1: float) -> dict[str, float]:
    """The figures of one measurement window from its marks and CPU readings."""
    if len(marks) < 2 or marks[-1][4] <= marks[0][4]:
        return {
            "rate": 0.0,
            "p50": float("nan"),
            "p95": float("nan"),
            "server_p50": float("nan"),
            "server_p95": float("nan"),
            "pushed": 0.0,
            "cores": (c1 - c0) / (w1 - w0),
        }
    lat = [1000.0 * (m[4] - m[0]) for m in marks]
    age = [float(m[2]) for m in marks]
    return {
        "rate": (len(marks) - 1) / (marks[-1][4] - marks[0][4]),
        "p50": percentile(lat, 50),
        "p95": percentile(lat, 95),
        "server_p50": percentile(age, 50),
        "server_p95": percentile(age, 95),
        "dom_p95": percentile([1000.0 * (m[3] - m[0]) for m in marks], 95),
        "pushed": (marks[-1][1] - marks[0][1]) / (w1 - w0),
        "cores": (c1 - c0) / (w1 - w0),
    }


def _arrivals(marks: list, arrivals: dict[str, float]) -> dict[str, float]:
    """T's age when its update reached the page's main thread (transport: server, socket, worker)."""
    ages = []
    for m in marks:
        a = arrivals.get(f"{m[0]:.3f}")
        if a is not None:
            ages.append(1000.0 * (a - m[0]))
    if not ages:
        return {"main_p50": float("nan"), "main_p95": float("nan")}
    return {"main_p50": percentile(ages, 50), "main_p95": percentile(ages, 95)}


def run(
    repeats: int = 5,
    seconds: float = 8.0,
    view_3d: bool = False,
    plain_atomic: bool = False,
    page_rate: float | None = None,
    tree: Path | None = None,
) -> list[Result]:
    """Measure ``repeats`` consecutive windows of ``seconds`` on one demo + browser
    (``plain_atomic``: each whole page update inside viser's ``atomic()``, the form before
    ``one_batch``, through bench/sender_hold.py's instrumented entry point; ``tree``: the demo
    of another checkout, through bench/tree_entry.py)."""
    from playwright.sync_api import sync_playwright

    port = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="bench-webui-"))
    wins: list[dict[str, float]] = []
    args = ["--port", str(port), "--record", str(tmp / "bench.mcap")]
    args += ["--duration", str(repeats * seconds + 90)] + (["--3d-view"] if view_3d else [])
    args += ["--page-rate", str(page_rate)] if page_rate else []
    entry = None
    if plain_atomic:
        os.environ["JERBOA_BENCH_PLAIN_ATOMIC"] = "1"
        entry = [str(Path(__file__).resolve().parent / "sender_hold.py"), "--child"]
    if tree is not None:
        if entry:
            raise SystemExit("--tree and --plain-atomic do not go together")
        os.environ["JERBOA_TREE"] = str(tree)
        entry = [str(Path(__file__).resolve().parent / "tree_entry.py")]
    proc = start_demo(args, tmp, entry=entry)
    try:
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = b.new_page(viewport={"width": VIEW[0], "height": VIEW[1]})
            page.add_init_script(GL_COUNTER)
            page.add_init_script(ARRIVAL_HOOK)
            page.goto(f"http://127.0.0.1:{port}")
            page.get_by_text("newest frame:").first.wait_for(timeout=60_000)
            # warm-up: the first analysis, the figure worker's start, and the page's own start
            # (building the GUI and the 3-D view in software GL keeps its main thread busy
            # for 5-10 s on this machine, and the updates queued meanwhile are drawn after)
            time.sleep(12.0)
            page.evaluate(OBSERVER)
            cdp = page.context.new_cdp_session(page)
            cdp.send("Performance.enable")
            for _ in range(repeats):
                page.evaluate(
                    "() => { window.__marks = []; window.__gl = 0; window.__arrivals = {}; }"
                )
                c0, w0 = tree_cpu_s(proc.pid), time.monotonic()
                m0 = main_thread_s(cdp)
                time.sleep(seconds)
                c1, w1 = tree_cpu_s(proc.pid), time.monotonic()
                m1 = main_thread_s(cdp)
                marks, gl, arr = page.evaluate(
                    "() => [window.__marks, window.__gl, window.__arrivals]"
                )
                wins.append(
                    {
                        **_window(marks, c0, c1, w0, w1),
                        "scene": gl / (w1 - w0),
                        "main_busy": (m1 - m0) / (w1 - w0),
                        "main_ms_per_update": 1000.0 * (m1 - m0) / max(1, len(marks)),
                        **_arrivals(marks, arr),
                    }
                )
            b.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    load = os.getloadavg()[0]
    if os.environ.get("JERBOA_BENCH_WINDOWS"):  # each window's figures, for a closer look
        for i, w in enumerate(wins):
            print(f"window {i + 1}: " + ", ".join(f"{k} {v:.3g}" for k, v in w.items()))

    def med(k: str) -> float:
        return statistics.median(w[k] for w in wins)

    def rng(k: str, fmt: str = "{:.0f}") -> str:
        v = [w[k] for w in wins]
        return f"min {fmt.format(min(v))} / max {fmt.format(max(v))} over {len(v)} windows of {seconds:.0f} s"

    rate, p95, cores = med("rate"), med("p95"), med("cores")
    return [
        Result(
            "webui page update rate",
            rate,
            "Hz",
            target=">= 30",
            passed=rate >= 30,
            spread=rng("rate", "{:.1f}"),
            note=f"rendered frames showing new data (charts and text); the page's main thread "
            f"was busy {100 * med('main_busy'):.0f} % of the time, "
            f"{med('main_ms_per_update'):.0f} ms per rendered update; the 3-D view rendered "
            f"{med('scene'):.1f} frames/s; the server pushed {med('pushed'):.1f} updates/s; "
            f"load average {load:.1f}",
        ),
        Result(
            "webui frame-to-browser latency p95",
            p95,
            "ms",
            target="<= 60",
            passed=p95 <= 60,
            spread=rng("p95"),
            note=f"p50 {med('p50'):.0f} ms; to the page's main thread p50 {med('main_p50'):.0f} / "
            f"p95 {med('main_p95'):.0f} ms; to the DOM change p95 {med('dom_p95'):.0f} ms; "
            f"server side (sample age when the batch was built) p50 {med('server_p50'):.0f} / "
            f"p95 {med('server_p95'):.0f} ms",
        ),
        Result(
            "webui demo CPU (robot+ingest+recorder+dashboard)",
            cores,
            "cores",
            target="<= 1",
            passed=cores <= 1.0,
            spread=rng("cores", "{:.2f}"),
            note="browser not counted",
        ),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seconds", type=float, default=8.0, help="length of one window (s)")
    ap.add_argument("--repeats", type=int, default=5, help="number of windows")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--viewport", default="1600x1000", help="browser window WIDTHxHEIGHT")
    ap.add_argument(
        "--3d-view", dest="view_3d", action="store_true", help="the demo with its 3-D view shown"
    )
    ap.add_argument(
        "--plain-atomic",
        action="store_true",
        help="each whole page update inside atomic() (the reference for webui/server.one_batch)",
    )
    ap.add_argument(
        "--page-rate", type=float, help="the demo's --page-rate (default: the demo's default)"
    )
    ap.add_argument(
        "--tree",
        type=Path,
        help="run the demo of another checkout (an A/B against an older commit: git worktree "
        "add /tmp/old COMMIT; then --tree /tmp/old). PYTHONPATH alone does not do it with an "
        "editable install: see bench/tree_entry.py",
    )
    a = ap.parse_args()
    global VIEW
    VIEW = tuple(int(v) for v in a.viewport.split("x"))  # type: ignore[assignment]
    results = run(
        a.repeats,
        a.seconds,
        view_3d=a.view_3d,
        plain_atomic=a.plain_atomic,
        page_rate=a.page_rate,
        tree=a.tree,
    )
    for r in results:
        print(f"{r.name}: {r.ours:.3g} {r.unit} (target {r.target}) {r.spread} {r.note}")
    if a.json:
        a.json.write_text(json.dumps([r.to_dict() for r in results], indent=2))


if __name__ == "__main__":
    main()
