"""The delay compensations of force reflection by name (``redteleop.network.compensation``),
light to import: the scenario schema checks ``[channel] compensation`` against them
without loading the network's code. Each entry is a factory of a fresh
``DelayCompensation`` with its default parameters, imported when first made; a new
compensation is its own class and one line here."""

from ..registry import Registry

#: name -> factory of the compensation (``Registry``: "module:attribute", imported lazily).
REGISTRY: Registry = Registry("delay compensation", {
    "none": "redteleop.network.compensation:DelayCompensation",
    "predictor": "redteleop.network.compensation:Predictor",
    "observed-passivity": "redteleop.network.compensation:observed_passivity",
    "predictor+passivity": "redteleop.network.compensation:predictor_and_passivity",
})
#: The names, in registration order (what ``[channel] compensation`` accepts besides "auto").
COMPENSATIONS = REGISTRY.names()
