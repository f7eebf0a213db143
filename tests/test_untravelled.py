"""The paths the rest of the suite does not travel, each against the literal reference
law (``benchmarks/reference.py``), free-running (no state copied between them): non-default
gains everywhere (k_1 != k_2, a short sub-task ramp, per-row B_T and C_T), t0 != 0, xi_d0
given and "current", every sub-task and field class (shipped, subclassed, written by a
user with its own kernel function, a plain callable), both tasks and a heterogeneous
pair, on both backends. Also the plant's update rule itself, the exact sgn on the fast
path, the named layouts, and copies of a controller."""

from __future__ import annotations

import copy
import pickle
import warnings

import numpy as np
import pinocchio as pin
import pytest

import redteleop as rt
from redteleop import Gains, RedundantTeleopController, Teleoperator
from redteleop.law.jit import HAVE_NUMBA, numba_disabled
from redteleop.fields import CircleField
from redteleop.forces import SpringOperator
from redteleop.law.layout import Layout
from redteleop.plants.euler import Plant
from redteleop.subtasks import JointLimits, Manipulability, NoSubTask, ObstacleDistance

from benchmarks.reference import ReferenceController
from tests.user_classes import Posture, Sink

BACKENDS = ["numpy"] + (["numba"] if HAVE_NUMBA and not numba_disabled() else [])
DT = 1e-3
TOL = 1e-9


class MyJointLimits(JointLimits):
    """A subclass with no change of the evaluation: keeps the kernel's function."""


class MyCircle(CircleField):
    """A subclass with no change of the evaluation."""


class LoggedJointLimits(JointLimits):
    """A subclass that overrides the evaluation: the kernel cannot know it, so the step
    falls back to Python for it."""

    def evaluate(self, q, v):
        return super().evaluate(q, v)


# -- the cases -------------------------------------------------------------------------
def _gains(m, **kw):
    base = dict(Ks=40.0, beta1=1.5, beta2=0.3, K_T=30.0, beta3=1.0, beta4=0.7,
                B_T=np.linspace(6.0, 9.0, 2 * m), C_T=np.linspace(12.0, 20.0, 2 * m), K_N=7.0, K_g=1.5,
                k=(0.7, 1.6), sign_epsilon=0.05, subtask_ramp=0.2, observer="paper")
    base.update(kw)
    return Gains(**base)


def _case(name):
    """(tele, gains, subtasks, assist, t0, xi_d0) of one case: every class and option."""
    if name == "pose-xarm7-python-subtasks":
        tele = Teleoperator("panda", "xarm7", task="pose")
        subtasks = (Manipulability(tele.master),
                    ObstacleDistance(tele.slave, tele.slave.model.frames[tele.slave.frame_id].name,
                                     center=tele.home_placements[1].translation + [0.3, 0.0, 0.0], radius=0.05))
        field = CircleField(center=(0.0, 0.06, 0.0), m=6)
        assist = lambda xi: field(xi)  # noqa: E731 - a plain callable: evaluated by the caller
        return tele, _gains(6), subtasks, assist, 0.37, "current"
    if name == "user-classes":
        tele = Teleoperator("panda", "panda")
        subtasks = (Posture(tele.master), MyJointLimits(tele.slave))
        return tele, _gains(3, subtask_ramp=0.15), subtasks, Sink(center=(0.02, 0.05, -0.03)), 1.2, \
            np.array([0.01, -0.02, 0.03, 0.0, 0.01, -0.01])
    if name == "ur5-subclasses":
        tele = Teleoperator("panda", "ur5")
        lower, upper = tele.slave.lower + 0.2, tele.slave.upper - 0.3
        subtasks = (NoSubTask(tele.master), JointLimits(tele.slave, lower=lower, upper=upper))
        return tele, _gains(3, jphi_term=True), subtasks, MyCircle(center=(0.0, 0.08, 0.0)), 0.05, None
    raise KeyError(name)


CASES = ["pose-xarm7-python-subtasks", "user-classes", "ur5-subclasses"]


