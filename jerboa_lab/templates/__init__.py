"""The paper's theory in one place: the four 1-DOF templates, their controllers and compositions.

Plain functions and small frozen dataclasses (numpy/scipy only, no physics engine), used by the
emulated firmware, the analysis, the report and the UI alike:

- :mod:`~jerboa_lab.templates.vertical`: spring-mass-damper with the tail pump, kappa, limit cycle;
- :mod:`~jerboa_lab.templates.foreaft`: modified BHop with Raibert stepping, w = h_w(v);
- :mod:`~jerboa_lab.templates.hir`: hybrid inertial reorientation (pitch and shape);
- :mod:`~jerboa_lab.templates.controllers`: the controllers of Table II as pure functions;
- :mod:`~jerboa_lab.templates.composition`: the predictions of what the app measures, corrected
  where the robot departs from the templates (loaded vertical, Prop. 6's w map, exact HIR;
  docs/fidelity.md).

Every constant comes from the robot profile (``from_profile``); nothing here has a default robot.
"""

from jerboa_lab.templates.base import TemplateError, profile_and_gains
from jerboa_lab.templates.composition import (
    LoadedVertical,
    hir_contraction,
    slip_w_jacobian,
)
from jerboa_lab.templates.foreaft import ForeAftTemplate, kappa_of_w2
from jerboa_lab.templates.hir import (
    HirRun,
    hir_k_bound,
    hir_return_map,
    hir_stride_eigenvalues,
    hir_zeta,
    hir_zeta_unequal,
    simulate_hir,
)
from jerboa_lab.templates.linalg import J, numerical_jacobian, rotate, rotation
from jerboa_lab.templates.vertical import (
    LimitCycle,
    StanceResult,
    VerticalRun,
    VerticalTemplate,
    chi_phase,
)

__all__ = [
    "ForeAftTemplate",
    "HirRun",
    "J",
    "LimitCycle",
    "LoadedVertical",
    "StanceResult",
    "TemplateError",
    "VerticalRun",
    "VerticalTemplate",
    "chi_phase",
    "hir_contraction",
    "hir_k_bound",
    "hir_return_map",
    "hir_stride_eigenvalues",
    "hir_zeta",
    "hir_zeta_unequal",
    "kappa_of_w2",
    "numerical_jacobian",
    "profile_and_gains",
    "rotate",
    "rotation",
    "simulate_hir",
    "slip_w_jacobian",
]
