"""Figures rendered in a worker process, so matplotlib never holds the dashboard's GIL.

A template figure takes a few hundred milliseconds of matplotlib; drawn on the dashboard's own
process it would stall the page updates (32 a second) each time. :func:`render` runs a
module-level figure function in one spawned worker process (started on first use) and waits for
the image there (the dashboard waits on its own thread: the stride table has another).
"""

from __future__ import annotations

import atexit
import contextlib
import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np

_pool: ProcessPoolExecutor | None = None
_lock = threading.Lock()
TIMEOUT_S = 60.0


def _executor() -> ProcessPoolExecutor:
    global _pool
    with _lock:
        if _pool is None:
            _pool = ProcessPoolExecutor(
                max_workers=1, mp_context=mp.get_context("spawn"), initializer=_background
            )
            atexit.register(shutdown)
        return _pool


def _background() -> None:
    """The worker runs at a lower CPU priority, deaf to Ctrl-C: a figure is background work, and on a small
    machine its bursts (~170 ms every analysis period) would otherwise take a core from the
    live page updates and from the browser showing them."""
    with contextlib.suppress(OSError, AttributeError):
        os.nice(10)
    # Ctrl-C reaches the whole foreground process group: the parent handles it and shuts the
    # worker down; the worker itself must not die printing a KeyboardInterrupt traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class RenderTimeout(TimeoutError):
    """The figure worker returned no image in time (a starved machine): the figure is skipped."""


def render(fn: Callable[..., np.ndarray], *args: Any, in_process: bool = False) -> np.ndarray:
    """``fn(*args)`` in the worker process (``in_process=True`` for tests); raises
    :class:`RenderTimeout` when no image comes within ``TIMEOUT_S``."""
    if in_process:
        return fn(*args)
    try:
        return _executor().submit(fn, *args).result(timeout=TIMEOUT_S)
    except FutureTimeout:
        raise RenderTimeout(
            f"{getattr(fn, '__name__', 'figure')}: no image from the figure worker in "
            f"{TIMEOUT_S:g} s (the machine is busy); it is drawn again next period"
        ) from None
    except BrokenProcessPool:
        shutdown()  # the worker died (killed, out of memory): a fresh one next time
        raise


def shutdown() -> None:
    global _pool
    with _lock:
        if _pool is not None:
            _pool.shutdown(wait=False, cancel_futures=True)
            _pool = None
