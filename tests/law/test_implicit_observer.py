"""The implicit observer (the default, ``Gains.observer = "implicit"``,
``redteleop.law.observers``): its sign solve checked against the equation it claims to
solve, backward Euler of (32), (37) with sigma in Sgn(e) (and, for (64), s_T one step on
predicted by (62)); the sliding-set case |q| <= dt^2 beta, where the error is zero at the
sample and the estimate is the force the last step's momentum change implies; and the
controller on a momentum that obeys (31) exactly in discrete time."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import redteleop as rt
from redteleop.law.observers import rise_estimate_into, rise_implicit_into, rise_implicit_rows_into

DT = 1e-3
G = rt.Gains()
K, BETA = G.Ks, G.beta1 + G.beta2
HB = DT * DT * BETA          # the sliding set's half-width in q
N = 400


def _joint_inputs(rng, spread):
    """p (theta_f_hat_{k-1} + dt u_{k-1} - theta_f,k), e0 and the integrals of N components,
    p of size ``spread`` x dt^2 beta: both regimes of the solve at spread ~ 1."""
    return (spread * HB * rng.standard_normal(N), 1e-4 * rng.standard_normal(N), 1e-4 * rng.standard_normal(N),
            1e-3 * rng.standard_normal(N))


def _solve(p, e0, int_e, int_sgn, on=1.0):
    e, I, Z = p.copy(), int_e.copy(), int_sgn.copy()
    rise_implicit_into(e, e0, I, Z, K, BETA, on, DT)
    F_hat = np.empty(N)
    rise_estimate_into(F_hat, e, e0, I, Z, K, BETA, on)
    return e, I, Z, F_hat


def _q(p, e0, int_e, int_sgn):
    """The known part of the solve's equation (module docstring): c e = q - dt^2 beta sigma."""
    return p + DT * ((K + 1.0) * (e0 - int_e) - BETA * int_sgn)


def test_joint_sign_solve_is_backward_euler_of_32_and_37():
    """The returned e, sigma = (Z_k - Z_k-1) / dt and integrals solve the step exactly:
    e = p + dt F_hat_k with F_hat_k = (37) at the integrals advanced by dt e and dt sigma
    (residual at rounding, 1e-12 of p), and sigma in Sgn(e): sigma = sgn(e) where e != 0,
    |sigma| <= 1 where e = 0 (to rounding of q). Both regimes occur."""
    rng = np.random.default_rng(1)
    p, e0, int_e, int_sgn = _joint_inputs(rng, 1.0)
    e, I, Z, F_hat = _solve(p, e0, int_e, int_sgn)
    sigma = (Z - int_sgn) / DT
    scale = np.abs(p).max()
    np.testing.assert_allclose(I, int_e + DT * e, rtol=0, atol=1e-15 * np.abs(int_e).max())
    assert np.abs(e - (p + DT * F_hat)).max() < 1e-9 * scale
    assert np.all(np.abs(sigma) <= 1.0 + 1e-9)
    rounding = 1e-12 * np.abs(_q(p, e0, int_e, int_sgn)).max()
    off = np.abs(e) > rounding
    np.testing.assert_allclose(sigma[off], np.sign(e[off]), rtol=0, atol=1e-9)
    sliding = np.abs(sigma) < 1.0 - 1e-9
    assert np.all(np.abs(e[sliding]) <= rounding)
    assert off.sum() > N // 10 and sliding.sum() > N // 10


def test_joint_sliding_case_is_the_force_the_momentum_change_implies():
    """Where |q| <= dt^2 beta the solution is on the sliding set: e = 0 at the sample
    (rounding of q), sigma = q / (dt^2 beta) strictly inside (-1, 1) where |q| < dt^2 beta, and
    F_hat_k = -p / dt, the force that makes (32) meet theta_f,k exactly. Where |q| > dt^2 beta:
    |sigma| = 1 and e has the sign of q, e = (q - dt^2 beta sgn q) / (1 + dt (K + 1)(1 + dt))."""
    rng = np.random.default_rng(2)
    p, e0, int_e, int_sgn = _joint_inputs(rng, 1.5)
    q = _q(p, e0, int_e, int_sgn)
    e, _, Z, F_hat = _solve(p, e0, int_e, int_sgn)
    sigma = (Z - int_sgn) / DT
    inside = np.abs(q) < HB
    assert inside.sum() > N // 10 and (~inside).sum() > N // 10
    assert np.all(np.abs(e[inside]) <= 1e-15 * np.abs(q).max())
    np.testing.assert_allclose(sigma[inside], q[inside] / HB, rtol=1e-9, atol=0)
    np.testing.assert_allclose(F_hat[inside], -p[inside] / DT, rtol=1e-9, atol=1e-9 * np.abs(p).max() / DT)
    c = 1.0 + DT * (K + 1.0) * (1.0 + DT)
    np.testing.assert_allclose(e[~inside], (q[~inside] - HB * np.sign(q[~inside])) / c, rtol=1e-9, atol=0)
    np.testing.assert_allclose(np.abs(sigma[~inside]), 1.0, rtol=0, atol=1e-12)
    assert np.all(np.sign(e[~inside]) == np.sign(q[~inside]))


def test_joint_solve_with_the_observers_off_solves_nothing():
    """``observers = False`` (on = 0): no estimate, the error is p itself (nothing solved) and
    the sgn integral does not move."""
    rng = np.random.default_rng(3)
    p, e0, int_e, int_sgn = _joint_inputs(rng, 1.0)
    e, _, Z, F_hat = _solve(p, e0, int_e, int_sgn, on=0.0)
    np.testing.assert_array_equal(e, p)
    np.testing.assert_array_equal(Z, int_sgn)
    assert not F_hat.any()


