"""One site's network side (redteleop.network.link.SiteLink) on an in-process fake network
with fake clocks (tests/network/fakes.py), the test playing the other site packet by packet
or a second SiteLink: every refused datagram counted under its cause and never reaching
what the controller uses (the other arm's state, the clutch, the reflected force); the
replay window, the session and the sender's address; a restarted master taken on; the
watchdog's timeout before and after the first packet, to the nanosecond; and the age, delay
and offset of the data with the slave's clock 37.5 ms ahead, so every sign is exercised."""

from __future__ import annotations

import json

import numpy as np
import pytest

import redteleop as rt
from redteleop.network import handshake as hs
from redteleop.network import packets as pk
from redteleop.network.channel import MASTER_TO_SLAVE
from redteleop.network.clock import ClockFilter
from redteleop.network.link import STARTUP, SiteLink
from tests.network.fakes import OFFSET_NS, FakeClock, FakeNetwork

DT = 1e-3
STEP_NS = 1_000_000
KEY = bytes(range(32))
SESSION = 0x5E55_1011_0000_0001
MASTER, SLAVE, STRANGER, NEW_MASTER = ("10.0.0.1", 47001), ("10.0.0.2", 47000), ("10.0.0.9", 5555), \
    ("10.0.0.1", 47002)
TIMEOUT = 0.05
TIMEOUT_NS = 50_000_000
#: The one-way delay of the fake wire (ns): less than a step, so each packet is read at the
#: other site's next step.
D = 200_000


@pytest.fixture(scope="module")
def tele():
    return rt.Teleoperator("panda", "panda")


def _controller(tele, reflection=0.0):
    ctrl = rt.RedundantTeleopController(tele, DT, reflection=reflection, backend="numpy")
    ctrl.reset(tele.q_home, np.zeros(tele.nv), 0.0)
    ctrl.step(0.0, tele.q_home, np.zeros(tele.nv))    # the slave's packet carries its f_hat
    return ctrl


def _link(tele, role, clock, net, offset_ns=0, *, clock_filter=None, reflection=0.0, responder=None, channel=None,
          compensation="none"):
    ctrl = _controller(tele, reflection)
    me, peer = (MASTER, SLAVE) if role == "master" else (SLAVE, MASTER)
    shake = hs.Handshake(SESSION, peer, clock_filter or ClockFilter(), clock.ns, b"m" * 8, b"s" * 8)
    link = SiteLink(role, ctrl, KEY, net.transport(me), shake, responder=responder, channel=channel,
                    timeout=TIMEOUT, compensation=compensation, now_ns=clock.site(offset_ns))
    link.prepare(tele.q_home, np.zeros(tele.nv), 0.0)
    return link, ctrl


def _master_payload(tele, i, clutch=1.0):
    """What a master sends (q_m, v_m, E_in, clutch, its step time), distinct per ``i``."""
    n = tele.n[0]
    return np.concatenate([tele.q_home[:n] + 0.01 * i, np.full(n, 0.001 * i), [0.1 * i, clutch, i * DT]])


def _slave_payload(tele, i):
    """What a slave sends (q_s, v_s, E_in, f_hat_e, the reference stamp, its step time)."""
    n, m = tele.n[1], tele.m
    return np.concatenate([tele.q_home[n:] - 0.01 * i, np.full(n, -0.001 * i), [0.2 * i], np.full(m, 1.0 + i),
                           [(i - 1) * DT, i * DT]])


def _data(seq, payload, *, session=SESSION, t_tx=1, key=KEY, echo=(0, 0)):
    return pk.encode(key, pk.DATA, session, seq, t_tx, echo[0], echo[1], memoryview(np.asarray(payload)).cast("B"))


class Stepper:
    """Runs a link's before_step once per fake step (1 ms of true time) and keeps what it
    wrote into the step's input."""

    def __init__(self, tele, link, clock):
        self.tele, self.link, self.clock, self.k = tele, link, clock, 0
        self.q, self.v = tele.q_home.copy(), np.zeros(tele.nv)

    def step(self, ns=STEP_NS):
        self.clock.advance(ns)
        self.k += 1
        self.link.before_step(self.k, self.k * DT, self.q, self.v)
        return self.q[self.link.other].copy(), self.v[self.link.other].copy()


