"""The task option: an unknown task is refused naming the known ones; an arm with fewer
joints than the task has dimensions (n < m) is refused for that task only."""

from __future__ import annotations

import re

import pytest

import redteleop
from redteleop import RedteleopError

from tests.model._fixtures import write_toml
from tests.paths import ROBOTS


@pytest.mark.parametrize("task", ["torque", "Position", ""])
def test_unknown_task(task):
    with pytest.raises(RedteleopError, match=re.escape(repr(task))) as err:
        redteleop.Teleoperator("panda", "panda", task=task)
    assert "pose" in str(err.value) and "position" in str(err.value)


def test_square_arm_refused_when_n_below_m(tmp_path):
    """n < m: a 6-DOF arm cannot do a 6-D task with a joint locked (UR5, 5 joints left)."""
    text = (ROBOTS / "ur5.toml").read_text()
    text = text.replace("locked_joints = []", 'locked_joints = ["wrist_3_joint"]')
    text = re.sub(r"home = \[([^\]]*), 0\.0\]", r"home = [\1]", text)
    text = text.replace("armature = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]", "armature = [0.1, 0.1, 0.1, 0.1, 0.1]")
    text = re.sub(r"(lower|upper) = \[(.*), ([-0-9.]+)\]", r"\1 = [\2]", text)
    path = write_toml(tmp_path, text, "ur5_locked.toml")
    assert redteleop.Teleoperator("panda", path, task="position").slave.n == 5
    with pytest.raises(RedteleopError, match="n = 5 < m = 6"):
        redteleop.Teleoperator("panda", path, task="pose")
