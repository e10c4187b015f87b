"""Helpers of the browser tests: run a jerboa-lab command on a free port, drive headless chromium."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from contextlib import contextmanager
from pathlib import Path

from jerboa_lab.webui.headless_browser import CHROMIUM, CHROMIUM_ARGS, stop_process

ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"


def have_browser() -> bool:
    try:
        import playwright  # noqa: F401
    except ImportError:
        return False
    return os.path.exists(CHROMIUM)


class Running:
    """A jerboa-lab subprocess and what it printed."""

    def __init__(self, proc: subprocess.Popen, port: int, log_path: Path):
        self.proc = proc
        self.port = port
        self.log_path = log_path

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def token(self, timeout_s: float = 30.0) -> str:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = re.search(r"control token:\s+(\S+)", self.output())
            if m:
                return m.group(1)
            if self.proc.poll() is not None:
                raise AssertionError(f"jerboa-lab exited early:\n{self.output()}")
            time.sleep(0.1)
        raise AssertionError(f"no token printed:\n{self.output()}")

    def wait_ready(self, timeout_s: float = 40.0) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if "Jerboa Lab dashboard:" in self.output():
                return
            if self.proc.poll() is not None:
                raise AssertionError(f"jerboa-lab exited early:\n{self.output()}")
            time.sleep(0.1)
        raise AssertionError(f"dashboard did not start:\n{self.output()}")


@contextmanager
def jerboa_lab(args: Sequence[str], port: int, tmp: Path):
    log_path = tmp / f"jerboa-lab-{port}.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "jerboa_lab", *args, "--port", str(port)],
            stdout=log,
            stderr=subprocess.STDOUT,
            cwd=tmp,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    run = Running(proc, port, log_path)
    try:
        run.wait_ready()
        yield run
    except BaseException:
        # what the app said goes into the failure report (pytest shows a test's stdout), with
        # every thread's stack (the CLI prints them on SIGUSR1: what a stuck app was doing)
        if proc.poll() is None:
            proc.send_signal(signal.SIGUSR1)
            time.sleep(1.0)
        tail = run.output().splitlines()[-150:]
        print(f"--- jerboa-lab {' '.join(args)} said (last {len(tail)} lines):", *tail, sep="\n")
        raise
    finally:
        stop_process(proc)


@contextmanager
def browser_page(width: int = 1600, height: int = 1000):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = b.new_page(viewport={"width": width, "height": height})
            yield page
        finally:
            b.close()


def dismiss_notifications(page) -> None:
    """Close viser's notices (e.g. "Software WebGL rendering detected", shown in the top-left
    corner by a browser without a GPU), which would take the clicks meant for what is under."""
    close = page.locator(".mantine-Notification-root button")
    for i in reversed(range(close.count())):
        close.nth(i).click()


def screenshot(page, name: str, timeout_s: float = 20.0) -> Path | str:
    """Save a picture of the page in artifacts/ (for the people reading a run, never evidence).

    A headless chromium without a GPU can take half a minute to hand over the first picture of
    a second page (measured 34 s, then 0.2 s each); a picture that does not come in
    ``timeout_s`` is skipped with a note, so an artifact never fails a test of behaviour."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    ARTIFACTS.mkdir(exist_ok=True)
    p = ARTIFACTS / f"{name}.png"
    try:
        page.screenshot(path=str(p), timeout=timeout_s * 1000)
    except PlaywrightTimeout:
        print(f"screenshot {name}: none within {timeout_s:g} s (the page drew no frame)")
        return f"no screenshot of {name}"
    return p


def text_of(page, pattern: str, timeout_s: float = 60.0) -> str:
    """The first body text match of a regex (waits for it)."""
    end = time.monotonic() + timeout_s
    rx = re.compile(pattern)
    while time.monotonic() < end:
        m = rx.search(page.inner_text("body"))
        if m:
            return m.group(0)
        time.sleep(0.5)
    shot = screenshot(page, "failed-" + re.sub(r"\W+", "_", pattern)[:40])
    raise AssertionError(f"page never showed /{pattern}/ (screenshot {shot})")


