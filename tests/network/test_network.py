"""Two sites across a network (redteleop.network): the channel's packets, the split law
against the centralised one, determinism, packet loss, and the passivity controller."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from redteleop.controllers.baselines import CartesianImpedance
from redteleop.network import CHANNEL_SIGNALS, TwoSites
from redteleop.network.channel import MASTER_TO_SLAVE, SLAVE_TO_MASTER
from redteleop.sim import scenario as scn
from redteleop.analysis.metrics import error_norms, summary

DT = 1e-3


@pytest.fixture(scope="module")
def contact():
    """wall-contact, shortened: the operator pushes the slave into the soft wall."""
    sc = scn.apply_settings(scn.load_scenario("wall-contact"), {"operator.ramp": 0.1,
                                                                 "environment.point_offset": [0.01, 0.0, 0.0]})
    return scn.build(sc, duration=0.4)


def _run(setup, controller, duration=None, **kw):
    return rt.simulate(setup.tele, controller, setup.q0, None, duration or setup.duration, setup.dt,
                       setup.operator, setup.environment, progress=False, **kw)


# -- the channel alone -----------------------------------------------------------------------

def test_channel_refuses_bad_input():
    for kwargs, word in (({"delay": -0.01}, "delay"), ({"delay": (0.1, 0.2, 0.3)}, "pair"),
                         ({"jitter": float("nan")}, "jitter"), ({"loss": 1.0}, "loss"),
                         ({"rate": 0.0}, "rate"), ({"seed": 1.5}, "seed")):
        with pytest.raises(rt.ChannelError, match=word):
            rt.Channel(**kwargs)
    ch = rt.Channel(rate=2000.0)
    with pytest.raises(rt.ChannelError, match="above the control rate"):
        ch.reset(0.0, DT, np.zeros(1), np.zeros(1))


def test_jittered_packets_arrive_late_and_never_out_of_order():
    """Delays drawn in [delay, delay + jitter] with jitter >> dt reorder packets in flight:
    the receiver's stamps never go backwards, each packet held is between delay and
    delay + jitter + one step old when it arrives, and the overtaken ones count as stale."""
    delay, jitter = 0.01, 0.02
    ch = rt.Channel(delay=delay, jitter=jitter, seed=3)
    ch.reset(0.0, DT, np.zeros(1), np.zeros(1))
    stamps, ages = [], []
    for k in range(2000):
        t = k * DT
        ch.send(MASTER_TO_SLAVE, t, np.array([t]))
        got = ch.receive(MASTER_TO_SLAVE, t)
        assert got.payload[0] == got.stamp          # the payload sent at that stamp
        stamps.append(got.stamp)
        ages.append(t - got.stamp)
    stamps, ages = np.array(stamps), np.array(ages)
    assert np.all(np.diff(stamps) >= 0.0)
    fresh = np.flatnonzero(np.diff(stamps) > 0) + 1      # steps where a new packet arrived
    assert ages[fresh].min() >= delay - 1e-12 and ages[fresh].max() <= delay + jitter + 1e-12
    c = ch.counts(MASTER_TO_SLAVE)
    assert c.stale > 0 and c.sent == 2000 and c.sent == c.lost + c.stale + c.delivered + len(ch._links[0].in_flight)


def test_packet_rate_below_the_control_rate():
    """rate = 100 packets/s at dt = 1 ms: one packet per 10 steps, held in between."""
    ch = rt.Channel(rate=100.0)
    ch.reset(0.0, DT, np.zeros(1), np.zeros(1))
    for k in range(1000):
        ch.send(SLAVE_TO_MASTER, k * DT, np.array([k]))
        got = ch.receive(SLAVE_TO_MASTER, k * DT)
        assert got.payload[0] == 10 * (k // 10)
    assert ch.counts(SLAVE_TO_MASTER).sent == 100


# -- the split law ------------------------------------------------------------------------------

@pytest.mark.parametrize("make", ["paper", "paper-reflection", "impedance", "impedance-bilateral"])
def test_zero_delay_split_equals_the_centralised_law(contact, make):
    """Each site's copy sees exactly the centralised inputs through an ideal channel, so
    the torques agree to rounding (1e-9 N m) at every step of a contact run; with force
    reflection the master site reflects the slave site's estimate, sent with its state."""
    s = contact
    build = {"paper": lambda: rt.RedundantTeleopController(s.tele, DT, s.controller.gains,
                                                           subtask=s.controller.subtasks),
             "paper-reflection": lambda: rt.RedundantTeleopController(s.tele, DT, s.controller.gains,
                                                                      subtask=s.controller.subtasks, reflection=1.0),
             "impedance": lambda: CartesianImpedance(s.tele, DT),
             "impedance-bilateral": lambda: CartesianImpedance(s.tele, DT, feedback=1.0)}[make]
    central = _run(s, build())
    split = _run(s, build(), channel=rt.Channel())
    assert np.max(np.abs(split["tau"] - central["tau"])) < 1e-9
    assert np.max(np.abs(split["q"] - central["q"])) < 1e-9
    assert np.max(np.linalg.norm(central["F"], axis=1)) > 0.5    # the run touched the wall
    assert split.meta["channel"]["counts"]["master_to_slave"]["delivered"] == s.duration / DT


