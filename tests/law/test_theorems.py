"""Every theorem of the paper, checked on closed-loop runs of the shipped scenarios.

The thresholds come from the physics of the law, not from a recorded run:
- (44), (45), (61), (62): once the observer has converged, e_T decays like exp(-t), so
  an 8 s run shrinks an initial offset by up to e^-8 ~ 1/3000, down to a floor set by
  the observers' discrete-time error under a moving hand (~1e-4 m at dt = 1e-3). Two
  orders of magnitude is the bar, for the final value and for the RMS over the last
  20 % of the run (which starts at 6.4 s: e^-6.4 ~ 1/600 before the floor).
- The pose task's orientation rows of F_T_bar = S J M^-1 F are angular accelerations
  (tens of rad/s^2 for a few N m on the light wrist); the default beta3 of those rows is
  sized for their rates (tests/law/test_gains.py checks the moving-hand case); the pose
  check here tests Theorem 2 with a hand that comes to rest.
- The RISE observers converge asymptotically in continuous time; in discrete time the
  sgn terms chatter with an amplitude ~ beta dt per step, which the (K + 1) loop filters
  into an error of a few per cent of |F| at dt = 1e-3 (it falls like sqrt(dt)). 15 % is
  the bar for the late RMS of the estimate errors, and the estimate must have improved at
  least 5x on its initial error (at t0 it is exactly |F|, since F_hat(t0) = 0).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.ndimage import uniform_filter1d

from redteleop import Gains, RedundantTeleopController
from redteleop.sim import scenario as scn
from redteleop.analysis.metrics import joint_margins, error_norms


def _run(name: str, **overrides):
    gains = overrides.pop("gains", None)
    setup = scn.build(scn.load_scenario(name), gains=gains, **overrides)
    return setup, scn.run(setup, progress=False)


@pytest.fixture(scope="module")
def free_motion():
    return _run("free-motion", duration=8.0)


@pytest.fixture(scope="module")
def joint_limit():
    return _run("joint-limit", duration=6.0)


def _late(a: np.ndarray, frac: float = 0.2) -> np.ndarray:
    return a[int((1 - frac) * len(a)):]


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def _assert_theorem2(setup, log):
    m = setup.tele.m
    e1, e2 = error_norms(log, m)
    assert e1[0] > 5e-3 and e2[0] > 5e-3, "the scenario must start with an offset"
    for name, e in (("e1", e1), ("e2", e2)):
        assert np.all(np.isfinite(e))
        assert e[-1] < e[0] / 100.0, f"{name}: {e[0]:.3e} -> {e[-1]:.3e}, less than 100x"
        assert _rms(_late(e)) < e[0] / 100.0, f"{name}: late RMS {_rms(_late(e)):.3e} vs initial {e[0]:.3e}"


def test_theorem2_tracking_and_coordination(free_motion):
    _assert_theorem2(*free_motion)


def test_theorem2_mixed_pair():
    _assert_theorem2(*_run("free-motion", slave="xarm7", duration=8.0))


def test_theorem2_pose_task():
    sc = scn.load_scenario("free-motion")
    sc["operator"]["amplitude"] = [0.0, 0.0, 0.0]     # the hand pushes, then holds still
    sc["operator"]["offset"] = [0.0, 0.03, 0.02]
    setup = scn.build(sc, task="pose", duration=8.0)
    _assert_theorem2(setup, scn.run(setup, progress=False))


def test_theorem1_force_observer(free_motion):
    _, log = free_motion
    F, F_hat = log["F"], log["F_hat"]
    err = np.linalg.norm(F_hat - F, axis=1)
    assert np.allclose(F_hat[0], 0.0), "F_hat(t0) = 0 by construction of (37)"
    assert _rms(np.linalg.norm(_late(F), axis=1)) > 0.5, "the operator must push for this test to mean anything"
    rel = _rms(_late(err)) / _rms(np.linalg.norm(_late(F), axis=1))
    assert rel < 0.15, f"late RMS |F_hat - F| / |F| = {rel:.3f}"
    assert _rms(_late(err)) < err[0] / 5.0


def test_theorem2_task_force_observer(free_motion):
    _, log = free_motion
    F_T_bar, F_T_hat = log["F_T_bar"], log["F_T_hat"]
    err = np.linalg.norm(F_T_hat - F_T_bar, axis=1)
    rel = _rms(_late(err)) / _rms(np.linalg.norm(_late(F_T_bar), axis=1))
    assert rel < 0.15, f"late RMS |F_T_hat - F_T_bar| / |F_T_bar| = {rel:.3f}"
    assert _rms(_late(err)) < err[0] / 5.0


def test_theorem3_null_space_velocity(free_motion):
    """|e_N_dot| -> small: (76) drives it at rate K_N; what is left is the discrete-time
    floor, far below the null-space momentum the arms carry (|theta_f| ~ 0.1-1)."""
    setup, log = free_motion
    eN = np.linalg.norm(log["e_N_dot"], axis=1)
    M_v = np.array([np.linalg.norm(pin.crba(a.model, a.create_data(), q[s]) @ v[s])
                    for q, v in zip(log["q"][::200], log["v"][::200])
                    for a, s in zip(setup.tele.arms, setup.tele.slices)])
    assert _rms(_late(eN)) < 0.01 * _rms(M_v), f"late |e_N_dot| {_rms(_late(eN)):.2e} vs |theta_f| {_rms(M_v):.2e}"
    assert _rms(_late(eN)) < eN.max()


def test_theorem3_needs_the_jphi_term(free_motion):
    """Without -J_phi (g - theta_f) in (75) the cancellation in (76) is lost: a smooth,
    persistent error. With the term, what is left is the chatter of F_hat (its sgn term,
    amplitude ~ (beta1 + beta2) dt, zero mean at the step rate), so the two are compared
    on their 0.1 s averages, where the chatter averages out and the lost term does not
    (the raw RMS of the floor grows with beta1: 1.4e-4 at beta1 = 2, 5.2e-4 at 9)."""
    setup0, log0 = free_motion
    setup, log = _run("free-motion", duration=8.0, gains={"jphi_term": False})
    window = int(round(0.1 / setup.dt))
    with_term = _rms(_late(np.linalg.norm(uniform_filter1d(log0["e_N_dot"], window, axis=0), axis=1)))
    without = _rms(_late(np.linalg.norm(uniform_filter1d(log["e_N_dot"], window, axis=0), axis=1)))
    assert without > 5.0 * with_term, f"without J_phi: {without:.2e}, with: {with_term:.2e}"


def test_theorem4_subtask_bounded(free_motion, joint_limit):
    """y_a ultimately bounded (85); and the joint-limit sub-task pulls a joint that starts
    3 % of its range from a limit away from it (y_a falls: the margin grows)."""
    for _setup, log in (free_motion, joint_limit):
        y = log["y_a"]
        assert np.all(np.isfinite(y)) and np.all(y > 0)
        assert y.max() <= max(y[0], 2.0) + 1e-9  # y_ai <= 1 for rho >= 0
    setup, log = joint_limit
    margins = joint_margins(log["q"], setup.tele)
    assert margins[0].min() < 0.035
    assert margins[-1].min() > 3.0 * margins[0].min(), (margins[0].min(), margins[-1].min())
    assert log["y_a"][-1] < log["y_a"][0]


def _momentum_residual(setup, log):
    """max_k |(theta_f(k+1) - theta_f(k))/dt - (u_k + F_k)| with u = tau - g + C^T v (30)."""
    tele = setup.tele
    dt = setup.dt
    data = [a.create_data() for a in tele.arms]
    K = log.steps
    theta_f = np.empty((K, tele.nv))
    u = np.empty((K, tele.nv))
    for k in range(K):
        q, v, tau = log["q"][k], log["v"][k], log["tau"][k]
        for a, d, s in zip(tele.arms, data, tele.slices):
            M = pin.crba(a.model, d, q[s])
            C = pin.computeCoriolisMatrix(a.model, d, q[s], v[s])
            g = pin.computeGeneralizedGravity(a.model, d, q[s])
            theta_f[k, s] = M @ v[s]
            u[k, s] = tau[s] - g + C.T @ v[s]
    res = (theta_f[1:] - theta_f[:-1]) / dt - (u[:-1] + log["F"][:-1])
    return np.abs(res).max(), np.abs(u + log["F"]).max()


def test_momentum_dynamics_31_first_order():
    """d/dt (M theta_dot) = u + F (31) holds along the run up to the integrator's O(dt)."""
    out = []
    for dt in (1e-3, 5e-4):
        setup, log = _run("free-motion", duration=0.6, dt=dt)
        out.append(_momentum_residual(setup, log))
    (r1, scale), (r2, _) = out
    assert r1 < 0.05 * scale, (r1, scale)
    assert 1.6 < r1 / r2 < 2.6, f"residual {r1:.3e} -> {r2:.3e} as dt halves: not first order"


