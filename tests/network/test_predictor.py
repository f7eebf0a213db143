"""The delay predictor of the reflected force (redteleop.network.compensation.Predictor)
as a unit, step by step: which past sample of the master's own history it reads for the
round trip of each received force, the advance K_s n.(x_m(t - tau) - x_m(t)) and the
damping -c K_s tau n.x_m_dot with their signs, the servo stiffness 2 (K_T + 1) n.A_2^-1 n
by default, the one-sided clip, and the contact weight's low-pass and ramp. The master's
positions are Pinocchio's frame placements, computed here independently of the predictor."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

import redteleop as rt
from redteleop.network.compensation import ContactWeight, Predictor

DT = 1e-3
K = 1000.0           # N/m, a declared stiffness
#: Forces agree to rounding: K (1e3 N/m) times positions of ~1 m in doubles (1e-16).
ATOL = 1e-9


@pytest.fixture(scope="module")
def tele():
    return rt.Teleoperator("panda", "panda")


def _tool(tele, i, q):
    """(position, linear velocity rows of the Jacobian) of arm i's tool frame."""
    arm = tele.arms[i]
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    J = pin.computeFrameJacobian(arm.model, data, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
    return data.oMf[arm.frame_id].translation.copy(), J[:3]


def _predictor(tele, stiffness=K, damping=0.0, f_on=(0.2, 0.5)):
    # a contact weight of (nearly) no lag: w = 1 from the first step of a steady force
    p = Predictor(stiffness=stiffness, damping=damping, contact=ContactWeight(tau=1e-9, f_on=f_on))
    sites = SimpleNamespace(tele=tele, dt=DT, sites=(SimpleNamespace(gains=rt.Gains()),) * 2)
    q1, q2 = (tele.q_home[s] for s in tele.slices)
    p.reset(sites, tele.q_home, np.zeros(tele.nv), 0.0)
    return p, sites, q1, q2


def _master_q(tele, k):
    """The master's configuration at step k: a steady motion of ~1 mm per step at the tool."""
    return tele.q_home[tele.slices[0]] + k * np.array([2e-3, -1.5e-3, 1e-3, 2e-3, 0.0, 1e-3, 0.0])


#: The received force's round trip per step, in steps: a steady 5, packets lost for a while
#: (the reference stays, the round trip grows), then a fresher packet (3), and 0 at the start.
def _lag(k):
    if k < 8:
        return k            # the start state: reference t0
    if k < 40:
        return 5
    if k < 60:
        return 5 + (k - 40)  # held: the reference stays at step 35
    return 3


def test_the_advance_reads_the_masters_position_one_round_trip_ago(tele):
    """The received force answered the master's position at the reference stamp: the
    advance is K n.(x_m(reference) - x_m(t)), x_m(reference) the master's own sample of
    that step exactly (a sample one step off differs by K times a millimetre, 1 N), for a
    steady round trip, a growing one (losses) and a shorter one after."""
    p, sites, q1, q2 = _predictor(tele)
    f = np.array([0.0, 0.0, 50.0])       # along z: n = e_z
    qs = [_master_q(tele, k) for k in range(80)]
    z = np.array([_tool(tele, 0, q)[0][2] for q in qs])
    assert K * np.abs(np.diff(z)).min() > 1.0      # a sample one step off is 1 N off
    for k, q in enumerate(qs):
        j = k - _lag(k)
        out = p.reflect(sites, k * DT, q, np.zeros(7), f, q2, np.zeros(7), j * DT)
        assert out[:2].tolist() == [0.0, 0.0]
        assert abs(out[2] - (f[2] + K * (z[j] - z[k]))) < ATOL, (k, j)
        assert p.signals()["round_trip"] == k * DT - j * DT and p.signals()["w_contact"] == 1.0


def test_the_damping_opposes_the_masters_velocity_times_the_round_trip(tele):
    """c K tau n.x_m_dot, subtracted: a master moving along n (away from the wall, whose
    force points along n) gets less force, one moving against n more; both vanish with v."""
    c = 0.5
    p, sites, q1, q2 = _predictor(tele, damping=c)
    f = np.array([0.0, 0.0, 50.0])
    for k in range(12):
        p.reflect(sites, k * DT, q1, np.zeros(7), f, q2, np.zeros(7), 0.0)
    lag = 4
    for sign in (1.0, -1.0):
        v = sign * np.array([0.0, 0.3, 0.0, -0.4, 0.0, 0.2, 0.1])
        t = 12 * DT
        out = p.reflect(sites, t, q1, v, f, q2, np.zeros(7), t - lag * DT)
        xdot_z = (_tool(tele, 0, q1)[1] @ v)[2]
        assert abs(xdot_z) > 0.01
        # the master stood still: the advance is 0, what changes is the damping
        assert abs(out[2] - (f[2] - c * K * (lag * DT) * xdot_z)) < ATOL
        assert (out[2] < f[2]) == (xdot_z > 0)


def test_the_default_stiffness_is_the_slave_servos(tele):
    """K_s = 2 (K_T + 1) n.A_2^-1 n, A_2 = J_2 M_2^-1 J_2^T at the received slave
    configuration (not the master's): with the master five steps ahead of the reference,
    the advance is that K_s times n.(x_m(reference) - x_m(t))."""
    p, sites, q1, _ = _predictor(tele, stiffness=None)
    q2 = tele.q_home[tele.slices[1]] + np.array([0.3, -0.2, 0.1, -0.3, 0.2, 0.4, 0.0])   # not the master's
    arm = tele.arms[1]
    data = arm.model.createData()
    J2 = _tool(tele, 1, q2)[1]
    A2 = J2 @ np.linalg.solve(pin.crba(arm.model, data, q2), J2.T)
    n = np.array([0.6, 0.0, 0.8])
    Ks = 2.0 * (rt.Gains().K_T + 1.0) * float(n @ np.linalg.solve(A2, n))
    f = 40.0 * n
    qa, qb = _master_q(tele, 0), _master_q(tele, 5)
    p.reflect(sites, 0.0, qa, np.zeros(7), f, q2, np.zeros(7), 0.0)
    out = p.reflect(sites, DT, qb, np.zeros(7), f, q2, np.zeros(7), 0.0)
    advance = Ks * float(n @ (_tool(tele, 0, qa)[0] - _tool(tele, 0, qb)[0]))
    assert abs(advance) > 1.0
    assert np.allclose(out, f + advance * n, rtol=0.0, atol=1e-8)


def test_the_stale_force_is_taken_out_down_to_zero_never_reversed(tele):
    """A master that moved away from the wall (along n) further than f_n / K in one round
    trip: the advance takes the stale force out to exactly 0 along n, not below (contact
    is one-sided); the tangential rows are reflected as received."""
    p, sites, _, q2 = _predictor(tele, f_on=(0.0, 0.1))
    f = np.array([0.2, -0.1, 0.3])
    n = f / np.linalg.norm(f)                # the low-passed force's direction
    qa = _master_q(tele, 0)
    xa = _tool(tele, 0, qa)[0]
    # a master that went along n by more than |f| / K = 0.37 mm (a few steps of _master_q)
    qb = next(q for q in map(lambda k: _master_q(tele, k), range(1, 50)) if n @ (_tool(tele, 0, q)[0] - xa) > 1e-3)
    assert np.array_equal(p.reflect(sites, 0.0, qa, np.zeros(7), f, q2, np.zeros(7), 0.0), f)
    out = p.reflect(sites, DT, qb, np.zeros(7), f, q2, np.zeros(7), 0.0)
    assert np.allclose(out, f - (n @ f) * n, rtol=0.0, atol=1e-12)     # zero along n, not below
    assert abs(float(n @ out)) < 1e-12


@pytest.mark.xfail(strict=True, reason="compensation.py: the clip bounds the advance only; the damping term "
                   "can still reverse the normal force (module docstring: 'the normal component never below 0')")
def test_the_normal_force_is_never_reversed_with_the_damping(tele):
    """The module docstring's promise, f = f_hat_e + n [advance - c K tau n.x_m_dot] with
    the normal component never below 0, for a master retreating from the wall (along n)."""
    p, sites, _, q2 = _predictor(tele, damping=0.5, f_on=(0.0, 0.1))
    f = np.array([0.0, 0.0, 0.3])
    q = _master_q(tele, 0)
    v = np.array([0.0, -0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert (_tool(tele, 0, q)[1] @ v)[2] > 0.0              # retreating: along n
    p.reflect(sites, 0.0, q, v, f, q2, np.zeros(7), 0.0)
    out = p.reflect(sites, 0.2, q, v, f, q2, np.zeros(7), 0.0)
    assert out[2] >= 0.0


def test_no_round_trip_or_no_contact_reflects_the_received_force(tele):
    """Both terms vanish with the round trip (reference = now) and with the contact
    weight (a force below f_on[0] after the low-pass): the force is passed as received."""
    p, sites, _, q2 = _predictor(tele)
    f = np.array([0.0, 0.0, 50.0])
    for k in range(5):
        q = _master_q(tele, k)
        assert np.array_equal(p.reflect(sites, k * DT, q, np.ones(7), f, q2, np.zeros(7), k * DT), f)
    p, sites, _, q2 = _predictor(tele)
    small = np.array([0.0, 0.0, 0.15])       # below f_on[0] = 0.2 N
    for k in range(5):
        q = _master_q(tele, k)
        assert np.array_equal(p.reflect(sites, k * DT, q, np.ones(7), small, q2, np.zeros(7), 0.0), small)
        assert p.signals()["w_contact"] == 0.0


def test_contact_weight_low_passes_and_ramps():
    """The low-pass f_k = f_{k-1} + dt / (tau + dt) (f - f_{k-1}) from 0 toward a steady
    force: w = 0 while |f_k| <= f_on[0], 1 from f_on[1], the C1 ramp s^2 (3 - 2 s) between
    (0.5 at the middle), and the unit direction of the low-passed force."""
    tau, lo, hi = 0.01, 0.2, 0.5
    cw = ContactWeight(tau=tau, f_on=(lo, hi))
    cw.reset(3)
    f = np.array([0.0, 0.6, 0.8])            # |f| = 1 N
    a = DT / (tau + DT)
    level = 0.0
    seen = set()
    for _ in range(200):
        w, n = cw.update(f, DT)
        level += a * (1.0 - level)
        s = min(max((level - lo) / (hi - lo), 0.0), 1.0)
        assert abs(w - s * s * (3.0 - 2.0 * s)) < 1e-12
        assert np.allclose(n, f, rtol=0.0, atol=1e-12)
        seen.add(0 if s == 0 else 1 if s == 1 else 2)
    assert seen == {0, 1, 2}                 # below, in the ramp and above
    mid = ContactWeight(tau=1e-12, f_on=(lo, hi))
    mid.reset(3)
    assert abs(mid.update(np.array([0.0, 0.0, (lo + hi) / 2]), DT)[0] - 0.5) < 1e-6
