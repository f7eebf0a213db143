"""Broken robots are refused when the arm is built, with a RobotConfigError naming the
cause: an end-effector frame on the base, links without mass and without armature,
negative masses, an inertia matrix that is not positive definite at the home pose."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from redteleop import Arm, RobotConfigError

LINK = """  <link name="link{i}">{inertial}</link>
  <joint name="joint{i}" type="revolute">
    <parent link="link{p}"/><child link="link{i}"/>
    <origin xyz="{x} 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="50" velocity="2"/>
  </joint>
"""
INERTIAL = """<inertial><mass value="{m}"/><origin xyz="0.2 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial>"""


def write_robot(tmp_path, masses=(1.0, 1.0, 1.0), izz=(0.01, 0.01, 0.01), frame="tip", armature=None,
                name="planar"):
    """A 3-joint planar arm (URDF and robot TOML) with the given link masses (None: no
    <inertial>) and inertias."""
    links = "".join(LINK.format(i=i + 1, p=i, x=0.0 if i == 0 else 0.4,
                                inertial="" if m is None else INERTIAL.format(m=m, izz=izz[i]))
                    for i, m in enumerate(masses))
    urdf = (f'<robot name="{name}">\n  <link name="link0"/>\n{links}'
            '  <link name="tip"/>\n  <joint name="tip_joint" type="fixed"><parent link="link3"/>'
            '<child link="tip"/><origin xyz="0.4 0 0"/></joint>\n</robot>\n')
    (tmp_path / f"{name}.urdf").write_text(urdf)
    arm = "" if armature is None else f"armature = {list(armature)}\n"
    toml = (f'name = "{name}"\n[urdf]\npath = "{name}.urdf"\n[model]\nframe = "{frame}"\n'
            f"home = [0.3, 0.5, 0.4]\n{arm}")
    path = tmp_path / f"{name}.toml"
    path.write_text(toml)
    return path


def test_a_sound_arm_loads(tmp_path):
    """The template itself is sound: the broken variants below fail for their fault."""
    arm = Arm(write_robot(tmp_path))
    assert arm.n == 3 and arm.frame == "tip"
    np.linalg.cholesky(pin.crba(arm.model, arm.create_data(), arm.q_home))  # M positive definite


@pytest.mark.parametrize("frame", ["link0", "universe"])
def test_frame_on_the_base(tmp_path, frame):
    with pytest.raises(RobotConfigError, match=f"frame '{frame}' is attached to the base"):
        Arm(write_robot(tmp_path, frame=frame))


def test_massless_links_without_armature(tmp_path):
    """The last two links have no <inertial> (Pinocchio: zero mass and inertia): joints 2
    and 3 move nothing."""
    with pytest.raises(RobotConfigError) as err:
        Arm(write_robot(tmp_path, masses=(1.0, None, None)))
    msg = str(err.value)
    assert "['joint2', 'joint3'] move no mass" in msg and "armature" in msg and "planar.toml" in msg
    Arm(write_robot(tmp_path, masses=(1.0, None, None), armature=(0.1, 0.1, 0.1)))  # rotor inertia fixes it


def test_negative_mass(tmp_path):
    with pytest.raises(RobotConfigError, match="joint2 has mass -1: link masses must be >= 0"):
        Arm(write_robot(tmp_path, masses=(1.0, -1.0, 1.0)))


def test_inertia_not_positive_definite(tmp_path):
    """A negative rotational inertia (izz = -5 kg m^2, far beyond m r^2) with a positive
    mass: M has a negative eigenvalue at the home pose."""
    with pytest.raises(RobotConfigError, match="not positive definite at the home pose"):
        Arm(write_robot(tmp_path, izz=(0.01, 0.01, -5.0)))