def test_torque_depends_only_on_t_q_v(free_motion):
    """Replaying the logged (t, q, v) through a fresh controller gives the logged torques
    exactly: the controller has no other input (it cannot see F)."""
    setup, log = free_motion
    fresh = scn.build(setup.scenario).controller
    K = 1500
    fresh.reset(log["q"][0], log["v"][0], log["t"][0])
    for k in range(K):
        tau = fresh.step(log["t"][k], log["q"][k], log["v"][k])
        assert np.array_equal(tau, log["tau"][k]), f"step {k}"


def test_subtask_starts_smoothly():
    """Pitfall 2: with the C2 ramp, g(t0) = g_dot(t0) = 0, so the first torque is exactly
    that of the law without the sub-task; with no ramp, K_N P g(t0) adds a kick."""
    setup = scn.build(scn.load_scenario("joint-limit"))
    tele, q0 = setup.tele, setup.q0
    v0 = np.zeros(tele.nv)
    taus = {}
    for label, gains in (("ramp", Gains()), ("off", Gains(K_g=0.0)), ("noramp", Gains(subtask_ramp=0.0))):
        c = RedundantTeleopController(tele, 1e-3, gains, subtask=setup.controller.subtasks)
        c.reset(q0, v0)
        taus[label] = c.step(0.0, q0, v0)
    assert np.allclose(taus["ramp"], taus["off"], rtol=0, atol=1e-12)
    assert np.abs(taus["noramp"] - taus["off"]).max() > 1e-3


def test_observer_error_falls_with_dt():
    """Pitfall 3: the sgn chatter shrinks with dt (roughly like sqrt(dt))."""
    rel = []
    for dt in (1e-3, 2.5e-4):
        setup, log = _run("free-motion", duration=3.0, dt=dt)
        err = np.linalg.norm(log["F_hat"] - log["F"], axis=1)
        rel.append(_rms(_late(err, 0.3)) / _rms(np.linalg.norm(_late(log["F"], 0.3), axis=1)))
    assert rel[1] < rel[0] / 1.3, rel
