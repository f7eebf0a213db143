"""``simulate``'s arguments: a dt or a duration that is not a positive number, a dt other
than the controller's, a start outside the joint limits: one RedteleopError naming the value."""

from __future__ import annotations

import math

import pytest

import redteleop
from redteleop import RedteleopError

from tests.controllers._fixtures import controller_fixture, panda_fixture  # noqa: F401 - pytest fixtures, used as arguments
from tests.sim._fixtures import assert_names


@pytest.mark.parametrize("kwargs, parts", [
    ({"dt": 0.0}, ["dt must be > 0", "0.0"]),
    ({"dt": -1e-3}, ["dt must be > 0", "-0.001"]),
    ({"duration": 0.0}, ["duration must be > 0", "0.0"]),
    ({"duration": math.nan}, ["duration must be > 0", "nan"]),
    ({"dt": 2e-3}, ["dt = 0.002", "controller's dt = 0.001"]),
    ({"dt": "fast"}, ["dt must be a number", "fast"]),
])
def test_simulate_bad_arguments(panda, controller, kwargs, parts):
    with pytest.raises(RedteleopError) as err:
        redteleop.simulate(panda, controller, panda.q_home, **{"duration": 0.01, **kwargs})
    assert_names(err.value, *parts)


def test_simulate_start_outside_joint_limits(panda, controller):
    q0 = panda.q_home.copy()
    q0[3] = panda.lower[3] - 0.05
    with pytest.raises(RedteleopError) as err:
        redteleop.simulate(panda, controller, q0, duration=0.01)
    assert_names(err.value, "q0[3]", "outside the joint limits")
