"""The passivity observer and controller of two sites across a delayed channel
(``redteleop.network.sites``, ``passivity=True``), step by step against their documented
rule: site i observes E_in,i = sum max(-P_i, 0) dt and E_out,i = sum max(P_i, 0) dt of its
port power P_i; when E_out,i - E_pc,i exceeds the E_in,j it has received plus half the
credited initial energy E_0, a damper -alpha v_i dissipates that excess in the step, alpha
capped per joint at M_jj(q0) / dt; E_pc,i is what it has dissipated. The received E_in,j
is read off the channel itself (a recording subclass), so each step's budget is known
exactly; the port powers are recomputed from the logged torques and Pinocchio's gravity."""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

import redteleop as rt
from redteleop.controllers.baselines import CartesianImpedance
from redteleop.network import TwoSites
from redteleop.network.channel import MASTER_TO_SLAVE, SLAVE_TO_MASTER
from redteleop.sim import scenario as scn

DT = 1e-3
#: Energies are sums of a few thousand terms of up to ~1e-2 J: their rounding is < 1e-14 J.
ENERGY_TOL = 1e-12


class RecordingChannel(rt.Channel):
    """The channel, recording each payload a site receives (one receive per direction per
    step, in step order)."""

    def reset(self, *args, **kwargs) -> None:
        super().reset(*args, **kwargs)
        self.received: tuple[list, list] = ([], [])

    def receive(self, direction: int, t: float):
        got = super().receive(direction, t)
        self.received[direction].append(got.payload.copy())
        return got


def _impedance():
    """The bilateral impedance baseline (k_f = 1, a 2000 N/m coupling) under a light grip
    from the free-motion offsets, 100 ms one way with jitter and loss: the delayed
    coupling generates energy and the passivity controller acts on both sites, often at
    its cap (test_network's unstable case). Coupling ports, 0.3 J of initial energy
    credited (0.15 J to each site's budget)."""
    sc = scn.apply_settings(scn.load_scenario("free-motion"),
                            {"operator.stiffness": 30.0, "operator.damping": 1.0, "operator.ramp": 0.3,
                             "operator.amplitude": [0.0, 0.0, 0.0]})
    s = scn.build(sc, duration=1.0)
    ch = RecordingChannel(delay=0.1, jitter=0.01, loss=0.05, seed=2)
    sites = TwoSites(s.tele, lambda: CartesianImpedance(s.tele, DT, stiffness=2000.0, feedback=1.0), ch,
                     passivity=True, initial_energy=0.3)
    return s, ch, sites, 0.3


def _paper():
    """The paper's law at both sites (numpy step, joint ports: the torque minus gravity),
    free-motion, 50 ms one way with jitter and loss, no initial energy credited (the
    offsets' energy is what the controller dissipates)."""
    s = scn.build(scn.load_scenario("free-motion"), duration=0.6)
    ch = RecordingChannel(delay=0.05, jitter=0.01, loss=0.05, seed=2)
    law = rt.RedundantTeleopController(s.tele, DT, backend="numpy")
    return s, ch, TwoSites.around(s.tele, law, ch, passivity=True), 0.0


@functools.cache
def _simulated(name: str):
    """The run, its site controller, its log, each site's budget per step (the other's E_in
    as received plus E_0 / 2) and the damping cap M_jj(q0) / dt per joint."""
    s, ch, sites, E0 = {"impedance": _impedance, "paper": _paper}[name]()
    log = rt.simulate(s.tele, sites, s.q0, None, s.duration, s.dt, s.operator, s.environment, progress=False)
    n1, n2 = s.tele.n
    assert len(ch.received[MASTER_TO_SLAVE]) == len(ch.received[SLAVE_TO_MASTER]) == log.steps
    # the budget of each site: the other's E_in as received (master <- slave, slave <- master)
    budget = np.stack([[p[2 * n2] for p in ch.received[SLAVE_TO_MASTER]],
                       [p[2 * n1] for p in ch.received[MASTER_TO_SLAVE]]], axis=1) + 0.5 * E0
    cap = np.diag(pin.crba(s.tele.model, s.tele.model.createData(), s.q0)) / DT
    return s, sites, log, budget, cap


@pytest.fixture(scope="module", params=["impedance", "paper"])
def run(request):
    return _simulated(request.param)


@pytest.fixture(scope="module")
def paper_run():
    return _simulated("paper")


