"""What ``redteleop robot new`` is told: every ``--lock`` counts (repeated, comma or space
separated) and a joint locked twice or not in the URDF is one line, exit 2; a misspelt
``--frame`` is one line suggesting, once, the frames a joint moves, closest name first; an
example-robot-data name that loads another robot's URDF says so on the terminal, naming
the file loaded."""

from __future__ import annotations

import ast
import re
import tomllib

import pinocchio as pin
import pytest

from redteleop import cli
from redteleop.robot import example_robot_data_alias, example_robot_data_urdf


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, lines
    return lines[0]


@pytest.mark.parametrize("lock", [["--lock", "gripper", "--lock", "wrist_roll"], ["--lock", "gripper,wrist_roll"],
                                  ["--lock", "gripper wrist_roll"], ["--lock", "gripper, wrist_roll"]],
                         ids=["repeated", "comma", "space", "comma-space"])
def test_every_lock_counts(tmp_path, capsys, lock):
    """SO-101 (6 joints) with its gripper and wrist roll locked has n = 4, however the two
    are given: a repeated --lock kept only the last one."""
    out = tmp_path / "so101.toml"
    assert cli.main(["robot", "new", "so101", "--frame", "gripper_frame_link", *lock, "--out", str(out)]) == 0
    spec = tomllib.loads(out.read_text(encoding="utf-8"))
    assert spec["model"]["locked_joints"] == ["gripper", "wrist_roll"]
    assert len(spec["model"]["home"]) == 4 and "(n = 4)" in spec["description"]


@pytest.mark.parametrize("source, lock, parts", [
    ("so101", ["--lock", "gripper", "--lock", "gripper"], ["one joint 2 times", "'gripper', 'gripper'"]),
    ("so101", ["--lock", "gripper,wrist_roll", "--lock", "gripper"], ["one joint 2 times"]),
    # SO-100's joint "gripper" shares its name with a link: it is also "gripper_joint"
    ("so100", ["--lock", "gripper", "--lock", "gripper_joint"], ["one joint 2 times", "'gripper', 'gripper_joint'"]),
    ("so101", ["--lock", "gripper", "--lock", "wrist_rol"], ["unknown joint 'wrist_rol'", "wrist_roll"]),
], ids=["twice", "twice-across-flags", "twice-renamed", "unknown"])
def test_a_joint_twice_or_unknown_is_one_line(tmp_path, capsys, source, lock, parts):
    out = tmp_path / "arm.toml"
    assert cli.main(["robot", "new", source, "--frame", "gripper", *lock, "--out", str(out)]) == 2
    line = _error_line(capsys)
    assert line.startswith("redteleop: RobotConfigError: --lock")
    for part in parts:
        assert part in line, (part, line)
    assert not out.exists()


def test_misspelt_frame_suggests_moving_frames_by_closeness_once(tmp_path, capsys):
    """TIAGo (a mobile base: wheels, a laser on the base): the model's last frames are the
    wheels' and the laser's; the suggestions are frames a joint moves, the one a letter
    away first, listed once."""
    out = tmp_path / "tiago.toml"
    assert cli.main(["robot", "new", "tiago_no_hand", "--frame", "arm_tool_lnk", "--out", str(out)]) == 2
    line = _error_line(capsys)
    assert "unknown frame 'arm_tool_lnk'" in line and line.count("[") == 1 and "candidates" not in line
    suggested = ast.literal_eval(re.search(r"e\.g\. (\[.*?\])", line).group(1))
    assert suggested[0] == "arm_tool_link" and len(suggested) > 1
    model = pin.buildModelFromUrdf(str(example_robot_data_urdf("tiago_no_hand")[0]))
    assert all(model.frames[model.getFrameId(name)].parentJoint > 0 for name in suggested)
    assert not any("laser" in name for name in suggested)
    assert not out.exists()


def test_a_name_for_another_robots_urdf_says_which_file(tmp_path, capsys):
    """example-robot-data's "ur3" loads ur5_robot.urdf: the terminal says so in one line
    naming that file, and the file's first comment still does."""
    out = tmp_path / "ur3.toml"
    assert cli.main(["robot", "new", "ur3", "--frame", "tool0", "--out", str(out)]) == 0
    said = [line for line in capsys.readouterr().out.splitlines() if "ur5_robot.urdf" in line]
    assert len(said) == 1 and "'ur3'" in said[0] and "'ur5'" in said[0]
    first = out.read_text(encoding="utf-8").splitlines()[0]
    assert "example-robot-data's ur5_robot.urdf" in first and "'ur3'" in first


@pytest.mark.parametrize("name, alias", [("ur3", "ur5"), ("ur5", None), ("ur3_gripper", None), ("talos_arm", None),
                                         ("anymal_c", None)])
def test_which_names_load_another_robots_urdf(name, alias):
    """Only a name whose file another name loads and is named after (ur3: ur5_robot.urdf)
    is another robot's; a file named otherwise but loaded by one name is the robot's own."""
    assert example_robot_data_alias(name) == alias
