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


def test_the_page_rate_reaches_the_dashboard_session():
    p = argparse.ArgumentParser()
    add_server_arguments(p)
    assert layout_options(p.parse_args([]))["rate_hz"] == PAGE_RATE_HZ
    assert layout_options(p.parse_args(["--page-rate", "30"]))["rate_hz"] == 30.0
