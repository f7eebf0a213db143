"""Delay compensation of force reflection (redteleop.network.compensation): the
predictor's properties (the paper's reflection without delay, a settled stiff contact
at 100 ms where the raw reflection oscillates), the observed passivity controller's
(the observer unbiased by its damping, the channel's energy bounded), the choice of
"auto", and bad input."""

from __future__ import annotations


import numpy as np
import pytest

import redteleop as rt
from benchmarks.reference import ReferenceController
from redteleop.analysis.contact import endpoint_forces
from redteleop.analysis.metrics import error_norms
from redteleop.controllers.impedance import CartesianImpedance
from redteleop.network import ContactWeight, Predictor, TwoSites
from redteleop.sim import scenario as scn
from tests.old_package import old_and_new
from tests.compiled import compiled

DT = 1e-3
#: The package before the delay compensation (and before its core was reorganised).
BEFORE = "79d01bd"
#: The delay study's operator: a light grip (spring 30 N/m, 1 N s/m), still after 0.3 s.
GRIP = {"operator.stiffness": 30.0, "operator.damping": 1.0, "operator.ramp": 0.3,
        "operator.amplitude": [0.0, 0.0, 0.0]}
#: m/s: the study's criterion of a sustained oscillation (late RMS slave tool speed)
OSCILLATION = 0.05


@pytest.fixture(scope="module")
def stiff():
    """The delay study's stiff wall (2e4 N/m, 2 cm in front of the slave), 3 s."""
    sc = scn.apply_settings(scn.load_scenario("wall-contact"),
                            {**GRIP, "environment.stiffness": 2e4, "environment.point_offset": [0.02, 0.0, 0.0]})
    return scn.build(sc, duration=3.0)


@pytest.fixture(scope="module")
def contact():
    """wall-contact, shortened: the operator pushes the slave into the soft wall."""
    sc = scn.apply_settings(scn.load_scenario("wall-contact"), {"operator.ramp": 0.1,
                                                                 "environment.point_offset": [0.01, 0.0, 0.0]})
    return scn.build(sc, duration=0.4)


def _run(setup, controller, duration=None):
    return rt.simulate(setup.tele, controller, setup.q0, None, duration or setup.duration, setup.dt,
                       setup.operator, setup.environment, progress=False)


def _paper(setup, channel, compensation, **kw):
    return TwoSites.paper(setup.tele, DT, channel, delay_compensation=compensation, gains=setup.controller.gains,
                          subtask=setup.controller.subtasks, reflection=1.0, **kw)


def _late(log, setup):
    """(late RMS slave tool speed, late RMS ||e2||, late F_H / F_E) as the study measures
    them (last quarter of the run)."""
    m = setup.tele.m
    k0 = int(0.75 * log.steps)
    speed = np.linalg.norm(log["xdot"][k0:, m:m + 3], axis=1)
    e2 = error_norms(log, m)[1][k0:]
    f_h = endpoint_forces(setup.tele, 0, log["q"], log["F"], 5)
    f_e = endpoint_forces(setup.tele, 1, log["q"], log["F"], 5)
    k = len(f_h) // 4
    return float(np.sqrt(np.mean(speed ** 2))), float(np.sqrt(np.mean(e2 ** 2))), \
        float(np.mean(f_h[-k:]) / np.mean(f_e[-k:]))


def test_predictor_is_the_paper_reflection_without_delay(contact):
    """Both terms of the predictor vanish with the round trip: through an ideal channel
    the split law with delay_compensation="predictor" gives the centralised law's
    torques (1e-9 N m, as the uncompensated split), although the contact weight did
    rise (the predictor was engaged, not skipped)."""
    s = contact
    central = _run(s, rt.RedundantTeleopController(s.tele, DT, s.controller.gains, subtask=s.controller.subtasks,
                                                   reflection=1.0))
    split = _run(s, _paper(s, rt.Channel(), "predictor"))
    assert np.max(np.abs(split["tau"] - central["tau"])) < 1e-9
    assert split["w_contact"].max() == 1.0 and np.all(split["round_trip"] == 0.0)
    assert np.array_equal(split["f_reflected"][:, :3], split["f_hat"][:, 3:6])   # the slave site's own estimate


