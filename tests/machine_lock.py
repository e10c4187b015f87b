"""One lock across the xdist workers of a test run: heavy work beside which a test cannot run.

The --help examples run three at a time, several of them live demos (a dashboard and its
simulated robot each), so while they run the two cores carry five or six busy processes. A
test that drives the real-time demo in chromium and asserts on what its robot did needs the
machine no busier than a lab's (its second core busy, not four more processes on top). Such a
test takes the lock exclusively (marker ``exclusive``); the --help examples hold it shared for
their module. The lock is a file in the run's own temporary folder (pytest's ``pytest-N``, which
the workers' folders sit in and pytest prunes), so separate runs never meet and none leaves it
behind.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

WAIT_S = 420.0  # the --help examples take ~100 s; past this, go on and say so


def lock_path(tmp_path_factory: Any) -> Path:
    """The run's lock file: in ``pytest-N`` (an xdist worker's base folder is ``popen-gwK`` in it)."""
    base = Path(tmp_path_factory.getbasetemp())
    run = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    return run / "machine.lock"


@contextlib.contextmanager
def machine_lock(
    tmp_path_factory: Any, *, exclusive: bool, wait_s: float = WAIT_S
) -> Iterator[float]:
    """Hold the run's lock (shared or exclusive); yields the seconds waited for it."""
    mode = fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH
    t0 = time.monotonic()
    with open(lock_path(tmp_path_factory), "a+") as f:
        held = False
        while time.monotonic() - t0 < wait_s:
            try:
                fcntl.flock(f, mode | fcntl.LOCK_NB)
                held = True
                break
            except BlockingIOError:
                time.sleep(0.5)
        waited = time.monotonic() - t0
        if not held:
            print(f"machine lock: not free after {waited:.0f} s; going on without it")
        try:
            yield waited
        finally:
            if held:
                fcntl.flock(f, fcntl.LOCK_UN)
