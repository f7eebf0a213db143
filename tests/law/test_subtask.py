"""Sub-task functions (77)-(83): gradients and Hessians against finite differences, and
g_dot of (83) against the time derivative of g along a motion."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from redteleop import Teleoperator
from redteleop.subtasks import JointLimits, Manipulability, NoSubTask, ObstacleDistance
from redteleop.law.subtask_control import activation_into, smoothstep, subtask_control_into


def activation(rho, grad, hess_v, v, k):
    dy, dy_rate = np.empty(grad.shape[0]), np.empty(grad.shape[0])
    return activation_into(dy, dy_rate, rho, grad, hess_v, v, k), dy, dy_rate


def subtask_control(y_a, y_a_dot, dy, dy_rate, Minv, M_dot, K_g, ramp, ramp_dot):
    n = dy.shape[0]
    g, g_dot = np.empty(n), np.empty(n)
    subtask_control_into(g, g_dot, np.empty(n), np.empty(n), np.empty(n), y_a, y_a_dot, dy, dy_rate, Minv, M_dot,
                         K_g, ramp, ramp_dot)
    return g, g_dot

H = 1e-6


@pytest.fixture(scope="module")
def arms():
    tele = Teleoperator("panda", "ur5")
    return tele.arms


def _subtasks(arm):
    home_elbow = arm.frame_placement(arm.q_home, arm.model.frames[arm.frame_id - 3].name).translation
    frame = arm.model.frames[arm.frame_id - 3].name
    return {
        "joint-limits": JointLimits(arm),
        "manipulability": Manipulability(arm),
        "obstacle": ObstacleDistance(arm, frame, home_elbow + np.array([0.1, 0.05, 0.08]), 0.05),
    }


def _rel(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-9)


@pytest.mark.parametrize("which", [0, 1])
@pytest.mark.parametrize("kind", ["joint-limits", "manipulability", "obstacle"])
def test_gradient_and_hessian_against_finite_differences(arms, which, kind):
    arm = arms[which]
    st = _subtasks(arm)[kind]
    rng = np.random.default_rng(7)
    for _ in range(8):
        q = arm.random_configuration(rng, margin=0.1)
        v = rng.standard_normal(arm.n)
        rho, grad, hess_v = st.evaluate(q, v)
        fd_grad = np.array([(st.value(q + H * e) - st.value(q - H * e)) / (2 * H) for e in np.eye(arm.n)])
        assert _rel(grad, fd_grad) < 1e-6, kind
        fd_hess = np.column_stack([(st.gradient(q + H * e) - st.gradient(q - H * e)) / (2 * H)
                                   for e in np.eye(arm.n)])
        hess = st.hessian(q)
        assert _rel(hess, fd_hess) < 1e-5, kind
        assert np.allclose(hess, hess.T, atol=1e-6 * np.abs(hess).max() + 1e-12)
        assert _rel(hess_v, hess @ v) < 1e-6


def test_joint_limits_shape(arms):
    arm = arms[0]
    st = JointLimits(arm)
    mid = 0.5 * (arm.lower + arm.upper)
    assert st.value(mid) == pytest.approx(1.0)
    at_limit = mid.copy()
    at_limit[3] = arm.upper[3]
    assert st.value(at_limit) < st.value(mid)
    assert np.allclose(st.gradient(mid), 0.0)


def test_no_subtask_gives_no_g(arms):
    st = NoSubTask(arms[0])
    rho, grad, hv = st.evaluate(arms[0].q_home, np.ones(arms[0].n))
    assert rho == 0 and not grad.any() and not hv.any()


def test_g_dot_is_the_time_derivative_of_g(arms):
    """g = -K_g M^-1 grad(y_a) y_a (83) depends on q only (after the ramp), so its time
    derivative along theta_dot = v is a central difference of g(q + t v)."""
    a1, a2 = arms
    st = (JointLimits(a1), _subtasks(a2)["obstacle"])
    rng = np.random.default_rng(3)
    k = (1.5, 0.7)
    K_g = 2.0

    def g_of(q1, q2, v1, v2):
        parts = []
        for arm, s, q, v, ki in ((a1, st[0], q1, v1, k[0]), (a2, st[1], q2, v2, k[1])):
            rho, grad, hv = s.evaluate(q, v)
            y, dy, dyr = activation(rho, grad, hv, v, ki)
            d = arm.create_data()
            M = pin.crba(arm.model, d, q)
            C = pin.computeCoriolisMatrix(arm.model, d, q, v)
            parts.append((y, dy, dyr, v, np.linalg.inv(M), C + C.T))
        y_a = parts[0][0] + parts[1][0]
        y_a_dot = parts[0][1] @ parts[0][3] + parts[1][1] @ parts[1][3]
        out = [subtask_control(y_a, y_a_dot, dy, dyr, Minv, Md, K_g, 1.0, 0.0)
               for (_, dy, dyr, _, Minv, Md) in parts]
        return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])

    for _ in range(5):
        q1, q2 = a1.random_configuration(rng, 0.1), a2.random_configuration(rng, 0.1)
        v1, v2 = rng.standard_normal(a1.n), rng.standard_normal(a2.n)
        g, g_dot = g_of(q1, q2, v1, v2)
        gp, _ = g_of(q1 + H * v1, q2 + H * v2, v1, v2)
        gm, _ = g_of(q1 - H * v1, q2 - H * v2, v1, v2)
        assert _rel(g_dot, (gp - gm) / (2 * H)) < 1e-6


def test_smoothstep_is_c2():
    t0, T = 0.2, 1.0
    s0, ds0 = smoothstep(t0, t0, T)
    s1, ds1 = smoothstep(t0 + T, t0, T)
    assert (s0, ds0, s1, ds1) == (0.0, 0.0, 1.0, 0.0)
    ts = np.linspace(t0 + 1e-3, t0 + T - 1e-3, 50)
    for t in ts:
        s, ds = smoothstep(t, t0, T)
        fd = (smoothstep(t + H, t0, T)[0] - smoothstep(t - H, t0, T)[0]) / (2 * H)
        assert abs(ds - fd) < 1e-6