def _noisy(setup, seed):
    ctrl = TwoSites(setup.tele, lambda: CartesianImpedance(setup.tele, DT, feedback=1.0),
                    rt.Channel(delay=0.01, jitter=0.005, loss=0.1, seed=seed))
    return _run(setup, ctrl, duration=0.3)


def test_same_seed_same_log_another_seed_differs(contact):
    a, b, c = _noisy(contact, 1), _noisy(contact, 1), _noisy(contact, 2)
    for key in ("tau", "q", "q_recv", "age", "E_channel"):
        assert np.array_equal(a[key], b[key]), key
    assert not np.array_equal(a["age"], c["age"])        # other jitter and losses
    assert not np.array_equal(a["tau"], c["tau"])


def test_lost_packets_hold_the_last_value(contact):
    """20 % loss, no delay: the run completes; at every step each site holds exactly the
    state the other arm had ``age`` ago (the last packet that got through), and the
    log counts the losses (binomial: 20 % of 2 x 400 packets, within 5 sigma)."""
    s = contact
    ctrl = TwoSites(s.tele, lambda: CartesianImpedance(s.tele, DT, feedback=1.0), rt.Channel(loss=0.2, seed=7))
    log = _run(s, ctrl)
    assert log.steps == round(s.duration / DT)
    assert set(CHANNEL_SIGNALS) <= set(log)
    s1, s2 = s.tele.slices
    lag = np.rint(log["age"] / DT).astype(int)             # steps; column 0: master data at the slave site
    k = np.arange(log.steps)
    assert np.array_equal(log["q_recv"][:, s1], log["q"][k - lag[:, 0], s1])
    assert np.array_equal(log["q_recv"][:, s2], log["q"][k - lag[:, 1], s2])
    assert lag.max() >= 2                                  # some steps did hold an old value
    counts = log.meta["channel"]["counts"]
    lost = counts["master_to_slave"]["lost"] + counts["slave_to_master"]["lost"]
    n = 2 * log.steps
    assert abs(lost - 0.2 * n) < 5 * np.sqrt(n * 0.2 * 0.8)
    assert log["lost"][-1].sum() == lost
    assert summary(log, s.tele)["packets_lost"] == lost


# -- passivity ------------------------------------------------------------------------------------

