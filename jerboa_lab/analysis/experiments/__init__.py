"""The paper's experiments as analyses: recordings in, figure data and a claim table out.

One small module per experiment (``composition``, ``mbhop_contour``, ``vertical_field``,
``tail_mass``, ``leap``, ``speed_control``, ``planar_failure``, ``hanging``), each with
``analyze(recordings, profile, **options) -> ExperimentResult``: the numbers its figure draws
(``result.data``, what the tests check), the figure itself and the rows that put the paper's
statement beside the measured one. The recordings come from :func:`analyze_recording`, the
per-file job of the lab's stride pipeline (:func:`jerboa_lab.analysis.batch.analyze_telemetry`)
plus the few per-file quantities the experiments need, so the simulator's runs (written to MCAP
by ``jerboa-lab experiment``) and the lab's own logs (``--logs DIR``) go through one code path.

Where the sim and the robot are grouped (body, tail mass, gains), the grouping comes from each
recording's own metadata (``jerboa.session.*``: body, tail_mass_kg, gains) and stride table
(``body``, ``gain_*`` columns), never from how the sim was asked to run.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import Any

from jerboa_lab.analysis.experiments.core import (
    ClaimRow,
    ExperimentResult,
    Recording,
    analyze_recording,
    recording_job,
    write_outputs,
)

__all__ = [
    "EXPERIMENTS",
    "ClaimRow",
    "ExperimentResult",
    "Recording",
    "analyze",
    "analyze_recording",
    "recording_job",
    "write_outputs",
]

EXPERIMENTS: dict[str, str] = {
    "composition": "composition",
    "mbhop-contour": "mbhop_contour",
    "vertical-field": "vertical_field",
    "tail-mass": "tail_mass",
    "leap": "leap",
    "speed-control": "speed_control",
    "planar-failure": "planar_failure",
    "hanging": "hanging",
}
"""Experiment name (as on the command line) -> its module in this package."""


def analyze(
    name: str, recordings: Sequence[Recording], profile: Any = None, **options: Any
) -> ExperimentResult:
    """Run experiment ``name``'s analysis on ``recordings`` (its module's ``analyze``)."""
    from jerboa_lab.errors import ConfigError

    if name not in EXPERIMENTS:
        raise ConfigError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    mod = importlib.import_module(f"jerboa_lab.analysis.experiments.{EXPERIMENTS[name]}")
    return mod.analyze(recordings, profile, **options)