def _refusals(tele):
    """(what the test sends, from where, the cause it must be counted under or "" when
    it is valid, the index of the valid payload it carries). The refused ones carry a
    released clutch and a state of their own (index 99): a leak would show."""
    good = [_data(s, _master_payload(tele, s)) for s in range(3)]
    bad = _master_payload(tele, 99, clutch=0.0)
    raw = bytearray(_data(2, bad))
    flipped, header_flip = bytearray(raw), bytearray(raw)
    flipped[pk.HEADER.size + 3] ^= 1
    header_flip[16] ^= 1                                   # a bit of seq: the tag covers the header
    pong = pk.encode(KEY, pk.PONG, SESSION, 0, 1, 0, 0)    # a handshake packet (empty payload) mid-run
    rows = [
        (good[0], MASTER, "", 0),
        (good[0], MASTER, "replay", None),                  # the last packet, again
        (good[1], MASTER, "", 1),
        (good[0], MASTER, "replay", None),                  # an older one
        (_data(2, bad, session=SESSION + 1), MASTER, "session", None),   # another run, from the peer's address
        (_data(2, bad), STRANGER, "address", None),         # the run's session, from another address
        (_data(2, bad[:-1]), MASTER, "size", None),
        (_data(2, np.append(bad, 0.0)), MASTER, "size", None),
        (_data(2, np.where(np.arange(bad.size) == 3, np.nan, bad)), MASTER, "nonfinite", None),
        (_data(2, np.where(np.arange(bad.size) == 9, np.inf, bad)), MASTER, "nonfinite", None),
        (_data(2, bad, key=bytes(32)), MASTER, "tag", None),
        (bytes(flipped), MASTER, "tag", None),
        (bytes(header_flip), MASTER, "tag", None),
        (bytes(raw[:-1]), MASTER, "length", None),
        (bytes(raw) + b"\0", MASTER, "length", None),
        (bytes(raw[:20]), MASTER, "short", None),
        (b"XXXX" + bytes(raw[4:]), MASTER, "magic", None),
        (bytes(raw[:4]) + bytes([pk.VERSION + 1]) + bytes(raw[5:]), MASTER, "version", None),
        (bytes(raw[:5]) + bytes([99]) + bytes(raw[6:]), MASTER, "kind", None),
        (pong, MASTER, "unexpected", None),
        (good[2], MASTER, "", 2),                           # seq 2: no refused packet used it up
        (_data(5, _master_payload(tele, 5)), MASTER, "", 5),  # seqs 3 and 4 lost
        (_data(4, _master_payload(tele, 4)), MASTER, "replay", None),   # late: out of order
    ]
    return rows


def test_every_refused_packet_is_counted_and_moves_nothing(tele):
    """The test is the master, one datagram per slave step: each refused one is counted
    under its cause (exactly, every cause), and what the slave's controller uses — the
    master's q and v written into the step's input, the clutch, the reference stamp —
    stays the last valid packet's; valid ones are received, a seq gap is a loss."""
    clock = FakeClock()
    net = FakeNetwork(clock, D)
    link, ctrl = _link(tele, "slave", clock, net)
    run = Stepper(tele, link, clock)
    want = dict.fromkeys(pk.CAUSES, 0)
    held, received = None, 0
    for i, (data, sender, cause, index) in enumerate(_refusals(tele)):
        net.put(sender, SLAVE, data)
        q, v = run.step()
        if cause:
            want[cause] += 1
        else:
            held, received = _master_payload(tele, index), received + 1
        assert link.rejected == want, i
        assert link.received == received, i
        assert np.array_equal(q, held[:7]) and np.array_equal(v, held[7:14]), i
        assert ctrl.engaged and link.reference_stamp == held[16], i
    assert link.lost == 2 and link.last_seq == 5
    values = link.values
    assert (values["link_rx"], values["link_lost"], values["link_rejected"]) == (received, 2, sum(want.values()))
    assert all(want[c] > 0 for c in pk.CAUSES)             # every cause was exercised


