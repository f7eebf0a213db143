"""The law's terms against the physics and the paper's equations, not against the reference:
the Coriolis term of the torque (30) against Pinocchio's rnea, the joint observer (37) and the
task observer (64) against the closed-form response of their linear part, the target system
(51)-(53) against its second-order step response, and the sub-task control (83) with its ramp
against the time derivative of g."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import redteleop as rt
from redteleop.law.layouts import WORK
from redteleop.law.subtask_control import activation_into, smoothstep, subtask_control_into
from redteleop.law.target import target_acceleration_into, target_velocity_into

DT = 1e-3
OBSERVERS = ("paper", "implicit")
#: K + 1 = 4 is the one gain at which the observers' linear part, s^2 + (K + 1) s + (K + 1),
#: has a double root (at -2): the closed form is then one exponential; K instead of K + 1
#: would make it complex, -1.5 +- 0.87i.
K_DOUBLE = 3.0
RATE = 2.0
#: sgn gains (37), (64) small enough to leave the linear part alone: beta t <= 3e-9 over a run.
TINY = 1e-9


def pin_terms(arm, q, v):
    """One arm's M (armature included), g(q), rnea(q, v, 0) = C v + g and the position rows
    of the tool point's LOCAL_WORLD_ALIGNED Jacobian, from Pinocchio alone."""
    data = arm.create_data()
    M = pin.crba(arm.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    g = pin.computeGeneralizedGravity(arm.model, data, q)
    nle = pin.rnea(arm.model, data, q, v, np.zeros(arm.n))
    J = pin.computeFrameJacobian(arm.model, data, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
    return M, g, nle, J


def work_views(ctrl):
    """The named intermediates of a controller's last step (``WORK``)."""
    return WORK.views(ctrl.data.work, *ctrl.model.sizes)


# -- (30): the Coriolis term ----------------------------------------------------------------
@pytest.mark.parametrize("pair", [("panda", "panda"), ("panda", "ur5")])
def test_torque_less_u_is_rnea_less_the_inertia_rate(pair):
    """T = u + (N - M_dot) theta_dot (30): the torque less the step's u is
    rnea(q, v, 0) - M_dot v, with M_dot v the central difference of crba along v (step
    1e-6: error ~1e-10 of |M|, hence the 1e-7 bar). The bar is far below (C - C^T) v, what C v
    in place of C^T v would change."""
    tele = rt.Teleoperator(*pair)
    ctrl = rt.RedundantTeleopController(tele, DT, backend="numpy", limits=None)
    rng = np.random.default_rng(5)
    h = 1e-6
    for _ in range(3):
        q = tele.q_home + 0.05 * rng.standard_normal(tele.nv)
        v = 0.8 * rng.standard_normal(tele.nv)
        ctrl.reset(q, v)
        tau = ctrl.step(0.0, q, v)
        want, skew = np.empty(tele.nv), np.empty(tele.nv)
        for arm, s in zip(tele.arms, tele.slices):
            _, g, nle, _ = pin_terms(arm, q[s], v[s])
            Mp, Mm = (pin_terms(arm, q[s] + sign * h * v[s], v[s])[0] for sign in (1.0, -1.0))
            Mdot_v = (Mp - Mm) @ v[s] / (2 * h)
            want[s] = nle - Mdot_v
            skew[s] = 2.0 * (nle - g) - Mdot_v   # (C - C^T) v = 2 C v - M_dot v
        scale = 1.0 + np.abs(want).max()
        assert np.abs(tau - work_views(ctrl).u - want).max() < 1e-7 * scale
        assert np.abs(skew).max() > 1e3 * 1e-7 * scale


# -- (37): the joint observer ----------------------------------------------------------------
@pytest.mark.parametrize("observer", OBSERVERS)
def test_joint_observer_meets_a_constant_force_at_the_rate_of_its_gain(observer):
    """A constant joint force F on the master from t0: with theta_f_tilde' = F_hat - F (31),
    (32) and (37) without sgn term, e = theta_f_tilde obeys e'' + (K_s + 1)(e' + e) = 0 with
    e(0) = 0, e'(0) = -F, whatever the arm does; at K_s = 3 F_hat(t) = F [1 - (1 - 2t) e^-2t].
    Either discretisation is first order: the bar 5e-3 |F| is 2.5 x rate x dt, a twentieth of
    the 0.11 |F| by which K_s in place of K_s + 1 moves the curve. The slave, with no force,
    keeps F_hat at the discretisation's level."""
    tele = rt.Teleoperator("panda", "panda")
    F = np.array([1.0, -0.8, 0.6, 0.5, -0.4, 0.3, 0.2])
    gains = rt.Gains(Ks=K_DOUBLE, beta1=TINY, beta2=TINY, observer=observer)
    ctrl = rt.RedundantTeleopController(tele, DT, gains, backend="numpy", limits=None)
    log = rt.simulate(tele, ctrl, tele.q_home, duration=2.0, operator=lambda t, q, v: F)
    t = log["t"][:, None]
    want = F * (1.0 - (1.0 - RATE * t) * np.exp(-RATE * t))
    scale = np.abs(F).max()
    assert np.abs(log["F_hat"][:, :7] - want).max() < 5e-3 * scale
    assert np.abs(log["F_hat"][:, 7:]).max() < 5e-3 * scale


def test_null_space_control_cancels_the_estimated_force():
    """(71), (75): with u_N = ... + K_N e_N_dot - F_hat, the null-space error obeys
    d/dt e_N_dot = -K_N e_N_dot + P (F_hat - F), so once F_hat meets a constant force F the
    null-space velocity error settles (Theorem 3). Over the last 0.5 s of 2 s it stays below
    1 % of |F| / K_N, the error an uncancelled force would hold (F_hat of the wrong sign in
    (75): twice that)."""
    tele = rt.Teleoperator("panda", "panda")
    F = np.array([1.0, -0.8, 0.6, 0.5, -0.4, 0.3, 0.2])
    gains = rt.Gains()
    ctrl = rt.RedundantTeleopController(tele, DT, gains, backend="numpy", limits=None)
    log = rt.simulate(tele, ctrl, tele.q_home, duration=2.0, operator=lambda t, q, v: F)
    late = np.linalg.norm(log["e_N_dot"][-500:, :7], axis=1)
    assert late.max() < 0.01 * np.linalg.norm(F) / gains.K_N


# -- (64): the task observer -----------------------------------------------------------------
@pytest.mark.parametrize("observer", OBSERVERS)
def test_task_observer_starts_at_zero_and_decays_at_the_rate_of_its_gain(observer):
    """No external force: F_bar_T = 0, so s_T' = F_T_hat (62) and (64) without sgn term give
    s'' + (K_T + 1)(s' + s) = 0 with s(0) = s_T(t0), s'(0) = F_T_hat(t0) = 0 (the reset makes
    F_T_hat(t0) = 0 by s_T0); at K_T = 3 F_T_hat(t) = -4 s(t0) t e^-2t, on every row (a start
    off the target, xi_1 != x_m, and a slave off the master, x_s != x_m). The bar, 2.5 % of
    each row's peak, is three times B_T dt (the loop's fastest rate, 8 /s, times dt: the
    first-order error of the run), a fifth of the 13 % by which K_T in place of K_T + 1
    moves the curve; s_T(t0) of the wrong sign in (64) would start it at -8 s(t0)."""
    tele = rt.Teleoperator("panda", "panda")
    q0 = tele.q_home.copy()
    q0[7:] += 0.03
    xi0 = np.array([0.02, -0.015, 0.01, 0.0, 0.0, 0.0])
    gains = rt.Gains(K_T=K_DOUBLE, beta3=TINY, beta4=TINY, observer=observer)
    ctrl = rt.RedundantTeleopController(tele, DT, gains, backend="numpy", limits=None, xi_d0=xi0)
    log = rt.simulate(tele, ctrl, q0, duration=2.0)
    s0 = log["s_T"][0]
    assert np.abs(s0).min() > 5e-3    # every row starts off
    t = log["t"][:, None]
    want = -RATE * RATE * s0 * t * np.exp(-RATE * t)
    peak = np.abs(want).max(axis=0)
    assert np.all(np.abs(log["F_T_hat"] - want).max(axis=0) < 0.025 * peak)
    assert np.abs(log["F_T_hat"][0]).max() < 1e-9 * np.abs(s0).max()


# -- (51)-(53): the target system ------------------------------------------------------------
#: (B_T, C_T) per row: under-damped (zeta 0.2, 0.21), over-damped (zeta 1.67, 3), and two
#: in between; swapping B_T and C_T changes every row's poles.
B_ROWS = np.array([2.0, 10.0, 3.0, 12.0, 5.0, 7.0])
C_ROWS = np.array([25.0, 9.0, 50.0, 4.0, 16.0, 30.0])


def _step_response(B, C, t):
    """The unit step response of xi'' + B xi' + C xi = 1 from rest: 1/C + sum over the two
    distinct roots r of s^2 + B s + C of e^(r t) / (r (r - r_other))."""
    r1 = (-B + np.sqrt(complex(B * B - 4 * C))) / 2
    r2 = (-B - np.sqrt(complex(B * B - 4 * C))) / 2
    x = 1 / C + np.exp(r1 * t) / (r1 * (r1 - r2)) + np.exp(r2 * t) / (r2 * (r2 - r1))
    return x.real


def test_target_system_answers_a_force_step_with_the_poles_of_B_T_and_C_T():
    """(51)-(53) with gamma = 0: xi_d' = eta_d, eta_d' = F_T_hat - B_T eta_d - C_T xi_d: per row
    the step response of 1 / (s^2 + B_T s + C_T) (natural frequency sqrt(C_T), damping
    B_T / (2 sqrt(C_T))). Explicit Euler at dt = 1e-4 for 2 s errs by at most t dt |lambda|^2 / 2
    of the response (|lambda|^2 = C_T <= 50: 0.5 %); the bar is 1 % of 1 / C_T, the final value."""
    dt, steps = 1e-4, 20000
    K = B_ROWS.shape[0]
    xi, eta, lam = np.zeros(K), np.zeros(K), np.empty(K)
    xi_dot, eta_dot, force = np.empty(K), np.empty(K), np.ones(K)
    out = np.empty((steps, K))
    for k in range(steps):
        out[k] = xi
        target_velocity_into(xi_dot, eta, 0.0, np.zeros(K // 2))
        target_acceleration_into(eta_dot, lam, xi, eta, np.zeros(K // 2), force, B_ROWS, C_ROWS, 0.0)
        xi = xi + dt * xi_dot
        eta = eta + dt * eta_dot
    t = dt * np.arange(steps)
    for i in range(K):
        want = _step_response(B_ROWS[i], C_ROWS[i], t)
        assert np.abs(out[:, i] - want).max() < 0.01 / C_ROWS[i], i


def test_target_system_lambda_subtracts_the_field_integral():
    """(53): lambda_d = xi_d - gamma [int phi; 0]: with gamma = 1 the spring acts on xi_1 less
    the field's integral Phi (the master is not pulled back along the path the field drove it),
    and the slave's half is xi_2 itself."""
    xi, eta, Phi = np.array([0.3, -0.2, 0.1, 0.05, 0.0, -0.04]), np.array([0.1, 0.2, -0.1, 0.0, 0.3, 0.0]), \
        np.array([0.5, 0.25, -0.5])
    lam, eta_dot = np.empty(6), np.empty(6)
    target_acceleration_into(eta_dot, lam, xi, eta, Phi, np.zeros(6), B_ROWS, C_ROWS, 1.0)
    np.testing.assert_array_equal(lam, xi - np.concatenate([Phi, np.zeros(3)]))
    np.testing.assert_allclose(eta_dot, -B_ROWS * eta - C_ROWS * lam, rtol=1e-15, atol=0)


@pytest.mark.parametrize("observer", OBSERVERS)
def test_the_step_integrates_the_target_system_of_its_own_gains(observer):
    """One controller step from a target off its rest point and moving: xi_d advances by
    dt eta_d and eta_d by dt (F_T_hat - B_T eta_d - C_T xi_d) (52) with the step's own
    F_T_hat (k_f = 0, gamma = 0), per row with the rows' own B_T and C_T; to rounding."""
    tele = rt.Teleoperator("panda", "panda")
    gains = rt.Gains(B_T=tuple(B_ROWS), C_T=tuple(C_ROWS), observer=observer)
    ctrl = rt.RedundantTeleopController(tele, DT, gains, backend="numpy", limits=None)
    rng = np.random.default_rng(11)
    q, v = tele.q_home + 0.03, 0.2 * rng.standard_normal(tele.nv)
    ctrl.reset(q, v, xi_d0=0.02 * rng.standard_normal(6))
    ctrl.state.eta_d[:] = 0.05 * rng.standard_normal(6)
    xi, eta = ctrl.state.xi_d.copy(), ctrl.state.eta_d.copy()
    ctrl.step(0.0, q, v)
    F = ctrl.last["F_T_hat"]
    np.testing.assert_allclose(ctrl.state.xi_d, xi + DT * eta, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(ctrl.state.eta_d, eta + DT * (F - B_ROWS * eta - C_ROWS * xi), rtol=1e-13,
                               atol=1e-15)
    np.testing.assert_array_equal(ctrl.last["xi_d"], xi)


# -- (83): the sub-task and its ramp ----------------------------------------------------------
RAMP = 0.4


def _g_of(arms, subtasks, t, qs, vs, K_g=2.0, k=(1.0, 1.0)):
    """g and g_dot of (83), both arms, at time t of a ramp of RAMP s from 0."""
    rs, rs_dot = smoothstep(t, 0.0, RAMP)
    parts = []
    for arm, st, q, v, ki in zip(arms, subtasks, qs, vs, k):
        rho, grad, hv = st.evaluate(q, v)
        dy, dyr = np.empty(arm.n), np.empty(arm.n)
        y = activation_into(dy, dyr, rho, grad, hv, v, ki)
        M, *_ = pin_terms(arm, q, v)
        C = pin.computeCoriolisMatrix(arm.model, arm.create_data(), q, v)
        parts.append((y, dy, dyr, v, np.linalg.inv(M), C + C.T))
    y_a = sum(p[0] for p in parts)
    y_a_dot = sum(p[1] @ p[3] for p in parts)
    gs, gds = [], []
    for _, dy, dyr, _, Minv, Md in parts:
        n = dy.shape[0]
        g, g_dot = np.empty(n), np.empty(n)
        subtask_control_into(g, g_dot, np.empty(n), np.empty(n), np.empty(n), y_a, y_a_dot, dy, dyr, Minv, Md, K_g,
                             rs, rs_dot)
        gs.append(g)
        gds.append(g_dot)
    return np.concatenate(gs), np.concatenate(gds)


@pytest.mark.parametrize("phase", [0.2, 0.5, 0.8])
def test_subtask_control_rate_carries_the_ramps_rate(phase):
    """g = -K_g r(t) J_s_bar^T y_a (83) with the C2 ramp r over RAMP = 0.4 s (not 1 s: a rate
    that forgot to divide by the ramp's length would show): g_dot is the time derivative of g
    along q + t v, ramp included, a central difference in t (step 1e-6: error ~1e-9 of |g|)."""
    from redteleop.subtasks import JointLimits

    tele = rt.Teleoperator("panda", "ur5")
    arms = tele.arms
    subtasks = tuple(JointLimits(a) for a in arms)
    rng = np.random.default_rng(2)
    qs = [a.q_home + 0.3 * rng.standard_normal(a.n) for a in arms]
    vs = [rng.standard_normal(a.n) for a in arms]
    t, h = phase * RAMP, 1e-6
    g, g_dot = _g_of(arms, subtasks, t, qs, vs)
    gp, _ = _g_of(arms, subtasks, t + h, [q + h * v for q, v in zip(qs, vs)], vs)
    gm, _ = _g_of(arms, subtasks, t - h, [q - h * v for q, v in zip(qs, vs)], vs)
    fd = (gp - gm) / (2 * h)
    assert np.abs(g_dot - fd).max() < 1e-6 * np.abs(fd).max()
    assert np.abs(g).max() > 0.0


def test_the_steps_g_dot_is_the_rate_of_its_g_during_the_ramp():
    """The controller's g (output) depends on (t, q) only and its g_dot on (t, q, v): stepped
    at t - h, t, t + h of the sub-task's ramp along q0 + t v, the step's g_dot is the central
    difference of its g (h = 1e-5: error ~1e-8 of |g_dot|, bar 1e-5), the ramp's rate included
    (at mid-ramp its share, K_g r' y_a J_s_bar^T, is most of g_dot)."""
    tele = rt.Teleoperator("panda", "panda")
    gains = rt.Gains(subtask_ramp=RAMP, K_g=2.0)
    ctrl = rt.RedundantTeleopController(tele, DT, gains, backend="numpy", limits=None)
    rng = np.random.default_rng(4)
    q0 = tele.q_home + 0.2 * rng.standard_normal(tele.nv)
    v = 0.3 * rng.standard_normal(tele.nv)
    ctrl.reset(q0, v, t0=0.0)
    t, h = 0.5 * RAMP, 1e-5
    g = {}
    for dt_ in (-h, h, 0.0):
        ctrl.step(t + dt_, q0 + (t + dt_) * v, v)
        g[dt_] = ctrl.last["g"].copy()
    g_dot = work_views(ctrl).g_dot
    fd = (g[h] - g[-h]) / (2 * h)
    assert np.abs(g_dot - fd).max() < 1e-5 * np.abs(fd).max()
    assert np.abs(g[0.0]).max() > 0.0
