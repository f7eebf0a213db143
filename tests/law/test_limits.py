"""The safety limits of the law (``redteleop.law.feedback``): the torque clipped to +-tau_max
in both directions (``saturate_into`` and the step), the observer (32) integrating the torque
the arm received, and the anti-windup: while a limit is reached, exactly the integrals of (64)
that would grow |F_T_hat| are frozen."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from redteleop.controllers.paper import ControllerState
from redteleop.law.feedback import saturate_into

from tests.compiled import BACKENDS

DT = 1e-3
OBSERVERS = ("paper", "implicit")

CLIP_CASES = {
    # (tau_cmd, tau_max, tau, clipped)
    "above and below": ([5.0, -5.0, 0.5, -0.5, 2.5, -2.5], [1.0, 1.0, 1.0, 1.0, 2.0, 2.0],
                        [1.0, -1.0, 0.5, -0.5, 2.0, -2.0], True),
    "below only": ([0.0, -3.0, 0.1], [1.0, 1.0, 1.0], [0.0, -1.0, 0.1], True),
    "above only": ([3.0, 0.0, -0.1], [1.0, 1.0, 1.0], [1.0, 0.0, -0.1], True),
    "inside and at the limit": ([1.0, -1.0, 0.0], [1.0, 1.0, 1.0], [1.0, -1.0, 0.0], False),
    "no limit": ([1e6, -1e6], [np.inf, np.inf], [1e6, -1e6], False),
}


def _saturate(backend):
    if backend == "numpy":
        return saturate_into
    import numba  # a one-function compile (about a second), not a control step's

    return numba.njit(lambda tau, tau_cmd, tau_max: saturate_into(tau, tau_cmd, tau_max))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", CLIP_CASES, ids=list(CLIP_CASES))
def test_saturate_into_clips_to_plus_minus_the_limit(case, backend):
    """tau = clip(tau_cmd, -tau_max, tau_max) entry by entry, in both directions, and the
    return says whether any entry was clipped (one exactly at its limit is not)."""
    tau_cmd, tau_max, want, clipped = (np.array(x, dtype=float) if isinstance(x, list) else x
                                       for x in CLIP_CASES[case])
    tau = np.full_like(tau_cmd, np.nan)
    assert bool(_saturate(backend)(tau, tau_cmd, tau_max)) is clipped
    np.testing.assert_array_equal(tau, want)


def _state(tele, gains, seed=3):
    """(q, v, state vector) off rest: the target xi_d and eta_d, the observers' integrals and
    theta_f_hat away from zero, so that F_hat, F_T_hat and s_T have rows of both signs."""
    rng = np.random.default_rng(seed)
    ctrl = rt.RedundantTeleopController(tele, DT, gains, backend="numpy", limits=None)
    q, v = tele.q_home + 0.05 * rng.standard_normal(tele.nv), 0.3 * rng.standard_normal(tele.nv)
    ctrl.reset(q, v, xi_d0=0.02 * rng.standard_normal(2 * tele.m))
    st = ctrl.state
    st.eta_d[:] = 0.05 * rng.standard_normal(2 * tele.m)
    st.int_s_T[:] = 0.05 * rng.standard_normal(2 * tele.m)
    st.int_sgn_s_T[:] = 0.01 * rng.standard_normal(2 * tele.m)
    st.int_theta_f_tilde[:] = 0.02 * rng.standard_normal(tele.nv)
    st.theta_f_hat[:] += 0.01 * rng.standard_normal(tele.nv)
    return q, v, st.vector.copy()


def _step(tele, gains, limits, q, v, state, backend="numpy"):
    ctrl = rt.RedundantTeleopController(tele, DT, gains, backend=backend, limits=limits)
    ctrl.reset(q, v)
    ctrl.state.vector[:] = state
    tau = ctrl.step(0.0, q, v).copy()
    return tau, ctrl


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_step_clips_the_torque_in_both_directions(backend):
    """From the same state, the torque under per-joint limits is the unlimited torque clipped
    to +-tau_max, bit for bit (the same sums, then the clip), with joints clipped from above
    and from below and joints inside their limit passed unchanged; the step reports the limit
    (frozen = 1). Panda/panda, position task, default gains: with numba, the kernel the suite
    compiles anyway."""
    tele = rt.Teleoperator("panda", "panda")
    gains = rt.Gains()
    q, v, state = _state(tele, gains)
    free, ctrl_free = _step(tele, gains, None, q, v, state, backend)
    assert ctrl_free.last["frozen"] == 0.0
    # every other joint gets a limit of half its torque, the rest twice theirs
    halve = np.arange(tele.nv) % 2 == 0
    tau_max = np.where(halve, 0.5, 2.0) * np.abs(free)
    assert np.any(halve & (free > 0)) and np.any(halve & (free < 0))
    tau, ctrl = _step(tele, gains, rt.SafetyLimits(torque=tuple(tau_max), task_force=None), q, v, state, backend)
    np.testing.assert_array_equal(tau, np.clip(free, -tau_max, tau_max))
    np.testing.assert_array_equal(tau[~halve], free[~halve])
    assert ctrl.last["frozen"] == 1.0


@pytest.mark.parametrize("observer", OBSERVERS)
def test_the_observer_integrates_the_torque_the_arm_received(observer):
    """(32) integrates u + (tau - tau_cmd): a clipped step leaves theta_f_hat dt (tau - tau_cmd)
    from where the unclipped step leaves it (explicit: theta_f_hat + dt (u + F_hat);
    implicit: theta_f + theta_f_tilde + dt u), to rounding; F_hat itself, formed before the
    torque, is the same."""
    tele = rt.Teleoperator("panda", "ur5")
    gains = rt.Gains(observer=observer)
    q, v, state = _state(tele, gains)
    free, ctrl_free = _step(tele, gains, None, q, v, state)
    tau_max = 0.5 * np.abs(free)
    tau, ctrl = _step(tele, gains, rt.SafetyLimits(torque=tuple(tau_max), task_force=None), q, v, state)
    np.testing.assert_array_equal(ctrl.last["F_hat"], ctrl_free.last["F_hat"])
    moved = ctrl.state.theta_f_hat - ctrl_free.state.theta_f_hat
    scale = np.abs(ctrl_free.state.theta_f_hat).max()
    np.testing.assert_allclose(moved, DT * (tau - free), rtol=0, atol=1e-13 * scale)
    assert np.abs(DT * (tau - free)).min() > 1e6 * 1e-13 * scale


@pytest.mark.parametrize("observer", OBSERVERS)
def test_anti_windup_freezes_exactly_the_rows_that_would_grow_the_estimate(observer):
    """While a torque is clipped, a row i of (64) is frozen (int s_T and int sgn s_T kept)
    exactly when its integral step would grow |F_T_hat,i|: -(K_T + 1) dt s_T,i has the sign
    of F_T_hat,i, i.e. F_T_hat,i s_T,i < 0. Every other row advances as without the limit,
    bit for bit; without the limit every row advances by dt s_T (rounding)."""
    tele = rt.Teleoperator("panda", "panda")
    gains = rt.Gains(observer=observer)
    q, v, state = _state(tele, gains)
    free, ctrl_free = _step(tele, gains, None, q, v, state)
    _, ctrl = _step(tele, gains, rt.SafetyLimits(torque=tuple(0.5 * np.abs(free)), task_force=None), q, v, state)
    assert ctrl.last["frozen"] == 1.0
    F, s = ctrl.last["F_T_hat"], ctrl.last["s_T"]
    np.testing.assert_array_equal(F, ctrl_free.last["F_T_hat"])
    grows = np.abs(F - (gains.K_T + 1.0) * DT * s) > np.abs(F)
    np.testing.assert_array_equal(grows, F * s < 0.0)
    assert grows.any() and (~grows).any()
    old, mine, unlimited = ControllerState(state, *ctrl.model.sizes), ctrl.state, ctrl_free.state
    np.testing.assert_allclose(unlimited.int_s_T, old.int_s_T + DT * s, rtol=1e-15, atol=1e-17)
    for name in ("int_s_T", "int_sgn_s_T"):
        np.testing.assert_array_equal(getattr(mine, name)[grows], getattr(old, name)[grows])
        np.testing.assert_array_equal(getattr(mine, name)[~grows], getattr(unlimited, name)[~grows])
        assert np.all(getattr(unlimited, name)[grows] != getattr(old, name)[grows])


def test_the_task_force_limit_freezes_without_clipping():
    """The limit on the slave's estimated contact force |f_e_hat| (N at its tool point) freezes
    the same rows with no torque clipped: below |f_e_hat| the step reports the limit and the
    torque is the unlimited one; above it the step is the unlimited one, state and all."""
    tele = rt.Teleoperator("panda", "panda")
    gains = rt.Gains()
    q, v, state = _state(tele, gains)
    free, ctrl_free = _step(tele, gains, None, q, v, state)
    f_e = np.linalg.norm(ctrl_free.last["f_hat"][tele.m:])
    assert f_e > 0.1
    for factor, frozen in ((0.5, True), (2.0, False)):
        tau, ctrl = _step(tele, gains, rt.SafetyLimits(torque=None, task_force=factor * f_e), q, v, state)
        np.testing.assert_array_equal(tau, free)
        assert ctrl.last["frozen"] == float(frozen)
        same = np.array_equal(ctrl.state.int_s_T, ctrl_free.state.int_s_T)
        assert same is not frozen