def test_the_clutch_and_the_reflected_force_are_the_last_valid_packets(tele):
    """The master's clutch reaches the slave with its packet (released by a valid packet,
    not by a refused one); the reflecting master's force input is the slave's f_hat_e of
    the last valid packet, whatever refused packets came after."""
    clock = FakeClock()
    net = FakeNetwork(clock, D)
    slave, sctrl = _link(tele, "slave", clock, net)
    run = Stepper(tele, slave, clock)
    net.put(MASTER, SLAVE, _data(0, _master_payload(tele, 0, clutch=0.0)))
    run.step()
    assert not sctrl.engaged
    net.put(MASTER, SLAVE, _data(0, _master_payload(tele, 1, clutch=1.0)))    # a replay: refused
    run.step()
    assert not sctrl.engaged and slave.rejected["replay"] == 1
    net.put(MASTER, SLAVE, _data(1, _master_payload(tele, 2, clutch=1.0)))
    run.step()
    assert sctrl.engaged

    master, mctrl = _link(tele, "master", clock, net, reflection=1.0)
    given = []
    mctrl.reflect_force = lambda f: given.append(np.array(f))
    run = Stepper(tele, master, clock)
    sent = [(_data(0, _slave_payload(tele, 3)), SLAVE, 3), (_data(0, _slave_payload(tele, 4)), SLAVE, 3),
            (_data(1, _slave_payload(tele, 5), session=SESSION + 2), SLAVE, 3),
            (_data(1, _slave_payload(tele, 6)), STRANGER, 3), (_data(1, _slave_payload(tele, 7)), SLAVE, 7)]
    for data, sender, index in sent:
        net.put(sender, MASTER, data)
        q, _ = run.step()
        assert np.array_equal(given[-1], np.full(tele.m, 1.0 + index))
        assert np.array_equal(q, _slave_payload(tele, index)[:7])
    assert master.rejected["replay"] == master.rejected["session"] == master.rejected["address"] == 1


def test_the_newest_of_several_waiting_packets_is_held(tele):
    """A stalled step finds several packets waiting: all valid ones are received, the one
    held is the newest (the highest seq), and a gap among them is counted as lost."""
    clock = FakeClock()
    net = FakeNetwork(clock, D)
    link, _ = _link(tele, "slave", clock, net)
    run = Stepper(tele, link, clock)
    for s in (0, 1, 2, 4):
        net.put(MASTER, SLAVE, _data(s, _master_payload(tele, s)))
    q, _ = run.step()
    assert np.array_equal(q, _master_payload(tele, 4)[:7])
    assert (link.received, link.lost) == (4, 1)


def test_a_restarted_master_is_taken_on_at_its_first_valid_packet(tele):
    """A new master handshakes with the running slave (from another port): the slave's
    responder answers during the run; its first valid DATA makes its session and address
    the run's (an event), its seqs start again, and the old master's packets are then
    refused as from another address."""
    clock = FakeClock()
    net = FakeNetwork(clock, D)
    info = {"protocol": pk.VERSION, "robots": {"master": {"name": "panda", "sha256": "a"},
                                               "slave": {"name": "panda", "sha256": "a"}},
            "task": "position", "dt": DT, "fingerprint": "f"}
    responder = hs.Responder(KEY, info, now_ns=clock.site(OFFSET_NS))
    link, _ = _link(tele, "slave", clock, net, OFFSET_NS, responder=responder)
    run = Stepper(tele, link, clock)
    new = net.transport(NEW_MASTER)
    for s in range(3):
        net.put(MASTER, SLAVE, _data(s, _master_payload(tele, s)))
        run.step()
    hello = json.dumps({"info": info, "nonce": bytes([5] * 8).hex()}).encode()
    new.send(pk.encode(KEY, pk.HELLO, 1, 0, clock.ns, 0, 0, hello), SLAVE)
    run.step()
    buf = bytearray(pk.MAX_PACKET)
    assert new.wait(0.01)
    n, _ = new.receive_into(buf)
    welcome, _ = pk.decode(buf, n, KEY)
    assert welcome.kind == pk.WELCOME and link.session == SESSION     # answered, not yet taken on
    new.send(_data(0, _master_payload(tele, 7), session=welcome.session), SLAVE)
    q, _ = run.step()
    assert (link.session, link.peer, link.last_seq) == (welcome.session, NEW_MASTER, 0)
    assert np.array_equal(q, _master_payload(tele, 7)[:7])
    assert [e["kind"] for e in link.events] == ["session"]
    net.put(MASTER, SLAVE, _data(3, _master_payload(tele, 3)))
    q, _ = run.step()
    assert link.rejected["address"] == 1 and np.array_equal(q, _master_payload(tele, 7)[:7])
    assert sum(link.rejected.values()) == 1 and link.received == 4 and link.lost == 0


