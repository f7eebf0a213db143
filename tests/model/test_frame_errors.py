"""Frames and joints that do not exist, named in the arguments or in a robot file: one
FrameError naming them readably; a known frame is accepted."""

from __future__ import annotations

import pytest

import redteleop
from redteleop import FrameError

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
