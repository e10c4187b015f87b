"""The figure worker: a separate process, at a lower CPU priority than the dashboard."""

from __future__ import annotations

import os

import numpy as np

from jerboa_lab.webui import render


def worker_niceness() -> np.ndarray:
    return np.array([os.nice(0), os.getpid()])


def test_figures_render_in_a_background_priority_process():
    nice, pid = render.render(worker_niceness).tolist()
    try:
        assert pid != os.getpid()
        assert nice >= min(19, os.nice(0) + 10)
    finally:
        render.shutdown()


def test_the_figure_worker_survives_ctrl_c():
    """Ctrl-C goes to the whole process group; the parent stops the worker, which must not die
    of it (a KeyboardInterrupt traceback in the terminal, a broken pool)."""
    import os
    import signal
    import time

    import numpy as np

    from jerboa_lab.webui import render

    try:
        assert render.render(np.zeros, 3).shape == (3,)  # the worker starts
        (pid,) = render._pool._processes  # type: ignore[union-attr]
        os.kill(pid, signal.SIGINT)
        time.sleep(1.0)
        assert render.render(np.ones, 4).sum() == 4.0  # the same worker, alive
        assert set(render._pool._processes) == {pid}  # type: ignore[union-attr]
    finally:
        render.shutdown()


def slow_figure(seconds: float) -> np.ndarray:
    import time

    time.sleep(seconds)
    return np.zeros(1)


def test_a_figure_that_comes_late_is_a_named_timeout(monkeypatch):
    import pytest

    render.render(np.zeros, 1)  # the worker started (its start is not the figure's time)
    monkeypatch.setattr(render, "TIMEOUT_S", 0.5)
    try:
        with pytest.raises(TimeoutError, match="slow_figure: no image .* in 0.5 s") as ei:
            render.render(slow_figure, 3.0)
        assert type(ei.value) is render.RenderTimeout  # named, and a TimeoutError for callers
    finally:
        render.shutdown()
