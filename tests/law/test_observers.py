"""The observers' discretisations (``Gains.observer``, ``redteleop.law.observers``) and the
felt-ripple metric (``redteleop.analysis.ripple``).

The implicit observer is backward Euler of (32), (37) and (64) with the sgn solved at the
sample. Its discrete behaviour follows from the scheme (the module docstring derives it):
on a momentum that obeys the observer's model exactly, theta_f,k+1 = theta_f,k + dt (u_k +
F_k), the sliding set theta_f_tilde = 0 is reached in finitely many steps and kept while F
changes by less than dt (beta_1 + beta_2) per step, and on it F_hat_k = F_k-1: a constant
force is estimated exactly, a ramp of slope a with the error a dt. The task observer
predicts s_T one step on with the force the last step implies, so on s_T,k+1 = s_T,k +
dt (F_T_hat,k - F_bar_T,k) (62) its error is the second difference of F_bar_T: zero for a
constant and for a ramp. The explicit sgn (the paper's law) never settles: it switches at
every sample. These tests check exactly that, on the law's own functions, then on the
controller against the literal reference, then in closed loop.
"""

from __future__ import annotations

import numpy as np
import pytest

from redteleop import Gains, RedundantTeleopController, Teleoperator, simulate
from redteleop.errors import GainError, RedteleopError, ScenarioError
from redteleop.forces import SpringOperator
from redteleop.law.observers import (rise_estimate_into, rise_estimate_rows_into, rise_implicit_into,
                                     rise_implicit_rows_into, signum_into)
from redteleop.analysis.metrics import summary
from redteleop.analysis.ripple import ripple_metrics, ripple_rms
from redteleop.sim import scenario as scn

from benchmarks.reference import ReferenceController
from tests.compiled import compiled

DT = 1e-3
G = Gains()
BETA = G.beta1 + G.beta2
#: A constant joint force (N m) and a ramp's slopes (N m/s, all below beta = 9.5).
F0 = np.array([3.0, -2.0, 0.5, 0.0, 1.0, -1.5, 0.2])
SLOPE = np.array([2.0, -3.0, 0.5, 0.0, 8.0, -1.0, 4.0])


def _joint_observer(force, steps: int, implicit: bool):
    """(F_hat_k, F_k) per step of the joint observer (37) on an arm whose momentum obeys
    (31) exactly in discrete time, theta_f,k+1 = theta_f,k + dt (u_k + F_k), with a known
    input u that the observer must be indifferent to. The kernel's sequence: the error at
    the sample, the estimate, then (32) and the integrals."""
    n = len(F0)
    theta = np.zeros(n)
    theta_hat, e0, int_e, int_sgn = theta.copy(), np.zeros(n), np.zeros(n), np.zeros(n)
    e, F_hat, sgn = np.zeros(n), np.zeros(n), np.zeros(n)
    est, true = np.zeros((steps, n)), np.zeros((steps, n))
    for k in range(steps):
        t = k * DT
        u = 5.0 * np.sin(3.0 * t + np.arange(n))
        e[:] = theta_hat - theta
        if implicit:
            rise_implicit_into(e, e0, int_e, int_sgn, G.Ks, BETA, 1.0, DT)
        rise_estimate_into(F_hat, e, e0, int_e, int_sgn, G.Ks, BETA, 1.0)
        est[k], true[k] = F_hat, force(t)
        if implicit:
            theta_hat = theta + e + DT * u
        else:
            theta_hat = theta_hat + DT * (u + F_hat)
            int_e += DT * e
            signum_into(sgn, e, 0.0)
            int_sgn += DT * sgn
        theta = theta + DT * (u + true[k])
    return est, true


def test_implicit_joint_observer_is_exact_on_a_constant_force():
    """A constant force: F_hat equals F to rounding from a step on, reached within 1.5 x
    max|F| / beta (the multiplier is saturated until then, so the sgn integral climbs at
    beta per second; the linear part's slow pole, about -1 /s, adds little). The explicit
    sgn of the paper's law still errs by more than beta dt over the last half second."""
    est, true = _joint_observer(lambda t: F0, 2000, implicit=True)
    err = np.max(np.abs(est - true), axis=1)
    reached = np.flatnonzero(err > 1e-12 * np.abs(F0).max())[-1] + 1
    assert reached * DT < 1.5 * np.abs(F0).max() / BETA, reached
    est, true = _joint_observer(lambda t: F0, 2000, implicit=False)
    assert np.max(np.abs(est - true)[-500:]) > BETA * DT