def _q0(tele):
    q0 = tele.q_home.copy()
    q0[tele.slices[0]][[1, 3]] += (0.08, 0.08)      # master and slave start apart, so
    q0[tele.slices[1]][[1, 3]] += (-0.08, 0.1)      # "current" takes the master's x
    return q0


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b))))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", CASES)
def test_free_running_against_the_reference(name, backend):
    """The library and the literal reference, each from its own reset (t0, xi_d0), fed the
    same closed-loop (t, q, v), give the same torque and signals at every step to 1e-9:
    with the smooth sgn the law is continuous, so any difference in a gain's place, the
    ramp, the reset or a sub-task/field term shows up, and stays (nothing is resynced).
    The run covers the sub-task's ramp (0.15-0.2 s) and beyond."""
    tele, gains, subtasks, assist, t0, xi_d0 = _case(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rt.FastPathWarning)
        lib = RedundantTeleopController(tele, DT, gains=gains, subtask=subtasks, assist=assist, backend=backend)
    ref = ReferenceController(tele, DT, gains=gains, subtask=subtasks, assist=assist)
    if name != "pose-xarm7-python-subtasks":
        assert lib.fast_path == (backend == "numba"), lib.fast_path_reasons
    else:
        assert not lib.fast_path and len(lib.fast_path_reasons) == 3
    q, v = _q0(tele), np.zeros(tele.nv)
    for c in (lib, ref):
        c.reset(q, v, t0=t0, xi_d0=xi_d0)
    plant = Plant(tele, SpringOperator(tele.master, stiffness=100.0, amplitude=(0.0, 0.04, 0.04),
                                       frequency=(0.0, 1.0, 1.0), ramp=0.05))
    worst = {k: 0.0 for k in ("tau", "F_hat", "F_T_hat", "g", "e_T", "xi_d", "y_a")}
    for k in range(300):
        t = t0 + k * DT
        tau = lib.step(t, q, v).copy()
        worst["tau"] = max(worst["tau"], _rel(tau, ref.step(t, q, v)))
        for key in worst:
            if key != "tau":
                worst[key] = max(worst[key], _rel(lib.signals()[key], ref.signals()[key]))
        q, v = plant.step(q, v, tau, plant.force(t, q, v), DT)
    assert max(worst.values()) < TOL, worst
    # the run did exercise the sub-task (a ramp that completed) and the assist
    assert np.max(np.abs(lib.signals()["g"])) > 1e-4


@pytest.mark.parametrize("eps", [0.0, 0.05])
def test_sign_integrals_on_the_fast_path(eps):
    """Free-running (the shipped default path, numba when installed): each step adds
    exactly dt sgn(e) (eps = 0, the paper) or dt tanh(e / eps) to the sgn integrals of
    (37) and (64), e = s_T of the step's output and e = theta_f_hat - M v recomputed from
    Pinocchio (compared where |e| is clear of rounding)."""
    tele = Teleoperator("panda", "panda")
    ctrl = RedundantTeleopController(tele, DT, gains=Gains(sign_epsilon=eps, observer="paper"))
    st = ctrl.state
    q, v = _q0(tele), np.zeros(tele.nv)
    ctrl.reset(q, v)
    plant = Plant(tele, SpringOperator(tele.master, amplitude=(0.0, 0.05, 0.05), ramp=0.05))
    data = tele.model.createData()
    sgn = (lambda e: np.sign(e)) if eps == 0.0 else (lambda e: np.tanh(e / eps))
    nonzero = 0
    for k in range(200):
        before = st.vector.copy()
        tf_tilde = st.theta_f_hat - pin.crba(tele.model, data, q) @ v
        tau = ctrl.step(k * DT, q, v).copy()
        s_T = ctrl.signals()["s_T"]
        d_sT = st.int_sgn_s_T - before[ctrl.state._slices["int_sgn_s_T"]]
        np.testing.assert_allclose(d_sT, DT * sgn(s_T), rtol=0, atol=1e-15)
        d_f = st.int_sgn_theta_f_tilde - before[ctrl.state._slices["int_sgn_theta_f_tilde"]]
        clear = np.abs(tf_tilde) > 1e-9
        np.testing.assert_allclose(d_f[clear], DT * sgn(tf_tilde[clear]), rtol=0, atol=1e-15)
        nonzero += int(np.count_nonzero(d_f[clear])) + int(np.count_nonzero(d_sT))
        q, v = plant.step(q, v, tau, plant.force(k * DT, q, v), DT)
    assert nonzero > 1000  # the sgn integrals did move


def test_plant_update_rule_is_semi_implicit_euler(rng):
    """The plant's step is v1 = v + dt a, q1 = q + dt v1 with a = aba(q, v, tau + F) (the
    symplectic Euler of the SPEC), not explicit Euler (q1 = q + dt v): at dt = 1e-2 the two
    differ by dt^2 |a| ~ 1e-4, far above the rounding tolerance."""
    tele = Teleoperator("panda", "xarm7")
    plant = Plant(tele, SpringOperator(tele.master, offset=(0.02, 0.0, 0.0)))
    data = tele.model.createData()
    dt = 1e-2
    for _ in range(3):
        q = tele.random_configuration(rng, 0.2)
        v = rng.standard_normal(tele.nv) * 0.5
        tau = rng.standard_normal(tele.nv) * 2.0
        F = plant.force(0.1, q, v)
        a = pin.aba(tele.model, data, q, v, tau + F).copy()
        q1, v1 = plant.step(q, v, tau, F, dt)
        np.testing.assert_allclose(v1, v + dt * a, rtol=0, atol=1e-12)
        np.testing.assert_allclose(q1, q + dt * (v + dt * a), rtol=0, atol=1e-14)
        assert np.max(np.abs(q1 - (q + dt * v))) > 1e-5  # explicit Euler is told apart


