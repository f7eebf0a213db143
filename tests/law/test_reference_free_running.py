"""The law against its literal reference (``benchmarks/reference.py``), free-running (no
state copied between them), on the paths the rest of the suite does not travel: non-default
gains everywhere (k_1 != k_2, a short sub-task ramp, per-row B_T and C_T), t0 != 0, xi_d0
given and "current", every sub-task and field class (shipped, subclassed, written by a
user with its own kernel function, a plain callable), both tasks and a heterogeneous
pair, on both backends."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import redteleop as rt
from redteleop import Gains, RedundantTeleopController, Teleoperator
from redteleop.fields import CircleField
from redteleop.forces import SpringOperator
from redteleop.plants.euler import Plant
from redteleop.subtasks import JointLimits, Manipulability, NoSubTask, ObstacleDistance

from benchmarks.reference import ReferenceController
from tests.compiled import compiled
from tests.law._fixtures import DT, MyCircle, MyJointLimits, _q0
from tests.user_classes import Posture, Sink

TOL = 1e-9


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
#: Every case on the numpy step; the compiled twins where they cost no kernel of their own
#: (the Python sub-tasks run beside the pose task's shipped kernel) or are the point (the
#: user's own kernel functions compiled into the step: one compile). The ur5 case's
#: NoSubTask on the master would be a kernel of its own: its law is the numpy step's.
RUNS = [pytest.param(name, "numpy", id=f"{name}-numpy") for name in CASES] + \
    [pytest.param(name, "numba", id=f"{name}-numba", marks=compiled)
     for name in ("pose-xarm7-python-subtasks", "user-classes")]


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b))))


@pytest.mark.parametrize("name, backend", RUNS)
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
    assert lib.backend == backend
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