def test_implicit_joint_observer_lags_a_ramp_by_one_step():
    """A ramp F = F0 + a t with |a| < beta: on the sliding set F_hat_k = F_k-1, so from 2 s
    on (the slowest component, a = 8 against beta = 9.5, catches up at 1.5 N m/s) the
    error is exactly -a dt per joint, to rounding of the force's size."""
    est, true = _joint_observer(lambda t: F0 + SLOPE * t, 3000, implicit=True)
    late = slice(2000, None)
    np.testing.assert_allclose(est[late] - true[late], np.broadcast_to(-SLOPE * DT, est[late].shape),
                               rtol=0, atol=1e-10)


def _task_observer(force, steps: int, implicit: bool):
    """(F_T_hat_k, F_bar_T,k, s_T,k) of the task observer (64) on s_T that obeys (62)
    exactly in discrete time, s_T,k+1 = s_T,k + dt (F_T_hat,k - F_bar_T,k), from s_T = 0.01."""
    K = len(F0) - 1
    beta_a, beta_b = np.full(K, G.beta1), np.full(K, G.beta2)
    s, s0 = np.full(K, 0.01), np.full(K, 0.01)
    int_s, int_sgn, s_prev, F_prev = np.zeros(K), np.zeros(K), s0.copy(), np.zeros(K)
    F_hat, sigma = np.zeros(K), np.zeros(K)
    est, true, slide = np.zeros((steps, K)), np.zeros((steps, K)), np.zeros((steps, K))
    for k in range(steps):
        rise_estimate_rows_into(F_hat, s, s0, int_s, int_sgn, G.Ks, beta_a, beta_b, 1.0)
        if implicit:
            rise_implicit_rows_into(F_hat, sigma, s, s_prev, F_prev, beta_a, beta_b, 1.0, DT)
            s_prev, F_prev = s.copy(), F_hat.copy()
        else:
            signum_into(sigma, s, 0.0)
        F_bar = force(k * DT)[:K]
        est[k], true[k], slide[k] = F_hat, F_bar, s
        int_s += DT * s
        int_sgn += DT * sigma
        s = s + DT * (F_hat - F_bar)
    return est, true, slide


def test_implicit_task_observer_is_exact_on_constants_and_ramps():
    """On (62) the implicit task observer's error is the second difference of F_bar_T:
    zero for a constant and for a ramp, once the sliding set is reached (within 2 s here);
    s_T then settles at -dt^2 a (a the ramp's slope). The explicit sgn errs by more than
    beta dt."""
    for slope in (np.zeros_like(SLOPE), SLOPE):
        est, true, s = _task_observer(lambda t, slope=slope: F0 + slope * t, 3000, implicit=True)
        late = slice(2000, None)
        np.testing.assert_allclose(est[late], true[late], rtol=0, atol=1e-9)
        np.testing.assert_allclose(s[late], np.broadcast_to(-DT * DT * slope[:-1], s[late].shape), rtol=0,
                                   atol=1e-12)
    est, true, _ = _task_observer(lambda t: F0, 3000, implicit=False)
    assert np.max(np.abs(est - true)[-500:]) > BETA * DT


# -- the controller: against the literal reference, and continuity --------------------------
def _lockstep_run(task, observer, steps=300):
    tele = Teleoperator("panda", "xarm7", task=task)
    gains = Gains(observer=observer)
    op = SpringOperator(tele.master, stiffness=150.0, amplitude=(0.0, 0.05, 0.05), frequency=(0.0, 0.5, 0.5),
                        ramp=0.2)
    q0 = tele.q_home + 0.04
    lead = RedundantTeleopController(tele, DT, gains, reflection=0.5)
    log = simulate(tele, lead, q0, duration=steps * DT, operator=op)
    return tele, gains, log


