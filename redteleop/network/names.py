"""The names of the delay compensations of force reflection
(``redteleop.network.compensation``), light to import: the scenario schema checks
``[channel] compensation`` against them without loading the network's code."""

COMPENSATIONS = ("none", "predictor", "observed-passivity", "predictor+passivity")
