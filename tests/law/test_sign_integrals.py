"""The sgn integrals of (37) and (64) on the shipped default path (numba when installed):
each step adds exactly dt sgn(e), or dt tanh(e / eps) with the smooth sgn."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from redteleop import Gains, RedundantTeleopController, Teleoperator
from redteleop.forces import SpringOperator
from redteleop.plants.euler import Plant

from tests.law._fixtures import DT, _q0


@pytest.mark.parametrize("eps", [0.0, 0.05])
def test_sign_integrals_on_the_fast_path(eps):
    """Free-running (the shipped default path, numba when installed): each step adds
    exactly dt sgn(e) (eps = 0, the paper) or dt tanh(e / eps) to the sgn integrals of
    (37) and (64), e = s_T of the step's output and e = theta_f_hat - M v recomputed from
    Pinocchio (compared where |e| is clear of rounding)."""
    tele = Teleoperator("panda", "panda")
    ctrl = RedundantTeleopController(tele, DT, gains=Gains(sign_epsilon=eps, observer="paper"))
    st = ctrl.state
    q, v = _q0(tele), np.zeros(tele.nv)
    ctrl.reset(q, v)
    plant = Plant(tele, SpringOperator(tele.master, amplitude=(0.0, 0.05, 0.05), ramp=0.05))
    data = tele.model.createData()
    sgn = (lambda e: np.sign(e)) if eps == 0.0 else (lambda e: np.tanh(e / eps))
    nonzero = 0
    for k in range(200):
        before = st.vector.copy()
        tf_tilde = st.theta_f_hat - pin.crba(tele.model, data, q) @ v
        tau = ctrl.step(k * DT, q, v).copy()
        s_T = ctrl.signals()["s_T"]
        d_sT = st.int_sgn_s_T - before[ctrl.state._slices["int_sgn_s_T"]]
        np.testing.assert_allclose(d_sT, DT * sgn(s_T), rtol=0, atol=1e-15)
        d_f = st.int_sgn_theta_f_tilde - before[ctrl.state._slices["int_sgn_theta_f_tilde"]]
        clear = np.abs(tf_tilde) > 1e-9
        np.testing.assert_allclose(d_f[clear], DT * sgn(tf_tilde[clear]), rtol=0, atol=1e-15)
        nonzero += int(np.count_nonzero(d_f[clear])) + int(np.count_nonzero(d_sT))
        q, v = plant.step(q, v, tau, plant.force(k * DT, q, v), DT)
    assert nonzero > 1000  # the sgn integrals did move
