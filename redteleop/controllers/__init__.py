"""Controllers: the ``Controller`` protocol, the paper's controller and the baselines it
is compared with."""

from .paper import Gains, RedundantTeleopController, check_gains
from .protocol import Controller, check_controller

__all__ = ["Controller", "Gains", "RedundantTeleopController", "check_controller", "check_gains"]
