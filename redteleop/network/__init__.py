"""Master and slave at two sites joined by a network: the :class:`Channel` (delay, jitter,
loss, packet rate) and :class:`TwoSites` (the law split per site, with a passivity
observer, an optional time-domain passivity controller and the delay compensation of
force reflection, ``redteleop.network.compensation``)."""

from .channel import Channel, Counts, Received
from .compensation import ContactWeight, DelayCompensation, ObservedPassivity, Predictor
from .sites import CHANNEL_SIGNALS, COMPENSATION_SIGNALS, CouplingPorts, JointPorts, TwoSites, copy_controller

__all__ = ["CHANNEL_SIGNALS", "COMPENSATION_SIGNALS", "Channel", "ContactWeight", "CouplingPorts", "Counts",
           "DelayCompensation", "JointPorts", "ObservedPassivity", "Predictor", "Received", "TwoSites",
           "copy_controller"]
