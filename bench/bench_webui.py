"""Web dashboard benchmark: page update rate, frame-to-browser latency, demo CPU.

Starts ``jerboa-lab demo`` (simulated robot at the profile's ~5,000 frames/s, live ingest,
recorder, dashboard) on a free port, opens the page in headless chromium and, for
``--seconds``, records in the browser every change of the dashboard's "newest frame: T" line
(a MutationObserver; T is the receive time of the newest sample the page shows):

- **page update rate**: changes per second (target >= 20 Hz);
- **frame-to-browser latency**: browser ``Date.now()`` minus T at each change, p50/p95 (target
  p95 <= 100 ms); both clocks are this machine's;
- **demo CPU**: CPU seconds of the demo process and its children (the figure worker) from
  /proc over the same interval, in cores (target <= 1, the browser not counted).

    python bench/bench_webui.py                 # 20 s
    python bench/bench_webui.py --seconds 60 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import Result  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
VIEW = (1600, 1000)
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
OBSERVER = """
() => {
  window.__marks = [];
  const rx = /newest frame: (\\d+\\.\\d+) \\(unix s\\) · page update (\\d+) · (\\d+) ms old/;
  const hits = [...document.querySelectorAll('div,p,span')]
    .filter(e => e.textContent.includes('newest frame:'))
    .sort((a, b) => a.textContent.length - b.textContent.length);
  const box = hits[0].parentElement.parentElement;  // survives re-renders of the markdown
  let last = null;
  const obs = new MutationObserver(() => {
    const m = rx.exec(box.textContent);
    if (m && m[1] !== last) { last = m[1]; window.__marks.push([Date.now() / 1000, parseFloat(m[1]), parseInt(m[2]), parseInt(m[3])]); }
  });
  obs.observe(box, {subtree: true, childList: true, characterData: true});
}
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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


def percentile(v: list[float], q: float) -> float:
    s = sorted(v)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))]


def run(repeats: int = 1, seconds: float = 20.0) -> list[Result]:
    from playwright.sync_api import sync_playwright

    port = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="bench-webui-"))
    with open(tmp / "demo.log", "w") as log:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "jerboa_lab",
                "demo",
                "--port",
                str(port),
                "--record",
                str(tmp / "bench.mcap"),
                "--duration",
                str(seconds + 60),
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        try:
            end = time.monotonic() + 60
            while "Jerboa Lab dashboard:" not in (tmp / "demo.log").read_text():
                if time.monotonic() > end or proc.poll() is not None:
                    raise RuntimeError((tmp / "demo.log").read_text())
                time.sleep(0.2)
            with sync_playwright() as pw:
                b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
                page = b.new_page(viewport={"width": VIEW[0], "height": VIEW[1]})
                page.goto(f"http://127.0.0.1:{port}")
                page.get_by_text("newest frame:").first.wait_for(timeout=60_000)
                time.sleep(3.0)  # warm-up: first analysis, figure worker start
                page.evaluate(OBSERVER)
                c0, w0 = tree_cpu_s(proc.pid), time.monotonic()
                time.sleep(seconds)
                c1, w1 = tree_cpu_s(proc.pid), time.monotonic()
                marks = page.evaluate("() => window.__marks")
                b.close()
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    span = marks[-1][0] - marks[0][0] if len(marks) > 1 else float("nan")
    rate = (len(marks) - 1) / span if len(marks) > 1 else 0.0
    lat = [1000.0 * (w - t) for w, t, _, _ in marks]
    server_age = [float(a) for *_, a in marks]
    server_rate = (marks[-1][2] - marks[0][2]) / span if len(marks) > 1 else 0.0
    cores = (c1 - c0) / (w1 - w0)
    return [
        Result(
            "webui page update rate",
            rate,
            "Hz",
            target=">= 20",
            passed=rate >= 20,
            note=f"{len(marks)} page updates seen in {span:.1f} s; the server pushed "
            f"{server_rate:.1f} updates/s",
        ),
        Result(
            "webui frame-to-browser latency p95",
            percentile(lat, 95),
            "ms",
            target="<= 100",
            passed=percentile(lat, 95) <= 100,
            spread=f"p50 {percentile(lat, 50):.0f} ms / max {max(lat):.0f} ms",
            note=f"of which server side (sample age when pushed): p50 "
            f"{percentile(server_age, 50):.0f} ms, p95 {percentile(server_age, 95):.0f} ms",
        ),
        Result(
            "webui demo CPU (robot+ingest+recorder+dashboard)",
            cores,
            "cores",
            target="<= 1",
            passed=cores <= 1.0,
            note="browser not counted",
        ),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--viewport", default="1600x1000", help="browser window WIDTHxHEIGHT")
    a = ap.parse_args()
    global VIEW
    VIEW = tuple(int(v) for v in a.viewport.split("x"))  # type: ignore[assignment]
    results = run(seconds=a.seconds)
    for r in results:
        print(f"{r.name}: {r.ours:.3g} {r.unit} (target {r.target}) {r.spread} {r.note}")
    if a.json:
        a.json.write_text(json.dumps([r.to_dict() for r in results], indent=2))


if __name__ == "__main__":
    main()
