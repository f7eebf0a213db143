"""Master and slave at two sites joined by a network: the :class:`Channel` (delay, jitter,
loss, packet rate) and :class:`TwoSites` (the law split per site, with a passivity
observer and an optional time-domain passivity controller)."""

from .channel import Channel, Counts, Received
from .sites import CHANNEL_SIGNALS, CouplingPorts, JointPorts, TwoSites, copy_controller

__all__ = ["CHANNEL_SIGNALS", "Channel", "CouplingPorts", "Counts", "JointPorts", "Received", "TwoSites",
           "copy_controller"]
