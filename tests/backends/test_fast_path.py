"""The fast path computes the same law: the compiled kernel (numba), the pure-numpy path
and the literal reference of ``benchmarks/reference.py`` give the same torques over
closed-loop runs; the small-matrix primitives, the frame Jacobians read from Pinocchio's
data, the plant's fast step and the log's one-copy signals equal what they replace."""

from __future__ import annotations


import numpy as np
import pinocchio as pin
import pytest

import redteleop
from redteleop import Gains, RedundantTeleopController, Teleoperator, simulate
from redteleop.fields import CircleField
from redteleop.law.coordinates import frame_jacobians_into
from redteleop.law.layouts import COORDINATES
from redteleop.forces import SoftWall, SpringOperator
from redteleop.plants.euler import Plant, semi_implicit_euler

from benchmarks.reference import ReferenceController
from tests.compiled import BACKENDS, compiled
TOL = 1e-9
DT = 1e-3

#: (master, slave, task, assist, wall): free motion, the assist circle, the pose task with
#: two different arms, a wall contact.
CASES = [("panda", "panda", "position", False, False), ("panda", "panda", "position", True, False),
         ("panda", "ur5", "pose", False, False), ("panda", "ur5", "position", True, False),
         ("panda", "panda", "pose", False, True)]
IDS = ["free", "circle", "ur5-pose", "ur5-circle", "pose-wall"]
#: The cases the compiled step is compared on: the shipped kernels' sizes (panda/panda, each
#: task, each observer: a compile each, shared with the rest of the suite) and one pair of
#: different sizes with the default observer (n1 != n2: loop bounds of one arm used for the
#: other show there). The numpy step is compared on every case with either observer.
COMPILED = {"free": ("paper", "implicit"), "circle": ("paper", "implicit"), "pose-wall": ("paper", "implicit"),
            "ur5-circle": ("implicit",)}


def _step_cases(ids=IDS):
    out = []
    for case, case_id in zip(CASES, IDS):
        if case_id not in ids:
            continue
        for observer in ("paper", "implicit"):
            out.append(pytest.param(case, "numpy", observer, id=f"{case_id}-numpy-{observer}"))
            if observer in COMPILED.get(case_id, ()):
                out.append(pytest.param(case, "numba", observer, id=f"{case_id}-numba-{observer}", marks=compiled))
    return out


def _run(case, steps=400, gains=None):
    master, slave, task, assist, wall = case
    tele = Teleoperator(master, slave, task=task)
    field = CircleField(center=(0.0, 0.08, 0.0), m=tele.m) if assist else None
    op = SpringOperator(tele.master, stiffness=100.0, amplitude=(0.0, 0.05, 0.05), frequency=(0.0, 0.5, 0.5),
                        ramp=0.2)
    env = None
    if wall:
        env = SoftWall(tele.slave, point=tele.home_placements[1].translation + [0.01, 0.0, 0.0],
                       normal=[-1.0, 0.0, 0.0], stiffness=400.0)
    q0 = tele.q_home.copy()
    q0[tele.slices[0]][[1, 3]] += (0.08, 0.08)
    q0[tele.slices[1]][[1, 3]] += (-0.08, 0.1)
    ctrl = RedundantTeleopController(tele, DT, gains=gains, assist=field, backend="numpy")
    log = simulate(tele, ctrl, q0, duration=steps * DT, operator=op, environment=env)
    return tele, field, log


_RUNS: dict = {}


def _logged(case):
    """One closed-loop run per case, on the numpy step (shared by the backends' tests)."""
    if case not in _RUNS:
        _RUNS[case] = _run(case)
    return _RUNS[case]


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b))))


