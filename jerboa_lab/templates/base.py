"""What every template module shares: the error type and the profile-with-gains lookup."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

from jerboa_lab.errors import JerboaError

if TYPE_CHECKING:
    from jerboa_lab.model.profile import Profile


class TemplateError(JerboaError, ValueError):
    """Template parameters for which the requested quantity does not exist (e.g. no limit cycle)."""


def profile_and_gains(
    profile: Profile | str | None, gains: Mapping[str, float] | None
) -> tuple[Profile, dict[str, float]]:
    from jerboa_lab.model.profile import load_profile

    p = load_profile(profile)
    g = p.default_gains()
    if gains:
        g.update({k: float(v) for k, v in gains.items()})
    return p, g
