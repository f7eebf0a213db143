"""Force reflection (52'): the slave's estimated tool-point force, scaled by k_f and mapped by
the master's A_1 = J_1 M_1^-1 J_1^T, added to the master's half of the target system's input,
and from there through (58) to the torque; ``reflect_force()`` replacing the controller's own
estimate by a given one, and a master site that reflects the slave site's estimate as it
arrives over a delayed channel."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from redteleop.forces import SoftWall, SpringOperator
from redteleop.law.feedback import tool_force_into
from redteleop.network import TwoSites

from tests.law.test_physics import pin_terms

DT = 1e-3
K_F = 0.5
#: A tool-point force (N) to reflect: every axis, not the controller's own estimate.
F_GIVEN = np.array([2.0, -1.5, 3.0])


def _mobility(arm, q):
    """A = J M^-1 J^T of one arm (position rows, M with armature) and J_f^+ = J_f^T (J_f J_f^T)^-1
    with J_f = J M^-1 (17), (20), from Pinocchio alone."""
    M, _, _, J = pin_terms(arm, q, np.zeros(arm.n))
    Jf = np.linalg.solve(M, J.T).T
    return J @ np.linalg.solve(M, J.T), Jf.T @ np.linalg.inv(Jf @ Jf.T)


def test_tool_force_of_a_known_tool_point_force():
    """A force f at arm i's tool point acts in joint space as F = J_i^T f; the dynamically
    consistent inverse A_i^-1 J_f,i F gives f back, to rounding (A_i is well conditioned near
    home), on arms of 7 and 6 joints."""
    tele = rt.Teleoperator("panda", "ur5")
    rng = np.random.default_rng(8)
    for arm in tele.arms:
        q = arm.q_home + 0.05 * rng.standard_normal(arm.n)
        M, _, _, J = pin_terms(arm, q, np.zeros(arm.n))
        Jf = np.linalg.solve(M, J.T).T
        f = rng.standard_normal(3) * 5.0
        A, Ainv, out, tmp = np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3)
        tool_force_into(A, Ainv, out, tmp, Jf, J, J.T @ f)
        np.testing.assert_allclose(A, J @ np.linalg.solve(M, J.T), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(out, f, rtol=0, atol=1e-10 * np.abs(f).max())


def _pair(tele, k_f=K_F, **kw):
    """(q, v) and two controllers reset there, their integrals off rest (an own estimate
    F_hat != 0, a moving target): the caller gives each its force and steps both."""
    rng = np.random.default_rng(6)
    q, v = tele.q_home + 0.04 * rng.standard_normal(tele.nv), 0.2 * rng.standard_normal(tele.nv)
    ctrls = [rt.RedundantTeleopController(tele, DT, backend="numpy", limits=None, reflection=k_f, **kw)
             for _ in range(2)]
    for c in ctrls:
        c.reset(q, v)
        c.state.int_theta_f_tilde[:] = 0.01 * np.arange(tele.nv)   # an own estimate F_hat != 0
        c.state.eta_d[:] = 0.02
    return q, v, ctrls


def test_reflect_force_adds_k_f_A1_f_to_the_master_target_system_and_torque():
    """With a given f (``reflect_force``) instead of a zero one, from the same state: eta_d's
    master half moves by dt k_f A_1 f more (52'), its slave half not at all; and u_T by
    S^-1 [k_f A_1 f; 0] = [k_f A_1 f; k_f A_1 f] (58), so the torque moves by
    blkdiag(J_f1^+, J_f2^+) of it (the slave keeps coordinating with the master's commanded
    acceleration), to rounding."""
    tele = rt.Teleoperator("panda", "panda")
    q, v, (ctrl, zero) = _pair(tele)
    ctrl.reflect_force(F_GIVEN)
    zero.reflect_force(np.zeros(3))
    tau, tau0 = ctrl.step(0.0, q, v), zero.step(0.0, q, v)
    A1, pinv1 = _mobility(tele.master, q[:7])
    _, pinv2 = _mobility(tele.slave, q[7:])
    d = K_F * A1 @ F_GIVEN
    np.testing.assert_allclose(ctrl.state.eta_d - zero.state.eta_d, np.concatenate([DT * d, np.zeros(3)]),
                               rtol=0, atol=1e-12 * DT * np.abs(d).max())
    want = np.concatenate([pinv1 @ d, pinv2 @ d])
    np.testing.assert_allclose(tau - tau0, want, rtol=0, atol=1e-9 * np.abs(want).max())
    assert ctrl.last["k_f"] == K_F


def test_reflect_force_none_is_the_controllers_own_estimate():
    """Reflecting the slave half of the controller's own f_hat, given through
    ``reflect_force``, is bit for bit the controller without it; ``reflect_force(None)``
    after a given force returns to the own estimate, bit for bit."""
    tele = rt.Teleoperator("panda", "panda")
    q, v, (own, given) = _pair(tele)
    later = own.copy()
    tau = own.step(0.0, q, v).copy()
    f_own = own.last["f_hat"][3:].copy()
    assert np.abs(f_own).max() > 0.1
    given.reflect_force(f_own)
    np.testing.assert_array_equal(given.step(0.0, q, v), tau)
    later.reflect_force(F_GIVEN)
    later.reflect_force(None)
    np.testing.assert_array_equal(later.step(0.0, q, v), tau)
    np.testing.assert_array_equal(later.state.vector, own.state.vector)


@pytest.mark.parametrize("k_f", [0.0, 0.25, 1.0])
def test_the_reflected_term_scales_with_k_f(k_f):
    """The reflected term is linear in k_f (52'): the torque's change by a given force is
    k_f / K_F times its change at K_F, and nothing at k_f = 0 (bit for bit)."""
    tele = rt.Teleoperator("panda", "panda")
    changes = {}
    for gain in (K_F, k_f):
        q, v, (ctrl, zero) = _pair(tele, k_f=gain)
        ctrl.reflect_force(F_GIVEN)
        zero.reflect_force(np.zeros(3))
        changes[gain] = ctrl.step(0.0, q, v) - zero.step(0.0, q, v)
    if k_f == 0.0:
        assert not changes[k_f].any()
    np.testing.assert_allclose(changes[k_f], k_f / K_F * changes[K_F], rtol=0, atol=1e-9 * np.abs(changes[K_F]).max())


def test_a_released_clutch_reflects_nothing():
    """Released (kappa = 0 once the release ramp is over), the master follows the operator
    alone: a given force changes nothing of the torque or the target system, bit for bit."""
    tele = rt.Teleoperator("panda", "panda")
    q, v, (ctrl, zero) = _pair(tele, clutch_ramp=0.0)
    for c in (ctrl, zero):
        c.clutch(False)
    ctrl.reflect_force(F_GIVEN)
    zero.reflect_force(np.zeros(3))
    np.testing.assert_array_equal(ctrl.step(0.0, q, v), zero.step(0.0, q, v))
    assert ctrl.last["kappa"] == 0.0
    np.testing.assert_array_equal(ctrl.state.eta_d, zero.state.eta_d)


# -- over a delayed channel ------------------------------------------------------------------
DELAY_STEPS = 10


@pytest.mark.parametrize("compensation", ["none", "predictor"])
def test_the_master_site_reflects_the_slave_sites_estimate_as_received(compensation):
    """Two sites, 10 ms one way, the slave pressed into a soft wall. The force the master
    site's target system received at each step, recovered from its state by (52'):
    k_f A_1 f = (eta_1,k+1 - eta_1,k) / dt + B_T eta_1 + C_T xi_1 - F_T_hat,1, equals, to
    rounding, the slave site's own estimate of 10 steps before (zero before the first packet
    arrives; with the predictor, the force it logs as reflected); the slave half of the
    target system gets nothing. The master copy's own estimate of the slave's force is wrong
    under delay by newtons (the test would see it reflected)."""
    tele = rt.Teleoperator("panda", "panda")
    sites = TwoSites.paper(tele, DT, rt.Channel(delay=DELAY_STEPS * DT), delay_compensation=compensation,
                           reflection=K_F, backend="numpy", limits=None)
    master = sites.sites[0]
    kept = []

    def monitor(k, t, q):
        st = master.state
        kept.append((st.eta_d.copy(), st.xi_d.copy(), master.last["F_T_hat"].copy(), master.last["f_hat"][3:].copy()))

    home = tele.home_placements[1].translation
    wall = SoftWall(tele.slave, home + [-0.005, 0.0, 0.0], [-1.0, 0.0, 0.0], stiffness=2000.0)
    log = rt.simulate(tele, sites, tele.q_home, duration=0.3, operator=SpringOperator(tele.master), environment=wall,
                      monitor=monitor)
    B, C = master.gains.diagonal("B_T", 3), master.gains.diagonal("C_T", 3)
    sent = log["f_hat"][:, 3:]           # the slave site's own estimate, per step
    assert np.abs(sent).max() > 1.0      # the wall pushes back
    worst = gap = 0.0
    for k in range(1, log.steps):
        (eta0, xi0, _, _), (eta1, _, F_T, f_master_copy) = kept[k - 1], kept[k]
        into = (eta1 - eta0) / DT + B * eta0 + C * xi0 - F_T
        A1, _ = _mobility(tele.master, log["q"][k, :7])
        reflected = np.linalg.solve(A1, into[:3]) / K_F
        if compensation == "none":
            want = sent[k - DELAY_STEPS] if k >= DELAY_STEPS else np.zeros(3)
        else:
            want = log["f_reflected"][k]
        worst = max(worst, float(np.abs(reflected - want).max()), float(np.abs(into[3:]).max()))
        gap = max(gap, float(np.abs(f_master_copy - want).max()))
    scale = 1.0 + np.abs(sent).max()
    assert worst < 1e-9 * scale, worst
    assert gap > 0.5, gap