@pytest.mark.parametrize("case, backend, observer", _step_cases())
def test_backends_and_reference_agree_step_by_step(case, backend, observer):
    """Every step of a closed-loop run, from the same controller state: the step of
    ``backend`` and the literal reference give the numpy step's torques and signals, with
    either observer (Gains.observer). (With the paper's exact sgn a free-running replay is
    not a fair comparison: theta_f_tilde(t0) = 0 exactly, so some components start at
    rounding level and their sign, hence beta dt of F_hat, is decided by the last bit.)"""
    tele, field, log = _logged(case)
    T, Q, V = log["t"], log["q"], log["v"]
    gains = Gains(observer=observer)
    lead = RedundantTeleopController(tele, DT, gains, assist=field, backend="numpy")
    others = [RedundantTeleopController(tele, DT, gains, assist=field, backend=backend)]
    assert others[0].backend == backend
    ref = ReferenceController(tele, DT, gains, assist=field)
    for c in (lead, *others, ref):
        c.reset(Q[0], V[0], T[0])
    worst = {name: 0.0 for name in ("tau", "F_hat", "F_T_hat", "e_N_dot", "g", "x", "xi_d", "sigma_min")}
    for k in range(len(T)):
        for c in others:
            c.state.vector[:] = lead.state.vector
        ref.load_state(lead.state)
        tau = lead.step(T[k], Q[k], V[k])
        sig = lead.signals()
        if observer == Gains().observer:  # the run's own law: the logged torque is this step's
            assert np.array_equal(tau, log["tau"][k])
        for c in (*others, ref):
            worst["tau"] = max(worst["tau"], _rel(c.step(T[k], Q[k], V[k]), tau))
            for name in worst:
                if name != "tau":
                    worst[name] = max(worst[name], _rel(c.signals()[name], sig[name]))
    assert worst["tau"] < TOL, worst
    assert max(worst.values()) < 1e-7, worst


@pytest.mark.parametrize("case, backend, observer", [p for p in _step_cases(IDS[:3]) if p.values[2] == "paper"])
def test_free_running_replay_agrees_with_smooth_sign(case, backend, observer):
    """With the smooth sgn (sign_epsilon > 0) the law is continuous: fresh controllers of
    ``backend`` and the reference, fed the logged (t, q, v) of the numpy step's run, give
    the same torques over the whole run without any resynchronisation."""
    gains = Gains(sign_epsilon=0.05, observer=observer)
    tele, field, log = _run(case, steps=300, gains=gains)
    T, Q, V = log["t"], log["q"], log["v"]
    ctrls = [RedundantTeleopController(tele, DT, gains=gains, assist=field, backend=backend)]
    ctrls.append(ReferenceController(tele, DT, gains=gains, assist=field))
    for c in ctrls:
        c.reset(Q[0], V[0], T[0])
    for k in range(len(T)):
        for c in ctrls:
            assert _rel(c.step(T[k], Q[k], V[k]), log["tau"][k]) < TOL, (type(c).__name__, k)


def test_log_holds_the_step_signals():
    """simulate's one-copy logging of the controller's output vector equals signals()."""
    tele = Teleoperator("panda", "panda")
    ctrl = RedundantTeleopController(tele, DT, assist=CircleField(m=tele.m))
    log = simulate(tele, ctrl, tele.q_home, duration=0.05,
                   operator=SpringOperator(tele.master, amplitude=(0.0, 0.05, 0.05)))
    replay = RedundantTeleopController(tele, DT, assist=CircleField(m=tele.m))
    replay.reset(log["q"][0], log["v"][0], log["t"][0])
    for k in range(log.steps):
        np.testing.assert_array_equal(replay.step(log["t"][k], log["q"][k], log["v"][k]), log["tau"][k])
        for name, value in replay.signals().items():
            np.testing.assert_array_equal(log[name][k], value, err_msg=name)
    assert all(log[key].flags.c_contiguous for key in log if key not in ("F_T", "F_T_bar", "xdot"))


def test_signals_are_fresh_each_step():
    tele = Teleoperator("panda", "panda")
    ctrl = RedundantTeleopController(tele, DT)
    ctrl.reset(tele.q_home)
    tau0 = ctrl.step(0.0, tele.q_home, np.zeros(tele.nv))
    s0 = {k: np.copy(v) for k, v in ctrl.signals().items()}
    kept = ctrl.signals()
    ctrl.step(DT, tele.q_home + 0.01, np.full(tele.nv, 0.1))
    for k, v in kept.items():
        np.testing.assert_array_equal(v, s0[k], err_msg=k)
    assert np.all(np.isfinite(tau0))


def test_step_into_writes_what_step_returns():
    tele = Teleoperator("panda", "ur5")
    a, b = RedundantTeleopController(tele, DT), RedundantTeleopController(tele, DT)
    q, v = tele.q_home + 0.05, np.full(tele.nv, 0.2)
    for c in (a, b):
        c.reset(q, v)
    out = np.full(b.output_size, np.nan)
    for k in range(3):
        tau = a.step(k * DT, q, v)
        tau_into = b.step_into(k * DT, q, v, out)
        np.testing.assert_array_equal(tau_into, tau)
        assert np.shares_memory(tau_into, out) and np.all(np.isfinite(out))
        for name, value in a.signals().items():
            np.testing.assert_array_equal(b.signals()[name], value, err_msg=name)
    with pytest.raises(redteleop.ShapeError, match=f"{b.output_size} values"):
        b.step_into(0.0, q, v, np.empty(b.output_size - 1))
    with pytest.raises(redteleop.ShapeError):
        b.step_into(0.0, q, v, np.empty(b.output_size, dtype=np.float32))


