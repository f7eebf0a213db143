"""Closed-loop studies: ``simulate`` and its ``Log``, named scenarios, the summary
metrics.

``Log`` and ``simulate`` load the simulation when first used, so the light modules here
(``schema``, ``logfile``) import without Pinocchio or numba.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .simulation import Log as Log, simulate as simulate


def __getattr__(name: str) -> Any:
    if name in ("Log", "simulate"):
        return getattr(importlib.import_module("redteleop.sim.simulation"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Log", "simulate"]
