"""The pre-flight check of a home pose (``redteleop.preflight``): its numbers, not only its
verdicts, against an arm whose kinematics and statics are known in closed form: the
singular values and the weak direction of J, the levers along it, the gravity load, the
force headroom at the tool, the joint-limit margins, sigma_min(J_f), and the verdict each
of them gives against the module's thresholds."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import redteleop as rt
from redteleop.preflight import (COND_REFUSE, COND_WARN, GRAVITY_REFUSE, GRAVITY_WARN, LIMIT_WARN, check_home,
                                 preflight, task_jacobian)

#: a yaw joint (z) carrying a shoulder and an elbow (both y) in a vertical plane: links of
#: length L, masses M2, M3 at their middles, the shoulder H above the base
L, H, M2, M3, G = 0.4, 0.1, 2.0, 1.5, 9.81
JOINTS = ["yaw", "shoulder", "elbow"]
LIMIT = 2.5
GENERIC = (0.4, -0.3, 1.1)

_URDF = """<robot name="ypp">
  <link name="base"/>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="turret"/><axis xyz="0 0 1"/>{lim}</joint>
  <link name="turret">{turret}</link>
  <joint name="shoulder" type="revolute"><parent link="turret"/><child link="upper"/>
    <origin xyz="0 0 {H}"/><axis xyz="0 1 0"/>{lim}</joint>
  <link name="upper">{upper}</link>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="{L} 0 0"/><axis xyz="0 1 0"/>{lim}</joint>
  <link name="fore">{fore}</link>
  <joint name="tip_joint" type="fixed"><parent link="fore"/><child link="tip"/><origin xyz="{L} 0 0"/></joint>
  <link name="tip"/>
</robot>
"""


def _inertial(m: float, x: float, z: float = 0.0) -> str:
    return (f'<inertial><mass value="{m}"/><origin xyz="{x} 0 {z}"/>'
            '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>')


def write_arm(folder: Path, home=GENERIC, effort=(20.0, 20.0, 20.0), armature=None) -> Path:
    """The yaw-shoulder-elbow arm's URDF and robot TOML (tool frame at the forearm's end);
    the turret's mass sits on the yaw axis, so gravity loads only the shoulder and elbow."""
    lim = f'<limit lower="{-LIMIT}" upper="{LIMIT}" effort="100" velocity="2"/>'
    (folder / "ypp.urdf").write_text(_URDF.format(lim=lim, H=H, L=L, turret=_inertial(1.0, 0.0, 0.05),
                                                  upper=_inertial(M2, L / 2), fore=_inertial(M3, L / 2)))
    extra = "" if armature is None else f"armature = {list(armature)}\n"
    path = folder / "ypp.toml"
    path.write_text(f'name = "ypp"\n[urdf]\npath = "ypp.urdf"\n[model]\nframe = "tip"\nhome = {[float(x) for x in home]}\n'
                    f'{extra}[limits]\neffort = {[float(x) for x in effort]}\n')
    return path


def closed_form(theta):
    """J (position rows, world axes), g (generalized gravity, N m) and the joint and tool
    points of the arm at joint angles theta = (yaw, shoulder, elbow): a rotation by b about
    y turns the x axis to (cos b, 0, -sin b)."""
    a, b, c = theta
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    d2, d3 = Rz @ [np.cos(b), 0.0, -np.sin(b)], Rz @ [np.cos(b + c), 0.0, -np.sin(b + c)]
    p2 = np.array([0.0, 0.0, H])
    p3 = p2 + L * d2
    tip = p3 + L * d3
    y = Rz @ [0.0, 1.0, 0.0]
    J = np.column_stack([np.cross([0.0, 0.0, 1.0], tip), np.cross(y, tip - p2), np.cross(y, tip - p3)])
    # g = dV/dtheta, V = G (M2 z_c2 + M3 z_c3), z_c2 = H - L/2 sin b, z_c3 = H - L sin b - L/2 sin(b + c)
    g = -G * np.array([0.0, (M2 * L / 2 + M3 * L) * np.cos(b) + M3 * L / 2 * np.cos(b + c),
                       M3 * L / 2 * np.cos(b + c)])
    return J, g, {"shoulder": p2, "elbow": p3, "tip": tip, "d2": d2}


