"""How the browser tests, benchmarks and soak drive Debian's chromium headless (no download).

Recent Chromium needs ``--enable-unsafe-swiftshader`` for software WebGL, or viser's canvas stays
blank; the networking flags keep it from calling out of this machine.
"""

from __future__ import annotations

import subprocess

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS: list[str] = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def stop_process(proc: subprocess.Popen, timeout_s: float = 20.0) -> None:
    """Stop a demo/dashboard subprocess the way a user would: SIGTERM (a clean shutdown that
    closes the recording), then SIGKILL if it has not exited within ``timeout_s``."""
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)
