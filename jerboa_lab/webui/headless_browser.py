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

GL_COUNTER = """
(() => {
  // count the browser frames in which the 3-D view rendered (any WebGL clear in that frame;
  // a render issues several, all within one animation frame)
  window.__gl = 0;
  let last = null;
  for (const C of [window.WebGL2RenderingContext, window.WebGLRenderingContext]) {
    if (!C) continue;
    const clear = C.prototype.clear;
    C.prototype.clear = function (...a) {
      const f = document.timeline.currentTime;
      if (f !== last) { window.__gl++; last = f; }
      return clear.apply(this, a);
    };
  }
})();
"""
"""A page init script: ``window.__gl`` counts the browser frames in which viser's 3-D view
rendered (the benchmark's figure, and the browser test of the 3-D view's switch)."""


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
