"""Frames and joints that do not exist, named in the arguments or in a robot file: one
FrameError naming them readably; a known frame is accepted."""

from __future__ import annotations

import ast

import pytest

import redteleop
from redteleop import FrameError, cli

from tests.model._fixtures import PANDA_TOML, write_toml


@pytest.mark.parametrize("frames", [("nosuchframe", None), (None, "nosuchframe")],
                         ids=["master", "slave"])
def test_unknown_frame(frames):
    with pytest.raises(FrameError, match="nosuchframe") as err:
        redteleop.Teleoperator("panda", "ur5", frames=frames)
    assert "'nosuchframe'" in str(err.value)  # readable, not KeyError's quoted repr


def test_known_frame_is_accepted():
    tele = redteleop.Teleoperator("panda", "panda", frames=("panda_link8", None))
    assert tele.master.frame == "panda_link8" and tele.slave.frame == "panda_hand_tcp"


def test_unknown_locked_joint(tmp_path):
    text = PANDA_TOML.replace('"panda_finger_joint2"]', '"nosuchjoint"]')
    assert text != PANDA_TOML
    with pytest.raises(FrameError, match="nosuchjoint") as err:
        redteleop.Teleoperator(write_toml(tmp_path, text), "panda")
    assert "locked_joints" in str(err.value)


def test_unknown_frame_in_toml(tmp_path):
    text = PANDA_TOML.replace('frame = "panda_hand_tcp"', 'frame = "nosuchframe"')
    with pytest.raises(FrameError, match="nosuchframe"):
        redteleop.Teleoperator(write_toml(tmp_path, text), "panda")


def _suggested(message: str) -> list[str]:
    assert message.count("e.g. [") == 1, message
    return ast.literal_eval(message.split("e.g. ", 1)[1].split("]", 1)[0] + "]")


def test_unknown_frame_suggests_the_closest_moving_frames():
    """A look-up by name other than the tool's (a sub-task's, a force's) suggests frames a
    joint moves, the name a letter away first."""
    arm = redteleop.Arm("panda")
    with pytest.raises(FrameError) as err:
        arm.frame_index("panda_lnk3")
    suggested = _suggested(str(err.value))
    assert suggested[0] == "panda_link3" and len(suggested) > 1
    assert all(arm.model.frames[arm.model.getFrameId(name)].parentJoint > 0 for name in suggested)


def test_unknown_subtask_frame_on_the_command_line(tmp_path, capsys):
    scenario = tmp_path / "obstacle.toml"
    scenario.write_text('name = "obstacle"\n[subtask]\ntype = "obstacle"\nframe = "panda_lnk3"\n')
    assert cli.main(["run", str(scenario)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "[subtask] frame" in err
    assert _suggested(err)[0] == "panda_link3"
