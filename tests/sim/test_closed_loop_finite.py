"""Property test (hypothesis): short closed-loop runs under random smooth operator forces
(Assumption 2) stay finite and within the torque limit, or stop with an error naming the
step and keeping the log."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from redteleop import RedteleopError
from redteleop.sim import scenario as scn

from tests.sim._fixtures import SETTINGS

BASE = scn.load_scenario("free-motion")


@settings(SETTINGS, max_examples=6)
@given(stiffness=st.floats(20.0, 300.0), damping=st.floats(5.0, 40.0),
       amplitude=st.lists(st.floats(0.0, 0.08), min_size=3, max_size=3),
       frequency=st.lists(st.floats(0.0, 0.5), min_size=3, max_size=3),
       phase=st.lists(st.floats(0.0, 2 * math.pi), min_size=3, max_size=3),
       offset=st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3),
       ramp=st.floats(0.05, 1.0))
def test_closed_loop_stays_finite(stiffness, damping, amplitude, frequency, phase, offset, ramp):
    operator = dict(type="spring", stiffness=stiffness, damping=damping, amplitude=amplitude,
                    frequency=frequency, phase=phase, offset=offset, ramp=ramp)
    setup = scn.build({**BASE, "operator": operator}, duration=0.3, dt=1e-3)
    try:
        log, stopped = scn.run(setup), None
    except RedteleopError as err:  # a refusal naming the step is allowed; a NaN is not
        log, stopped = err.log, err
        assert log is not None and err.step >= 0, err
    assert log.steps > 0
    for key in ("q", "v", "tau", "F", "F_hat", "F_T_hat", "x", "xi_d", "e_T", "sigma_min"):
        assert np.isfinite(log[key]).all(), key
    if stopped is None:
        assert log.steps == 300
        assert np.all(np.abs(log["tau"]) <= setup.torque_factor * setup.tele.effort_limit)