def test_predictor_settles_the_stiff_wall_at_100_ms(stiff):
    """The study's stiff wall, 100 ms one way: the uncompensated reflection oscillates
    (late slave speed above the study's 0.05 m/s), the predictor settles it: no sustained
    oscillation, late ||e2|| <= 2 mm (the issue's target) and the operator feels the wall
    as at 0 ms (F_H/F_E within 25 % of the 0 ms run's, a static ratio: the predictor's
    terms vanish with the master at rest)."""
    s = stiff
    _, _, ratio0 = _late(_run(s, _paper(s, rt.Channel(), "predictor")), s)
    raw = _late(_run(s, _paper(s, rt.Channel(delay=0.1), "none")), s)
    pred_log = _run(s, _paper(s, rt.Channel(delay=0.1), "predictor"))
    speed, e2, ratio = _late(pred_log, s)
    assert raw[0] > OSCILLATION
    assert speed < OSCILLATION and e2 <= 2e-3 and abs(ratio / ratio0 - 1.0) <= 0.25
    assert np.allclose(pred_log["round_trip"][-1], 0.2, atol=1e-9)     # 100 ms each way


def test_predictor_passes_the_received_force_at_rest(stiff):
    """At rest the predicted force is the received one: late in the settled 100 ms run,
    the reflected force differs from the slave's estimate it was computed from (the slave
    site's f_hat of ``round_trip / 2`` earlier) by at most (1 + c) K tau |x_m_dot| plus
    the contact weight's share, which the late master speed keeps below 5 % of it."""
    s = stiff
    log = _run(s, _paper(s, rt.Channel(delay=0.1), "predictor"))
    m = s.tele.m
    lag = int(round(0.1 / DT))
    k0 = int(0.75 * log.steps)
    received = log["f_hat"][k0 - lag:log.steps - lag, m:m + 3]
    reflected = log["f_reflected"][k0:, :3]
    diff = np.linalg.norm(reflected - received, axis=1)
    assert np.mean(diff) < 0.05 * np.mean(np.linalg.norm(received, axis=1))


def test_observed_passivity_keeps_the_estimate_unbiased(stiff):
    """The observed passivity controller gives its damping to the law as a known torque:
    (32) integrates u + tau_pc, so the joint observer's error F_hat - F on the slave arm is
    not the damping (regression coefficient on tau_pc below 0.2; an observer that took the
    damper for an external force gives about 1), on a run where the damping is not small
    (its RMS above the observer's own error, 0.24 N m at dt = 1e-3 in SPEC)."""
    s = stiff
    log = _run(s, _paper(s, rt.Channel(delay=0.1), "observed-passivity"))
    s2 = s.tele.slices[1]
    err = log["F_hat"][:, s2] - log["F"][:, s2]
    tau_pc = log["tau_pc"][:, s2]
    power = float(np.sum(tau_pc * tau_pc))
    assert np.sqrt(power / log.steps) > 0.0
    acting = np.linalg.norm(tau_pc, axis=1) > 0.0
    assert acting.sum() > 100                                # the controller did act
    assert np.sqrt(np.mean(np.sum(tau_pc[acting] ** 2, axis=1))) > 0.24
    beta = float(np.sum(err * tau_pc)) / power
    assert abs(beta) < 0.2


def test_observed_passivity_bounds_the_channel_energy(stiff):
    """Stiff wall, 100 ms: the uncompensated split generates energy (E_channel above
    0.05 J, the oscillation's); with the observed passivity controller each site gives out
    at most what the other has put in, up to one step's excess (the damping answers the
    energies of the step before): E_channel stays below 0.01 J at every step, and the
    run settles."""
    s = stiff
    raw = _run(s, _paper(s, rt.Channel(delay=0.1), "none"))
    log = _run(s, _paper(s, rt.Channel(delay=0.1), "observed-passivity"))
    assert raw["E_channel"].max() > 0.05
    assert log["E_channel"].max() < 0.01 and log["E_pc"][-1].sum() > 0.0
    assert _late(log, s)[0] < OSCILLATION


