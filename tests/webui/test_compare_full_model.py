"""Compare's verdict table with the full model's column, the simulator passed in by the CLI."""

from __future__ import annotations

import pytest

from jerboa_lab.cli.simbridge import full_model_for_table, run_simulation
from jerboa_lab.model.profile import load_profile
from jerboa_lab.webui.compare import SimRequest, entry_from_telemetry, groups_of, verdicts_markdown


def _speed_row(md: str, group: str) -> list[str]:
    """The cells of the verdict table's speed row of ``group`` (a markdown table)."""
    rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in md.splitlines()]
    (row,) = [r for r in rows if r[:2] == [group, "speed"]]
    return row


@pytest.mark.slow
def test_full_model_column_filled_when_the_simulator_is_given() -> None:
    profile = load_profile()
    tel = run_simulation(SimRequest(body="point-mass", n_strides=25), profile)
    groups = groups_of([entry_from_telemetry(tel, profile, "pm")], "body")
    calls = []

    def full_model(table, prof):
        calls.append(sorted(table["body"].unique()))
        return full_model_for_table(table, prof)

    without = verdicts_markdown(groups, profile, n_boot=50)
    with_fm = verdicts_markdown(groups, profile, n_boot=50, full_model=full_model)
    assert calls == [["point-mass"]]  # once, for the one group, with that group's strides
    row = _speed_row(with_fm, "point-mass")
    assert _speed_row(without, "point-mass")[:6] == row[:6]  # the measured part is the same
    # the speed map: the full model's eigenvalue is a number where it was "-"
    assert "full model" not in without and "| full model |" in with_fm
    full_col = row[6]
    assert full_col != "-" and abs(float(full_col)) < 1.5, with_fm
