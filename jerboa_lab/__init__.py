"""Jerboa Lab: telemetry, logging and experiment analysis for the Penn Jerboa hopping robot.

Heavy dependencies (viser, rerun, pymunk, cantools, mcap) are imported lazily by the modules that
need them, so ``import jerboa_lab`` and ``jerboa-lab --help`` stay fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from jerboa_lab.model.telemetry import Telemetry


def load(path: Any, *, profile: Any = None, **kwargs: Any) -> Telemetry:
    """Read any supported log (MCAP, candump, ASC, BLF, TRC, CSV) into the telemetry table."""
    from jerboa_lab.ingest import load as _load

    return _load(path, profile=profile, **kwargs)


__all__ = ["__version__", "load"]