@compiled
def test_the_compiled_step_allocates_nothing():
    """With the shipped joint-limit sub-task, without and with the circle field, in both
    tasks, compiled steps make no numba allocation beyond the ones any compiled call with
    the same arguments makes (``redteleop._allocations``, numba's allocation statistics):
    every intermediate lives in the work buffer. Reflection and motion scaling are on so
    that their branches run too. On panda/panda, whose kernels the suite compiles anyway
    (``benchmarks/allocations.py`` measures panda/ur5 and the other sub-tasks). The count is
    live: ``count`` refuses to answer unless the same statistics counted the argument
    adaptations of a no-op compiled call of the step's arguments."""
    from benchmarks.allocations import count

    for task in ("position", "pose"):
        assert count(task, 0, "limits", slave="panda") == 0.0
        assert count(task, 1, "limits", slave="panda") == 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_frame_jacobians_from_coriolis_data_equal_pinocchio(tele, rng, backend):
    """After computeCoriolisMatrix the frame placement, Jacobian and its time variation
    are read from data.oMi, data.J, data.dJ: equal to Pinocchio's frame functions."""
    def fj(buf, n, *args):  # the law's function on a COORDINATES buffer the test owns
        frame_jacobians_into(COORDINATES.views(buf, n, 3), *args)

    if backend == "numba":
        import numba

        from redteleop.law._layouts import unpack_coordinates

        @numba.njit
        def fj(buf, n, *args):  # noqa: F811 - the compiled twin
            frame_jacobians_into(unpack_coordinates(buf, n, 3), *args)
    for arm in tele.arms:
        model, data = arm.model, arm.create_data()
        frame = model.frames[arm.frame_id]
        for _ in range(3):
            q, v = arm.random_configuration(rng, 0.05), rng.standard_normal(arm.n)
            pin.computeCoriolisMatrix(model, data, q, v)
            oMi = data.oMi[frame.parentJoint]
            buf = COORDINATES.zeros(arm.n, 3)
            fj(buf, arm.n, oMi.rotation, oMi.translation, frame.placement.rotation, frame.placement.translation,
               data.J, data.dJ, np.ones(arm.n), v)
            c = COORDINATES.views(buf, arm.n, 3)
            p, R, J6, J6d = c.p, c.R, c.J6, c.J6_dot
            ref = arm.create_data()
            pin.computeJointJacobiansTimeVariation(model, ref, q, v)
            pin.framesForwardKinematics(model, ref, q)
            np.testing.assert_allclose(p, ref.oMf[arm.frame_id].translation, atol=1e-14)
            np.testing.assert_allclose(R, ref.oMf[arm.frame_id].rotation, atol=1e-14)
            np.testing.assert_allclose(J6, pin.getFrameJacobian(model, ref, arm.frame_id, pin.LOCAL_WORLD_ALIGNED),
                                       atol=1e-13)
            np.testing.assert_allclose(
                J6d, pin.getFrameJacobianTimeVariation(model, ref, arm.frame_id, pin.LOCAL_WORLD_ALIGNED), atol=1e-13)


def _tree_models():
    """The shipped arms' models, and Pinocchio's random humanoid: a tree with branches
    and a free-flyer (6-dof) root, where M_ij = 0 across branches."""
    arms = [redteleop.Teleoperator("panda", "ur5").arms[i].model for i in (0, 1)]
    return [("panda", arms[0]), ("ur5", arms[1]), ("humanoid", pin.buildSampleModelHumanoidRandom())]


