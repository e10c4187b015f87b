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
