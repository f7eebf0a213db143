"""Contact the operator feels and the environment survives (redteleop.law.feedback):
force reflection, the safety limit with anti-windup, motion scaling and the clutch, each
checked on the logged signals of closed-loop runs against what the physics says. The
controller never reads the simulated forces; the checks read the plant's truth (log "F")
through the dynamically consistent inverse (redteleop.analysis.contact)."""

from __future__ import annotations


import numpy as np
import pinocchio as pin
import pytest

import redteleop as rt
from benchmarks.reference import ReferenceController
from redteleop.controllers.safety import effort_force
from redteleop.forces import SoftWall, SpringOperator
from redteleop.sim import scenario as scn
from redteleop.analysis.contact import tool_forces
from redteleop.analysis.metrics import summary
from tests.lockstep import worst_torque_difference
from tests.old_package import old_and_new
from tests.compiled import compiled

#: contact runs of the shipped panda/panda scenarios, seconds to tens of seconds each: on the
#: shipped kernels, which the suite compiles anyway, they take a fraction of the numpy step's time
pytestmark = compiled

#: The last commit before force reflection, limits, scaling and the clutch: k_f = 0 must
#: reproduce its torques bit for bit.
BEFORE = "88fa790"


def _stiff(name="stiff-contact", **settings):
    """The stiff-contact scenario (a 2e4 N/m floor 3 cm under the slave's tool, the
    operator's 300 N/m hand spring pushing 6 cm down) or rigid-contact (the same on a
    MuJoCo table), with settings applied."""
    return scn.run(scn.build(scn.apply_settings(scn.load_scenario(name), settings)))


def _window(log, tele, t0, t1):
    """Mean tool-point forces (operator on the master, environment on the slave) over
    [t0, t1)."""
    rows = (log["t"] >= t0) & (log["t"] < t1)
    sub = rt.Log({k: log[k][rows][::20] for k in ("t", "q", "v", "F")}, log.meta, tele)
    tf = tool_forces(sub, tele)
    return tf.operator.mean(axis=0), tf.environment.mean(axis=0)


@pytest.fixture(scope="module", params=["stiff-contact", "rigid-contact"])
def reflected(request):
    if request.param == "rigid-contact":
        pytest.importorskip("mujoco")
    return {kf: _stiff(request.param, **{"teleop.reflection": kf}) for kf in (1.0, 0.5)}


@pytest.mark.parametrize("kf", [1.0, 0.5])
def test_steady_contact_force_is_push_over_kf(reflected, kf):
    """Steady contact on the stiff floor and on MuJoCo's rigid table: the master's target
    system balances A_1 (f_h + k_f f_e) against its
    spring C_T xi_1 (law/feedback.py), so with the scenario's soft spring (C_T = 2, about
    0.3 N at 3 cm) |f_e| = |f_h| / k_f within 10 %; the contact force stays there (no
    wind-up: it changes by less than 2 % between 10 s and 20 s) and no torque reaches
    its effort limit."""
    log = reflected[kf]
    tele = rt.Teleoperator("panda", "panda")
    fh, fe = _window(log, tele, 15.0, 20.0)
    ratio = np.linalg.norm(fe) / np.linalg.norm(fh)
    assert abs(ratio * kf - 1.0) < 0.10, ratio
    assert fe[2] > 0 and fh[2] < 0  # the floor pushes the slave up, the hand pushes down
    _, fe10 = _window(log, tele, 9.0, 10.0)
    _, fe20 = _window(log, tele, 19.0, 20.0)
    assert abs(np.linalg.norm(fe20) - np.linalg.norm(fe10)) < 0.02 * np.linalg.norm(fe20)
    assert np.max(np.abs(log["tau"]) / tele.effort_limit) <= 1.0


