"""Every error of the model layer is a RedteleopError (one ``except`` catches them all)."""

from __future__ import annotations

from redteleop import FrameError, NonFiniteError, RedteleopError, RobotConfigError, ShapeError, SingularityError


def test_every_error_is_a_redteleop_error():
    for cls in (RobotConfigError, FrameError, ShapeError, NonFiniteError, SingularityError):
        assert issubclass(cls, RedteleopError)
