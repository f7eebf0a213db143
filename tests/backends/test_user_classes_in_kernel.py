"""Users' classes and the compiled step: a subclass that changes nothing keeps the fast
path; one that overrides the evaluation falls back to Python, says why once and computes
the same torque; kernel parameters that are not a finite 1-D vector are refused."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import redteleop as rt
from redteleop import RedundantTeleopController, Teleoperator
from redteleop.subtasks import JointLimits

from tests.compiled import compiled
from tests.law._fixtures import DT, MyCircle, MyJointLimits, _q0
from tests.user_classes import Posture


class LoggedJointLimits(JointLimits):
    """A subclass that overrides the evaluation: the kernel cannot know it, so the step
    falls back to Python for it."""

    def evaluate(self, q, v):
        return super().evaluate(q, v)


@compiled
def test_subclasses_keep_the_fast_path_and_overrides_warn_once():
    """A subclass without changes runs in the kernel; one that overrides the evaluation
    falls back to Python, says why once (FastPathWarning) and computes the same torque.
    (Both steps are the shipped kernel of panda/panda's position task: a Python sub-task
    leaves the shipped kernel function in its place.)"""
    tele = Teleoperator("panda", "panda")
    backend = "numba"
    plain = RedundantTeleopController(tele, DT, subtask=MyJointLimits, assist=MyCircle(), backend=backend)
    assert plain.fast_path == (backend == "numba") and plain.fast_path_reasons == ()
    rt.controllers.law_model._WARNED.clear()
    with pytest.warns(rt.FastPathWarning, match="LoggedJointLimits overrides evaluate") if backend == "numba" \
            else warnings.catch_warnings():
        slow = RedundantTeleopController(tele, DT, subtask=LoggedJointLimits, assist=MyCircle(), backend=backend)
    assert not slow.fast_path and "LoggedJointLimits overrides evaluate" in slow.fast_path_reasons[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error", rt.FastPathWarning)  # once: not again
        RedundantTeleopController(tele, DT, subtask=LoggedJointLimits, assist=MyCircle(), backend=backend)
    q, v = _q0(tele), np.full(tele.nv, 0.1)
    for c in (plain, slow):
        c.reset(q, v, t0=-0.5)
    for k in range(3):  # the same function, as numpy (Python) or loops (kernel): equal to rounding
        np.testing.assert_allclose(plain.step(k * DT, q, v), slow.step(k * DT, q, v), rtol=1e-13, atol=1e-13)


def test_bad_kernel_parameters_are_refused():
    class Broken(Posture):
        def jit_params(self):
            return np.full((2, 3), np.nan)

    tele = Teleoperator("panda", "panda")
    with pytest.raises(rt.RedteleopError, match="Broken.jit_params\\(\\) must give a finite 1-D vector"):
        RedundantTeleopController(tele, DT, subtask=Broken)
