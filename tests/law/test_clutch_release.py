"""The clutch's release holds the slave where it stands (``redteleop.law.feedback``, "The
clutch's release"): the slave's reference moves to the slave at the release, the jump of
s_T going into the observer's offset so that the torque does not jump; the coordination
rows' force estimate moves with the coupling kappa K_p; the reflected force is weighted by
1 - (1 - kappa)^31. Checked on closed loops, on the numpy law, against what the physics
asks of a hold: the reference ends at the slave's position, the slave comes to rest within
the release ramp (0.2 s) after travelling at most 2 mm, the contact force does not grow,
and re-engaging does not step the torque.

The slave's reference is read off the logged signals: e_T's lower half is x_s - r."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from redteleop.forces import SpringOperator
from redteleop.plants.euler import Plant
from redteleop.sim import scenario as scn

DT = 1e-3
#: The issue's hold: at most this travel (m) after the release, and under REST_SPEED (m/s)
#: from HOLD_TIME (s, the default release ramp: a fifth of clutch_ramp = 1 s) on.
TRAVEL, REST_SPEED, HOLD_TIME = 2e-3, 1e-3, 0.2
#: The master's process falls silent at T_SILENT; the slave's watchdog releases the clutch
#: T_WAIT later, the slave site's controller holding the master's last state (q and v) as a
#: site holds the last packet's.
T_SILENT, T_WAIT, T_AFTER = 1.6, 0.5, 1.0


def _silent_master():
    """A closed loop on the Euler plant whose controller sees the master's last state from
    T_SILENT on (the master swaying 2 cm sideways at 0.15 Hz, up to 19 mm/s), released at
    T_SILENT + T_WAIT. Per step: t, x, e_T, kappa, from the step's signals."""
    tele = rt.Teleoperator("panda", "panda")
    ctrl = rt.RedundantTeleopController(tele, DT, backend="numpy")
    plant = Plant(tele, SpringOperator(tele.master, stiffness=300.0, amplitude=(0.0, 0.02, 0.0),
                                       frequency=(0.0, 0.15, 0.0), ramp=0.5))
    q, v = tele.q_home.copy(), np.zeros(tele.nv)
    ctrl.reset(q, v)
    qm, vm = tele.q_slices[0], tele.slices[0]
    held = None
    rows = []
    t_release = T_SILENT + T_WAIT
    for k in range(int(round((t_release + T_AFTER) / DT))):
        t = k * DT
        if abs(t - t_release) < DT / 2:
            ctrl.clutch(False)
        q_in, v_in = q.copy(), v.copy()
        if t >= T_SILENT:
            if held is None:
                held = (q[qm].copy(), v[vm].copy())
            q_in[qm], v_in[vm] = held
        tau = ctrl.step(t, q_in, v_in).copy()
        sig = ctrl.signals()
        rows.append((t, np.array(sig["x"]), np.array(sig["e_T"]), float(sig["kappa"])))
        q, v = plant.step(q, v, tau, plant.force(t, q, v), DT)
    t, x, e, kappa = (np.array([r[i] for r in rows]) for i in range(4))
    return tele, t, x, e, kappa, int(round(t_release / DT))


def _contact(name: str, declutched=(5.0, 6.0), duration=6.3):
    """A MuJoCo contact scenario (the slave pressed on the table since 3 s) shortened,
    declutched over ``declutched``; the log and the step of the release."""
    pytest.importorskip("mujoco")
    settings = {"duration": duration, "clutch.declutched": [list(declutched)]}
    setup = scn.build(scn.apply_settings(scn.load_scenario(name), settings))
    log = scn.run(setup)
    kappa = log["kappa"]
    k_release = int(np.flatnonzero((log["t"] >= declutched[0] - 0.01) & (kappa < 1.0))[0]) - 1
    return setup.tele, log, k_release


@pytest.fixture(scope="module")
def silent():
    return _silent_master()


@pytest.fixture(scope="module", params=["rigid-contact", "rigid-contact-feedback"])
def contact(request):
    return (request.param, *_contact(request.param))


def _hold_checks(t, x, e, kappa, k_release, m):
    """The hold after the release at step k_release: (reference at the end minus x_s at
    the release, travel after the release, the largest speed from HOLD_TIME after it on)."""
    x_s = x[:, m:]
    r = x_s - e[:, m:]
    released = np.flatnonzero(kappa == 0.0)
    assert released.size and released[0] > k_release
    end_offset = float(np.max(np.abs(r[released] - x_s[k_release])))
    travel = float(np.max(np.linalg.norm(x_s[k_release:, :3] - x_s[k_release, :3], axis=1)))
    speed = np.linalg.norm(np.diff(x_s[:, :3], axis=0), axis=1) / np.diff(t)[:, None][:, 0]
    late = speed[k_release + int(round(HOLD_TIME / DT)):]
    return end_offset, travel, float(late.max())