@pytest.mark.parametrize("name,model", _tree_models(), ids=lambda x: x if isinstance(x, str) else "")
@pytest.mark.parametrize("backend", BACKENDS)
def test_joint_space_model_from_coriolis_data_equals_crba_and_gravity(name, model, backend, rng):
    """The compiled step forms M(q) and g(q) from what computeCoriolisMatrix leaves in
    data.J and data.Ag (redteleop.law.dynamics) instead of calling crba and
    computeGeneralizedGravity: equal to both to rounding, with armature on the diagonal
    and an arbitrary gravity vector, on serial arms and on a branched tree."""
    from redteleop.law.dynamics import ancestors, joint_space_into

    fn = joint_space_into
    if backend == "numba":
        import numba

        fn = numba.njit(lambda *a: joint_space_into(*a))
    model = model.copy()
    model.armature = rng.uniform(0.0, 0.5, model.nv)
    model.gravity.linear = rng.standard_normal(3) * 5.0
    lower = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -1.0)
    upper = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, 1.0)
    model.lowerPositionLimit, model.upperPositionLimit = lower, upper
    anc = ancestors(model)
    assert anc.sum() < model.nv ** 2 or name != "humanoid"  # the tree has branches
    for _ in range(4):
        q, v = pin.randomConfiguration(model), rng.standard_normal(model.nv)
        data = model.createData()
        pin.computeCoriolisMatrix(model, data, q, v)
        M, g = np.empty((model.nv, model.nv)), np.empty(model.nv)
        fn(M, g, data.J, data.Ag, anc, model.armature, model.gravity.linear)
        ref = model.createData()
        M_ref = pin.crba(model, ref, q)
        M_ref = np.triu(M_ref) + np.triu(M_ref, 1).T
        g_ref = pin.computeGeneralizedGravity(model, ref, q)
        scale = np.abs(M_ref).max() + np.abs(g_ref).max()
        assert np.abs(M - M_ref).max() <= 1e-13 * scale
        assert np.abs(g - g_ref).max() <= 1e-13 * scale


# -- the plant -------------------------------------------------------------------------------
def test_plant_fast_step_equals_semi_implicit_euler(rng):
    tele = Teleoperator("panda", "xarm7")
    op = SpringOperator(tele.master, offset=(0.02, 0.0, 0.0))
    env = SoftWall(tele.slave, point=tele.home_placements[1].translation, normal=[-1.0, 0.0, 0.0])
    plant = Plant(tele, op, env)
    assert plant._fast
    for _ in range(5):
        q = tele.random_configuration(rng, 0.1)
        v = rng.standard_normal(tele.nv) * 0.3
        tau = rng.standard_normal(tele.nv)
        F = plant.force(0.3, q, v)
        np.testing.assert_array_equal(F, np.concatenate([op(0.3, q[:7], v[:7]), env(0.3, q[7:], v[7:])]))
        q1, v1 = plant.step(q, v, tau, F, DT)
        # the fast update is the same arithmetic as semi_implicit_euler on the model the
        # plant integrates (both arms in one), to the last bit for v
        q_ref, v_ref, _ = semi_implicit_euler(tele.model, tele.model.createData(), q, v, tau + F, DT)
        np.testing.assert_array_equal(v1, v_ref)
        np.testing.assert_allclose(q1, q_ref, rtol=0, atol=1e-15)
        # and that model's dynamics are each arm's own: aba on one arm differs from aba on
        # the combined tree only by the summation order (a few ulp of the acceleration,
        # dt times that in v)
        for arm, s in zip(tele.arms, tele.slices):
            q_arm, v_arm, _ = semi_implicit_euler(arm.model, arm.create_data(), q[s], v[s], tau[s] + F[s], DT)
            np.testing.assert_allclose(v1[s], v_arm, rtol=0, atol=1e-12)
            np.testing.assert_allclose(q1[s], q_arm, rtol=0, atol=1e-14)


def test_plant_checks_torque_and_speed():
    tele = Teleoperator("panda", "panda")
    plant = Plant(tele)
    q, v = tele.q_home.copy(), np.zeros(tele.nv)
    qn, vn = np.empty(tele.nv), np.empty(tele.nv)
    tmax, vmax = 5 * tele.effort_limit, 3 * tele.velocity_limit
    tau = np.zeros(tele.nv)
    assert plant.advance(q, v, tau, np.zeros(tele.nv), DT, vmax, tmax, qn, vn) == 0
    tau[3] = np.nan
    assert plant.advance(q, v, tau, np.zeros(tele.nv), DT, vmax, tmax, qn, vn) == 1
    tau[3] = 2 * tmax[3]
    assert plant.advance(q, v, tau, np.zeros(tele.nv), DT, vmax, tmax, qn, vn) == 1
    v[2] = 1.5 * vmax[2]
    assert plant.advance(q, v, np.zeros(tele.nv), np.zeros(tele.nv), DT, vmax, tmax, qn, vn) == 2


def test_force_models_keep_their_parameters_live():
    tele = Teleoperator("panda", "panda")
    op = SpringOperator(tele.master, stiffness=100.0, offset=(0.02, 0.0, 0.0))
    q, v = tele.master.q_home, np.zeros(7)
    f100 = op(2.0, q, v)
    op.stiffness = 50.0
    np.testing.assert_allclose(op(2.0, q, v), 0.5 * f100, rtol=1e-12)
    with pytest.raises(ValueError):
        op.offset[0] = 1.0  # parameters are read-only: set the attribute instead
    assert redteleop.__version__
