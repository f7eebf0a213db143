"""How a site of a split teleoperator stops (redteleop.network.link, redteleop.realtime.site):
as ``redteleop teleop`` does. Its loop has teleop's real-time flags and defaults; a peer
silent for ``peer_timeout`` s is gone, and the site stops safely (the runner's safe stop,
kind "peer") instead of running on alone, at the first step past the limit, to the
nanosecond on fake clocks (tests/network/fakes.py); once stopping, packets that return
re-engage nothing. As processes (tests/network/test_two_process.py's helpers): a safe
stop (the other site killed or interrupted, too many overruns) is one stderr line naming
the cause and exit 1 at either site; a start that hears nothing is one line naming --wait
and exit 2. Exit codes and the lines' shape are checked, never timings."""

from __future__ import annotations

import signal
import subprocess

import numpy as np
import pytest

import redteleop as rt
from redteleop.cli import _parser
from redteleop.errors import RedteleopError
from redteleop.network import handshake as hs
from redteleop.network.clock import ClockFilter
from redteleop.network.link import PEER_TIMEOUT, STARTUP, SiteLink, SitePlant
from redteleop.realtime import RealtimeRunner
from redteleop.realtime.site import build_site
from redteleop.sim import scenario as scn
from tests.network.fakes import FakeClock, FakeNetwork
from tests.network.test_link import DT, KEY, MASTER, SESSION, SLAVE, STEP_NS, TIMEOUT, Stepper, _controller, \
    _data, _master_payload, _slave_payload
from tests.network.test_two_process import ENV, SCENARIO, _cli, _master, _running, _slave, _wait, key  # noqa: F401
from tests.paths import ROOT

#: The limit of the fake-clock tests (s): above STARTUP, so the first packet's grace is not it.
LIMIT = 1.25
LIMIT_NS = 1_250_000_000


@pytest.fixture(scope="module")
def tele():
    return rt.Teleoperator("panda", "panda")


def _gone_link(tele, role, clock, net, calls, peer_timeout=LIMIT):
    ctrl = _controller(tele)
    me, peer = (MASTER, SLAVE) if role == "master" else (SLAVE, MASTER)
    shake = hs.Handshake(SESSION, peer, ClockFilter(), clock.ns, b"m" * 8, b"s" * 8)
    link = SiteLink(role, ctrl, KEY, net.transport(me), shake, timeout=TIMEOUT, compensation="none",
                    now_ns=clock.site(), peer_timeout=peer_timeout,
                    on_gone=lambda kind, message: calls.append((kind, message)))
    link.prepare(tele.q_home, np.zeros(tele.nv), 0.0)
    return link, ctrl


@pytest.mark.parametrize("role", ["master", "slave"])
def test_a_peer_silent_past_the_limit_is_gone_once_at_the_first_step_past_it(tele, role):
    """The peer sends for 300 steps, then nothing: the watchdog holds first (50 ms), and the
    link calls on_gone("peer", ...) once, at the first step whose silence exceeds the limit
    (silence exactly the limit is not enough), naming the peer and the step time of its last
    packet."""
    clock = FakeClock()
    net = FakeNetwork(clock)
    calls: list[tuple[str, str]] = []
    link, _ = _gone_link(tele, role, clock, net, calls)
    me, peer = (MASTER, SLAVE) if role == "master" else (SLAVE, MASTER)
    payload = _slave_payload if role == "master" else _master_payload
    stepper = Stepper(tele, link, clock)
    link.before_step(0, 0.0, stepper.q, stepper.v)
    for i in range(300):
        net.put(peer, me, _data(i, payload(tele, i)), delay_ns=0)
        stepper.step()
    last = stepper.k   # the step that read the last packet
    while stepper.k < last + LIMIT_NS // STEP_NS:
        stepper.step()
    assert calls == [] and link.holding   # silent exactly the limit: held, not gone
    stepper.step()
    other = "slave" if role == "master" else "master"
    assert len(calls) == 1 and calls[0][0] == "peer"
    assert calls[0][1] == (f"the {other} stopped sending at t = {last * DT:.3f} s (silent for 1.25 s, the limit "
                           "--peer-timeout 1.25 s)"), calls
    assert link.gone == calls[0][1] and link.summary()["gone"] == link.gone
    assert [e["kind"] for e in link.events] == ["hold", "gone"]
    for _ in range(5):
        stepper.step()
    assert len(calls) == 1


