"""The simulator as the web UI sees it: the callables the CLI hands to a dashboard session.

``jerboa_lab.webui`` never imports ``sim2d`` (data flows one way; the simulator is a source like
any robot). The dashboard's overlay, the Compare tab's Simulate panel and its full-model verdict
column take these functions as arguments instead; ``demo`` and ``dashboard`` pass them in. Both are module-level, so the Compare
panel can run :func:`run_simulation` in a spawned child process.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from typing import Any

from jerboa_lab.model.frames import Body
from jerboa_lab.model.profile import Profile


def predict_stride(
    profile: Profile, state: Mapping[str, float], gains: Mapping[str, float], body: Body
) -> Any:
    """One simulated stride from a measured touchdown state (the overlay's ghost).

    ``state`` holds the :class:`~jerboa_lab.sim2d.model.TrueState` fields measured at the
    touchdown (``webui.overlay.state_at``); the toe is placed on the ground there.
    """
    from jerboa_lab.sim2d import headless
    from jerboa_lab.sim2d.model import TrueState

    names = {f.name for f in dataclasses.fields(TrueState)}
    td = TrueState(**{k: v for k, v in state.items() if k in names})
    return headless.predict_stride(profile, td, gains, body)


def run_simulation(req: Any, profile: Profile) -> Any:
    """A headless run -> bus frames -> telemetry (the same path a recording takes).

    ``req`` is a :class:`~jerboa_lab.webui.compare.SimRequest` (body, strides, gains, body
    parameters); the telemetry is labelled with it for the Compare tab.
    """
    from jerboa_lab.model.convert import frames_to_telemetry
    from jerboa_lab.sim2d.canbus import FrameGenerator, TickBlock, simulated_body
    from jerboa_lab.sim2d.headless import simulate

    run = simulate(
        simulated_body(profile),  # any profile: its frames are made through it below
        req.body,
        n_strides=int(req.n_strides),
        gains=dict(req.gains),
        seed=req.seed,
        max_duration_s=max(5.0, 1.0 * req.n_strides),
        **req.overrides(profile),
    )
    gen = FrameGenerator(profile, req.body, t0_unix=time.time())
    frames = gen.frames(TickBlock.from_simrun(run), gains=run.gains)
    tel = frames_to_telemetry(frames, profile, source=req.label)
    tel.meta.extra.update({"body": Body.parse(req.body).label, "tail_mass_kg": req.tail_mass_kg})
    return tel


def full_model_for_table(table: Any, profile: Profile) -> Any:
    """The full model (kick experiments on the sim) at each body of a stride table, for the
    Compare tab's verdict column: ``sim2d.returnmap.full_model_for_table``."""
    from jerboa_lab.sim2d.returnmap import full_model_for_table as fm

    return fm(table, profile)
