"""Soak test of ``jerboa-lab demo`` with a browser attached: memory and CPU stay flat, no frame lost.

Issue 7, "Fault injection" -> Soak. One run:

1. starts ``jerboa-lab demo --duration D --record F --port P --token T --stats-json J`` as a
   subprocess (simulated robot at the profile's own rate on a virtual bus, live ingest, MCAP
   recorder, viser dashboard, all in that one process);
2. attaches headless chromium (Playwright, Debian's ``/usr/bin/chromium``) to the dashboard and
   keeps its Live tab open the whole time, reading the page's "newest frame" line at each sample
   to prove the page is still being fed;
3. every ``--interval`` seconds (default 10) samples the demo process's resident memory
   (``/proc/PID/status`` VmRSS) and CPU time (``/proc/PID/stat`` utime + stime: process CPU
   time, not wall time, because the machine is shared) and the machine's load average;
4. at the end: plots RSS, CPU and load against time (``--plot``, default docs/soak.png), fits a
   line to RSS over the second half (MB/min), compares CPU of the last and first thirds, reads the
   recording back (``read_recording``: no problems, not truncated) and compares the frames the
   robot sent per arbitration ID (the demo's ``--stats-json``) with the robot's frames in the
   recording per ID, plus the rolling-counter drops per ID from the recording itself.

Usage::

    python bench/soak_demo.py                    # 30 minutes (the issue's soak)
    python bench/soak_demo.py --minutes 2        # quick look
    python bench/soak_demo.py --out /tmp/soak --port 18950

``run(repeats=1)`` (for ``bench/run.py``) does one 5-minute soak; a soak is not repeated.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import secrets
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import Result, machine  # noqa: E402

ROOT = HERE.parent
from jerboa_lab.webui.headless_browser import CHROMIUM, CHROMIUM_ARGS, stop_process  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")
# Flatness targets (a leak of 0.25 MB/min is 15 MB/h; the CPU of the last third within 15 % of
# the first third's, both after the first minute of warm-up).
RSS_SLOPE_TARGET_MB_MIN = 0.25
CPU_DRIFT_TARGET = 0.15
WARMUP_S = 60.0


# ------------------------------------------------------------------------------ sampling


@dataclass
class Sample:
    t_s: float  # since the browser was attached
    rss_mb: float
    cpu_s: float  # utime + stime of the demo process so far
    load1: float
    page_clock: str  # the dashboard's "newest frame: ..." line as the browser shows it


@dataclass
class SoakRun:
    """Everything one soak measured."""

    minutes: float
    samples: list[Sample] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)  # the demo's --stats-json
    recorded_per_id: dict[int, int] = field(default_factory=dict)  # robot frames (not TX)
    tx_frames: int = 0  # frames the lab sent (heartbeats, arm), recorded with the TX flag
    counter_drops: dict[int, int] = field(default_factory=dict)  # IDs with a rolling counter
    gaps_per_id: dict[int, int] = field(default_factory=dict)
    rate_per_id: dict[int, tuple[float, float | None]] = field(default_factory=dict)  # Hz, nominal
    problems: list[str] = field(default_factory=list)
    truncated: bool = False
    recording_bytes: int = 0
    page_errors: list[str] = field(default_factory=list)
    exit_code: int | None = None
    log_tail: str = ""

    # ---- derived figures
    def t(self) -> np.ndarray:
        return np.array([s.t_s for s in self.samples])

    def rss(self) -> np.ndarray:
        return np.array([s.rss_mb for s in self.samples])

    def cpu_pct(self) -> np.ndarray:
        """CPU of each sampling interval, % of one core (one value fewer than the samples)."""
        t = self.t()
        c = np.array([s.cpu_s for s in self.samples])
        return 100.0 * np.diff(c) / np.diff(t)

    def rss_slope_mb_min(self) -> float:
        """Least-squares slope of RSS over the second half of the run."""
        t, r = self.t(), self.rss()
        half = t >= t[-1] / 2
        if half.sum() < 3:
            return float("nan")
        return float(np.polyfit(t[half] / 60.0, r[half], 1)[0])

    def page_updates(self) -> np.ndarray:
        """The dashboard's page-update counter at each sample (-1 where the page did not show it)."""
        rx = re.compile(r"page update (\d+)")
        return np.array(
            [int(m.group(1)) if (m := rx.search(s.page_clock)) else -1 for s in self.samples]
        )

    def updates_per_s(self) -> np.ndarray:
        """Page updates the dashboard pushed per second in each sampling interval."""
        u = self.page_updates().astype(float)
        u[u < 0] = np.nan
        return np.diff(u) / np.diff(self.t())

    def cpu_drift(self, per_update: bool = False) -> float:
        """Mean CPU of the last third over that of the first third (after warm-up), minus 1.

        ``per_update``: CPU seconds per dashboard page update instead. The dashboard pushes
        updates as fast as it gets the CPU, so on a shared machine its update rate (and the
        process's CPU) follows the other jobs' load; CPU per update is the flatness measure.
        """
        t_mid = self.t()[1:]
        dcpu = np.diff([s.cpu_s for s in self.samples])
        dt = np.diff(self.t())
        den = np.diff(self.page_updates()).astype(float) if per_update else dt
        keep = (t_mid > WARMUP_S) & (den > 0)
        t_mid, dcpu, den = t_mid[keep], dcpu[keep], den[keep]
        if len(dcpu) < 6:
            return float("nan")
        span = t_mid[-1] - t_mid[0]
        first = t_mid <= t_mid[0] + span / 3
        last = t_mid >= t_mid[-1] - span / 3
        return float(
            (dcpu[last].sum() / den[last].sum()) / (dcpu[first].sum() / den[first].sum()) - 1
        )

    def sent_per_id(self) -> dict[int, int]:
        return {int(k): int(v) for k, v in self.stats.get("robot_sent_per_id", {}).items()}

    def lost_per_id(self) -> dict[int, int]:
        """Frames the robot sent minus the frames of that ID in the recording."""
        sent, rec = self.sent_per_id(), self.recorded_per_id
        return {i: sent.get(i, 0) - rec.get(i, 0) for i in sorted(set(sent) | set(rec))}

    def frames_ok(self) -> bool:
        return (
            bool(self.stats)
            and not any(self.lost_per_id().values())
            and not any(self.counter_drops.values())
        )

    def readback_ok(self) -> bool:
        return not self.problems and not self.truncated and bool(self.recorded_per_id)

    def page_live(self) -> bool:
        """The page's newest-frame line changed between (almost) every pair of samples."""
        clocks = [s.page_clock for s in self.samples]
        changed = sum(a != b for a, b in zip(clocks, clocks[1:], strict=False))
        return len(clocks) > 1 and changed >= len(clocks) - 2 and "—" not in clocks[-1]