def test_passivity_controller_bounds_the_delayed_bilateral_impedance():
    """The bilateral impedance baseline (k_f = 1, coupling 2000 N/m, critical damping) with
    a light grip (30 N/m, 1 N s/m), free motion from the free-motion scenario's offsets, 100 ms
    one way: the delayed coupling generates energy (> 1 J in 2 s, the study's unstable case)
    and the arms oscillate (late ||e2|| > 20 mm). With the passivity controller each site
    gives out at most what the other put in, so the energy the network generates stays <=
    0 up to the one-step excess the damping cap carries over (bound 0.01 J), and ||e2||
    settles (< 5 mm late)."""
    sc = scn.apply_settings(scn.load_scenario("free-motion"),
                            {"operator.stiffness": 30.0, "operator.damping": 1.0, "operator.ramp": 0.3,
                             "operator.amplitude": [0.0, 0.0, 0.0]})
    s = scn.build(sc, duration=2.0)
    m = s.tele.m

    def run(passivity):
        ctrl = TwoSites(s.tele, lambda: CartesianImpedance(s.tele, DT, stiffness=2000.0, feedback=1.0),
                        rt.Channel(delay=0.1), passivity=passivity)
        log = _run(s, ctrl)
        e2 = error_norms(log, m)[1]
        return log, np.sqrt(np.mean(e2[-log.steps // 4:] ** 2))

    free, e2_free = run(False)
    bounded, e2_pc = run(True)
    assert free["E_channel"].max() > 1.0 and e2_free > 0.02
    assert bounded["E_channel"].max() < 0.01 and e2_pc < 0.005
    assert bounded["E_pc"][-1].sum() > 0.0                 # it did act


# -- scenario, command line, figure ---------------------------------------------------------------

def test_cli_runs_split_and_refuses_a_bad_loss(capsys, tmp_path):
    """--delay/--loss make a [channel]: the summary names the delay and the losses, the
    log records the channel and the network figure is written; a loss of 1.5 is one line
    on stderr naming the key, exit 2."""
    from redteleop.cli import main

    out = tmp_path / "run.npz"
    assert main(["run", "free-motion", "--duration", "0.2", "--delay", "0.01", "--loss", "0.2",
                 "--out", str(out), "--plot", str(tmp_path / "run.png")]) == 0
    text = capsys.readouterr().out
    assert "channel delay master -> slave, ms" in text and "packets lost" in text and "packets sent" in text
    meta = rt.Log.load(out).meta
    assert meta["channel"]["delay"] == [0.01, 0.01] and meta["channel"]["counts"]["master_to_slave"]["lost"] > 0
    assert (tmp_path / "run_network.png").is_file()
    assert main(["run", "free-motion", "--duration", "0.2", "--loss", "1.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[channel] loss" in err[0]


def test_network_figure_draws_the_logged_energy(contact):
    from redteleop import plots

    ctrl = TwoSites(contact.tele, lambda: CartesianImpedance(contact.tele, DT, feedback=1.0),
                    rt.Channel(delay=0.02), passivity=True)
    log = _run(contact, ctrl, duration=0.2)
    fig = plots.plot_network(log, contact.tele)
    axes = {ax.get_gid(): ax for ax in fig.axes if ax.get_gid() in plots.NETWORK_PANELS}
    assert set(axes) == set(plots.NETWORK_PANELS)
    line = axes["channel_energy"].get_lines()[0]
    rows = plots._Thinned(log).rows
    assert np.array_equal(line.get_ydata(), log["E_channel"][rows])


def test_asymmetric_delay_per_direction(contact):
    """delay = (5 ms, 20 ms): once packets flow, the slave site holds the master's state
    5 ms old and the master site the slave's 20 ms old, at every step."""
    ctrl = TwoSites(contact.tele, lambda: CartesianImpedance(contact.tele, DT), rt.Channel(delay=(0.005, 0.02)))
    log = _run(contact, ctrl, duration=0.1)
    late = log["t"] >= 0.02 - 1e-12
    assert np.allclose(log["age"][late], [0.005, 0.02], atol=1e-9)


def test_two_sites_refuse_bad_input(contact):
    s = contact
    sites = TwoSites(s.tele, lambda: CartesianImpedance(s.tele, DT))
    with pytest.raises(rt.RedteleopError, match="its own channel"):
        _run(s, sites, duration=0.01, channel=rt.Channel())
    one = CartesianImpedance(s.tele, DT)
    with pytest.raises(rt.RedteleopError, match="new controller per site"):
        TwoSites(s.tele, lambda: one)
    with pytest.raises(rt.ChannelError, match="redteleop.Channel"):
        TwoSites(s.tele, lambda: CartesianImpedance(s.tele, DT), channel=0.1)
    with pytest.raises(rt.RedteleopError, match="initial_energy"):
        TwoSites(s.tele, lambda: CartesianImpedance(s.tele, DT), initial_energy=-1.0)
    # **controller_kwargs reach both copies
    paper = TwoSites.paper(s.tele, DT, gains=rt.Gains(Ks=40.0), subtask=s.controller.subtasks)
    assert [c.gains.Ks for c in paper.sites] == [40.0, 40.0] and paper.sites[0] is not paper.sites[1]


def test_clutch_crosses_the_channel():
    """The operator's clutch is pressed at the master site and reaches the slave site with
    the master's packet: with an ideal channel a scenario with [clutch] intervals gives the
    centralised torques (1e-9 N m); with 20 ms of delay the slave site releases 20 ms
    later (its coupling kappa, logged from the slave's copy, starts falling 20 steps after
    the centralised run's)."""
    sc = scn.apply_settings(scn.load_scenario("free-motion"), {"duration": 0.4, "clutch.declutched": [[0.1, 0.3]]})
    central = scn.run(scn.build(sc))
    split = scn.run(scn.build(scn.apply_settings(sc, {"channel.delay": 0.0})))
    assert np.max(np.abs(split["tau"] - central["tau"])) < 1e-9
    assert central["kappa"].min() < 0.5     # the clutch was released in the run
    delayed = scn.run(scn.build(scn.apply_settings(sc, {"channel.delay": 0.02})))
    first = (np.argmax(central["kappa"] < 1.0), np.argmax(delayed["kappa"] < 1.0))
    assert first[1] - first[0] == 20
