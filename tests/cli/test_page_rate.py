"""``--page-rate`` of demo and dashboard: checked before anything starts, handed to the page."""

from __future__ import annotations

import argparse

import pytest

from jerboa_lab.cli.demo import PAGE_RATE_HZ, add_server_arguments, layout_options
from tests.cli.conftest import run_cli


@pytest.mark.parametrize("rate", ["0", "61", "nan", "-5"])
@pytest.mark.parametrize("command", [["demo"], ["dashboard", "--replay", "missing.mcap"]])
def test_a_page_rate_out_of_range_is_refused_before_anything_starts(
    capsys, tmp_path, command, rate
):
    code, out, err = run_cli(capsys, *command, "--page-rate", rate, "--port", "1")
    assert code != 0
    assert f"--page-rate {float(rate):g}: must be between 1 and 60 Hz" in err
    assert "Traceback" not in err and "dashboard:" not in out


def test_the_page_rate_sets_how_often_the_page_is_updated():
    """From the command line to the running dashboard: at --page-rate 5 a replay's page gets
    about 5 updates a second, at the default about PAGE_RATE_HZ."""
    import time

    from jerboa_lab.cli.simbridge import run_simulation
    from jerboa_lab.model.profile import load_profile
    from jerboa_lab.webui.compare import SimRequest
    from jerboa_lab.webui.replay import ReplayFeed
    from jerboa_lab.webui.server import free_port
    from jerboa_lab.webui.session import DashboardSession

    p = argparse.ArgumentParser()
    add_server_arguments(p)
    profile = load_profile()
    tel = run_simulation(SimRequest(body="point-mass", n_strides=20), profile)
    for argv, rate in ((["--page-rate", "5"], 5.0), ([], PAGE_RATE_HZ)):
        opts = layout_options(p.parse_args(argv))
        assert opts["rate_hz"] == rate
        feed = ReplayFeed(tel, speed=1.0)
        session = DashboardSession(profile, feed, port=free_port(), **opts).start()
        try:
            time.sleep(0.5)
            n0, t0 = session.dashboard.updates, time.monotonic()
            time.sleep(2.0)
            got = (session.dashboard.updates - n0) / (time.monotonic() - t0)
        finally:
            session.stop()
        # the tick clock is fixed; a loaded machine can only make it slower, by a few ticks
        assert 0.6 * rate <= got <= 1.1 * rate, (argv, got)
