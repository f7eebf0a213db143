"""Every error of the model layer: the named class, and a message that names the problem."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import redteleop
from redteleop import (FrameError, NonFiniteError, RedteleopError, RobotConfigError, ShapeError,
                       SingularityError)

ROBOTS = Path(__file__).resolve().parent.parent / "robots"
PANDA_TOML = (ROBOTS / "panda.toml").read_text()


@pytest.fixture(scope="module")
def panda_panda():
    return redteleop.Teleoperator("panda", "panda")


def write_toml(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_every_error_is_a_redteleop_error():
    for cls in (RobotConfigError, FrameError, ShapeError, NonFiniteError, SingularityError):
        assert issubclass(cls, RedteleopError)


# -- robot files ---------------------------------------------------------------------------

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


# -- frames and joints ---------------------------------------------------------------------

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


# -- arrays ----------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", ["short", "long", "2d"])
@pytest.mark.parametrize("which", ["q", "v"])
def test_state_of_wrong_shape(panda_panda, bad, which):
    tele = panda_panda
    nv = tele.nv
    arr = {"short": np.zeros(nv - 1), "long": np.zeros(nv + 1), "2d": np.zeros((1, nv))}[bad]
    q, v = tele.q_home, np.zeros(nv)
    args = (arr, v) if which == "q" else (q, arr)
    with pytest.raises(ShapeError) as err:
        tele.compute(*args)
    msg = str(err.value)
    assert msg.startswith(f"{which}:"), msg
    assert f"({nv},)" in msg and str(arr.shape) in msg, msg


def test_state_that_is_not_numeric(panda_panda):
    with pytest.raises(ShapeError, match=r"q: expected a numeric array of shape \(14,\)"):
        panda_panda.compute(["a"] * 14, np.zeros(14))


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("which", ["q", "v"])
def test_state_not_finite(panda_panda, which, value):
    tele = panda_panda
    q, v = tele.q_home.copy(), np.zeros(tele.nv)
    (q if which == "q" else v)[9] = value
    with pytest.raises(NonFiniteError) as err:
        tele.compute(q, v)
    msg = str(err.value)
    assert msg.startswith(f"{which}:") and "non-finite" in msg and "[9]" in msg, msg


# -- singularities --------------------------------------------------------------------------

def _assert_singularity_message(err, sigma: float, delta: float) -> None:
    msg = str(err.value)
    assert f"{sigma:.3g}" in msg and f"{delta:.3g}" in msg and "delta" in msg, msg
    assert err.value.sigma_min == pytest.approx(sigma, rel=1e-12)
    assert err.value.delta == delta


def test_near_singular_stretched_panda():
    """Panda fully stretched (all joints 0, joint 4 at its upper limit -0.0698).

    Measured sigma_min(J_f) there: 0.179 (position task), so it is *not* below the default
    delta = 1e-3: the end-effector sits 0.088 m off the arm's axis (flange offset), which
    keeps the position Jacobian full rank. The test then raises delta above it.
    """
    tele = redteleop.Teleoperator("panda", "panda")
    q = tele.q_home.copy()
    q[tele.slices[0]] = 0.0
    q[3] = tele.upper[3]
    assert tele.upper[3] == pytest.approx(-0.0698)
    v = np.zeros(tele.nv)
    sigma = tele.compute(q, v, check=False).sigma_min
    sigma_home = tele.compute(tele.q_home, v).sigma_min
    assert sigma < sigma_home  # closer to a singularity than the home pose ...
    if sigma < tele.delta:     # ... but (measured) not below 1e-3
        delta = tele.delta
    else:
        delta = 1.5 * sigma
        tele = redteleop.Teleoperator("panda", "panda", delta=delta)
    with pytest.raises(SingularityError) as err:
        tele.compute(q, v)
    _assert_singularity_message(err, sigma, delta)
    tele.compute(tele.q_home, v)  # home stays accepted with the raised delta


def test_singular_ur5_wrist_with_default_delta():
    """A true singularity inside the limits: UR5 wrist (joint 5 = 0) in the pose task."""
    tele = redteleop.Teleoperator("panda", "ur5", task="pose")
    q = tele.q_home.copy()
    q[tele.n[0] + 4] = 0.0
    v = np.zeros(tele.nv)
    assert np.all(q >= tele.lower) and np.all(q <= tele.upper)
    sigma = tele.compute(q, v, check=False).sigma_min
    assert sigma < 1e-6
    with pytest.raises(SingularityError) as err:
        tele.compute(q, v)
    _assert_singularity_message(err, sigma, tele.delta)


def test_pose_rotation_beyond_limit():
    """The orientation coordinate log3 is refused near its singularity at pi."""
    from redteleop.law.coordinates import ROTATION_ANGLE_LIMIT

    tele = redteleop.Teleoperator("panda", "panda", task="pose")
    q = tele.q_home.copy()
    q[6] -= 3.05  # flange joint, 0.785 -> -2.265 (limit -2.897): 3.05 rad about the tool axis
    assert q[6] > tele.lower[6]
    snap = tele.compute(q, np.zeros(tele.nv), check=False)
    angle = np.linalg.norm(snap.x[3:6])
    assert angle > ROTATION_ANGLE_LIMIT
    with pytest.raises(SingularityError, match="rotated") as err:
        tele.compute(q, np.zeros(tele.nv))
    assert f"{angle:.3f}" in str(err.value)


# -- options -----------------------------------------------------------------------------------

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