@compiled
@pytest.mark.parametrize("task", ["position", "pose"])
@pytest.mark.parametrize("observer", ["implicit", "paper"])
def test_observer_against_the_reference_in_lock_step(task, observer):
    """From the same state at every step of a closed-loop run (force reflection on), both
    backends and the literal reference (benchmarks/reference.py, which solves the implicit
    sgn by its cases) give the same torque (1e-9 N m) and, after the step, the same stored
    state (1e-12 relative: rounding): every integral, the implicit observer's last s_T and
    F_T_hat, and theta_f_hat (for the implicit observer theta_f_hat + dt u)."""
    tele, gains, log = _lockstep_run(task, observer)
    backends = ["numpy"] + (["numba"] if RedundantTeleopController(tele, DT).backend == "numba" else [])
    ctrls = [RedundantTeleopController(tele, DT, gains, reflection=0.5, backend=b) for b in backends]
    ref = ReferenceController(tele, DT, gains, reflection=0.5)
    T, Q, V = log["t"], log["q"], log["v"]
    lead = RedundantTeleopController(tele, DT, gains, reflection=0.5)
    for c in (lead, *ctrls, ref):
        c.reset(Q[0], V[0], T[0])
    worst_tau, worst_state = 0.0, 0.0
    for k in range(len(T)):
        for c in ctrls:
            c.state.vector[:] = lead.state.vector
        ref.load_state(lead.state)
        tau = lead.step(T[k], Q[k], V[k])
        np.testing.assert_array_equal(tau, log["tau"][k])
        for c in (*ctrls, ref):
            worst_tau = max(worst_tau, float(np.max(np.abs(c.step(T[k], Q[k], V[k]) - tau))))
        for name, value in ref.state_dict().items():
            mine = getattr(lead.state, name)
            scale = 1.0 + float(np.max(np.abs(mine)))
            for other in (value, *(getattr(c.state, name) for c in ctrls)):
                worst_state = max(worst_state, float(np.max(np.abs(other - mine))) / scale)
    assert worst_tau < 1e-9 and worst_state < 1e-12, (worst_tau, worst_state)


def test_implicit_observer_replays_free_running():
    """The implicit law is a continuous function of the samples (the multiplier is a
    saturation, not a sgn): fresh controllers of both backends and the reference, fed a
    run's logged (t, q, v), give its torques over the whole run without resynchronising
    (the explicit sgn needs sign_epsilon > 0 for that: a component at rounding level takes
    its sign from the last bit)."""
    tele, gains, log = _lockstep_run("pose", "implicit", steps=400)
    ctrls = [RedundantTeleopController(tele, DT, gains, reflection=0.5, backend=b) for b in ("numpy", "auto")]
    ctrls.append(ReferenceController(tele, DT, gains, reflection=0.5))
    T, Q, V = log["t"], log["q"], log["v"]
    for c in ctrls:
        c.reset(Q[0], V[0], T[0])
    for k in range(len(T)):
        for c in ctrls:
            tau = c.step(T[k], Q[k], V[k])
            assert np.max(np.abs(tau - log["tau"][k])) < 1e-8 * (1.0 + np.max(np.abs(log["tau"][k]))), \
                (type(c).__name__, k)


def test_paper_observer_is_the_explicit_law():
    """observer = "paper" runs the explicit law: its torques equal, bit for bit, those of a
    controller whose state is advanced by the explicit scheme written here from (32) and
    (37) (the joint observer) on the same steps; the implicit one's differ."""
    tele = Teleoperator("panda", "panda")
    q0 = tele.q_home + 0.03
    logs = {obs: simulate(tele, RedundantTeleopController(tele, DT, Gains(observer=obs), backend="numpy"), q0,
                          duration=0.1, operator=SpringOperator(tele.master)) for obs in ("paper", "implicit")}
    paper = logs["paper"]
    ctrl = RedundantTeleopController(tele, DT, Gains(observer="paper"), backend="numpy")
    ctrl.reset(paper["q"][0], paper["v"][0], 0.0)
    for k in range(paper.steps):
        theta_f_hat, int_sgn = ctrl.state.theta_f_hat.copy(), ctrl.state.int_sgn_theta_f_tilde.copy()
        tau = ctrl.step(paper["t"][k], paper["q"][k], paper["v"][k])
        np.testing.assert_array_equal(tau, paper["tau"][k])
        tf_tilde = theta_f_hat - tele.task_state(paper["q"][k], paper["v"][k]).theta_f
        np.testing.assert_array_equal(ctrl.state.int_sgn_theta_f_tilde, int_sgn + DT * np.sign(tf_tilde))
    assert np.max(np.abs(logs["implicit"]["tau"] - paper["tau"])) > 1e-6