def test_the_arm_is_its_closed_form(tmp_path):
    """The premise of the tests below: Pinocchio's J and g of the written arm are the closed
    form's (to rounding)."""
    arm = rt.Arm(write_arm(tmp_path))
    J, g, _ = closed_form(GENERIC)
    data = arm.create_data()
    assert np.allclose(pin.computeFrameJacobian(arm.model, data, arm.q_home, arm.frame_id,
                                                pin.LOCAL_WORLD_ALIGNED)[:3], J, atol=1e-12)
    assert np.allclose(pin.computeGeneralizedGravity(arm.model, data, arm.q_home), g, atol=1e-12)


@pytest.mark.parametrize("home", [GENERIC, (0.0, 0.2, 0.6), (-1.2, -0.8, 2.0), (2.0, 0.5, -1.4)])
def test_the_weak_direction_is_the_least_singular_direction_of_J(tmp_path, home):
    """The weak direction u is the unit eigenvector of J J^T of the smallest eigenvalue
    sigma_min^2 (the task direction the joints move the tool along the least), signed with
    its largest component positive; the levers |u . J_j| are the joints' shares of it
    (their squares sum to sigma_min^2); the report names the joints in the order of them."""
    rep = check_home(rt.Arm(write_arm(tmp_path, home)))
    J, _, _ = closed_form(home)
    eig, vec = np.linalg.eigh(J @ J.T)   # ascending
    u = vec[:, 0] * np.sign(vec[np.argmax(np.abs(vec[:, 0])), 0])
    assert np.allclose(rep.sigma, np.sqrt(eig[::-1]), rtol=1e-10)
    assert rep.cond == pytest.approx(np.sqrt(eig[2] / eig[0]), rel=1e-9)
    assert np.allclose(rep.weak_direction, u, atol=1e-9)
    assert np.linalg.norm(J.T @ rep.weak_direction) == pytest.approx(rep.sigma[-1], rel=1e-9)
    assert np.allclose(rep.levers, np.abs(u @ J), atol=1e-10)
    order = np.argsort(-np.abs(u @ J))
    assert rep.lever_text() == ", ".join(f"{JOINTS[j]} {abs(u @ J[:, j]):.3f}" for j in order)
    words = rep.direction().strip("()").split(", ")
    assert [w[-1] for w in words] == list("xyz")
    assert np.allclose([float(w[:-2]) for w in words], u, atol=0.005)   # printed to 2 decimals


def test_a_stretched_arm_is_weak_along_itself_and_refused(tmp_path):
    """The elbow straight (0): no joint moves the tool along the arm (every column of J is
    perpendicular to it), so the weak direction is the arm's own (the upper arm's direction
    d2), sigma_min ~ 0, and the home is refused naming that direction."""
    home = (0.7, -0.4, 0.0)
    arm = rt.Arm(write_arm(tmp_path, home))
    rep = check_home(arm)
    d2 = closed_form(home)[2]["d2"]
    d2 = d2 * np.sign(d2[np.argmax(np.abs(d2))])
    assert np.allclose(rep.weak_direction, d2, atol=1e-9) and rep.sigma[-1] < 1e-12
    assert rep.refusals and "nearly singular" in rep.refusals[0] and rep.direction() in rep.refusals[0]
    with pytest.raises(rt.RobotConfigError, match="nearly singular"):
        preflight(arm)


