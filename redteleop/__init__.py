"""redteleop: control of a teleoperator whose master and slave are kinematically
redundant arms (RISE force observers, task-space control with a target system and user
assist, null-space and sub-task control), on Pinocchio models."""

from .errors import (CacheWarning, ChannelError, DivergenceError, FastPathWarning, ForceModelError, FrameError,
                     GainError, LogError, NonFiniteError, RedteleopError, ReproducibilityWarning, RobotConfigError,
                     ScenarioError, ShapeError, SingularityError, SweepError)
from ._jit import jitable
from .model import Snapshot, Teleoperator
from .robot import Arm, available_robots, load_robot_spec
from .controllers.paper import Gains, RedundantTeleopController
from .controllers.safety import SafetyLimits
from .controllers.protocol import Controller
from .sim.simulation import Log, simulate
from .network import Channel, TwoSites
from .sim.sweep import sweep
from . import forces
# the modules users reached as redteleop.scenario and redteleop.baselines before the
# subpackages
from .sim import scenario
from .sim.conditions import condition_report
from .sim.tune import tune
from .controllers import baselines

__version__ = "0.1.0"

__all__ = ["Arm", "CacheWarning", "Channel", "ChannelError", "Controller", "DivergenceError", "FastPathWarning",
           "ForceModelError", "FrameError", "GainError", "Gains", "Log", "LogError", "NonFiniteError",
           "RedteleopError", "RedundantTeleopController", "ReproducibilityWarning", "RobotConfigError",
           "SafetyLimits", "ScenarioError", "ShapeError", "SingularityError", "Snapshot", "SweepError",
           "Teleoperator", "TwoSites", "available_robots", "baselines", "condition_report", "forces", "jitable",
           "load_robot_spec", "scenario", "simulate", "sweep", "tune", "__version__"]
