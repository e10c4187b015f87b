"""Short simulated runs of each experiment's conditions, analysed as the command analyses them."""

from __future__ import annotations

from pathlib import Path

import pytest


def run_conditions(name: str, folder: Path, *, duration_s: float, seeds: int, keep=None) -> list:
    """Simulate experiment ``name``'s conditions (``keep(cond)`` filters them) into ``folder``
    and run the experiments' per-file job on each, in this process."""
    from jerboa_lab.analysis.experiments import analyze_recording
    from jerboa_lab.cli.experiment import plan, simulate_condition
    from jerboa_lab.model.profile import load_profile

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for c in plan(name, duration_s, seeds, load_profile()):
        if keep is not None and not keep(c):
            continue
        path = folder / f"{c.stem}.mcap"
        simulate_condition(path, c, None)
        rec = analyze_recording(path)
        assert not rec.error, rec.error
        out.append(rec)
    return out


@pytest.fixture(scope="session")
def runs_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("experiment-runs")
