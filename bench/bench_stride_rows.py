"""Live stride table: how long after its stride ends does each stride's row reach the page?

Issue 15: "each stride's row appears in the live table within one stride of its touchdown".
A stride runs from its touchdown to the next one, and its row needs that next touchdown (its
flight ends there), so the row can appear only after the stride has ended. The figure is the
delay from that end to the moment the row is in the page's DOM, against the stride's own
duration: within one stride means delay <= stance + flight of that stride.

Starts ``jerboa-lab demo`` (the simulated robot on its virtual CAN bus, live ingest, recorder,
dashboard) on a free port, opens the page in headless chromium (the flags of the browser
tests), opens the Template tab where the table is, and for ``--seconds`` watches it with a
MutationObserver: the first time a stride number is listed, the page notes ``Date.now()``.
The stride's end on the robot's clock is ``t_td + stance_s + flight_s`` (session seconds, from
the row itself); the page's clock line gives the offset from session seconds to unix seconds
(``t = ...`` beside the hidden ``newest frame: T (unix s)``), the median over all its updates.
Both clocks are this machine's (the robot runs in a child process of the demo).

    python bench/bench_stride_rows.py                 # 60 s
    python bench/bench_stride_rows.py --seconds 120 --busy 1   # a busy loop beside it
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import Result, busy_loops, percentile, start_demo  # noqa: E402

from jerboa_lab.webui.headless_browser import CHROMIUM, CHROMIUM_ARGS, stop_process  # noqa: E402
from jerboa_lab.webui.server import free_port  # noqa: E402

WATCH = r"""
() => {
  // rows: stride number -> [first seen (unix s), t_td, stance_s, flight_s]
  window.__rows = {};
  window.__offsets = [];  // unix - session seconds, from each clock line update
  const clock = /newest frame: (\d+\.\d+) \(unix s\)/;
  const tline = /\(t = (-?\d+\.\d+) s\)/;
  const scan = () => {
    const now = Date.now() / 1000;
    for (const tr of document.querySelectorAll('tr')) {
      const td = tr.querySelectorAll('td');
      if (td.length < 4) continue;
      const n = td[0].textContent.trim();
      if (!/^\d+$/.test(n) || n in window.__rows) continue;
      const head = tr.closest('table').querySelectorAll('th');
      if (!head.length || !head[1].textContent.startsWith('TD at')) continue;
      window.__rows[n] = [now, parseFloat(td[1].textContent), parseFloat(td[2].textContent),
                          parseFloat(td[3].textContent)];
    }
    const c = document.getElementById('jerboa-clock');
    if (c) {
      const u = clock.exec(c.textContent), t = tline.exec(c.textContent);
      if (u && t) window.__offsets.push(parseFloat(u[1]) - parseFloat(t[1]));
    }
  };
  new MutationObserver(scan).observe(document.body,
    {subtree: true, childList: true, characterData: true});
  scan();
}
"""


def run(repeats: int = 1, seconds: float = 60.0, busy: int = 0, dump: bool = False) -> list[Result]:
    """One demo and page, watched for ``seconds`` (``repeats`` is accepted for bench/run.py and
    ignored: the figure is over every stride of the one run)."""
    from playwright.sync_api import sync_playwright

    port = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="bench-stride-rows-"))
    args = ["--port", str(port), "--record", str(tmp / "bench.mcap")]
    args += ["--duration", str(seconds + 90)]
    proc = start_demo(args, tmp)
    try:
        with busy_loops(busy), sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = b.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(f"http://127.0.0.1:{port}")
            page.get_by_text("newest frame:").first.wait_for(timeout=60_000)
            page.get_by_role("tab", name="Template").click()
            page.get_by_text("Last strides").first.wait_for(timeout=60_000)
            time.sleep(3.0)  # the rows already listed at load are not timed
            page.evaluate(WATCH)
            time.sleep(0.5)
            first = set(page.evaluate("() => Object.keys(window.__rows)"))
            time.sleep(seconds)
            rows, offsets = page.evaluate("() => [window.__rows, window.__offsets]")
            b.close()
    finally:
        stop_process(proc)
    offset = statistics.median(offsets)
    delays, strides = [], []
    for n, (seen, t_td, stance, flight) in rows.items():
        if n in first:
            continue
        end = offset + t_td + stance + flight
        delays.append(seen - end)
        if dump:
            print(
                f"stride {n}: TD {t_td:.2f} s, ends {end - offset:.3f} s, row after {seen - end:+.3f} s"
            )
        strides.append(stance + flight)
    if not delays:
        raise RuntimeError("no stride row appeared while watching")
    ratio = [d / s for d, s in zip(delays, strides, strict=True)]
    within = sum(r <= 1.0 for r in ratio)
    load = os.getloadavg()[0]
    p95 = percentile(delays, 95) * 1000
    return [
        Result(
            "live stride table: row delay after the stride's end, p95",
            p95,
            "ms",
            target="<= one stride",
            passed=within == len(ratio),
            spread=f"p50 {percentile(delays, 50) * 1000:.0f} / max {max(delays) * 1000:.0f} ms "
            f"over {len(delays)} strides",
            note=f"{within} of {len(ratio)} rows within one stride of the stride's end (the "
            f"stride's own duration: median {statistics.median(strides) * 1000:.0f} ms); delay / "
            f"stride p50 {percentile(ratio, 50):.2f}, max {max(ratio):.2f}; {busy} busy loop(s) "
            f"beside it; load average {load:.1f}",
        )
    ]


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seconds", type=float, default=60.0, help="how long to watch (default 60)")
    ap.add_argument("--busy", type=int, default=0, help="busy loops beside it (default 0)")
    ap.add_argument("--dump", action="store_true", help="print each stride's row delay")
    a = ap.parse_args()
    for r in run(1, a.seconds, a.busy, a.dump):
        verdict = "PASS" if r.passed else "SHORT"
        print(f"{r.name}: {r.ours:.0f} {r.unit} ({r.spread}) {verdict}")
        print(f"    {r.note}")


if __name__ == "__main__":
    main()
