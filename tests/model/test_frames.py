"""Frame names (``redteleop.frames``): a URDF whose links and joints share names loads with
every name made unique, the link keeping its name wherever it comes in Pinocchio's frame
list, so that a frame name in a robot file is the link's (its body frame, at the link's
place), and a locked joint is still found by its URDF name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import redteleop as rt
from redteleop.errors import FrameError
from redteleop.frames import disambiguate, frame_id

H, L1, L2 = 0.1, 0.4, 0.3

#: Clashes of three kinds, each with the joint's frame BEFORE the link's in Pinocchio's list
#: (a joint's frame is added before its child link's): the revolute joint "reach" (the
#: shoulder) and the tool link "reach" at the forearm's end, far from it; the fixed joint
#: "flange" and its own child link; and a link already named "reach_joint", the name the
#: joint would get.
URDF = """<robot name="clash">
  <link name="base"/>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="turret"/><axis xyz="0 0 1"/>{lim}</joint>
  <link name="turret">{inertial}</link>
  <joint name="cam_mount" type="fixed"><parent link="turret"/><child link="reach_joint"/><origin xyz="0 0.05 0"/></joint>
  <link name="reach_joint"/>
  <joint name="reach" type="revolute"><parent link="turret"/><child link="upper"/>
    <origin xyz="0 0 {H}"/><axis xyz="0 1 0"/>{lim}</joint>
  <link name="upper">{inertial}</link>
  <joint name="bend" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="{L1} 0 0"/>
    <axis xyz="0 1 0"/>{lim}</joint>
  <link name="fore">{inertial}</link>
  <joint name="reach_mount" type="fixed"><parent link="fore"/><child link="reach"/><origin xyz="{L2} 0 0"/></joint>
  <link name="reach"/>
  <joint name="flange" type="fixed"><parent link="reach"/><child link="flange"/><origin xyz="0.05 0 0"/></joint>
  <link name="flange"/>
</robot>
"""
INERTIAL = ('<inertial><mass value="1"/><origin xyz="0.1 0 0"/>'
            '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>')
HOME = (0.3, -0.4, 0.9)


def write(folder: Path, frame: str = "reach", locked: tuple[str, ...] = (), home=HOME) -> Path:
    lim = '<limit lower="-2.5" upper="2.5" effort="50" velocity="2"/>'
    (folder / "clash.urdf").write_text(URDF.format(lim=lim, inertial=INERTIAL, H=H, L1=L1, L2=L2))
    lock = f"locked_joints = {list(locked)}\nlocked_values = {[0.5] * len(locked)}\n" if locked else ""
    path = folder / "clash.toml"
    path.write_text(f'name = "clash"\n[urdf]\npath = "clash.urdf"\n[model]\nframe = "{frame}"\n'
                    f"home = {[float(x) for x in home]}\n{lock}")
    return path


def raw_model(folder: Path) -> pin.Model:
    write(folder)
    return pin.buildModelFromUrdf(str(folder / "clash.urdf"))


def tool_point(yaw: float, shoulder: float, elbow: float, length: float = L1 + L2) -> np.ndarray:
    """Where the link "reach" is: a rotation by b about y turns x to (cos b, 0, -sin b)."""
    def along(b):
        return np.array([np.cos(yaw) * np.cos(b), np.sin(yaw) * np.cos(b), -np.sin(b)])
    return np.array([0.0, 0.0, H]) + L1 * along(shoulder) + (length - L1) * along(shoulder + elbow)


def frames_named(model: pin.Model, name: str) -> list[tuple[int, pin.FrameType]]:
    return [(i, f.type) for i, f in enumerate(model.frames) if f.name == name]


def test_the_premise_the_joints_frame_comes_first(tmp_path):
    """Pinocchio lists the joint's frame of each clashing name before the link's: the case the
    SO-100 (its link first) does not test."""
    model = raw_model(tmp_path)
    for name, joint_type in (("reach", pin.FrameType.JOINT), ("flange", pin.FrameType.FIXED_JOINT)):
        types = [t for _, t in frames_named(model, name)]
        assert types == [joint_type, pin.FrameType.BODY], (name, types)


def test_the_link_keeps_its_name_and_the_joints_are_renamed(tmp_path):
    """After disambiguate: every frame name once; "reach" and "flange" are the links' body
    frames; the joints' frames are NAME_joint, NAME_fixed_joint, the revolute joint's own
    name with them ("reach_joint" taken by a link: "reach_joint2"), and the renamed joint is
    returned for the robot file's locked_joints (a fixed joint has no joint name to rename)."""
    model = raw_model(tmp_path)
    renamed = disambiguate(model)
    names = [f.name for f in model.frames]
    assert len(names) == len(set(names))
    assert renamed == {"reach": "reach_joint2"}
    assert frames_named(model, "reach") == [(names.index("reach"), pin.FrameType.BODY)]
    assert frames_named(model, "flange") == [(names.index("flange"), pin.FrameType.BODY)]
    assert [t for _, t in frames_named(model, "reach_joint2")] == [pin.FrameType.JOINT]
    assert [t for _, t in frames_named(model, "flange_fixed_joint")] == [pin.FrameType.FIXED_JOINT]
    assert [t for _, t in frames_named(model, "reach_joint")] == [pin.FrameType.BODY]   # the link untouched
    assert list(model.names) == ["universe", "yaw", "reach_joint2", "bend"]
    assert model.frames[model.getFrameId("reach_joint2")].parentJoint == model.getJointId("reach_joint2")


