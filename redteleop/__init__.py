"""redteleop: control of a teleoperator whose master and slave are kinematically
redundant arms (RISE force observers, task-space control with a target system and user
assist, null-space and sub-task control), on Pinocchio models."""

from .errors import (CacheWarning, DivergenceError, ForceModelError, FrameError, GainError, LogError, NonFiniteError,
                     RedteleopError, ReproducibilityWarning, RobotConfigError, ScenarioError, ShapeError,
                     SingularityError)
from .model import Snapshot, Teleoperator
from .robot import Arm, available_robots, load_robot_spec
from .controllers.paper import Gains, RedundantTeleopController
from .controllers.protocol import Controller
from .sim.simulation import Log, simulate
from . import forces
# the modules users reached as redteleop.scenario and redteleop.baselines before the
# subpackages
from .sim import scenario
from .controllers import baselines

__version__ = "0.1.0"

__all__ = ["Arm", "CacheWarning", "Controller", "DivergenceError", "ForceModelError", "FrameError", "GainError", "Gains", "Log",
           "LogError", "NonFiniteError",
           "RedteleopError", "RedundantTeleopController", "ReproducibilityWarning", "RobotConfigError",
           "ScenarioError", "ShapeError", "SingularityError", "Snapshot", "Teleoperator", "available_robots",
           "baselines", "forces", "load_robot_spec", "scenario", "simulate", "__version__"]
