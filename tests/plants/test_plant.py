"""The plant checked on its own, with a controller of this file (no part of the paper's law).

``simulate`` integrates (1), (2) with semi-implicit Euler (SPEC "Plant"): its global error
is O(dt). The reference is an independent high-accuracy integration of the same ODE,
q' = v, v' = aba(q, v, tau(t, q) + F(t, q, v)), by scipy's DOP853 at rtol 1e-10, atol 1e-12
(error ~1e-10, far below the Euler errors measured here). Halving dt must halve the
error: the observed order log2(err(dt) / err(dt/2)) must be ~1.

Run with ``pytest -s`` to see the errors per dt and the observed orders.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

import redteleop
from redteleop.forces import SpringOperator
from redteleop.controllers.protocol import Controller

DTS = (4e-3, 2e-3, 1e-3, 5e-4)
DURATION = 0.5
CHECK_TIMES = (0.1, 0.2, 0.3, 0.4)   # multiples of every dt: log rows exist at these times
ORDER_RANGE = (0.8, 1.3)


class GravityPlusExcitation:
    """tau = g(q) + a_j sin(w_j t + phi_j) per joint: smooth, no feedback but gravity,
    moderate amplitudes (0.3 N m on rotor inertias of 0.1 kg m^2 move each joint by a
    few tenths of a radian in 0.5 s)."""

    def __init__(self, tele: redteleop.Teleoperator):
        self.tele = tele
        self.data = [arm.create_data() for arm in tele.arms]
        j = np.arange(tele.nv)
        self.a = 0.3 * (1.0 + 0.1 * (j % 3))
        self.w = 2 * np.pi * (0.8 + 0.15 * j)
        self.phi = 0.4 * j

    def reset(self, q0, v0=None, t0=0.0):
        pass

    def torque(self, t: float, q: np.ndarray) -> np.ndarray:
        g = np.concatenate([pin.computeGeneralizedGravity(arm.model, d, q[s])
                            for arm, d, s in zip(self.tele.arms, self.data, self.tele.slices)])
        return g + self.a * np.sin(self.w * t + self.phi)

    def step(self, t, q, v):
        return self.torque(t, q)


def _forces(tele):
    """Smooth hidden forces on both arms (a hand on the master, a second spring-damper
    on the slave), so the force path of the plant is in the check too."""
    op = SpringOperator(tele.master, stiffness=100.0, damping=10.0, offset=(0.03, 0.0, 0.0),
                        amplitude=(0.0, 0.03, 0.02), frequency=(0.0, 1.0, 1.5), ramp=0.2)
    env = SpringOperator(tele.slave, stiffness=80.0, damping=5.0, offset=(0.0, -0.03, 0.02),
                         amplitude=(0.02, 0.0, 0.0), frequency=(1.2, 0.0, 0.0), ramp=0.2)
    return op, env


def _reference(tele, ctrl, forces, q0):
    """DOP853 of the continuous plant, with its own pinocchio.Data (dense output)."""
    data = [arm.create_data() for arm in tele.arms]
    nv = tele.nv

    def rhs(t, y):
        q, v = y[:nv], y[nv:]
        tau = ctrl.torque(t, q)
        a = np.empty(nv)
        for arm, d, f, s in zip(tele.arms, data, forces, tele.slices):
            a[s] = pin.aba(arm.model, d, q[s], v[s], tau[s] + f(t, q[s], v[s]))
        return np.concatenate([v, a])

    sol = solve_ivp(rhs, (0.0, max(CHECK_TIMES)), np.concatenate([q0, np.zeros(nv)]), method="DOP853",
                    rtol=1e-10, atol=1e-12, dense_output=True)
    assert sol.success, sol.message
    return sol.sol


@pytest.fixture(scope="module", params=[("panda", "panda"), ("panda", "xarm7")], ids=["panda-panda", "panda-xarm7"])
def pair(request):
    tele = redteleop.Teleoperator(*request.param)
    for arm in tele.arms:
        # q' = v holds literally only for a Euclidean configuration space (revolute joints)
        assert arm.model.nq == arm.model.nv
    return tele


def test_plant_converges_at_first_order(pair):
    tele = pair
    ctrl = GravityPlusExcitation(tele)
    assert isinstance(ctrl, Controller)
    forces = _forces(tele)
    q0 = tele.q_home.copy()
    ref = _reference(tele, ctrl, forces, q0)
    nv = tele.nv
    errors_q, errors_v = [], []
    for dt in DTS:
        log = redteleop.simulate(tele, ctrl, q0, None, DURATION, dt, *forces, progress=False)
        eq = ev = 0.0
        for T in CHECK_TIMES:
            k = int(round(T / dt))
            assert abs(log["t"][k] - T) < 1e-12   # row k holds the state at t_k
            y = ref(T)
            eq = max(eq, float(np.max(np.abs(log["q"][k] - y[:nv]))))
            ev = max(ev, float(np.max(np.abs(log["v"][k] - y[nv:]))))
        errors_q.append(eq)
        errors_v.append(ev)
    orders_q = np.log2(np.array(errors_q[:-1]) / np.array(errors_q[1:]))
    orders_v = np.log2(np.array(errors_v[:-1]) / np.array(errors_v[1:]))
    print(f"\n{tele}: dt {list(DTS)}\n  max|q - q_ref| {[f'{e:.3e}' for e in errors_q]}  orders "
          f"{np.round(orders_q, 3).tolist()}\n  max|v - v_ref| {[f'{e:.3e}' for e in errors_v]}  orders "
          f"{np.round(orders_v, 3).tolist()}")
    lo, hi = ORDER_RANGE
    assert np.all((orders_q > lo) & (orders_q < hi)), f"q: observed orders {orders_q} (errors {errors_q})"
    assert np.all((orders_v > lo) & (orders_v < hi)), f"v: observed orders {orders_v} (errors {errors_v})"
    # the finest run must be accurate relative to the motion itself (it moved ~0.1-1 rad)
    motion = max(float(np.max(np.abs(ref(T)[:nv] - q0))) for T in CHECK_TIMES)
    assert motion > 0.05, "the excitation must move the arms for the check to mean anything"
    assert errors_q[-1] < 1e-2 * motion
