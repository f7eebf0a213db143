"""Robot files that do not load (an unknown name, a missing path, an unknown key, TOML that
is not TOML or not text, a URDF that is not one or is missing, a value of the wrong type):
one RobotConfigError naming the file or the key, and what would be accepted."""

from __future__ import annotations

import re

import pytest

import redteleop
from redteleop import RobotConfigError

from tests.model._fixtures import PANDA_TOML, write_toml


@pytest.mark.parametrize("role", ["master", "slave"])
def test_unknown_robot_name(role):
    args = ("nosuchrobot", "panda") if role == "master" else ("panda", "nosuchrobot")
    with pytest.raises(RobotConfigError, match="nosuchrobot") as err:
        redteleop.Teleoperator(*args)
    # and the message says what would have been accepted
    assert "panda" in str(err.value) and "ur5" in str(err.value)


def test_nonexistent_toml_path(tmp_path):
    missing = tmp_path / "missing.toml"
    with pytest.raises(RobotConfigError, match=re.escape(str(missing))) as err:
        redteleop.Teleoperator(missing, "panda")
    assert "not found" in str(err.value)
    with pytest.raises(RobotConfigError, match="missing.toml"):
        redteleop.Teleoperator("panda", str(missing))


def test_copied_panda_toml_loads(tmp_path):
    """The fixtures below edit a copy of robots/panda.toml: the unedited copy must load."""
    tele = redteleop.Teleoperator(write_toml(tmp_path, PANDA_TOML), "panda")
    assert tele.master.n == 7


def _with_unknown_key(where: str) -> str:
    if where == "top level":
        return "colour = \"red\"\n" + PANDA_TOML
    if where == "[urdf]":
        return PANDA_TOML.replace("[urdf]\n", "[urdf]\ncolour = \"red\"\n")
    assert where == "[model]"
    return PANDA_TOML + "\ncolour = \"red\"\n"   # [limits] is commented out: last table is [model]


@pytest.mark.parametrize("where", ["top level", "[urdf]", "[model]"])
def test_toml_with_unknown_key(tmp_path, where):
    text = _with_unknown_key(where)
    assert text != PANDA_TOML
    with pytest.raises(RobotConfigError, match="colour") as err:
        redteleop.Teleoperator(write_toml(tmp_path, text), "panda")
    assert where in str(err.value)


def test_invalid_toml_syntax(tmp_path):
    with pytest.raises(RobotConfigError, match="not valid TOML"):
        redteleop.Teleoperator(write_toml(tmp_path, PANDA_TOML + "\n[[[oops\n"), "panda")


NOT_URDFS = {
    "plain text": "this is not a URDF at all\n",
    "xml, not a robot": '<?xml version="1.0"?>\n<notarobot><link name="a"/></notarobot>\n',
    "robot without links": '<?xml version="1.0"?>\n<robot name="r"></robot>\n',
}


@pytest.mark.parametrize("kind", list(NOT_URDFS))
@pytest.mark.parametrize("absolute", [False, True], ids=["relative", "absolute"])
def test_urdf_path_that_is_not_a_urdf(tmp_path, kind, absolute):
    urdf = tmp_path / "not_a_robot.urdf"
    urdf.write_text(NOT_URDFS[kind])
    target = str(urdf) if absolute else urdf.name
    text = PANDA_TOML.replace('example_robot_data = "panda"', f'path = "{target}"')
    assert text != PANDA_TOML
    with pytest.raises(RobotConfigError, match="not_a_robot.urdf") as err:
        redteleop.Teleoperator(write_toml(tmp_path, text), "panda")
    assert "does not load" in str(err.value)


def test_urdf_path_that_does_not_exist(tmp_path):
    text = PANDA_TOML.replace('example_robot_data = "panda"', 'path = "nowhere.urdf"')
    with pytest.raises(RobotConfigError, match="nowhere.urdf"):
        redteleop.Teleoperator(write_toml(tmp_path, text), "panda")


# Bad TOMLs whose values have the wrong type: RobotConfigError naming the key.
BAD_TOMLS_ESCAPING = {
    # robot.py:103-104 _check_keys(limits_t, ...) runs set(5): TypeError
    "limits is not a table": ("limits", PANDA_TOML.replace('name = "panda"', 'name = "panda"\nlimits = 5')),
    # robot.py:122 Path(3): TypeError
    "urdf path is not a string": ("path", PANDA_TOML.replace('example_robot_data = "panda"', "path = 3")),
}


@pytest.mark.parametrize("case", list(BAD_TOMLS_ESCAPING))
def test_bad_toml_value_types(tmp_path, case):
    key, text = BAD_TOMLS_ESCAPING[case]
    with pytest.raises(RobotConfigError, match=key):
        redteleop.Teleoperator(write_toml(tmp_path, text), "panda")


def test_toml_that_is_not_text(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"\xff\xfe\x00 not utf-8")
    with pytest.raises(RobotConfigError, match="binary.toml"):
        redteleop.Teleoperator(path, "panda")


def test_a_joint_locked_twice(tmp_path):
    """Pinocchio's reduction refuses it with a bare ValueError; the file's error names it."""
    text = PANDA_TOML.replace('"panda_finger_joint2"]', '"panda_finger_joint1"]')
    assert text != PANDA_TOML
    path = write_toml(tmp_path, text)
    with pytest.raises(RobotConfigError, match="locked_joints names joint 'panda_finger_joint1' twice") as err:
        redteleop.Arm(path)
    assert str(path) in str(err.value)