def test_a_silent_masters_hold_keeps_the_slave_where_it_stands(silent):
    """The slave is more than 1 mm from its reference at the watchdog's release (it
    tracked the master's last state, velocity included, for T_WAIT): the reference ends
    at the slave's position at the release, to rounding, once kappa = 0; the slave travels
    at most 2 mm after the release and moves under 1 mm/s from 0.2 s after it on (the
    issue's hold: before, it travelled its e_2)."""
    tele, t, x, e, kappa, k_release = silent
    m = tele.m
    assert np.linalg.norm(e[k_release - 1, m:m + 3]) > 1e-3
    end_offset, travel, late_speed = _hold_checks(t, x, e, kappa, k_release, m)
    assert end_offset < 1e-12, end_offset
    assert travel <= TRAVEL, travel
    assert late_speed < REST_SPEED, late_speed


def test_a_release_in_contact_keeps_the_slave_where_it_stands(contact):
    """Pressed on MuJoCo's table (without reflection the slave's reference is 2.7 cm inside
    it; with k_f = 1 the operator's push holds it there): after the release the reference
    ends at the slave's position at the release, to rounding, the slave travels at most
    2 mm and moves under 1 mm/s from 0.2 s after the release until the re-engagement."""
    name, tele, log, k_release = contact
    m = tele.m
    k_engage = int(np.flatnonzero(log["t"] >= 6.0)[0])
    sl = slice(0, k_engage)
    end_offset, travel, late_speed = _hold_checks(log["t"][sl], log["x"][sl], log["e_T"][sl], log["kappa"][sl],
                                                  k_release, m)
    assert end_offset < 1e-12, end_offset
    assert travel <= TRAVEL, travel
    assert late_speed < REST_SPEED, late_speed


def test_the_contact_force_does_not_grow_while_declutched(contact):
    """MuJoCo's contact force on the slave from the release until the re-engagement never
    exceeds its engaged value (mean over the 0.5 s before the release) by more than 10 %
    and its mean over the hold is within 2 % of it. The table is rigid (8.6 N at 42 um of
    depth, 2e5 N/m): 10 % is 4 um of the tool's position, what the fading reflection's
    residual push (kappa (1 - kappa)^31 of the reflected force, at most 1.2 %) and the
    estimate's transfer (F_T_hat_1 - F_T_1) d(kappa K_p) move it by. Before, the force rose
    to 2.2x its engaged value with k_f = 1 (18.7 N from 8.6 N)."""
    name, tele, log, k_release = contact
    t = log["t"]
    force = np.linalg.norm(log["contact_force"], axis=1)
    engaged = float(force[(t >= t[k_release] - 0.5) & (t < t[k_release])].mean())
    assert engaged > 5.0   # in contact
    held = (t >= t[k_release]) & (t < 6.0)
    assert force[held].max() <= 1.10 * engaged, (force[held].max(), engaged)
    assert abs(force[held].mean() - engaged) <= 0.02 * engaged, (force[held].mean(), engaged)


def _torque_steps(log, at: float):
    """(largest per-step torque change over the 50 ms from the step at ``at`` on, largest
    over the 0.1 s before it)."""
    d = np.max(np.abs(np.diff(log["tau"], axis=0)), axis=1)
    tt = log["t"][1:]
    return d[(tt >= at - 1e-3) & (tt < at + 0.05)].max(), d[(tt >= at - 0.1) & (tt < at - 1e-3)].max()


def test_reengaging_gives_no_torque_step():
    """Released at 1.5 s and engaged again at 2.5 s while the operator sways the master
    (as ``tests/sim/test_contact.py`` bounds it): the largest per-step torque change in
    the 50 ms after the re-engagement continues that of the declutched operation in the
    0.1 s before it, within 1 % (the septic ramp's coupling is 35 s^4, 2e-4 of its span
    after 50 ms, and the reflection's weight 31 times that)."""
    tele = rt.Teleoperator("panda", "panda")
    ctrl = rt.RedundantTeleopController(tele, DT, backend="numpy")
    op = SpringOperator(tele.master, stiffness=200.0, amplitude=(0.0, 0.06, 0.04), frequency=(0.0, 0.3, 0.3), ramp=1.0)
    schedule = {1.5: False, 2.5: True}

    def monitor(k, t, q):
        for at, engaged in schedule.items():
            if abs(t - at) < 5e-4:
                ctrl.clutch(engaged)
    log = rt.simulate(tele, ctrl, tele.q_home, duration=2.7, dt=DT, operator=op, monitor=monitor)
    after, before = _torque_steps(log, 2.5)
    assert after <= 1.01 * before, (after, before)


def test_reengaging_in_contact_gives_no_torque_step(contact):
    """The same at the re-engagement on MuJoCo's table after the hold (6 s), the master
    having moved on its own meanwhile, where the contact itself jitters the torque: the
    largest per-step change in the 50 ms after it is at most that of the 0.1 s before plus
    the largest of engaged steady contact (4 s to 4.95 s), about 1e-3 N m each, where an
    abrupt switch (clutch_ramp = 0) steps it by several N m."""
    name, tele, log, k_release = contact
    after, before = _torque_steps(log, float(log["t"][int(np.flatnonzero(log["t"] >= 6.0)[0])]))
    d = np.max(np.abs(np.diff(log["tau"], axis=0)), axis=1)
    tt = log["t"][1:]
    jitter = d[(tt > 4.0) & (tt < 4.95)].max()
    assert after <= before + jitter, (after, before, jitter)