def test_auto_compensates_reflection_under_delay_only(contact):
    """"auto": the default compensation for a reflecting master across a channel that
    can delay or lose packets; none for an ideal channel (the centralised law), without
    reflection (the paper's law) or with passivity=True (today's controller)."""
    s = contact
    kw = {"gains": s.controller.gains, "subtask": s.controller.subtasks}
    assert TwoSites.paper(s.tele, DT, rt.Channel(delay=0.05), reflection=1.0, **kw).compensation.name == "predictor"
    assert TwoSites.paper(s.tele, DT, rt.Channel(loss=0.05), reflection=1.0, **kw).compensation.name == "predictor"
    assert TwoSites.paper(s.tele, DT, rt.Channel(), reflection=1.0, **kw).compensation.name == "none"
    assert TwoSites.paper(s.tele, DT, rt.Channel(delay=0.05), **kw).compensation.name == "none"
    assert TwoSites.paper(s.tele, DT, rt.Channel(delay=0.05), passivity=True, reflection=1.0,
                          **kw).compensation.name == "none"


def test_delay_compensation_refuses_bad_input(contact):
    s = contact
    with pytest.raises(rt.RedteleopError, match="delay_compensation must be 'auto', one of"):
        TwoSites.paper(s.tele, DT, rt.Channel(delay=0.01), delay_compensation="smith", reflection=1.0)
    with pytest.raises(rt.RedteleopError, match="delay_compensation must be"):
        TwoSites.paper(s.tele, DT, rt.Channel(delay=0.01), delay_compensation=3)
    with pytest.raises(rt.RedteleopError, match="choose one"):
        TwoSites.paper(s.tele, DT, rt.Channel(delay=0.01), passivity=True, delay_compensation="observed-passivity")
    sites = TwoSites(s.tele, lambda: CartesianImpedance(s.tele, DT, feedback=1.0), rt.Channel(delay=0.01),
                     delay_compensation="observed-passivity")
    with pytest.raises(rt.RedteleopError, match="add_torque"):
        _run(s, sites, duration=0.01)
    with pytest.raises(rt.RedteleopError, match="stiffness"):
        Predictor(stiffness=-1.0)
    with pytest.raises(rt.RedteleopError, match="damping"):
        Predictor(damping=float("nan"))
    with pytest.raises(rt.RedteleopError, match="f_on"):
        ContactWeight(f_on=(0.5, 0.2))
    with pytest.raises(rt.ScenarioError, match="compensation"):
        scn.build(scn.apply_settings(scn.load_scenario("wall-contact"), {"channel.compensation": "smith"}))


def test_scenario_chooses_the_compensation():
    """[channel] compensation reaches TwoSites: "none" runs the uncompensated split (no
    compensation signals in the log), the default "auto" the predictor for a reflecting
    scenario with a delay."""
    sc = scn.apply_settings(scn.load_scenario("wall-contact"), {"duration": 0.05, "teleop.reflection": 1.0,
                                                                 "channel.delay": 0.01})
    auto = scn.run(scn.build(sc))
    none = scn.run(scn.build(scn.apply_settings(sc, {"channel.compensation": "none"})))
    assert auto.meta["delay_compensation"] == "predictor" and "f_reflected" in auto
    assert none.meta["delay_compensation"] == "none" and "f_reflected" not in none


