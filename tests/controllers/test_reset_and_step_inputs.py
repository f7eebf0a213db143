"""The controller's reset and step inputs: a step before reset, a start outside the joint
limits, a state of the wrong shape or type or with NaN/inf is one error naming the call,
the argument, the entry and what was expected."""

from __future__ import annotations

import math

import numpy as np
import pytest

from redteleop import NonFiniteError, RedteleopError, RedundantTeleopController, ShapeError

from tests.controllers._fixtures import controller_fixture, panda_fixture  # noqa: F401 - pytest fixtures, used as arguments
from tests.sim._fixtures import assert_names


def test_step_before_reset(panda):
    ctrl = RedundantTeleopController(panda, 1e-3, backend="numpy")
    with pytest.raises(RedteleopError) as err:
        ctrl.step(0.0, panda.q_home, np.zeros(panda.nv))
    assert_names(err.value, "reset", "before step")


@pytest.mark.parametrize("joint", [0, 6, 9])
def test_reset_outside_joint_limits(panda, controller, joint):
    q0 = panda.q_home.copy()
    q0[joint] = panda.upper[joint] + 0.1
    with pytest.raises(RedteleopError) as err:
        controller.reset(q0)
    assert_names(err.value, f"q0[{joint}]", "outside the joint limits",
                 f"{panda.lower[joint]:.4f}", f"{panda.upper[joint]:.4f}")


@pytest.mark.parametrize("which, bad, error, parts", [
    ("q", np.zeros(3), ShapeError, ["reset: q", "(14,)", "(3,)"]),
    ("v", np.zeros((14, 1)), ShapeError, ["reset: v", "(14,)", "(14, 1)"]),
    ("q", "home", ShapeError, ["reset: q", "numeric array", "str"]),
    ("v", np.r_[np.zeros(13), np.nan], NonFiniteError, ["reset: v", "NaN or inf", "[13]"]),
])
def test_reset_bad_state(panda, controller, which, bad, error, parts):
    q, v = panda.q_home, np.zeros(panda.nv)
    with pytest.raises(error) as err:
        controller.reset(bad if which == "q" else q, bad if which == "v" else v)
    assert_names(err.value, *parts)


@pytest.mark.parametrize("which, index, value, error", [
    ("q", None, None, ShapeError), ("v", None, None, ShapeError),
    ("q", 2, math.nan, NonFiniteError), ("v", 5, math.inf, NonFiniteError), ("v", 11, -math.inf, NonFiniteError),
])
def test_step_bad_state(panda, controller, which, index, value, error):
    controller.reset(panda.q_home)
    q, v = panda.q_home.copy(), np.zeros(panda.nv)
    if index is None:
        bad = np.zeros(panda.nv - 1)
    else:
        bad = (q if which == "q" else v).copy()
        bad[index] = value
    args = (bad, v) if which == "q" else (q, bad)
    with pytest.raises(error) as err:
        controller.step(0.0, *args)
    assert_names(err.value, f"step: {which}")
    if index is not None:
        assert_names(err.value, "NaN or inf", f"[{index}]")
    else:
        assert_names(err.value, "(14,)", "(13,)")
