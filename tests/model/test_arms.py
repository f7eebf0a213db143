"""Arms the project does not ship, loaded from their example-robot-data names
(``tests/robots/*.toml``, written by ``redteleop robot new``): each is the slave of a Panda
in free-motion and wall-contact. URDFs with a link and a joint of one name (Z1, SO-100),
continuous joints (Kinova j2s6s200, Bravo 7), an arm cut out of a two-armed robot (Baxter).
The pre-flight refuses the homes that cannot work, before the run, with the reason.

The arms are grouped by n (6, 5, 7; master n = 7, position task): one compiled kernel per
group."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import redteleop as rt
from redteleop import cli
from redteleop.analysis.contact import CONTACT_THRESHOLD
from redteleop.analysis.metrics import summary
from redteleop.preflight import GRAVITY_REFUSE, GRAVITY_WARN, check_home, preflight
from redteleop.sim import scenario as scn
from redteleop.subtasks import JointLimits, NoSubTask
from tests.paths import TEST_ROBOTS

ROBOTS = TEST_ROBOTS
#: grouped by n: 6, 5, 7
ARMS = ["z1", "ur10", "kinova", "bravo7_no_ee", "talos_arm", "so100", "so101", "baxter_left"]
DURATION = 4.0


def _run(slave: str, scenario: str, duration: float = DURATION):
    sc = scn.apply_settings(scn.load_scenario(scenario), [("slave", str(slave)), ("duration", duration)])
    with warnings.catch_warnings():
        warnings.simplefilter("error", rt.ArmWarning)       # a test arm's home passes without a warning
        warnings.simplefilter("ignore", rt.ScenarioWarning)  # the 7-value default offsets: home, said once
        setup = scn.build(sc)
    return setup, scn.run(setup, progress=False)


@pytest.mark.parametrize("name", ARMS)
def test_arm_follows_a_panda(name):
    """free-motion: the coordination error e_2 converges at the fixed rate 1/s of (44),
    (45) (pitfall 5), so over the last quarter of a 4 s run it is below e^-3 = 5 % of its
    largest value (the master's initial offset, ~3 cm), plus 1e-4 m for the sgn chatter's
    floor. wall-contact: the slave reaches the wall (its contact force passes the contact
    threshold), stays coordinated with the master there within 1 mm (the wall stops both:
    the master's spring pushes 7 cm, the wall sits 4 cm ahead) and no torque passes the
    effort limits (the safety limit clips them)."""
    setup, log = _run(ROBOTS / f"{name}.toml", "free-motion")
    tele = setup.tele
    e2 = np.linalg.norm(log["x"][:, 3:] - log["x"][:, :3], axis=1)
    late = e2[int(0.75 * len(e2)):]
    assert np.sqrt(np.mean(late ** 2)) < math.exp(-3.0) * e2.max() + 1e-4, (name, e2.max(), late.max())
    assert log["q"].shape[1] == tele.nq and log["v"].shape[1] == tele.nv

    setup, log = _run(ROBOTS / f"{name}.toml", "wall-contact")
    s = summary(log, setup.tele)
    assert s.get("contact_force_max", 0.0) > CONTACT_THRESHOLD, name
    assert s["e2_late_rms"] < 1e-3, (name, s["e2_late_rms"])
    assert np.all(np.abs(log["tau"]) <= setup.tele.effort_limit * (1 + 1e-12))


def test_continuous_joints_keep_q_in_pinocchio_form():
    """Kinova j2s6s200: three continuous joints, nq = 9, nv = 6. The plant integrates with
    pinocchio.integrate, so each (cos, sin) pair of the logged q stays on the unit circle;
    log.angles() gives one angle per joint, whose rate is the logged v (finite
    differences over one step: the semi-implicit Euler step is theta_next = theta + dt v_next)."""
    tele = rt.Teleoperator("panda", ROBOTS / "kinova.toml")
    assert tele.slave.nq == 9 and tele.slave.n == 6 and len(tele.slave.joints.continuous) == 3
    ctrl = rt.RedundantTeleopController(tele, 1e-3, backend="numpy")
    q0 = tele.integrate(tele.q_home, np.r_[np.zeros(7), 0.05 * np.ones(6)])
    log = rt.simulate(tele, ctrl, q0, duration=0.3, dt=1e-3)
    q = log["q"][:, tele.q_slices[1]]
    for i in tele.slave.joints.cos_q:
        assert np.allclose(np.hypot(q[:, i], q[:, i + 1]), 1.0, atol=1e-12)
    theta = log.angles()
    assert theta.shape == (log.steps, tele.nv)
    rate = np.diff(theta, axis=0) / 1e-3
    assert np.allclose(rate, log["v"][1:], atol=1e-9)
    # the joint-limit sub-task has no term for the unbounded joints
    st = JointLimits(tele.slave)
    _, grad, _ = st.evaluate(tele.slave.q_home, np.zeros(6))
    assert np.all(grad[~tele.slave.joints.bounded] == 0.0) and np.any(grad[tele.slave.joints.bounded] != 0.0)


def test_what_does_not_support_continuous_joints_names_them():
    """The MuJoCo plant (its hinge qpos is the angle) and the two-site split (each site
    sends n values of q) refuse an arm with continuous joints, naming them."""
    tele = rt.Teleoperator("panda", ROBOTS / "kinova.toml")
    from redteleop.plants.mujoco import MujocoPlant

    with pytest.raises(rt.RobotConfigError, match=r"MujocoPlant.*j2s6s200_joint_1.*j2s6s200_joint_6"):
        MujocoPlant(tele)
    with pytest.raises(rt.RobotConfigError, match=r"TwoSites.*j2s6s200_joint_4"):
        rt.TwoSites.paper(tele, 1e-3, rt.Channel(delay=0.01), backend="numpy")


def test_a_q_off_the_unit_circle_is_refused():
    tele = rt.Teleoperator("panda", ROBOTS / "kinova.toml")
    ctrl = rt.RedundantTeleopController(tele, 1e-3, backend="numpy")
    with pytest.raises(rt.ShapeError, match="j2s6s200_joint_1.*norm 1"):
        ctrl.reset(tele.q_home + 0.05)


def test_duplicate_names_are_renamed_link_keeps_its_name():
    """SO-100: a joint and a link both named "gripper". The link keeps the name (the robot
    file's frame), the joint becomes gripper_joint, and locking it by its URDF name works."""
    arm = rt.Arm(ROBOTS / "so100.toml")
    f = arm.model.frames[arm.frame_id]
    assert f.name == "gripper" and str(f.type).endswith("BODY")
    names = [fr.name for fr in arm.model.frames]
    assert len(names) == len(set(names)) and "gripper_joint" in names


def test_bad_talos_home_is_refused_before_the_run():
    """The Talos arm at a home whose position Jacobian is nearly singular (cond 21): the
    Teleoperator refuses it, naming the condition number and the weak direction."""
    with pytest.raises(rt.RobotConfigError, match=r"cond\(J\) = 21\.\d.*weak direction \(") as err:
        rt.Teleoperator("panda", ROBOTS / "talos_bad.toml")
    assert "arm_left_7_joint" in str(err.value)   # the largest lever along the weak direction
    rep = check_home(rt.Arm(ROBOTS / "talos_bad.toml"))
    assert GRAVITY_WARN < rep.load.max() < GRAVITY_REFUSE


def test_bad_talos_home_stops_on_the_relative_guard():
    """The same home with the pre-flight off and no sub-task: sigma_min(J_f) falls toward
    0 and the run stops with a SingularityError at the relative guard (0.05 x its home
    value), while no joint speed has reached the divergence bound (3 x its limit) yet;
    the absolute delta = 1e-3 alone let the same run go on to a DivergenceError."""
    tele = rt.Teleoperator("panda", ROBOTS / "talos_bad.toml", preflight=False)
    assert tele.delta == pytest.approx(0.05 * min(tele.sigma_home))
    sc = scn.apply_settings(scn.load_scenario("free-motion"), [("duration", 3.0), ("subtask.type", "none")])
    setup = scn.build(sc)
    ctrl = rt.RedundantTeleopController(tele, 1e-3, gains=setup.controller.gains, subtask=NoSubTask)
    op = rt.forces.SpringOperator(tele.master, **{k: v for k, v in sc["operator"].items() if k != "type"})
    q0 = tele.q_home.copy()
    q0[tele.q_slices[0]] += np.array(sc["initial"]["master_offset"]["default"])
    with pytest.raises(rt.SingularityError, match="0.05 x sigma_min") as err:
        rt.simulate(tele, ctrl, q0, duration=3.0, dt=1e-3, operator=op)
    v = np.abs(err.value.log["v"]) / tele.velocity_limit
    assert v.max() < 3.0


def test_baxter_neutral_pose_names_the_joint_and_its_gravity_load():
    """Baxter's left arm at the maker's neutral pose: holding gravity takes 50.2 N m on
    left_s1, whose limit is 50 (load 1.004 >= 1: refused, the arm cannot hold it); 8 %
    less of the upper arm's weight (left_s1 raised by 0.2 rad) leaves a load above 0.8:
    a warning naming the joint and its load."""
    with pytest.raises(rt.RobotConfigError, match=r"left_s1.*50\.2 of 50 N m"):
        rt.Teleoperator("panda", ROBOTS / "baxter_neutral.toml")
    arm = rt.Arm(ROBOTS / "baxter_neutral.toml")
    raised = arm.home.copy()
    raised[1] -= 0.2
    rep = check_home(arm, q=arm.configuration(raised))
    assert not rep.refusals and GRAVITY_WARN < rep.load[1] < GRAVITY_REFUSE
    with pytest.warns(rt.ArmWarning, match=r"left_s1's effort limit \(\d+\.?\d* of 50 N m"):
        preflight(arm, q=arm.configuration(raised))


def test_shipped_arms_pass_the_preflight_without_a_warning():
    checked = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", rt.ArmWarning)
        for task in ("position", "pose"):
            for name in rt.available_robots():
                if name in ("panda", "xarm7", "ur5"):
                    rt.Teleoperator(name, name, task=task)
                    checked.append((name, task))
    assert len(checked) == 6
    assert [str(w.message) for w in caught if issubclass(w.category, rt.ArmWarning)] == []


def test_effort_force_is_the_headroom_after_gravity():
    """min_j (tau_max,j - |g_j|) / |J_j| at home: below the gravity-blind min_j tau_max,j / |J_j|
    on the Panda, and negative on Baxter's neutral pose (left_s1 cannot hold it)."""
    import pinocchio as pin

    from redteleop.controllers.safety import effort_force

    arm = rt.Arm("panda")
    J = pin.computeFrameJacobian(arm.model, arm.create_data(), arm.q_home, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
    g = pin.computeGeneralizedGravity(arm.model, arm.create_data(), arm.q_home)
    lever = np.linalg.norm(J, axis=0)
    assert effort_force(arm) == pytest.approx(np.min((arm.effort_limit - np.abs(g)) / lever))
    assert effort_force(arm) < np.min(arm.effort_limit / lever)
    assert effort_force(rt.Arm(ROBOTS / "baxter_neutral.toml")) < 0.0


def test_robot_new_writes_a_file_that_passes_check_and_runs(tmp_path, capsys):
    """robot new on SO-101 (n = 5 with the gripper locked): the written TOML passes robot
    check without a warning and runs free-motion to convergence (as above); the summary
    names the URDF file."""
    out = tmp_path / "so101.toml"
    assert cli.main(["robot", "new", "so101", "--frame", "gripper_frame_link", "--lock", "gripper",
                     "--out", str(out)]) == 0
    capsys.readouterr()
    assert cli.main(["robot", "check", str(out)]) == 0
    text = capsys.readouterr().out
    assert "verdict         ok" in text
    _, log = _run(out, "free-motion", 3.0)
    e2 = np.linalg.norm(log["x"][:, 3:] - log["x"][:, :3], axis=1)
    assert np.sqrt(np.mean(e2[int(0.75 * len(e2)):] ** 2)) < math.exp(-2.25) * e2.max() + 1e-4
    path = tmp_path / "run.npz"
    log.save(path)
    assert cli.main(["summary", str(path)]) == 0
    assert "so101.urdf" in capsys.readouterr().out


def test_robot_check_refuses_with_exit_2(capsys):
    assert cli.main(["robot", "check", str(ROBOTS / "talos_bad.toml")]) == 2
    out = capsys.readouterr()
    assert "verdict         refused" in out.out and out.err.count("\n") == 1 and "cond(J) = 21" in out.err


def test_default_offsets_of_another_n_start_at_home():
    """free-motion's default offsets have 7 values; a 5-joint slave starts at its home
    with a ScenarioWarning instead of a refusal."""
    sc = scn.apply_settings(scn.load_scenario("free-motion"), [("slave", str(ROBOTS / "so101.toml"))])
    with pytest.warns(rt.ScenarioWarning, match="so101 has n = 5"):
        setup = scn.build(sc, backend="numpy")
    assert np.array_equal(setup.q0[setup.tele.q_slices[1]], setup.tele.slave.q_home)