@pytest.mark.parametrize("elbow, verdict", [(1.1, "ok"), (0.3, "warn"), (0.15, "refuse")])
def test_the_conditioning_verdict_follows_cond_J(tmp_path, elbow, verdict):
    """cond(J) grows as the elbow straightens (closed form: 4.1 at 1.1 rad, 17 at 0.3, 33 at
    0.15); above COND_WARN the check warns naming cond and the weak direction, above
    COND_REFUSE it refuses."""
    home = (0.4, -0.3, elbow)
    s = np.linalg.svd(closed_form(home)[0], compute_uv=False)
    cond = s[0] / s[-1]
    assert {"ok": cond < COND_WARN, "warn": COND_WARN < cond < COND_REFUSE, "refuse": cond > COND_REFUSE}[verdict]
    rep = check_home(rt.Arm(write_arm(tmp_path, home)))
    assert rep.cond == pytest.approx(cond, rel=1e-9)
    warned = [w for w in rep.warnings if "cond(J)" in w]
    refused = [r for r in rep.refusals if "cond(J)" in r]
    assert (len(warned), len(refused)) == {"ok": (0, 0), "warn": (1, 0), "refuse": (0, 1)}[verdict]
    for text in warned + refused:
        assert f"cond(J) = {cond:.3g}" in text and rep.direction() in text


#: the elbow's effort limit set to a multiple of its own gravity torque: that joint's load
@pytest.mark.parametrize("load, verdict", [(0.5, "ok"), (0.9, "warn"), (1.1, "refuse")])
def test_the_gravity_load_is_the_torque_over_the_effort_limit(tmp_path, load, verdict):
    """|g_j(q_home)| / tau_max,j per joint from the closed form: the shoulder holds the larger
    torque (11.4 N m, against the elbow's 2.1) but the elbow, with the smaller limit, has the
    larger load, and it is the one the report and the verdict name."""
    _, g, _ = closed_form(GENERIC)
    effort = (20.0, 40.0, abs(g[2]) / load)
    arm = rt.Arm(write_arm(tmp_path, effort=effort))
    rep = check_home(arm)
    assert np.allclose(rep.gravity, np.abs(g), atol=1e-12)
    assert np.allclose(rep.gravity, np.abs(pin.computeGeneralizedGravity(arm.model, arm.create_data(), arm.q_home)))
    assert np.allclose(rep.load, np.abs(g) / effort) and rep.load[2] == pytest.approx(load)
    assert f"= {load:.2f} on elbow ({abs(g[2]):.3g} of {effort[2]:.3g} N m)" in rep.format()
    assert "(elbow)" in rep.line()
    gravity = [w for w in rep.warnings + rep.refusals if "gravity takes" in w]
    if verdict == "ok":
        assert gravity == [] and load <= GRAVITY_WARN
        return
    assert len(gravity) == 1 and "elbow's effort limit" in gravity[0]
    if verdict == "warn":
        assert gravity[0] in rep.warnings and GRAVITY_WARN < load < GRAVITY_REFUSE
        with pytest.warns(rt.ArmWarning, match="gravity takes 90% of elbow's effort limit"):
            preflight(arm)
    else:
        assert gravity[0] in rep.refusals and "cannot hold its home" in gravity[0]
        with pytest.raises(rt.RobotConfigError, match="elbow's effort limit"):
            preflight(arm)


@pytest.mark.parametrize("effort", [(20.0, 20.0, 20.0), (1.0, 20.0, 20.0), (20.0, 20.0, 2.5), (20.0, 11.0, 20.0)])
def test_the_effort_headroom_is_the_weakest_joints_force_at_the_tool(tmp_path, effort):
    """A force f at the tool takes |J_j| f of joint j's torque at most, |J_j| the distance
    from joint j's axis to the tool (the tool's radius about the yaw axis; its distance to the
    shoulder, to the elbow: L): the headroom is min_j (tau_max,j - |g_j|) / |J_j|, each joint
    in turn the weakest (the shoulder, the yaw at 1 N m, the elbow at 2.5 N m); negative
    where a joint cannot hold gravity (the shoulder at 11 N m, under its 11.4)."""
    _, g, p = closed_form(GENERIC)
    tip = p["tip"]
    arms = np.array([np.hypot(tip[0], tip[1]), np.linalg.norm(tip - p["shoulder"]), L])
    rep = check_home(rt.Arm(write_arm(tmp_path, effort=effort)))
    want = (np.array(effort) - np.abs(g)) / arms
    assert rep.effort_force == pytest.approx(np.min(want), rel=1e-9)
    assert f"effort headroom {np.min(want):.3g} N" in rep.line()