# -- closed loop ---------------------------------------------------------------------------
def test_implicit_observer_feels_no_chatter_in_free_motion():
    """free-motion for 3 s at dt = 1e-3: the master torque's high-frequency RMS (the felt
    ripple) over the last 0.75 s. The explicit sgn switches at the sampling rate and puts
    some beta dt ~ 1e-2 N m into it; the implicit observer switches nothing, so what is
    left is the task's own content above 50 Hz: more than 10x less than the issue's bar of
    0.008 N m, while the paper's law is above the bar. Its estimate error is the one-step
    change of F and the plant's discretisation, well under 1.5 % of |F|."""
    out = {}
    for obs in ("paper", "implicit"):
        setup = scn.build(scn.load_scenario("free-motion"), duration=3.0, gains={"observer": obs})
        log = scn.run(setup, progress=False)
        out[obs] = (ripple_metrics(log, setup.tele), summary(log, setup.tele))
    assert out["paper"][0]["tau_master_ripple"] > 0.008
    assert out["implicit"][0]["tau_master_ripple"] < 0.0008
    assert out["implicit"][1]["F_hat_rel_err_late"] < 0.015 < out["paper"][1]["F_hat_rel_err_late"]


# -- the option --------------------------------------------------------------------------
def test_observer_option_is_validated_and_recorded():
    assert Gains().observer == "implicit" and Gains().to_dict()["observer"] == "implicit"
    assert Gains.from_dict(Gains(observer="paper").to_dict()).observer == "paper"
    with pytest.raises(GainError, match="observer must be one of 'paper', 'implicit', got 'explicit'"):
        Gains(observer="explicit")
    with pytest.raises(GainError, match="observer"):
        Gains(observer=1)
    tele = Teleoperator("panda", "panda")
    with pytest.raises(GainError, match="sign_epsilon = 0.01 smooths the explicit sgn of observer='paper'"):
        RedundantTeleopController(tele, DT, Gains(sign_epsilon=0.01))
    RedundantTeleopController(tele, DT, Gains(sign_epsilon=0.01, observer="paper"))
    with pytest.raises(ScenarioError, match=r"\[gains\] observer"):
        scn.build(scn.load_scenario("free-motion"), gains={"observer": "explicit"})


# -- the ripple metric -----------------------------------------------------------------------
def test_ripple_of_a_known_signal():
    """x_k = a (-1)^k + A sin(2 pi f t_k) at dt = 1e-3, f = 1 Hz. The centred moving average
    over 21 samples (20 ms) of the alternating part is a (-1)^k / 21 (11 terms of one sign,
    10 of the other); of the sinusoid, G A sin with G = sin(pi f n dt) / (n sin(pi f dt)).
    Over 2000 rows (two periods, on which the cross term sums to zero) the RMS of
    x - average is sqrt((20 a / 21)^2 + ((1 - G) A)^2 / 2)."""
    dt, f, a, A, n = 1e-3, 1.0, 0.01, 2.0, 21
    k = np.arange(2000 + 2 * 10 + 300)
    x = a * (-1.0) ** k + A * np.sin(2 * np.pi * f * k * dt)
    G = np.sin(np.pi * f * n * dt) / (n * np.sin(np.pi * f * dt))
    expected = np.sqrt((20 * a / 21) ** 2 + ((1 - G) * A) ** 2 / 2)
    got = ripple_rms(np.column_stack([x, 3 * x]), dt, start=310)  # rows 310 .. len - 10: 2000 rows
    np.testing.assert_allclose(got, [expected, 3 * expected], rtol=1e-9)
    assert ripple_rms(A * np.sin(2 * np.pi * f * k * dt), dt, 310)[0] < 1e-3 * A  # the task's content passes
    with pytest.raises(RedteleopError, match="dt"):
        ripple_rms(x, 0.0)
