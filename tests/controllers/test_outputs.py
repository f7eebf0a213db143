"""The paper controller's outputs (``RedundantTeleopController.outputs``): public slices of
the output vector for the torque and every signal, holding what the log's row holds."""

from __future__ import annotations

import numpy as np

import redteleop as rt
from redteleop import RedundantTeleopController, Teleoperator

from tests.law._fixtures import DT


def test_outputs_are_public_and_cover_the_log():
    tele = Teleoperator("panda", "ur5", task="pose")
    ctrl = RedundantTeleopController(tele, DT)
    where = ctrl.outputs
    assert where["tau"] == slice(0, tele.nv) and set(where) == {"tau", *rt.controllers.paper.SIGNALS}
    log = rt.simulate(tele, ctrl, tele.q_home, duration=0.005)
    out = np.empty(ctrl.output_size)
    replay = RedundantTeleopController(tele, DT)
    replay.reset(log["q"][0], log["v"][0])
    replay.step_into(0.0, log["q"][0], log["v"][0], out)
    for key, w in where.items():
        np.testing.assert_array_equal(log[key][0], out[w], err_msg=key)