def test_steady_contact_balances_the_target_spring():
    """With the default target spring (C_T = 16) the operator holds k_f |f_e| plus the
    target's spring: f_h + k_f f_e = A_1^-1 C_T xi_1 (the steady state of (52')), checked
    as vectors within 5 % of |f_h|."""
    log = scn.run(scn.build(scn.apply_settings(scn.load_scenario("stiff-contact"),
                                               {"teleop.reflection": 1.0, "gains.C_T": 16.0, "duration": 10.0})))
    tele = rt.Teleoperator("panda", "panda")
    fh, fe = _window(log, tele, 8.0, 10.0)
    arm = tele.master
    q = log["q"][-1, tele.slices[0]]
    data = arm.create_data()
    M = pin.crba(arm.model, data, q)
    J = pin.computeFrameJacobian(arm.model, data, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
    A = J @ np.linalg.solve(M, J.T)
    spring = np.linalg.solve(A, 16.0 * log["xi_d"][-1, :3])
    assert np.linalg.norm(fh + fe - spring) < 0.05 * np.linalg.norm(fh)
    assert np.linalg.norm(spring) > 0.2 * np.linalg.norm(fh)  # the spring's share is not negligible here


@pytest.fixture(scope="module")
def unreflected():
    return {"off": _stiff(**{"safety.torque": "none", "safety.task_force": "none"}), "on": _stiff()}


def test_windup_without_limit_not_with_it(unreflected):
    """k_f = 0 against the stiff floor: the coordination error the floor keeps open is
    integrated by (64) without end, so without the safety limit the contact force grows
    (by more than 2x from 8 s to 20 s) until the torque passes the effort limit; with the
    default limit the torque never passes it and the contact force stays within 1.3x the
    task-force limit (the arm's effort force after gravity, 42.6 N for the Panda), growing 10x slower."""
    tele = rt.Teleoperator("panda", "panda")
    f = {}
    for key, log in unreflected.items():
        f[key] = [np.linalg.norm(_window(log, tele, t - 0.5, t)[1]) for t in (8.0, 14.0, 20.0)]
        f[key + "_tau"] = np.max(np.abs(log["tau"]) / tele.effort_limit)
    assert f["off"][2] > 2.0 * f["off"][0] and f["off_tau"] > 1.0
    assert f["on_tau"] <= 1.0
    f_max = effort_force(tele.slave)
    assert max(f["on"]) < 1.3 * f_max
    assert (f["on"][2] - f["on"][1]) < 0.1 * (f["off"][2] - f["off"][1])


def test_zero_reflection_is_the_paper_law_bit_for_bit(tmp_path):
    """reflection = 0, motion_scale = 1, engaged, no limit reached: the torques of the
    package before these features (commit BEFORE) and of today's, on the numpy backend,
    over closed-loop runs in both tasks with the assist field and a wall, are equal bit
    for bit (with the gains that were the defaults then)."""
    a, b = old_and_new('''
import sys, numpy as np, redteleop as rt
from redteleop.forces import SpringOperator, SoftWall
try:
    from redteleop.fields import CircleField
except ImportError:
    from redteleop.assist import CircleField
out = {}
for task in ("position", "pose"):
    for assist in (False, True):
        tele = rt.Teleoperator("panda", "xarm7", task=task)
        # the defaults before issue 16, and the paper's explicit observer where there is a choice
        paper = {"observer": "paper"} if "observer" in rt.Gains.__dataclass_fields__ else {}
        gains = rt.Gains(beta1=2.0, beta2=0.5, beta3=2.0, beta4=0.5, **paper)
        c = rt.RedundantTeleopController(tele, 1e-3, gains, assist=CircleField(m=tele.m) if assist else None,
                                         backend="numpy")
        home = tele.home_placements[1].translation
        log = rt.simulate(tele, c, tele.q_home + 0.03, duration=0.3, dt=1e-3, operator=SpringOperator(tele.master),
                          environment=SoftWall(tele.slave, home + [0.01, 0, 0], [-1, 0, 0], stiffness=2000.0))
        out[f"{task}-{assist}"] = log["tau"]
np.savez(sys.argv[1], **out)
''', BEFORE, tmp_path)
    assert sorted(a) == sorted(b) and len(a) == 4
    for key in a:
        assert np.array_equal(a[key], b[key]), key


@compiled
@pytest.mark.parametrize("observer", ["paper", "implicit"])
def test_kernel_agrees_with_reference_with_everything_on(observer):
    """Reflection, motion scaling, a torque limit low enough to clip and a task-force
    limit low enough to freeze the task observer: from the same state at every step, both
    backends and the literal reference (benchmarks/reference.py) give the same torques,
    with either observer (Gains.observer)."""
    tele = rt.Teleoperator("panda", "panda")
    home = tele.home_placements[1].translation
    kw = dict(reflection=0.8, motion_scale=0.7, gains=rt.Gains(observer=observer))
    tau_max = 0.35 * tele.effort_limit
    limits = rt.SafetyLimits(torque="effort", torque_scale=0.35, task_force=3.0)
    lead = rt.RedundantTeleopController(tele, 1e-3, limits=limits, **kw)
    op = SpringOperator(tele.master, stiffness=300.0, offset=(0.0, 0.0, -0.06), amplitude=(0.0, 0.0, 0.0), ramp=0.3)
    env = SoftWall(tele.slave, home + [0.0, 0.0, -0.01], [0.0, 0.0, 1.0], stiffness=2e4, eps=0.001)
    log = rt.simulate(tele, lead, tele.q_home, duration=0.8, dt=1e-3, operator=op, environment=env)
    assert log["frozen"].sum() > 20  # the limits were reached: the test covers them
    backends = ["numpy"] + (["numba"] if lead.backend == "numba" else [])
    others = [rt.RedundantTeleopController(tele, 1e-3, limits=limits, backend=b, **kw) for b in backends]
    ref = ReferenceController(tele, 1e-3, tau_max=tau_max, f_max=3.0, **kw)
    worst = worst_torque_difference(lead, others, ref, log)
    assert worst < 1e-9


def _scaled_run(kp=1.0, events=(), ramp=1.0, duration=7.0):
    tele = rt.Teleoperator("panda", "panda")
    ctrl = rt.RedundantTeleopController(tele, 1e-3, motion_scale=kp, clutch_ramp=ramp)
    op = SpringOperator(tele.master, stiffness=200.0, amplitude=(0.0, 0.06, 0.04), frequency=(0.0, 0.3, 0.3), ramp=1.0)
    schedule = dict(events)

    def monitor(k, t, q):
        for at, engaged in schedule.items():
            if abs(t - at) < 5e-4:
                ctrl.clutch(engaged)
    return tele, rt.simulate(tele, ctrl, tele.q_home, duration=duration, dt=1e-3, operator=op, monitor=monitor)


def test_motion_scaling():
    """k_p = 0.5: the slave's displacement from its home is half the master's (the slope
    of slave against master position over the last 3 s, per axis, within 1e-3); the task
    observer (64) estimates F_T_bar with the scaled S, [F_T,1; k_p F_T,1 - F_T,2], which
    the log derives (late relative error < 10 %, as in the unscaled law), not the paper's
    S (the same estimate is then more than 20 % off)."""
    tele, log = _scaled_run(kp=0.5, duration=6.0)
    x = log["x"][3000:]
    for axis in (1, 2):
        assert abs(np.polyfit(x[:, axis], x[:, 3 + axis], 1)[0] - 0.5) < 1e-3
    assert summary(log, tele)["F_T_hat_rel_err_late"] < 0.1
    unscaled = rt.Log({k: log[k] for k in ("t", "q", "v", "F", "tau", "x", "F_T_hat", "kappa")},
                      {**log.meta, "motion_scale": 1.0}, tele)
    assert summary(unscaled, tele)["F_T_hat_rel_err_late"] > 0.2


def test_clutch_holds_then_resumes_without_a_torque_step():
    """Declutched (2 s to 4 s) the slave comes to rest within the release ramp (0.2 s) and
    holds (moves < 1 mm from 2.25 s to 4 s while the master moves more than 3 cm, and less
    than a third of the master's motion during the ramp itself); re-engaged it follows the
    master's displacement since re-engagement (within 2 mm at the end); the largest per-step torque change in the 50 ms after
    re-engagement continues that of the declutched operation in the 0.1 s before it
    (within 1 %: the septic ramp's coupling is 35 s^4, 2e-4 of its span after 50 ms), and
    without the ramp (clutch_ramp = 0) it is more than 10x the largest one in engaged
    steady operation: the ramp is what makes the transfer bumpless."""
    out = {}
    for ramp in (1.0, 0.0):
        tele, log = _scaled_run(events={2.0: False, 4.0: True}, ramp=ramp)
        t, x = log["t"], log["x"]
        d = np.max(np.abs(np.diff(log["tau"], axis=0)), axis=1)
        tt = t[1:]
        steady = ((tt > 1.2) & (tt < 1.95)) | (tt > 5.5)
        near = (tt >= 3.999) & (tt < 4.05)
        before = (tt >= 3.9) & (tt < 3.999)
        out[ramp] = (d[near].max(), d[steady].max(), d[before].max())
        if ramp:
            i2, i_rest, i4, i_end = 2000, 2250, 4000, len(t) - 1
            assert np.max(np.linalg.norm(x[i_rest:i4, 3:] - x[i_rest, 3:], axis=1)) < 1e-3
            assert np.linalg.norm(x[i4, :3] - x[i2, :3]) > 0.03
            assert np.linalg.norm(x[i_rest, 3:] - x[i2, 3:]) < np.linalg.norm(x[i_rest, :3] - x[i2, :3]) / 3
            assert np.linalg.norm((x[i_end, 3:] - x[i4, 3:]) - (x[i_end, :3] - x[i4, :3])) < 2e-3
    assert out[1.0][0] <= 1.01 * out[1.0][2]
    assert out[0.0][0] > 10 * out[1.0][1]


def test_bad_teleop_options_are_one_clear_error():
    tele = rt.Teleoperator("panda", "panda")
    for kw, word in ((dict(reflection=-1.0), "reflection"), (dict(motion_scale=0.0), "motion_scale"),
                     (dict(reflection=True), "reflection"), (dict(limits="effort"), "limits")):
        with pytest.raises(rt.RedteleopError, match=word):
            rt.RedundantTeleopController(tele, 1e-3, **kw)
    with pytest.raises(rt.RedteleopError, match="task_force"):
        rt.SafetyLimits(task_force=-3.0)
    with pytest.raises(rt.ScenarioError, match="declutched"):
        scn.apply_settings(scn.load_scenario("free-motion"), {"clutch.declutched": [[2.0, 1.0]]})
    ctrl = rt.RedundantTeleopController(tele, 1e-3)
    with pytest.raises(rt.RedteleopError, match="clutch"):
        ctrl.clutch("no")
