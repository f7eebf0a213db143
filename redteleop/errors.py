"""Errors raised by redteleop. Every one is a :class:`RedteleopError`."""

from __future__ import annotations

from typing import Any


class RedteleopError(Exception):
    """Base class of every error that redteleop raises on purpose."""


class RobotConfigError(RedteleopError, ValueError):
    """Unknown robot name or file, a URDF that does not load, a bad robot TOML."""


class FrameError(RedteleopError, KeyError):
    """Unknown frame or joint name."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class ShapeError(RedteleopError, ValueError):
    """An array has the wrong shape."""


class NonFiniteError(RedteleopError, ValueError):
    """An array holds NaN or inf."""


class GainError(RedteleopError, ValueError):
    """Gains that are not positive, or that explicit integration cannot hold at this dt."""


class ScenarioError(RedteleopError, ValueError):
    """A scenario file with an unknown key, or a value of the wrong type or range."""


class SingularityError(RedteleopError):
    """sigma_min(J_f) fell below the configured delta of Remark 2 (or the orientation
    coordinate reached its singularity)."""

    def __init__(self, message: str, sigma_min: float = float("nan"), delta: float = float("nan")):
        super().__init__(message)
        self.sigma_min = sigma_min
        self.delta = delta


class DivergenceError(RedteleopError):
    """A closed-loop run left the safe envelope. ``log`` holds the run up to that step."""

    def __init__(self, message: str, log: Any = None, step: int = -1, time: float = float("nan"),
                 quantity: str = ""):
        super().__init__(message)
        self.log = log
        self.step = step
        self.time = time
        self.quantity = quantity