def test_the_damper_dissipates_exactly_the_excess(run):
    """At every step and site, with excess = E_out,i (this step's included) - E_pc,i (up to
    the last step) - the budget, the energy dissipated in the step (the step's increase of
    E_pc,i) is sum_j min(a, cap_j) v_j^2 dt with a = excess / (dt |v_i|^2), and the logged
    alpha is max_j min(a, cap_j); 0 and 0 when the excess is <= 0. The run has steps
    where the cap binds and steps where it does not, on a site that had already
    dissipated energy (so that E_pc's place in the excess matters). alpha to 1e-9
    relative: it is the excess over dt |v|^2, up to 1e6 where the arm barely moves."""
    s, _, log, budget, cap = run
    E_out, E_pc, alpha, v = log["E_out"], log["E_pc"], log["alpha_pc"], log["v"]
    worst = worst_alpha = 0.0
    capped = uncapped = 0
    for i, sl in enumerate(s.tele.slices):
        for k in range(log.steps):
            before = E_pc[k - 1, i] if k else 0.0
            excess = E_out[k, i] - before - budget[k, i]
            vi = v[k, sl]
            vv = float(vi @ vi)
            if excess > 0.0 and vv > 1e-12:
                damp = np.minimum(excess / (DT * vv), cap[sl])
                want, want_alpha = float(damp @ (vi * vi)) * DT, float(damp.max())
                if before > 0.0:
                    capped += bool(np.any(damp < excess / (DT * vv)))
                    uncapped += not np.any(damp < excess / (DT * vv))
            else:
                want, want_alpha = 0.0, 0.0
            worst = max(worst, abs((E_pc[k, i] - before) - want))
            worst_alpha = max(worst_alpha, abs(alpha[k, i] - want_alpha) / (1.0 + want_alpha))
    assert worst < ENERGY_TOL and worst_alpha < 1e-9, (worst, worst_alpha)
    assert capped > 10 and uncapped > 10, (capped, uncapped)


def test_each_site_gives_out_no_more_than_its_budget(run):
    """After every step where the damper acted within its cap, site i has given out exactly
    its budget: E_out,i - E_pc,i = the received E_in,j + E_0 / 2 (to rounding); after every
    step where it did not act while the arm moved, E_out,i - E_pc,i <= that budget. Only a
    capped step leaves an excess, which the next steps dissipate."""
    s, _, log, budget, cap = run
    E_out, E_pc, alpha, v = log["E_out"], log["E_pc"], log["alpha_pc"], log["v"]
    exact = 0
    for i, sl in enumerate(s.tele.slices):
        moving = np.einsum("kj,kj->k", v[:, sl], v[:, sl]) > 1e-12
        acted = alpha[:, i] > 0.0
        within = acted & (alpha[:, i] < cap[sl].min())
        gap = E_out[:, i] - E_pc[:, i] - budget[:, i]
        assert np.max(np.abs(gap[within]), initial=0.0) < ENERGY_TOL
        assert np.max(gap[moving & ~acted], initial=-1.0) < ENERGY_TOL
        exact += int(within.sum())
    assert exact > 20, exact


def test_energies_are_the_port_powers_of_the_applied_torque(paper_run):
    """Joint ports (the paper's law at both sites): with P_i = (tau_i - g_i(q_i)) . v_i of
    the logged torque, which holds the damping, each step adds max(P_i + dE_pc,i / dt, 0) dt
    to E_out,i and max(-(P_i + dE_pc,i / dt), 0) dt to E_in,i (what the observer sees is
    the port before its damper), and (P_m + P_s) dt to E_channel: E_pc is the energy the
    applied damping took out, and the channel's energy counts it. (The impedance run's
    coupling ports need the site's coupling force, which the log does not hold.)"""
    s, sites, log, _, _ = paper_run
    assert isinstance(sites.sites[0], rt.RedundantTeleopController)
    datas = [arm.create_data() for arm in s.tele.arms]
    E_in, E_out, E_pc, E_ch = log["E_in"], log["E_out"], log["E_pc"], log["E_channel"]
    worst = 0.0
    damped = 0
    for k in range(log.steps):
        total = 0.0
        for i, (arm, sl) in enumerate(zip(s.tele.arms, s.tele.slices)):
            q, v, tau = log["q"][k, sl], log["v"][k, sl], log["tau"][k, sl]
            P = float((tau - pin.computeGeneralizedGravity(arm.model, datas[i], q)) @ v)
            d_pc = E_pc[k, i] - (E_pc[k - 1, i] if k else 0.0)
            damped += d_pc > 0.0
            port = P + d_pc / DT
            d_out = E_out[k, i] - (E_out[k - 1, i] if k else 0.0)
            d_in = E_in[k, i] - (E_in[k - 1, i] if k else 0.0)
            worst = max(worst, abs(d_out - max(port, 0.0) * DT), abs(d_in - max(-port, 0.0) * DT))
            total += P
        worst = max(worst, abs(E_ch[k] - (E_ch[k - 1] if k else 0.0) - total * DT))
    assert worst < ENERGY_TOL, worst
    assert damped > 20, damped
