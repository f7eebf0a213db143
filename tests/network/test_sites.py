"""The two sites of ``TwoSites`` are two datas of one controller model: with an ideal
channel each site's copy sees exactly the centralised law's inputs, so the split equals the
centralised law, whatever options the controller was built with."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from redteleop.network import TwoSites
from redteleop.sim import scenario as scn

#: Every option of the law away from its default: force reflection, motion scaling, the
#: clutch released and engaged again mid-run with its own ramp, and the limits either off
#: or low enough to clip and freeze (the anti-windup path); the pose task on a pair of
#: different arms, with the assist field and the target started at the master.
CASES = {
    "panda-panda-position-limits-off": {
        "master": "panda", "slave": "panda", "task": "position", "teleop.reflection": 0.7,
        "teleop.motion_scale": 0.5, "safety.torque": "none", "safety.task_force": "none",
        "clutch.declutched": [[0.12, 0.24]], "clutch.ramp": 0.08},
    "panda-xarm7-pose-limits-active": {
        "master": "panda", "slave": "xarm7", "task": "pose", "teleop.reflection": 0.7,
        "teleop.motion_scale": 0.5, "safety.torque_scale": 0.3, "safety.task_force": 2.0,
        "clutch.declutched": [[0.12, 0.24]], "clutch.ramp": 0.08, "assist.type": "circle",
        "initial.xi_d0": "current", "gains.sign_epsilon": 0.01, "gains.observer": "paper"},
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_zero_delay_split_equals_the_centralised_law_with_every_option_non_default(case):
    """The torques and the joint trajectories agree to 1e-9 (rounding: each site forms the
    same sums from the same numbers) at every step of a 0.4 s contact run; the run does
    cover the options (the clutch released, reflection felt, a limit reached where on)."""
    sc = scn.apply_settings(scn.load_scenario("wall-contact"),
                            {"duration": 0.4, "operator.ramp": 0.1, "environment.point_offset": [0.01, 0.0, 0.0],
                             **CASES[case]})
    central = scn.run(scn.build(sc), progress=False)
    split_setup = scn.build(scn.apply_settings(sc, {"channel.delay": 0.0}))
    assert split_setup.channel is not None
    split = scn.run(split_setup, progress=False)
    assert split.meta["controller"] == "TwoSites"
    assert np.max(np.abs(split["tau"] - central["tau"])) < 1e-9
    assert np.max(np.abs(split["q"] - central["q"])) < 1e-9
    # what the run exercised: the coupling released (kappa -> 0) and back, a contact force
    assert central["kappa"].min() < 1e-6 and central["kappa"][-1] == 1.0
    assert np.max(np.linalg.norm(central["F"], axis=1)) > 0.5
    if "safety.task_force" in CASES[case] and CASES[case]["safety.task_force"] != "none":
        assert central["frozen"].sum() > 0


def test_the_slave_site_is_a_second_data_of_the_masters_model():
    tele = rt.Teleoperator("panda", "panda")
    ctrl = rt.RedundantTeleopController(tele, 1e-3, reflection=0.3, motion_scale=0.6, limits=None, backend="numpy")
    sites = TwoSites.around(tele, ctrl, rt.Channel())
    master, slave = sites.sites
    assert master is ctrl and slave.model is ctrl.model and slave.data is not ctrl.data
    assert slave.data.state_vector is not ctrl.data.state_vector and slave.data.work is not ctrl.data.work
