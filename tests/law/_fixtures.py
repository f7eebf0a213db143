"""Set-ups shared by the law's free-running test, the fast path's fallbacks and the copies
of a controller: subclasses that keep the kernel's functions, and a
start with the master and the slave apart."""

from __future__ import annotations

from redteleop.fields import CircleField
from redteleop.subtasks import JointLimits

DT = 1e-3


class MyJointLimits(JointLimits):
    """A subclass with no change of the evaluation: keeps the kernel's function."""


class MyCircle(CircleField):
    """A subclass with no change of the evaluation."""


def _q0(tele):
    q0 = tele.q_home.copy()
    q0[tele.slices[0]][[1, 3]] += (0.08, 0.08)      # master and slave start apart, so
    q0[tele.slices[1]][[1, 3]] += (-0.08, 0.1)      # "current" takes the master's x
    return q0
