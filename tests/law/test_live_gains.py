"""Live changes of the force reflection k_f and the motion scale k_p
(``RedundantTeleopController.set_reflection``, ``set_motion_scale``), as a person makes
them with a key: no torque step, the slave re-anchored where it stands, and the same
law as the literal reference (benchmarks/reference.py) through the changes."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from benchmarks.reference import ReferenceController
from tests.lockstep import worst_torque_difference
from redteleop.analysis.metrics import summary
from redteleop.forces import SoftWall, SpringOperator
from redteleop.law.layouts import COMMANDS
from tests.compiled import compiled

#: (time, setter, value): reflection off in contact, the motion scale halved, reflection on.
EVENTS = ((2.0, "set_reflection", 0.0), (3.0, "set_motion_scale", 0.5), (4.0, "set_reflection", 1.0))


def _contact_run(ramp: float, events=EVENTS, duration: float = 5.0, backend: str = "auto"):
    """Two Pandas, the slave pressed onto a stiff floor (2e4 N/m, 3 cm under its tool) by
    the operator's hand spring (300 N/m, 6 cm down) while the hand sways 4 cm sideways, so
    the reflected force is large and the master moves when the gains change."""
    tele = rt.Teleoperator("panda", "panda")
    home = tele.home_placements[1].translation
    ctrl = rt.RedundantTeleopController(tele, 1e-3, reflection=1.0, clutch_ramp=ramp, backend=backend)
    op = SpringOperator(tele.master, stiffness=300.0, offset=(0.0, 0.0, -0.06), amplitude=(0.0, 0.04, 0.0),
                        frequency=(0.0, 0.3, 0.0), ramp=1.0)
    env = SoftWall(tele.slave, home + [0.0, 0.0, -0.03], [0.0, 0.0, 1.0], stiffness=2e4)

    def monitor(k, t, q):   # after step k: the change applies from step k + 1, at t
        for at, setter, value in events:
            if abs(t - at) < 5e-4:
                getattr(ctrl, setter)(value)
    log = rt.simulate(tele, ctrl, tele.q_home, duration=duration, dt=1e-3, operator=op, environment=env,
                      monitor=monitor)
    return tele, ctrl, log


@pytest.fixture(scope="module")
def runs():
    return {ramp: _contact_run(ramp) for ramp in (1.0, 0.0)}


def test_live_changes_have_no_torque_step(runs):
    """The largest per-step torque change in the 50 ms after each change is no larger than
    the largest one of the 0.5 s of steady operation before it (the sgn terms' chatter and
    the sway set that scale), while the same changes made at once (clutch_ramp = 0: no
    ramp) step the torque by more than 10x that: the ramp is what makes them bumpless."""
    for ramp, bound in ((1.0, "smooth"), (0.0, "abrupt")):
        _, _, log = runs[ramp]
        d = np.max(np.abs(np.diff(log["tau"], axis=0)), axis=1)
        tt = log["t"][1:]
        for at, setter, _ in EVENTS:
            near = d[(tt >= at - 1e-4) & (tt < at + 0.05)].max()
            steady = d[(tt > at - 0.5) & (tt < at - 0.01)].max()
            if bound == "smooth":
                assert near <= steady, (setter, at, near, steady)
            else:
                assert near > 10 * steady, (setter, at, near, steady)


def test_live_changes_reach_their_values_and_reanchor(runs):
    """k_f and k_p (logged per step) move from the old to the new value within the ramp
    (1 s) and stay there; after the motion scale is halved at 3 s the slave moves half the
    master's sideways displacement since 3 s (within 2 mm at the end: the re-anchoring
    keeps the slave where it stood, no jump toward 0.5 x the master's whole offset), and
    the log's F_T_bar, derived with each step's k_p, is what the task observer estimates
    (late relative error < 10 %, as without a change)."""
    tele, ctrl, log = runs[1.0]
    t, k_f, k_p = log["t"], log["k_f"], log["k_p"]
    assert np.all(k_f[t < 2.0] == 1.0) and np.all(k_f[(t > 3.0) & (t < 4.0)] == 0.0)
    assert np.all(k_f[t > 4.0 + 1.0] == 1.0) and 0.0 < k_f[np.searchsorted(t, 4.5)] < 1.0
    assert np.all(k_p[t < 3.0] == 1.0) and np.allclose(k_p[t > 4.0], 0.5, rtol=0, atol=1e-15)
    assert np.all(np.diff(k_p[(t >= 3.0) & (t <= 4.0)]) <= 0.0)
    assert (ctrl.reflection, ctrl.motion_scale) == (1.0, 0.5)
    x = log["x"]
    i3, end = np.searchsorted(t, 3.0), len(t) - 1
    dm, ds = x[end, 1] - x[i3, 1], x[end, 4] - x[i3, 4]
    assert abs(dm) > 0.01   # the master moved: the test covers the scaling
    assert abs(ds - 0.5 * dm) < 2e-3
    assert summary(log, tele)["F_T_hat_rel_err_late"] < 0.1


@compiled
def test_kernel_agrees_with_reference_across_live_changes():
    """From the same state at every step, both backends and the literal reference give the
    same torques while k_f and k_p change (short ramps, so each change ramps in and
    settles within the run)."""
    events = ((0.15, "set_reflection", 0.3), (0.3, "set_motion_scale", 0.6), (0.45, "set_reflection", 1.0),
              (0.5, "set_motion_scale", 1.3))
    tele, lead, log = _contact_run(0.1, events, duration=0.7)
    backends = ["numpy"] + (["numba"] if lead.backend == "numba" else [])
    kw = dict(reflection=1.0, clutch_ramp=0.1, limits=None)
    others = [rt.RedundantTeleopController(tele, 1e-3, backend=b, **kw) for b in backends]
    ref = ReferenceController(tele, 1e-3, reflection=1.0, ramp=0.1)
    lead = rt.RedundantTeleopController(tele, 1e-3, backend=lead.backend, **kw)
    worst = worst_torque_difference(lead, others, ref, log, events)
    assert worst < 1e-9


def test_bad_live_gains_are_one_clear_error():
    """Validated as the Teleop declaration validates reflection and motion_scale: one error
    naming the setter and the parameter, and the commands unchanged."""
    tele = rt.Teleoperator("panda", "panda")
    ctrl = rt.RedundantTeleopController(tele, 1e-3)
    before = ctrl.data.commands.copy()
    for setter, value in (("set_reflection", -1.0), ("set_reflection", True), ("set_motion_scale", 0.0),
                          ("set_motion_scale", float("nan")), ("set_reflection", "1")):
        field = "reflection" if setter == "set_reflection" else "motion_scale"
        with pytest.raises(rt.RedteleopError, match=rf"{setter}\(k_[fp]\): {field} must be"):
            getattr(ctrl, setter)(value)
    assert np.array_equal(ctrl.data.commands, before)


def test_live_gains_are_commands_of_the_data():
    """k_f and K_p's diagonal are the data's commands: a copy carries the live values, the
    model (and the log's declared parameters) keeps the constructed ones, and the
    orientation rows of K_p stay 1 in the pose task."""
    tele = rt.Teleoperator("panda", "panda", task="pose")
    ctrl = rt.RedundantTeleopController(tele, 1e-3, reflection=0.5)
    ctrl.set_reflection(1.0)
    ctrl.set_motion_scale(0.5)
    twin = ctrl.copy()
    assert (twin.reflection, twin.motion_scale) == (ctrl.reflection, ctrl.motion_scale) == (1.0, 0.5)
    assert ctrl.model.teleop.reflection == 0.5 and ctrl.log_meta()["reflection"] == 0.5
    kp = ctrl.data.commands[COMMANDS.slices(*ctrl.model.sizes)["motion_scale"]]
    assert np.array_equal(kp, [0.5, 0.5, 0.5, 1.0, 1.0, 1.0])