def test_a_peer_never_heard_is_gone_after_the_limit_or_the_startup_grace(tele):
    """Before its first packet the peer has at least STARTUP s; a limit below it waits that
    long, one above it its own."""
    for limit, want_ns in ((0.5, int(STARTUP * 1e9)), (LIMIT, LIMIT_NS)):
        clock = FakeClock()
        net = FakeNetwork(clock)
        calls: list[tuple[str, str]] = []
        link, _ = _gone_link(tele, "slave", clock, net, calls, peer_timeout=limit)
        stepper = Stepper(tele, link, clock)
        link.before_step(0, 0.0, stepper.q, stepper.v)
        while stepper.k < want_ns // STEP_NS:
            stepper.step()
        assert calls == []
        stepper.step()
        assert len(calls) == 1 and calls[0][1].startswith("no packet from the master since the start"), calls


def test_once_the_loop_stops_packets_that_return_reengage_nothing(tele):
    """The slave held by a silence; its loop stops safely (on_stop: SiteLink.stopping);
    the master's packets come back with its clutch engaged: the slave's clutch stays
    released and the link keeps holding (a link not stopping resumes: the watchdog's
    re-engagement)."""
    for stopping in (True, False):
        clock = FakeClock()
        net = FakeNetwork(clock)
        link, ctrl = _gone_link(tele, "slave", clock, net, [], peer_timeout=PEER_TIMEOUT)
        stepper = Stepper(tele, link, clock)
        link.before_step(0, 0.0, stepper.q, stepper.v)
        net.put(MASTER, SLAVE, _data(0, _master_payload(tele, 0)), delay_ns=0)
        stepper.step()
        for _ in range(100):
            stepper.step()
        assert link.holding and not ctrl.engaged
        if stopping:
            link.stopping()
        for i in range(1, 20):
            net.put(MASTER, SLAVE, _data(i, _master_payload(tele, i)), delay_ns=0)
            stepper.step()
        assert (link.holding, ctrl.engaged) == ((True, False) if stopping else (False, True))


def test_the_peer_timeout_is_checked(tele):
    clock = FakeClock()
    net = FakeNetwork(clock)
    for bad in (0.01, float("nan"), "3"):
        with pytest.raises(RedteleopError, match="peer_timeout must be a number of seconds >= the watchdog"):
            SiteLink("slave", _controller(tele), KEY, net.transport(SLAVE), timeout=TIMEOUT, peer_timeout=bad)