@compiled
def test_add_torque_is_applied_and_known_to_the_observer():
    """add_torque: the torque reaches the arms on top of (30) and enters (32) as a known
    input, the same in both backends and in the literal reference (benchmarks/reference.py):
    from the same state at every step of a contact run with a torque of 2 N m that changes
    every step, equal torques (1e-9 N m), each the law's plus the added one; theta_f_hat
    advanced by dt (u + tau) instead of dt u; None removes it (the law's torque again)."""
    tele = rt.Teleoperator("panda", "panda")
    home = tele.home_placements[1].translation
    op = rt.forces.SpringOperator(tele.master, stiffness=100.0, amplitude=(0.0, 0.05, 0.05),
                                  frequency=(0.0, 0.5, 0.5), ramp=0.2)
    env = rt.forces.SoftWall(tele.slave, home + [0.01, 0.0, 0.0], [-1.0, 0.0, 0.0], stiffness=2000.0)
    log = rt.simulate(tele, rt.RedundantTeleopController(tele, DT, limits=None), tele.q_home + 0.03,
                      duration=0.3, dt=DT, operator=op, environment=env)
    backends = ["numpy"] + (["numba"] if rt.RedundantTeleopController(tele, DT).backend == "numba" else [])
    ctrls = [rt.RedundantTeleopController(tele, DT, limits=None, backend=b) for b in backends]
    plain = rt.RedundantTeleopController(tele, DT, limits=None, backend="numpy")
    ref = ReferenceController(tele, DT)
    T, Q, V = log["t"], log["q"], log["v"]
    for c in (*ctrls, plain, ref):
        c.reset(Q[0], V[0], T[0])
    worst = 0.0
    for k in range(len(T)):
        extra = 2.0 * np.sin(0.05 * k + np.arange(tele.nv))
        for c in ctrls[1:]:
            c.state.vector[:] = ctrls[0].state.vector
        plain.state.vector[:] = ctrls[0].state.vector
        ref.load_state(ctrls[0].state)
        for c in (*ctrls, ref):
            c.add_torque(extra)
        taus = [c.step(T[k], Q[k], V[k]) for c in (*ctrls, ref)]
        law = plain.step(T[k], Q[k], V[k])
        worst = max(worst, *(float(np.max(np.abs(tau - taus[0]))) for tau in taus[1:]))
        assert np.allclose(taus[0] - law, extra, atol=1e-9), k   # applied on top of (30)
    assert worst < 1e-9
    # known to (32): from one state, the last step's theta_f_hat is the plain law's + dt tau
    assert np.allclose(ctrls[0].state.theta_f_hat - plain.state.theta_f_hat, DT * extra, rtol=0.0, atol=1e-12)
    for c in ctrls:
        c.add_torque(None)
        plain.state.vector[:] = c.state.vector
        assert np.allclose(c.step(T[-1], Q[-1], V[-1]), plain.step(T[-1], Q[-1], V[-1]), rtol=0.0, atol=1e-9)
    with pytest.raises(rt.RedteleopError, match="add_torque: tau"):
        ctrls[0].add_torque(np.zeros(3))


_SPLIT_RUNS = '''
import inspect, sys, numpy as np, redteleop as rt
from redteleop.network import TwoSites
from redteleop.sim import scenario as scn
grip = {"operator.stiffness": 30.0, "operator.damping": 1.0, "operator.ramp": 0.3,
        "operator.amplitude": [0.0, 0.0, 0.0]}
# the paper's explicit observer where there is a choice (the law of the split as it was)
paper = {"gains.observer": "paper"} if "observer" in rt.Gains.__dataclass_fields__ else {}
sc = scn.apply_settings(scn.load_scenario("wall-contact"),
                        {**grip, "environment.stiffness": 2e4, "environment.point_offset": [0.02, 0.0, 0.0], **paper})
s = scn.build(sc, duration=3.0)
# the keyword exists once the compensation does; "none" is the split as it was
extra = {"delay_compensation": "none"} if "delay_compensation" in inspect.signature(TwoSites.paper).parameters else {}
out = {}
for name, passivity in (("raw", False), ("passivity", True)):
    sites = TwoSites.paper(s.tele, s.dt, rt.Channel(delay=0.1, jitter=0.025, loss=0.05, seed=1), passivity=passivity,
                           gains=s.controller.gains, subtask=s.controller.subtasks, reflection=1.0, backend="numpy",
                           **extra)
    log = rt.simulate(s.tele, sites, s.q0, None, s.duration, s.dt, s.operator, s.environment, progress=False)
    out[name + "-tau"], out[name + "-E_pc"], out[name + "-lost"] = log["tau"], log["E_pc"], log["lost"]
np.savez(sys.argv[1], **out)
'''


def test_uncompensated_split_is_the_old_split_bit_for_bit(tmp_path):
    """With the compensation off, raw reflection (k_f = 1) and passivity=True across a
    100 ms channel with 25 ms jitter and 5 % loss, on the study's stiff wall for 3 s, give
    the torques of the package before the compensation (commit BEFORE, whose slave packet
    had one value less) bit for bit on the numpy backend; the runs lose packets and the
    passivity controller dissipates (the paths the packet's stamp and the damping touch)."""
    a, b = old_and_new(_SPLIT_RUNS, BEFORE, tmp_path)
    assert sorted(a) == sorted(b) and len(a) == 6
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    assert b["raw-lost"][-1].min() > 0 and b["passivity-E_pc"][-1].min() > 0.0
