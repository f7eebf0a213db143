"""Every shipped scenario runs on every shipped pair of arms (the 6-joint UR5 included):
per-robot initial offsets, joint indices counted from the last joint; and
``initial.master_offset_scale`` scales the master's initial offset."""

from __future__ import annotations

import numpy as np
import pytest

from redteleop.errors import ScenarioError
from redteleop.sim import scenario as scn
from redteleop.analysis.metrics import summary

PAIRS = [("ur5", "ur5"), ("panda", "ur5"), ("xarm7", "xarm7")]
DURATION = 0.3


def _backend(master, slave):
    """The numpy law (the same law, bit for bit) for a pair of two 6-joint arms: no other
    test compiles the kernel of those sizes, and these runs are short (a few seconds of
    numpy against a compile of about 75 s); the others share the suite's kernels."""
    return "numpy" if (master, slave) == ("ur5", "ur5") else "auto"


@pytest.mark.parametrize("pair", PAIRS, ids=["/".join(p) for p in PAIRS])
@pytest.mark.parametrize("name", scn.available_scenarios())
def test_every_scenario_runs_on_every_pair(name, pair):
    """A short run completes on the pair, starts inside the joint limits with the
    scenario's offsets applied for that arm, and stays inside the safe envelope: torque
    and speed well below the limits the run would stop at (5x, 3x)."""
    master, slave = pair
    sc = scn.load_scenario(name)
    setup = scn.build(sc, master=master, slave=slave, duration=DURATION, backend=_backend(master, slave))
    log = scn.run(setup, progress=False)
    assert log.steps == round(DURATION / setup.dt)
    ini = sc.get("initial", {})
    entry = ini.get("master_offset", 0.0)
    entry = entry.get(master, entry.get("default")) if isinstance(entry, dict) else entry
    if np.any(np.asarray(entry) != 0):  # this arm's entry is applied, not silently dropped
        n = setup.tele.master.n
        free = np.setdiff1d(np.arange(n), [j % n for j, _ in ini.get("master_near_limit", [])])
        offset = setup.q0[setup.tele.slices[0]] - setup.tele.master.q_home
        np.testing.assert_allclose(offset[free], np.broadcast_to(entry, (n,))[free], atol=1e-15)
    s = summary(log, setup.tele)
    assert s["joint_margin_min"] > 0
    assert s["tau_over_limit_max"] < 1.0 and s["v_over_limit_max"] < 1.0


def test_near_limit_counts_from_the_last_joint():
    """joint-limit's [[-1, -0.03]]: 3 % of the range below the upper limit of the last
    joint, joint 6 on a Panda and joint 5 on a UR5."""
    sc = scn.load_scenario("joint-limit")
    for arm in ("panda", "ur5"):
        setup = scn.build(sc, master=arm, slave=arm, duration=0.01, backend=_backend(arm, arm))
        a = setup.tele.master
        q_last = setup.q0[a.n - 1]
        assert q_last == pytest.approx(a.upper[-1] - 0.03 * (a.upper[-1] - a.lower[-1]))


def test_master_offset_scale():
    """master_offset_scale = s: q0_master = home + s * offset; the slave's untouched."""
    sc = scn.load_scenario("free-motion")
    base = scn.build(sc, duration=0.01)
    scaled = scn.build(scn.apply_settings(sc, {"initial.master_offset_scale": 2.5}), duration=0.01)
    m, s = base.tele.slices
    home = base.tele.q_home
    np.testing.assert_allclose(scaled.q0[m] - home[m], 2.5 * (base.q0[m] - home[m]), rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(scaled.q0[s], base.q0[s])
    with pytest.raises(ScenarioError, match="master_offset_scale"):
        scn.apply_settings(sc, {"initial.master_offset_scale": "big"})


def test_per_robot_offset_without_an_entry():
    sc = scn.load_scenario("free-motion")
    sc["initial"]["master_offset"] = {"ur5": [0.1] * 6}
    with pytest.raises(ScenarioError, match=r"no entry for 'panda' and no default; entries: \['ur5'\]"):
        scn.build(scn.validate(sc), duration=0.01)