def test_a_model_without_clashes_is_left_as_it_is():
    """The same robot with its joints named apart: nothing renamed, nothing returned."""
    urdf = URDF.replace('<joint name="reach"', '<joint name="shoulder"').replace('<joint name="flange"', '<joint name="cap"')
    model = pin.buildModelFromXML(urdf.format(lim='<limit lower="-2.5" upper="2.5" effort="50" velocity="2"/>',
                                              inertial=INERTIAL, H=H, L1=L1, L2=L2))
    before = [(f.name, f.type) for f in model.frames]
    assert disambiguate(model) == {} and [(f.name, f.type) for f in model.frames] == before


def test_the_robot_files_frame_is_the_link_at_the_forearms_end(tmp_path):
    """frame = "reach" is the tool link, L1 + L2 out along the arm, not the shoulder joint of
    the same name (at the base, H up): the tool point the law controls is the link's."""
    arm = rt.Arm(write(tmp_path))
    assert arm.model.frames[arm.frame_id].type == pin.FrameType.BODY
    assert np.allclose(arm.frame_placement(arm.q_home).translation, tool_point(*HOME), atol=1e-12)
    assert np.allclose(arm.frame_placement(arm.q_home, "flange").translation,
                       tool_point(*HOME, length=L1 + L2 + 0.05), atol=1e-12)


def test_a_clashing_joint_is_locked_by_its_urdf_name(tmp_path):
    """locked_joints = ["reach"] (the URDF's name of the renamed joint): the shoulder is held
    at 0.5 rad, the arm keeps yaw and bend (n = 2), and the tool is where that lock puts it."""
    arm = rt.Arm(write(tmp_path, locked=("reach",), home=(0.3, 0.9)))
    assert arm.n == 2 and list(arm.model.names)[1:] == ["yaw", "bend"]
    assert np.allclose(arm.frame_placement(arm.q_home).translation, tool_point(0.3, 0.5, 0.9), atol=1e-12)


def test_the_teleoperators_combined_model_finds_the_link(tmp_path):
    """The slave's frame in the two-arm model (names prefixed per arm) is the same link, at the
    same place as in the arm's own model."""
    tele = rt.Teleoperator("panda", write(tmp_path), preflight=False)
    model = tele.model
    fid = tele.frame_id(1)
    assert model.frames[fid].type == pin.FrameType.BODY and model.frames[fid].name.endswith("reach")
    data = model.createData()
    pin.framesForwardKinematics(model, data, tele.q_home)
    assert np.allclose(data.oMf[fid].translation, tele.slave.frame_placement(tele.slave.q_home).translation, atol=1e-12)


def test_frame_id_prefers_the_link_before_any_renaming(tmp_path):
    """On the URDF's own model (two frames named "reach", the joint's first) the look-up gives
    the link's body frame."""
    model = raw_model(tmp_path)
    for name in ("reach", "flange"):
        fid = frame_id(model, name)
        assert fid == frames_named(model, name)[1][0] and model.frames[fid].type == pin.FrameType.BODY


def test_frame_id_of_a_name_no_link_has(tmp_path):
    """The one frame of a joint's name is found; two frames of a name with no link among them
    are refused; an unknown name is refused with candidates, naming the owner."""
    model = raw_model(tmp_path)
    assert frame_id(model, "bend") == model.getFrameId("bend")
    f = model.frames[model.getFrameId("cam_mount")]
    f.name = "bend"
    model.addFrame(f)
    with pytest.raises(FrameError, match="clash: several frames are named 'bend' and none is a link's"):
        frame_id(model, "bend", owner="clash")
    with pytest.raises(FrameError, match=r"clash: unknown frame 'elbow'; e\.g\. \["):
        frame_id(model, "elbow", owner="clash")
