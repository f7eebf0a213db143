"""Robot limits that make no sense (a velocity limit of zero, a negative effort, lower >=
upper, a home outside the limits, a negative armature): one RobotConfigError naming the
file, the joint and the value."""

from __future__ import annotations

import re

import pytest

import redteleop
from redteleop import RobotConfigError

from tests.model._fixtures import PANDA_TOML
from tests.sim._fixtures import assert_names


@pytest.mark.parametrize("extra, parts", [
    ("[limits]\nvelocity = [2.0, 2.0, 2.0, 0.0, 2.0, 2.0, 2.0]", ["velocity limit of joint 3", "panda_joint4", "positive"]),
    ("[limits]\neffort = [87, 87, 87, 87, -12, 12, 12]", ["effort limit of joint 4", "panda_joint5", "-12"]),
    ("[limits]\nlower = [0, -1, -1, -3, -1, 0, 0]\nupper = [0, 1, 1, 0, 1, 3, 3]", ["joint 0", "lower limit 0 >= upper limit 0"]),
    ("[limits]\nupper = [2.8, 1.7, 2.8, -3.0, 2.8, 3.7, 2.8]", ["[model] home of joint 3", "-2.35", "outside its limits"]),
])
def test_robot_limits_that_make_no_sense(tmp_path, extra, parts):
    path = tmp_path / "robot.toml"
    path.write_text(PANDA_TOML + "\n" + extra + "\n")
    with pytest.raises(RobotConfigError) as err:
        redteleop.Teleoperator(path, "panda")
    assert_names(err.value, "robot.toml", *parts)


def test_negative_armature(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text(re.sub(r"armature = \[[^\]]*\]", "armature = [0.1, 0.1, -0.1, 0.1, 0.1, 0.1, 0.1]", PANDA_TOML))
    with pytest.raises(RobotConfigError) as err:
        redteleop.Teleoperator(path, "panda")
    assert_names(err.value, "armature", ">= 0", "-0.1")