def test_task_sign_solve_meets_s_T_one_step_on():
    """(64), implicit: F_T_hat,k = F0 - dt beta sigma with sigma in Sgn(s_T,k+1), s_T one step on
    predicted by (62) with the task force the last step implies held:
    s_k+1 = s_k + dt (F_T_hat,k - F_bar,k-1), F_bar,k-1 = F_prev - (s_k - s_prev) / dt. Checked
    on that prediction: s_k+1 = 0 (rounding) where |sigma| < 1, sgn(s_k+1) = sigma elsewhere;
    rows with their own beta_3 + beta_4; both regimes occur."""
    rng = np.random.default_rng(4)
    beta_a, beta_b = rng.uniform(2.0, 15.0, N), np.full(N, 0.5)
    b = beta_a + beta_b
    s, s_prev = 1e-4 * rng.standard_normal(N), 1e-4 * rng.standard_normal(N)
    F0 = rng.standard_normal(N)
    F_prev = F0 + (2.0 * s - s_prev) / DT + DT * b * 1.5 * rng.standard_normal(N)   # |q| ~ dt^2 beta
    F, sigma = F0.copy(), np.empty(N)
    rise_implicit_rows_into(F, sigma, s, s_prev, F_prev, beta_a, beta_b, 1.0, DT)
    np.testing.assert_allclose(F, F0 - DT * b * sigma, rtol=1e-15, atol=1e-15)
    s_next = s + DT * (F - (F_prev - (s - s_prev) / DT))
    rounding = 1e-12 * (np.abs(2.0 * s - s_prev).max() + DT * np.abs(F0 - F_prev).max())
    assert np.all(np.abs(sigma) <= 1.0)
    sliding = np.abs(sigma) < 1.0
    assert np.all(np.abs(s_next[sliding]) <= rounding)
    off = ~sliding
    assert np.all(np.sign(s_next[off]) == sigma[off])
    assert sliding.sum() > N // 10 and off.sum() > N // 10


# -- the controller on a momentum that obeys (31) exactly ------------------------------------
def _exact_momentum_run(force, steps, observer="implicit"):
    """The controller on a plant made for its observer: theta_f,k+1 = theta_f,k + dt (u_k + F_k)
    with u_k = tau_k - g(q_k) + C(q_k, v_k)^T v_k from the step's torque (30) and Pinocchio,
    v = M^-1 theta_f, q_k+1 = q_k + dt v_k. Returns F_hat_k and F_k per step."""
    tele = rt.Teleoperator("panda", "ur5")
    ctrl = rt.RedundantTeleopController(tele, DT, rt.Gains(observer=observer), backend="numpy", limits=None)
    datas = [a.create_data() for a in tele.arms]
    q, v = tele.q_home + 0.02, np.zeros(tele.nv)
    ctrl.reset(q, v)
    theta_f = np.zeros(tele.nv)
    est, true = np.empty((steps, tele.nv)), np.empty((steps, tele.nv))
    for k in range(steps):
        t = k * DT
        tau = ctrl.step(t, q, v)
        est[k], true[k] = ctrl.last["F_hat"], force(t)
        u = np.empty(tele.nv)
        for arm, d, s in zip(tele.arms, datas, tele.slices):
            C = pin.computeCoriolisMatrix(arm.model, d, q[s], v[s])
            u[s] = tau[s] - pin.computeGeneralizedGravity(arm.model, d, q[s]) + C.T @ v[s]
        theta_f = theta_f + DT * (u + true[k])
        q = q + DT * v
        for arm, d, s in zip(tele.arms, datas, tele.slices):
            M = pin.crba(arm.model, d, q[s])
            v[s] = np.linalg.solve(np.triu(M) + np.triu(M, 1).T, theta_f[s])
    return est, true


F0 = np.array([1.0, -0.8, 0.6, 0.5, -0.4, 0.3, 0.2, -0.5, 0.4, 0.8, -0.3, 0.2, 0.1])
SLOPE = 2.0 * np.sign(F0)    # N m / s, below beta = 9.5 per step's dt


@pytest.mark.parametrize("kind", ["constant", "ramp"])
def test_the_step_estimates_a_force_exactly_on_the_sliding_set(kind):
    """On that plant the observer's error obeys the scheme's own model whatever the law does
    with F_hat, so the sliding set is reached in finitely many steps (here within the first
    half of the run; how soon is tests/law/test_observers.py's) and kept while F changes by
    less than dt beta per step; on it F_hat_k = F_k-1: a constant force exactly, a ramp of
    slope a with the error -a dt, to 1e-9 of |F| (rounding over the run). The paper's explicit
    sgn never settles: its error stays above beta dt / 2 somewhere."""
    force = (lambda t: F0) if kind == "constant" else (lambda t: F0 + SLOPE * t)
    est, true = _exact_momentum_run(force, 700)
    lag = np.zeros_like(F0) if kind == "constant" else -SLOPE * DT
    err = np.abs(est - true - lag).max(axis=1)
    bad = np.flatnonzero(err > 1e-9 * np.abs(true).max())
    reached = bad[-1] + 1 if bad.size else 0
    assert reached < len(est) // 2, reached
    if kind == "constant":
        est, true = _exact_momentum_run(force, 700, observer="paper")
        assert np.abs(est - true)[-200:].max() > BETA * DT / 2