@pytest.mark.parametrize("home, joint, margin", [
    ((0.4, -0.3, 2.4), "elbow", 0.1 / 5.0),       # 0.1 rad under its upper limit
    ((-2.45, -0.3, 1.1), "yaw", 0.05 / 5.0),      # 0.05 rad over its lower limit
    ((0.4, -2.3, 1.1), "shoulder", 0.2 / 5.0),
])
def test_a_joint_near_a_limit_warns_with_its_margin(tmp_path, home, joint, margin):
    """The margin is the distance to the nearer limit over the range (5 rad): under
    LIMIT_WARN the check warns naming that joint and its angle."""
    rep = check_home(rt.Arm(write_arm(tmp_path, home)))
    theta = np.array(home)
    assert np.allclose(rep.margins, np.minimum(theta + LIMIT, LIMIT - theta) / (2 * LIMIT))
    assert rep.margins[JOINTS.index(joint)] == pytest.approx(margin) and margin < LIMIT_WARN
    near = [w for w in rep.warnings if "of its range from a limit" in w]
    assert len(near) == 1 and f"{joint} is {margin:.3f} of its range" in near[0]
    assert f"nearest: {joint} at {margin:.3f}" in rep.format()


def test_a_home_clear_of_the_limits_does_not_warn(tmp_path):
    rep = check_home(rt.Arm(write_arm(tmp_path)))
    assert rep.warnings == [] and rep.refusals == [] and rep.margins.min() > LIMIT_WARN


@pytest.mark.parametrize("task", ["position", "pose"])
def test_sigma_min_of_Jf_uses_the_inertia_with_armature(tmp_path, task):
    """J_f = J M^-1 over the task's rows (the pose task's angular rows included: Pinocchio's
    LOCAL rows), with M the rigid bodies' inertia (here from RNEA, column by column, on the
    arm without rotor inertia) plus the robot file's armature on the diagonal."""
    armature = (0.1, 0.2, 0.05)
    arm = rt.Arm(write_arm(tmp_path, armature=armature))
    bare = arm.model.copy()
    bare.armature[:] = 0.0
    data, zero = bare.createData(), np.zeros(3)
    M = np.column_stack([pin.rnea(bare, data, arm.q_home, zero, e) - pin.rnea(bare, data, arm.q_home, zero, zero)
                         for e in np.eye(3)]) + np.diag(armature)
    J = closed_form(GENERIC)[0]
    if task == "pose":
        J = np.vstack([J, pin.computeFrameJacobian(bare, data, arm.q_home, arm.frame_id, pin.LOCAL)[3:]])
    want = np.linalg.svd(J @ np.linalg.inv(M), compute_uv=False)[-1]
    assert check_home(arm, task=task).sigma_min_Jf == pytest.approx(want, rel=1e-9)


def test_the_pose_task_reports_the_angular_rows_in_the_tool_frame(tmp_path):
    """The angular velocity is yaw rate about z plus shoulder and elbow rates about one
    horizontal axis y': the angular rows [z, y', y'] have singular values sqrt(2), 1, 0 in any
    frame; task_jacobian gives them in the tool frame (Pinocchio's LOCAL rows)."""
    arm = rt.Arm(write_arm(tmp_path))
    rep = check_home(arm, task="pose")
    assert np.allclose(rep.sigma_orientation, [np.sqrt(2.0), 1.0, 0.0], atol=1e-12)
    assert np.allclose(rep.sigma, check_home(arm).sigma)   # cond(J) of the position rows alone
    local = pin.computeFrameJacobian(arm.model, arm.create_data(), arm.q_home, arm.frame_id, pin.LOCAL)[3:]
    assert np.allclose(task_jacobian(arm, arm.q_home, "pose")[3:], local, atol=1e-12)


def test_preflight_warns_once_per_warning(tmp_path):
    """A home both poorly conditioned and near a limit: two ArmWarnings, no refusal."""
    home = (-2.45, -0.3, 0.3)
    rep = check_home(rt.Arm(write_arm(tmp_path, home)))
    assert len(rep.warnings) == 2 and not rep.refusals
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        preflight(rt.Arm(write_arm(tmp_path, home)))
    assert [str(w.message) for w in caught if issubclass(w.category, rt.ArmWarning)] == rep.warnings