def test_a_site_whose_peer_goes_silent_stops_safely_after_the_limit(tmp_path):
    """A slave site's whole loop (the runner, the link, the scenario's plant, the numpy
    law) on a fake clock, the test playing the master for its first 300 steps: the run
    stops safely (kind "peer") at the step after the one past the limit, holds HOLD s
    more with the clutch released, and the log says why."""
    clock = FakeClock()
    net = FakeNetwork(clock)
    parts = build_site("slave", scn.load_scenario(SCENARIO), backend="numpy")
    setup, ctrl, tele = parts["setup"], parts["setup"].controller, parts["setup"].tele
    shake = hs.Handshake(SESSION, MASTER, ClockFilter(), clock.ns, b"m" * 8, b"s" * 8)
    link = SiteLink("slave", ctrl, KEY, net.transport(SLAVE), shake, timeout=TIMEOUT, now_ns=clock.site(),
                    peer_timeout=LIMIT, on_gone=lambda kind, message: runner.request_stop(kind, message))
    link.prepare(setup.q0, np.zeros(tele.nv), 0.0)
    n = tele.n[0]
    sent = 300

    def before(k, t, q, v):   # the master's packet of step k, read by the slave at step k + 1
        if k < sent:
            payload = np.concatenate([setup.q0[:n], np.zeros(n), [0.0, 1.0, t]])
            net.put(MASTER, SLAVE, _data(k, payload), delay_ns=STEP_NS // 2)
        link.before_step(k, t, q, v)

    runner = RealtimeRunner(tele, ctrl, SitePlant(parts["plant"], link), setup.q0, setup.dt, duration=5.0,
                            spin=0.0, before_step=before, after_step=link.after_step, on_stop=link.stopping,
                            clock=clock.site(), sleep=lambda s: clock.advance(round(s * 1e9)), gc_off=False)
    log = runner.run()
    stop = log.meta["stop"]
    gone_at = sent + LIMIT_NS // STEP_NS + 1     # the first step silent for more than the limit
    assert (stop["kind"], stop["safe"], stop["step"]) == ("peer", True, gone_at + 1)
    assert stop["message"].startswith(f"the master stopped sending at t = {sent * DT:.3f} s")
    assert log.steps == gone_at + 1 + round(0.5 / DT)
    assert link.summary()["gone"] == stop["message"]
    hold = np.asarray(log["link_hold"])
    assert hold[sent + 1] == 0.0 and np.all(hold[gone_at:] == 1.0)
    assert np.all(np.asarray(log["command"])[gone_at + 1:, 0] == 0.0)   # the clutch released


def test_sites_have_teleops_real_time_flags_and_defaults():
    parser = _parser()
    teleop = parser.parse_args(["teleop", SCENARIO])
    for role, where in (("slave", []), ("master", ["--connect", "127.0.0.1:1"])):
        site = parser.parse_args(["site", role, SCENARIO, "--key", "k", *where])
        assert (site.priority, site.spin, site.max_overruns) == (teleop.priority, teleop.spin, teleop.max_overruns)
        assert site.priority == 50 and site.peer_timeout == PEER_TIMEOUT and np.isfinite(site.wait)


# -- as processes ----------------------------------------------------------------------------

def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_a_killed_master_stops_the_slave_safely_with_one_line(key, tmp_path):  # noqa: F811
    """The master killed (SIGKILL: nothing said) once it runs: the slave, which would run
    120 s, holds, then stops safely after --peer-timeout: one line naming the master's
    silence, its log saved, exit 1."""
    slave, port = _slave(key, tmp_path / "slave.npz", 120.0, "--peer-timeout", "2")
    master = _master(key, port, tmp_path / "master.npz", 120.0)
    _running(master)
    master.send_signal(signal.SIGKILL)
    master.wait()
    rs, _, err = _wait(slave)
    line = _one_line(err)
    assert rs == 1, err
    assert line.startswith("redteleop: slave stopped safely at t = ") and "--peer-timeout 2 s" in line, line
    assert ("the master stopped sending at t = " in line or "no packet from the master" in line), line
    assert line.endswith(f"the slave held; log saved to {tmp_path / 'slave.npz'}"), line
    stop = rt.Log.load(tmp_path / "slave.npz").meta["stop"]
    assert stop["kind"] == "peer" and stop["safe"]


def test_an_interrupted_slave_stops_the_master_safely_with_one_line(key, tmp_path):  # noqa: F811
    """Ctrl-C at the slave (its partial log saved, exit 130): the master stops safely after
    --peer-timeout with one line naming the slave's silence, exit 1."""
    slave, port = _slave(key, tmp_path / "slave.npz", 120.0)
    master = _master(key, port, tmp_path / "master.npz", 120.0, "--peer-timeout", "2")
    _running(master)
    slave.send_signal(signal.SIGINT)
    (rs, _, err_s), (rm, _, err_m) = _wait(slave), _wait(master)
    assert rs == 130 and "interrupted" in _one_line(err_s), err_s
    line = _one_line(err_m)
    assert rm == 1, err_m
    assert line.startswith("redteleop: master stopped safely at t = ") and "--peer-timeout 2 s" in line, line
    assert ("the slave stopped sending at t = " in line or "no packet from the slave" in line), line
    assert line.endswith(f"the clutch released; log saved to {tmp_path / 'master.npz'}"), line


def test_overruns_stop_both_sites_safely_with_one_line(key, tmp_path):  # noqa: F811
    """A period no loop keeps (10 us) and --max-overruns 1: both sites stop safely at their
    first overrun, each with one line naming it, exit 1."""
    fast = ("--dt", "1e-5", "--max-overruns", "1")
    slave, port = _slave(key, tmp_path / "slave.npz", 0.02, *fast)
    master = _master(key, port, tmp_path / "master.npz", 0.02, *fast)
    (rm, _, err_m), (rs, _, err_s) = _wait(master), _wait(slave)
    for role, rc, err in (("master", rm, err_m), ("slave", rs, err_s)):
        line = _one_line(err)
        assert rc == 1, err
        assert line.startswith(f"redteleop: {role} stopped safely at t = ") and "1 consecutive overruns" in line, line
        assert rt.Log.load(tmp_path / f"{role}.npz").meta["stop"]["kind"] == "overrun"


@pytest.mark.parametrize("role", ["slave", "master"])
def test_a_start_that_hears_nothing_is_one_line_naming_wait(key, role, tmp_path):  # noqa: F811
    """No other site: the handshake ends after --wait with one line that names the option,
    exit 2, and no log."""
    where = ["--listen", "127.0.0.1:0"] if role == "slave" else ["--connect", "127.0.0.1:9"]
    rc = subprocess.run(_cli("site", role, SCENARIO, *where, "--key", str(key), "--wait", "1", "--priority", "0",
                             "--out", str(tmp_path / "site.npz")),
                        capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=600)
    line = _one_line(rc.stderr)
    assert rc.returncode == 2
    assert line.startswith("redteleop: HandshakeTimeout: ") and "within 1 s (--wait S waits longer)" in line, line
    assert not (tmp_path / "site.npz").exists()
