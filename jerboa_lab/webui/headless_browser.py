"""How the browser tests, benchmarks and soak drive Debian's chromium headless (no download).

Recent Chromium needs ``--enable-unsafe-swiftshader`` for software WebGL, or viser's canvas stays
blank; the networking flags keep it from calling out of this machine.
"""

from __future__ import annotations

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
