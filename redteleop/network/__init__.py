"""Master and slave at two sites joined by a network: the :class:`Channel` (delay, jitter,
loss, packet rate) and :class:`TwoSites` (the law split per site, with a passivity
observer, an optional time-domain passivity controller and the delay compensation of
force reflection, ``redteleop.network.compensation``)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .channel import Channel, Counts, Received

if TYPE_CHECKING:
    from .compensation import ContactWeight, DelayCompensation, ObservedPassivity, Predictor
    from .sites import CHANNEL_SIGNALS, COMPENSATION_SIGNALS, CouplingPorts, JointPorts, TwoSites, copy_controller

#: Loaded when first used (they need Pinocchio; the scenario schema and the channel do not).
_LAZY = {**dict.fromkeys(("ContactWeight", "DelayCompensation", "ObservedPassivity", "Predictor"), "compensation"),
         **dict.fromkeys(("CHANNEL_SIGNALS", "COMPENSATION_SIGNALS", "CouplingPorts", "JointPorts", "TwoSites",
                          "copy_controller"), "sites")}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = ["CHANNEL_SIGNALS", "COMPENSATION_SIGNALS", "Channel", "ContactWeight", "CouplingPorts", "Counts",
           "DelayCompensation", "JointPorts", "ObservedPassivity", "Predictor", "Received", "TwoSites",
           "copy_controller"]
