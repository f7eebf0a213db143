"""Errors raised by redteleop. Every one is a :class:`RedteleopError`.

An error raised during a closed-loop run (``redteleop.simulate``) also carries where the
run stopped: ``step``, ``time``, ``quantity`` and ``log``, the run up to that step.
"""

from __future__ import annotations

from typing import Any


class RedteleopError(Exception):
    """Base class of every error that redteleop raises on purpose.

    ``log``, ``step``, ``time`` and ``quantity`` stay at their defaults for bad input;
    ``simulate`` sets them when the error stops a run, and the message then names the
    step (and the time, when the original message did not already).
    """

    log: Any = None
    step: int = -1
    time: float = float("nan")
    quantity: str = ""

    def __str__(self) -> str:
        # args[0] directly: KeyError subclasses (FrameError) would otherwise quote it
        msg = str(self.args[0]) if len(self.args) == 1 else Exception.__str__(self)
        if self.step >= 0 and "step" not in msg:
            where = f"step {self.step}" if "t = " in msg else f"t = {self.time:.4f} s, step {self.step}"
            msg = f"{msg} ({where})"
        return msg


class RobotConfigError(RedteleopError, ValueError):
    """Unknown robot name or file, a URDF that does not load, a bad robot TOML."""


class FrameError(RedteleopError, KeyError):
    """Unknown frame or joint name."""


class ShapeError(RedteleopError, ValueError):
    """An array has the wrong shape."""


class NonFiniteError(RedteleopError, ValueError):
    """An array holds NaN or inf."""


class GainError(RedteleopError, ValueError):
    """Gains that are not positive, or that explicit integration cannot hold at this dt."""


class ScenarioError(RedteleopError, ValueError):
    """A scenario file with an unknown key, or a value of the wrong type or range."""


class SweepError(RedteleopError, ValueError):
    """A sweep spec that is not a sweep (bad [grid] / [random] block), or a results folder
    (``--out``) that records another sweep."""


class LogError(RedteleopError, ValueError):
    """A log file that cannot be read: missing, not an npz archive, truncated or damaged,
    or whose arrays and metadata disagree. The message names the file and the fault."""


class ForceModelError(RedteleopError):
    """A force model (a user's callable ``(t, q_i, v_i) -> F_i``) raised or returned a
    non-finite force during a run; ``simulate`` adds the time, the step and the log."""

    def __init__(self, message: str, quantity: str = "F"):
        super().__init__(message)
        self.quantity = quantity


class SingularityError(RedteleopError):
    """sigma_min(J_f) fell below the configured delta of Remark 2 (or the orientation
    coordinate reached its singularity)."""

    def __init__(self, message: str, sigma_min: float = float("nan"), delta: float = float("nan")):
        super().__init__(message)
        self.sigma_min = sigma_min
        self.delta = delta
        self.quantity = "sigma_min(J_f)" if sigma_min == sigma_min else "rotation angle"


class DivergenceError(RedteleopError):
    """A closed-loop run left the safe envelope. ``log`` holds the run up to that step;
    ``rows``, how many rows of it are complete (None: the rows before ``step``)."""

    def __init__(self, message: str, log: Any = None, step: int = -1, time: float = float("nan"),
                 quantity: str = "", rows: int | None = None):
        super().__init__(message)
        self.log = log
        self.step = step
        self.time = time
        self.quantity = quantity
        self.rows = rows


class ReproducibilityWarning(UserWarning):
    """A rerun (``redteleop run --from``) whose robot files or package versions differ
    from the ones the log records: the new log may not be bit-identical."""


class ScenarioWarning(UserWarning):
    """A scenario value that does not fit the arm it runs on and was replaced by a usable
    one (e.g. the default joint offsets of 7-joint arms on an arm of another n: zero)."""


class ArmWarning(UserWarning):
    """The pre-flight check of an arm's home pose (``redteleop.preflight``) found a pose
    that will work poorly: nearly singular, most of an effort limit spent on gravity,
    close to a joint limit. One line naming the quantity, the joint or direction and the
    number; a pose that cannot work is a :class:`RobotConfigError` instead."""


class ChannelError(RedteleopError, ValueError):
    """A network channel with a bad delay, jitter, loss or packet rate."""


class KeyFileError(RedteleopError, ValueError):
    """A site key file that is missing, malformed, or readable by others."""


class PacketError(RedteleopError, ValueError):
    """A packet layout declared wrongly, or a payload that does not fit its layout (the
    message names the layout, the size found and the size its fields make)."""


class HandshakeError(RedteleopError):
    """Two sites that cannot run together: no answer, or a protocol, robot, task, dt, packet
    layout or parameter that differs (the message names it)."""


class HandshakeTimeout(HandshakeError):
    """No answer from the other site within the handshake's wait."""


class FastPathWarning(UserWarning):
    """The compiled controller falls back to Python for part of its step (a sub-task or
    velocity field without a kernel function of its own): ``ctrl.fast_path`` is False."""


class CacheWarning(UserWarning):
    """A damaged entry of the compiled-code cache was discarded and is being recompiled."""
