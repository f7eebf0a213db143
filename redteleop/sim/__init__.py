"""Closed-loop studies: ``simulate`` and its ``Log``, named scenarios, the summary
metrics."""

from .simulation import Log, simulate

__all__ = ["Log", "simulate"]