def field(page, label: str):
    """The input next to a viser label."""
    row = page.locator("label", has_text=re.compile(rf"^{re.escape(label)}$")).first
    return row.locator("xpath=../../..").locator("input, textarea").first


def button(page, name: str):
    return page.get_by_role("button", name=name, exact=True)


def mouse_click(page, locator, timeout_s: float = 60.0) -> None:
    """Press the mouse on the middle of an element, as a hand does.

    ``locator.click`` also waits, after the click, for any navigation it may have scheduled;
    on a page whose main thread is saturated (two dashboards on a loaded 2-core machine) that
    wait alone can pass 30 s although the click was delivered. A mouse press at the element's
    place is the same input event, without that wait."""
    locator.wait_for(state="visible", timeout=timeout_s * 1000)
    box = locator.bounding_box(timeout=timeout_s * 1000)
    assert box is not None, "the element has no box on screen"
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)


def wait_until(cond, timeout_s: float = 120.0, what: str = "a condition", page=None) -> None:
    """Poll ``cond()`` until true (a wait on a condition, not a fixed sleep)."""
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            shot = screenshot(page, "failed-" + re.sub(r"\W+", "_", what)[:40]) if page else None
            raise AssertionError(f"timed out waiting for {what} (screenshot {shot})")
        time.sleep(0.1)


def wait_text(page, pattern: str, timeout_s: float = 120.0) -> str:
    """Wait (in the page, polling every 200 ms) until the body text matches a regex; the match.

    The generous timeout is for a page starved of CPU (software WebGL on a loaded 2-core CI
    machine can block its main thread for many seconds); a passing wait returns at once.
    """
    js = "([p]) => { const m = document.body.innerText.match(new RegExp(p)); return m && m[0]; }"
    try:
        handle = page.wait_for_function(js, arg=[pattern], polling=200, timeout=timeout_s * 1000)
    except Exception as e:
        shot = screenshot(page, "failed-" + re.sub(r"\W+", "_", pattern)[:40])
        raise AssertionError(f"page never showed /{pattern}/ (screenshot {shot}): {e}") from None
    return str(handle.json_value())


class PageStart:
    """What a page did after ``goto``: its websocket and console, for a failure report."""

    def __init__(self, page) -> None:
        self.t0 = time.monotonic()
        self.ws_opened: float | None = None
        self.frames = 0
        self.last_frame: float | None = None
        self.console: list[str] = []
        page.on("websocket", self._on_ws)
        page.on(
            "console", lambda m: self.console.append(f"{self._t():.1f} s {m.type}: {m.text[:160]}")
        )

    def _t(self) -> float:
        return time.monotonic() - self.t0

    def _on_ws(self, ws) -> None:
        self.ws_opened = self._t()
        ws.on("framereceived", self._on_frame)

    def _on_frame(self, _payload) -> None:
        self.frames += 1
        self.last_frame = self._t()

    def report(self) -> str:
        ws = "never opened" if self.ws_opened is None else f"opened at {self.ws_opened:.1f} s"
        last = "" if self.last_frame is None else f", the last at {self.last_frame:.1f} s"
        lines = [f"after {self._t():.0f} s: websocket {ws}, {self.frames} frames received{last}"]
        return "\n".join(lines + ["console (last 15):", *self.console[-15:]])


def open_page(page, url: str, ready: str = "E-STOP", timeout_s: float = 180.0) -> PageStart:
    """Load the app and wait for the button ``ready`` to show; a page that does not show it
    fails with what it did meanwhile (websocket, frames, console).

    The generous timeout is for a page starting on a loaded 2-core machine without a GPU,
    which can take tens of seconds; one that starts returns at once."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    start = PageStart(page)
    page.goto(url)
    try:
        button(page, ready).wait_for(timeout=timeout_s * 1000)
    except PlaywrightTimeout:
        shot = screenshot(page, f"failed-start-{ready}")
        raise AssertionError(f"the page never showed {ready} ({shot}); {start.report()}") from None
    return start
