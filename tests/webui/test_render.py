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


class _Window:
    """A feed whose window is one fixed telemetry table."""

    def __init__(self, tel) -> None:
        self.tel = tel

    def telemetry_window(self, seconds=None):
        return self.tel


def test_the_template_figure_is_analysed_in_the_worker(profile, monkeypatch):
    """The figure's analysis (tens of ms of CPU on its 20 s window) runs in the worker with the
    drawing, off the dashboard's GIL: the dashboard's figure comes with the analysis disabled
    in this process, and the worker's stride table equals the analysis run here."""
    import pandas as pd

    from jerboa_lab.cli.simbridge import run_simulation
    from jerboa_lab.webui import template_panel
    from jerboa_lab.webui.app import LabApp
    from jerboa_lab.webui.compare import SimRequest
    from jerboa_lab.webui.dashboard import Dashboard
    from jerboa_lab.webui.server import free_port, open_server

    tel = run_simulation(SimRequest(body="point-mass", n_strides=12), profile)
    expected = template_panel.analyse(tel, profile).table
    try:
        image, table = render.render(template_panel.analysed_figure, tel, profile)
        assert image.ndim == 3 and image.shape[2] == 3 and image.std() > 0  # a drawn figure
        assert len(expected) >= 8
        pd.testing.assert_frame_equal(table, expected)

        def not_here(*a, **k):
            raise AssertionError("the figure's analysis ran in the dashboard's process")

        monkeypatch.setattr(template_panel, "analyse", not_here)
        web = open_server(port=free_port())
        try:
            app = LabApp(web, profile, None)
            dash = Dashboard(app, _Window(tel), profile, overlay=None)
            dash._update_figure()
            assert np.array_equal(np.asarray(dash.template_img.image), image)
            app.stop()
        finally:
            web.stop()
    finally:
        render.shutdown()