@pytest.mark.parametrize("role", ["slave", "master"])
def test_the_watchdog_holds_exactly_when_the_silence_exceeds_its_timeout(tele, role):
    """Before the first packet the watchdog waits STARTUP (1 s, not the 50 ms timeout):
    silent for exactly that long it does not hold, 1 ns more it does. Holding, the slave
    releases its clutch (and keeps it released whatever the held packet says), the master
    stops reflecting; a refused packet does not resume, a valid one does (the master's k_f
    comes back, the slave's clutch engages). After it, silent for exactly the timeout: no
    hold; 1 ns more: hold. Each hold and resume is an event with its step and silence."""
    clock = FakeClock()
    net = FakeNetwork(clock, D)
    link, ctrl = _link(tele, role, clock, net, reflection=0.7)
    peer, me = (MASTER, SLAVE) if role == "slave" else (SLAVE, MASTER)
    payload = _master_payload if role == "slave" else _slave_payload
    run = Stepper(tele, link, clock)
    link.before_step(0, 0.0, run.q, run.v)           # the loop's start: the watchdog counts from here

    def holding():
        assert link.values["link_hold"] == float(link.holding)
        if role == "slave":
            assert ctrl.engaged == (not link.holding)
        else:
            assert ctrl.reflection == (0.0 if link.holding else 0.7)
        return link.holding

    startup = int(STARTUP * 1e9)
    run.step(startup - STEP_NS)
    run.step(STEP_NS)                                 # k = 2: silent for STARTUP exactly
    assert not holding()
    run.step(1)                                       # k = 3
    assert holding()
    run.step()
    assert holding()                                  # the held start state says "engaged": still released
    net.put(peer, me, _data(0, payload(tele, 0), session=SESSION + 1))
    run.step()                                        # k = 5: refused, no resume
    assert holding() and link.rejected["session"] == 1
    net.put(peer, me, _data(0, payload(tele, 1)))
    run.step()                                        # k = 6: valid
    assert not holding()
    run.step(TIMEOUT_NS)                              # k = 7: silent for the timeout exactly
    assert not holding()
    run.step(1)                                       # k = 8
    assert holding()
    events = [(e["kind"], e["step"], e.get("silent_s")) for e in link.events]
    assert events == [("hold", 3, (startup + 1) * 1e-9), ("resume", 6, None), ("hold", 8, (TIMEOUT_NS + 1) * 1e-9)]


#: How long a site's controller step takes (ns): its packet leaves that long after it read
#: the other's, so NTP's hold time (t3 - t2) is not 0.
COMPUTE = 100_000


def _exchange(tele, offset_ns, steps, *, lag_ns=0, channel=None, compensation="none"):
    """A master link and a slave link (the slave's clock ``offset_ns`` ahead), one step
    each per ms, each sending COMPUTE after it read; the slave's loop runs ``lag_ns``
    after the master's in true time. Each site's own arm moves (q = home + 1e-4 k on every
    joint) so the other's copy names the step it came from. The master's clock filter
    holds one exact sample of the handshake (connect's pings, a round trip of 2.4 ms,
    slower than the run's packets), the slave's is empty (listen's). Returns the values
    of each site after each before_step, and the two links."""
    clock = FakeClock()
    net = FakeNetwork(clock, D)
    shake = ClockFilter()
    t1 = clock.ns - 10 * STEP_NS
    shake.add(t1, t1 + 1_200_000 + offset_ns, t1 + 1_200_000 + offset_ns, t1 + 2_400_000)
    master, _ = _link(tele, "master", clock, net, 0, clock_filter=shake, reflection=1.0, compensation=compensation)
    slave, _ = _link(tele, "slave", clock, net, offset_ns, channel=channel)
    begin = clock.ns
    events = sorted((begin + k * STEP_NS + phase + after * COMPUTE, after, i, k)
                    for k in range(steps) for i, phase in ((0, 0), (1, lag_ns)) for after in (0, 1))
    rows = [{} for _ in range(steps)]
    state = {}
    for when, after, i, k in events:
        clock.advance_to(when)
        link, t = (master, slave)[i], k * DT
        if not after:
            q, v = tele.q_home + 1e-4 * k, np.zeros(tele.nv)
            link.before_step(k, t, q, v)
            state[i] = q, v
            rows[k][link.role] = {"held": q[link.other].copy(), **{key: np.copy(val) for key, val in link.values.items()}}
        else:
            link.after_step(k, t, *state[i], np.zeros(tele.nv))
    return rows, master, slave