def proc_rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def proc_cpu_s(pid: int) -> float:
    """utime + stime of a process (every thread), seconds."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ------------------------------------------------------------------------------ the run


def _wait_ready(proc: subprocess.Popen, log_path: Path, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if "Jerboa Lab dashboard:" in log_path.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            raise RuntimeError(f"demo exited early:\n{log_path.read_text(errors='replace')}")
        time.sleep(0.2)
    raise RuntimeError(f"dashboard did not start:\n{log_path.read_text(errors='replace')}")


def soak(minutes: float, out: Path, port: int | None = None, interval_s: float = 10.0) -> SoakRun:
    """Run the demo for ``minutes`` with a browser on its Live tab, sampling RSS and CPU."""
    from playwright.sync_api import sync_playwright

    out.mkdir(parents=True, exist_ok=True)
    port = port or free_port()
    token = secrets.token_hex(8)
    record, stats_json, log_path = out / "soak.mcap", out / "soak-stats.json", out / "demo.log"
    for p in (record, stats_json):
        p.unlink(missing_ok=True)
    run = SoakRun(minutes)
    attach_margin_s = 20.0  # the demo's clock starts before the browser is attached
    cmd = [
        sys.executable, "-m", "jerboa_lab", "demo",
        "--duration", f"{minutes * 60 + attach_margin_s:.0f}",
        "--record", str(record), "--port", str(port), "--token", token,
        "--stats-json", str(stats_json),
    ]  # fmt: skip
    with open(log_path, "w") as log:
        proc = subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, cwd=out,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
    try:
        _wait_ready(proc, log_path)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": 1600, "height": 1000})
                page.on("crash", lambda *_: run.page_errors.append("page crashed"))
                page.on("pageerror", lambda e: run.page_errors.append(str(e)[:200]))
                page.goto(f"http://127.0.0.1:{port}", timeout=60_000)
                live = page.get_by_role("tab", name="Live")
                live.wait_for(timeout=60_000)
                live.click()
                _sample_loop(run, proc, page, minutes * 60.0, interval_s)
                while proc.poll() is None:  # the page stays open until the demo stops
                    page.wait_for_timeout(500)
            finally:
                browser.close()
        proc.wait(timeout=attach_margin_s + 120)
    finally:
        stop_process(proc)
    run.exit_code = proc.returncode
    run.log_tail = log_path.read_text(errors="replace")[-2000:]
    if stats_json.exists():
        run.stats = json.loads(stats_json.read_text())
    _read_back(run, record)
    (out / "soak-samples.json").write_text(json.dumps([s.__dict__ for s in run.samples], indent=0))
    (out / "soak-run.json").write_text(
        json.dumps({"minutes": minutes, "exit_code": run.exit_code, "page_errors": run.page_errors})
    )
    return run


def load(out: Path) -> SoakRun:
    """A finished soak re-read from its output directory (to re-analyse without re-running)."""
    meta_p = out / "soak-run.json"
    meta = json.loads(meta_p.read_text()) if meta_p.exists() else {}
    run = SoakRun(float(meta.get("minutes", 0.0)))
    run.exit_code = meta.get("exit_code")
    run.page_errors = list(meta.get("page_errors", []))
    run.samples = [Sample(**d) for d in json.loads((out / "soak-samples.json").read_text())]
    stats_p = out / "soak-stats.json"
    if stats_p.exists():
        run.stats = json.loads(stats_p.read_text())
    _read_back(run, out / "soak.mcap")
    return run


def _sample_loop(
    run: SoakRun, proc: subprocess.Popen, page: Any, duration_s: float, interval_s: float
) -> None:
    """Sample every ``interval_s`` for ``duration_s`` (or until the demo exits)."""
    from tqdm import tqdm

    rx = re.compile(r"newest frame:[^\n]*")
    t0 = time.monotonic()
    n = int(duration_s // interval_s)
    for k in tqdm(range(n + 1), desc="soak", unit="sample", file=sys.stderr):
        # page.wait_for_timeout keeps Playwright's event loop (and so the page) running
        wait = t0 + k * interval_s - time.monotonic()
        if wait > 0:
            page.wait_for_timeout(wait * 1000)
        if proc.poll() is not None:
            break
        try:
            clock = rx.search(page.inner_text("body", timeout=5_000))
        except Exception as e:  # a stuck page is a finding, not a reason to stop sampling
            run.page_errors.append(f"read failed: {e}"[:200])
            clock = None
        run.samples.append(
            Sample(
                time.monotonic() - t0,
                proc_rss_mb(proc.pid),
                proc_cpu_s(proc.pid),
                os.getloadavg()[0],
                clock.group(0) if clock else "",
            )
        )


def _read_back(run: SoakRun, record: Path) -> None:
    from jerboa_lab.errors import JerboaError
    from jerboa_lab.ingest.accounting import account
    from jerboa_lab.ingest.mcap import read_recording
    from jerboa_lab.model.frames import FrameFlags

    if not record.exists():
        run.problems.append("no recording written")
        return
    run.recording_bytes = record.stat().st_size
    try:
        rec = read_recording(record)
    except JerboaError as e:
        run.problems.append(f"read failed: {e}")
        return
    run.problems, run.truncated = list(rec.problems), rec.truncated
    fr = rec.frames
    mine = (fr.flags & FrameFlags.TX) == 0
    run.tx_frames = int(np.count_nonzero(~mine))
    robot = fr.take(mine)
    ids, counts = np.unique(robot.arb_id, return_counts=True)
    run.recorded_per_id = dict(zip(ids.tolist(), counts.tolist(), strict=True))
    acc = account(robot, rec.profile())
    run.counter_drops = {i: s.dropped for i, s in acc.per_id.items() if s.has_counter}
    run.gaps_per_id = {i: s.gaps for i, s in acc.per_id.items()}
    run.rate_per_id = {i: (s.rate_hz, s.nominal_rate_hz) for i, s in acc.per_id.items()}


# ------------------------------------------------------------------------------ report


def results(run: SoakRun) -> list[Result]:
    t, rss, cpu = run.t(), run.rss(), run.cpu_pct()
    slope, drift, drift_u = run.rss_slope_mb_min(), run.cpu_drift(), run.cpu_drift(per_update=True)
    lost = run.lost_per_id()
    sent_total = sum(run.sent_per_id().values())
    load = [s.load1 for s in run.samples]
    note = f"{t[-1] / 60:.1f} min, load avg 1-min mean {statistics.mean(load):.1f} on 2 cores"
    cpu_w = cpu[t[1:] > WARMUP_S] if len(cpu) else cpu
    return [
        Result(
            "soak: demo RSS slope, 2nd half", slope, "MB/min",
            target=f"<= {RSS_SLOPE_TARGET_MB_MIN}", passed=bool(slope <= RSS_SLOPE_TARGET_MB_MIN),
            spread=f"start {rss[0]:.0f} / end {rss[-1]:.0f} / max {rss.max():.0f} MB",
            note=note,
        ),
        Result(
            "soak: demo CPU, % of one core", float(cpu_w.mean()), "%",
            target=f"CPU per page update: last third within {CPU_DRIFT_TARGET:.0%} of first",
            passed=bool(abs(drift_u) <= CPU_DRIFT_TARGET),
            spread=f"max {cpu_w.max():.0f} / std {cpu_w.std():.1f}; drift {drift:+.1%} raw, "
            f"{drift_u:+.1%} per page update",
            note="process CPU time (utime+stime) per 10 s, after 1 min warm-up; page updates "
            f"{np.nanmean(run.updates_per_s()):.1f}/s mean",
        ),
        Result(
            "soak: frames lost (robot sent - recorded)", float(sum(abs(v) for v in lost.values())),
            "frames", target="== 0", passed=run.frames_ok(),
            spread=f"{sent_total:,} sent over {len(lost)} IDs; counter drops "
            f"{sum(run.counter_drops.values())}",
        ),
        Result(
            "soak: recording read-back problems", float(len(run.problems) + run.truncated),
            "problems", target="== 0", passed=run.readback_ok(),
            spread=f"{run.recording_bytes / 2**20:.1f} MiB, truncated={run.truncated}",
            note="page live" if run.page_live() else "page NOT updating",
        ),
    ]  # fmt: skip


def plot(run: SoakRun, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_min = run.t() / 60.0
    rss, cpu = run.rss(), run.cpu_pct()
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(t_min, rss, ".-", ms=3)
    half = t_min >= t_min[-1] / 2
    if half.sum() >= 3:
        p = np.polyfit(t_min[half], rss[half], 1)
        ax[0].plot(t_min[half], np.polyval(p, t_min[half]), "r--", lw=1,
                   label=f"2nd-half fit: {p[0]:+.3f} MB/min")  # fmt: skip
        ax[0].legend(loc="lower right")
    ax[0].set_ylabel("demo RSS (MB)")
    ax[0].set_ylim(0, rss.max() * 1.15)
    ax[1].step(t_min[1:], cpu, where="pre")
    ax[1].set_ylabel("demo CPU (% of one core)")
    ax[1].set_ylim(0, max(cpu.max() * 1.15, 1))
    ax[2].plot(t_min, [s.load1 for s in run.samples], color="gray")
    ax[2].set_ylabel("machine load (1 min)")
    ups = ax[2].twinx()
    ups.step(t_min[1:], run.updates_per_s(), where="pre", color="tab:green", lw=1)
    ups.set_ylabel("page updates / s", color="tab:green")
    ax[2].set_xlabel("time since browser attached (min)")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(f"jerboa-lab demo soak, {t_min[-1]:.0f} min, headless chromium on the Live tab")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def print_report(run: SoakRun, res: list[Result]) -> None:
    print(f"machine: {machine()}")
    print(f"demo exit code {run.exit_code}; {len(run.samples)} samples; page errors "
          f"{run.page_errors[:3] or 'none'}; page live: {run.page_live()}")  # fmt: skip
    sent = run.sent_per_id()
    print(f"{'ID':>6} {'sent':>10} {'recorded':>10} {'lost':>6} {'ctr drops':>9} {'gaps':>5} "
          f"{'rate Hz':>8} {'nominal':>8}")  # fmt: skip
    for i, lost in run.lost_per_id().items():
        drops = run.counter_drops.get(i, "-")
        rate, nominal = run.rate_per_id.get(i, (float("nan"), None))
        print(f"0x{i:03x} {sent.get(i, 0):>10,} {run.recorded_per_id.get(i, 0):>10,} {lost:>6} "
              f"{drops!s:>9} {run.gaps_per_id.get(i, 0):>5} {rate:>8.2f} {nominal or 0:>8.1f}")  # fmt: skip
    print(
        f"lab TX frames recorded: {run.tx_frames}; demo stats: "
        + json.dumps({k: v for k, v in run.stats.items() if k != "robot_sent_per_id"})
    )
    print(f"read-back: problems {run.problems or 'none'}, truncated {run.truncated}")
    for r in res:
        verdict = {True: "PASS", False: "FAIL", None: ""}[r.passed]
        print(f"{verdict:4} {r.name}: {r.ours:.4g} {r.unit} (target {r.target}; {r.spread})"
              + (f" [{r.note}]" if r.note else ""))  # fmt: skip


def run(repeats: int = 1, minutes: float = 5.0) -> list[Result]:
    """One ``minutes`` soak (``repeats`` is ignored: a soak is one long run), for bench/run.py."""
    del repeats
    with tempfile.TemporaryDirectory(prefix="jerboa-soak-") as d:
        r = soak(minutes, Path(d))
    return results(r)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--minutes", type=float, default=30.0, help="soak length (default 30)")
    ap.add_argument("--port", type=int, help="dashboard port (default: a free one)")
    ap.add_argument("--out", type=Path, help="directory for the recording, stats and samples "
                    "(default: a new temp directory)")  # fmt: skip
    ap.add_argument("--plot", type=Path, default=ROOT / "docs" / "soak.png",
                    help="where to write the plot (default docs/soak.png)")  # fmt: skip
    ap.add_argument("--interval", type=float, default=10.0, help="sampling period, s (default 10)")
    ap.add_argument("--json", type=Path, help="also write the results as JSON here")
    ap.add_argument("--analyse", type=Path, metavar="DIR",
                    help="re-analyse a finished soak's --out directory instead of running one")  # fmt: skip
    a = ap.parse_args()
    if a.analyse:
        out, r = a.analyse, load(a.analyse)
    else:
        out = a.out or Path(tempfile.mkdtemp(prefix="jerboa-soak-"))
        r = soak(a.minutes, out, a.port, a.interval)
    if len(r.samples) < 3:
        print(f"too few samples; demo log tail:\n{r.log_tail}", file=sys.stderr)
        return 1
    res = results(r)
    plot(r, a.plot)
    print_report(r, res)
    print(f"outputs in {out}; plot {a.plot}")
    if a.json:
        a.json.write_text(json.dumps([x.to_dict() for x in res], indent=1))
    return 0 if all(x.passed for x in res) else 1


if __name__ == "__main__":
    sys.exit(main())