# -- the fast path and its fallbacks ---------------------------------------------------
def test_subclasses_keep_the_fast_path_and_overrides_warn_once():
    """A subclass without changes runs in the kernel; one that overrides the evaluation
    falls back to Python, says why once (FastPathWarning) and computes the same torque."""
    tele = Teleoperator("panda", "panda")
    backend = BACKENDS[-1]
    plain = RedundantTeleopController(tele, DT, subtask=MyJointLimits, assist=MyCircle(), backend=backend)
    assert plain.fast_path == (backend == "numba") and plain.fast_path_reasons == ()
    rt.controllers.law_model._WARNED.clear()
    with pytest.warns(rt.FastPathWarning, match="LoggedJointLimits overrides evaluate") if backend == "numba" \
            else warnings.catch_warnings():
        slow = RedundantTeleopController(tele, DT, subtask=LoggedJointLimits, assist=MyCircle(), backend=backend)
    assert not slow.fast_path and "LoggedJointLimits overrides evaluate" in slow.fast_path_reasons[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error", rt.FastPathWarning)  # once: not again
        RedundantTeleopController(tele, DT, subtask=LoggedJointLimits, assist=MyCircle(), backend=backend)
    q, v = _q0(tele), np.full(tele.nv, 0.1)
    for c in (plain, slow):
        c.reset(q, v, t0=-0.5)
    for k in range(3):  # the same function, as numpy (Python) or loops (kernel): equal to rounding
        np.testing.assert_allclose(plain.step(k * DT, q, v), slow.step(k * DT, q, v), rtol=1e-13, atol=1e-13)


def test_numba_disabled_with_numba_backend_runs_numpy(monkeypatch):
    """REDTELEOP_NUMBA=0 with backend="numba": a warning and the numpy path, not an
    error from deep inside the step."""
    monkeypatch.setenv("REDTELEOP_NUMBA", "0")
    rt.controllers.law_model._WARNED.clear()
    tele = Teleoperator("panda", "panda")
    if not HAVE_NUMBA:
        pytest.skip("numba not installed")
    with pytest.warns(rt.FastPathWarning, match="REDTELEOP_NUMBA=0"):
        ctrl = RedundantTeleopController(tele, DT, backend="numba")
    assert ctrl.backend == "numpy" and not ctrl.fast_path
    ctrl.reset(tele.q_home)
    assert np.all(np.isfinite(ctrl.step(0.0, tele.q_home, np.zeros(tele.nv))))


# -- layouts and copies ------------------------------------------------------------------
def test_layout_derives_offsets_views_and_packing():
    """Fields end to end in spec order; views, slices and pack agree; adding a field is
    one entry; a wrong shape or a missing field is an error naming it."""
    lay = Layout("demo", ("n1", "n2", "m"), [("a", "N"), ("s", ()), ("b", ("m", "K")), ("c", "2 * n1 + 1")])
    assert lay.size(2, 3, 3) == 5 + 1 + 18 + 5
    assert lay.slices(2, 3, 3) == {"a": slice(0, 5), "s": 5, "b": slice(6, 24), "c": slice(24, 29)}
    b = np.arange(18.0).reshape(3, 6)
    vec = lay.pack(2, 3, 3, a=np.ones(5), s=2.5, b=b, c=np.full(5, 7.0))
    views = lay.views(vec, 2, 3, 3)
    np.testing.assert_array_equal(views.b, b)
    assert views.s == 2.5 and np.shares_memory(views.a, vec)
    with pytest.raises(ValueError, match="field b has shape"):
        lay.pack(2, 3, 3, a=np.ones(5), s=1.0, b=np.ones(3), c=np.ones(5))
    with pytest.raises(TypeError, match="missing \\['c'\\]"):
        lay.pack(2, 3, 3, a=np.ones(5), s=1.0, b=b)
    more = Layout("demo2", ("n1", "n2", "m"), [*((f.name, f.shape) for f in lay.fields), ("extra", "m")])
    assert more.size(2, 3, 3) == lay.size(2, 3, 3) + 3 and more.slices(2, 3, 3)["extra"] == slice(29, 32)


def test_outputs_are_public_and_cover_the_log():
    tele = Teleoperator("panda", "ur5", task="pose")
    ctrl = RedundantTeleopController(tele, DT)
    where = ctrl.outputs
    assert where["tau"] == slice(0, tele.nv) and set(where) == {"tau", *rt.controllers.paper.SIGNALS}
    log = rt.simulate(tele, ctrl, tele.q_home, duration=0.005)
    out = np.empty(ctrl.output_size)
    replay = RedundantTeleopController(tele, DT)
    replay.reset(log["q"][0], log["v"][0])
    replay.step_into(0.0, log["q"][0], log["v"][0], out)
    for key, w in where.items():
        np.testing.assert_array_equal(log[key][0], out[w], err_msg=key)


def test_deepcopy_is_independent():
    """A deep copy has buffers of its own: stepping it (elsewhere in the state space) does
    not change the original, which then steps exactly as a twin that was never copied;
    the copy starts from the original's state."""
    tele = Teleoperator("panda", "panda")
    a, twin = (RedundantTeleopController(tele, DT, assist=CircleField()) for _ in range(2))
    q, v = _q0(tele), np.full(tele.nv, 0.1)
    for c in (a, twin):
        c.reset(q, v)
        c.step(0.0, q, v)
    b = copy.deepcopy(a)
    np.testing.assert_array_equal(b.state.vector, a.state.vector)
    assert not np.shares_memory(b.state.vector, a.state.vector)
    tau_b = b.step(DT, q, v).copy()
    for k in range(5):
        b.step((k + 2) * DT, q + 0.05, -v)
    taus = [a.step((k + 1) * DT, q, v).copy() for k in range(3)]
    for k in range(3):
        np.testing.assert_array_equal(taus[k], twin.step((k + 1) * DT, q, v))
    np.testing.assert_array_equal(tau_b, taus[0])
    with pytest.raises(rt.RedteleopError, match="shallow copy"):
        copy.copy(a)


def test_pickle_roundtrip_or_clear_error():
    """Pickling rebuilds the controller (its own Data, buffers and addresses) with the
    state, or fails with an error; never a controller reading another's memory."""
    tele = Teleoperator("panda", "panda")
    a = RedundantTeleopController(tele, DT)
    q, v = _q0(tele), np.full(tele.nv, 0.1)
    a.reset(q, v)
    a.step(0.0, q, v)
    try:
        b = pickle.loads(pickle.dumps(a))
    except (pickle.PicklingError, TypeError, RuntimeError) as err:
        pytest.skip(f"the teleoperator does not pickle: {err}")
    np.testing.assert_array_equal(b.state.vector, a.state.vector)
    np.testing.assert_array_equal(b.step(DT, q, v), a.step(DT, q, v))


def test_kernel_inputs_are_checked_by_name():
    """The arrays read in place are checked against the named spec: a wrong shape or
    memory order is a ShapeError naming the input, not a kernel reading past its end."""
    from redteleop.law.layouts import COMMANDS, CONSTANTS, INPUTS, STATE, WORK

    tele = Teleoperator("panda", "ur5")
    data = tele.model.createData()
    n1, n2 = tele.n
    arrays = {"C": data.C, "J": data.J, "dJ": data.dJ, "Ag": data.Ag,
              "R_joint1": np.eye(3, order="F"), "p_joint1": np.zeros(3), "sub1": np.zeros(2 * n1 + 1),
              "R_joint2": np.eye(3, order="F"), "p_joint2": np.zeros(3), "sub2": np.zeros(2 * n2 + 1),
              "phi": np.zeros(3), "dphi": np.zeros((3, 3)), "work": WORK.zeros(n1, n2, 3),
              "state": STATE.zeros(n1, n2, 3), "commands": COMMANDS.zeros(n1, n2, 3),
              "consts": CONSTANTS.zeros(n1, n2, 3, 4, 0, 0)}
    dims = (n1, n2, 3, 4, 0, 0)
    check = lambda a, *d: INPUTS.check(a, *d, error=rt.ShapeError)  # noqa: E731
    assert len(check(arrays, *dims)) == len(INPUTS.names)
    with pytest.raises(rt.ShapeError, match="kernel input sub2"):
        check({**arrays, "sub2": np.zeros(2 * n1 + 1)}, *dims)
    with pytest.raises(rt.ShapeError, match="kernel input R_joint1: expected a column-major"):
        check({**arrays, "R_joint1": np.eye(3)[:, [0, 2, 1]].copy()}, *dims)
    with pytest.raises(rt.ShapeError, match="kernel input consts"):  # sized by the parameter lengths
        check(arrays, n1, n2, 3, 5, 0, 0)


def test_bad_kernel_parameters_are_refused():
    class Broken(Posture):
        def jit_params(self):
            return np.full((2, 3), np.nan)

    tele = Teleoperator("panda", "panda")
    with pytest.raises(rt.RedteleopError, match="Broken.jit_params\\(\\) must give a finite 1-D vector"):
        RedundantTeleopController(tele, DT, subtask=Broken)