@pytest.mark.parametrize("offset_ns", [OFFSET_NS, -OFFSET_NS])
def test_age_delay_and_offset_of_the_data_with_a_declared_clock_offset(tele, offset_ns):
    """Both loops at the same instants, each packet read at the other's next step: the
    ways are equal, so NTP's offset is exact (the slave's clock minus the master's at the
    master, its negative at the slave); the round trip is 2 steps less the two sites' hold
    (2 COMPUTE); the data each site holds left the other site one step less COMPUTE ago,
    which the link's age and one-way delay say exactly once the site has a clock sample
    (the master from the start, the slave after the master's second packet). The held
    state is the other arm's of the step before."""
    rows, master, slave = _exchange(tele, offset_ns, 40)
    age = (STEP_NS - COMPUTE) * 1e-9
    for k in range(2, 40):
        m, s = rows[k]["master"], rows[k]["slave"]
        assert m["link_offset"] == offset_ns * 1e-9 and s["link_offset"] == -offset_ns * 1e-9, k
        assert m["link_rtt"] == s["link_rtt"] == (2 * STEP_NS - 2 * COMPUTE) * 1e-9, k
        for site in (m, s):
            assert abs(site["link_age"] - age) < 1e-12 and abs(site["link_delay"] - age) < 1e-12, k
        assert np.array_equal(m["held"], tele.q_home[7:] + 1e-4 * (k - 1))
        assert np.array_equal(s["held"], tele.q_home[:7] + 1e-4 * (k - 1))
    assert abs(rows[1]["master"]["link_age"] - age) < 1e-12    # the handshake's sample: right from the start
    assert master.clock.samples == 1 + 38 and slave.clock.samples == 38
    assert master.received == slave.received == 39 and master.lost == slave.lost == 0
    assert sum(master.rejected.values()) == sum(slave.rejected.values()) == 0


def test_unequal_ways_bias_the_offset_by_half_their_difference(tele):
    """The slave's loop runs 0.4 ms after the master's: a master packet is read 0.3 ms after
    it left, a slave packet 0.5 ms after (at the master's next step), so the round trip is
    0.8 ms and NTP's offset errs by half the ways' difference, 0.1 ms: the master's estimate
    of the slave's clock is 0.1 ms short, and the slave's of the master's (the same two ways)
    is its negative."""
    rows, _, _ = _exchange(tele, OFFSET_NS, 30, lag_ns=400_000)
    for k in range(3, 30):
        m, s = rows[k]["master"], rows[k]["slave"]
        assert m["link_rtt"] == s["link_rtt"] == 800_000 * 1e-9
        assert m["link_offset"] == (OFFSET_NS - 100_000) * 1e-9 and s["link_offset"] == -(OFFSET_NS - 100_000) * 1e-9


def test_the_reference_stamp_makes_the_predictors_round_trip(tele):
    """The slave sends back the step time of the master data it held: with each packet read
    at the other's next step, the master's reflected force answers its own data of two
    steps before, which is the predictor's round trip."""
    rows, _, _ = _exchange(tele, OFFSET_NS, 20, compensation="predictor")
    for k in range(3, 20):
        assert rows[k]["master"]["round_trip"] == k * DT - (k - 2) * DT


def test_the_emulated_channel_delays_and_loses_only_valid_packets(tele):
    """An emulated channel at the slave (3 ms, 40 % loss): the valid packets go through it
    in the slave's step time, so what is held is a packet received three steps before or
    older (a loss holds the last); the link's lost count adds the channel's losses to
    the wire's."""
    channel = rt.Channel(delay=0.003, loss=0.4, seed=4)
    rows, _, slave = _exchange(tele, OFFSET_NS, 200, channel=channel)
    counts = channel.counts(MASTER_TO_SLAVE)
    assert counts.sent == slave.received == 199 and counts.lost > 40
    assert slave.values["link_lost"] == counts.lost + slave.lost
    ages = []
    for k in range(5, 200):
        held = rows[k]["slave"]["held"]
        j = int(round((held[0] - tele.q_home[0]) / 1e-4))        # the master's step it came from
        assert np.array_equal(held, tele.q_home[:7] + 1e-4 * j)
        assert j <= k - 1 - 3, k                                 # read at step j + 1, then 3 steps in the channel
        ages.append(k - j)
    assert min(ages) == 4 and max(ages) > 4
