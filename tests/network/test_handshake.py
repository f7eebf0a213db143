"""The handshake of two sites (redteleop.network.handshake) on an in-process fake network
with fake clocks (tests/network/fakes.py): the session derived from both nonces under the
key, the clock offset measured by the pings and the start instant agreed in both clocks
(with a declared non-zero offset, so its sign matters), resends after a loss, the refusal
of a master that differs, and the slave's side (listen) counting what it refuses."""

from __future__ import annotations

import json

import pytest

from redteleop.errors import HandshakeError
from redteleop.network import handshake as hs
from redteleop.network import packets as pk
from tests.network.fakes import OFFSET_NS, FakeClock, FakeNetwork

KEY = bytes(range(32))
MASTER, SLAVE, STRANGER = ("10.0.0.1", 47001), ("10.0.0.2", 47000), ("10.0.0.9", 5555)
#: One-way delay of the fake network (ns).
D = 1_000_000
#: What both sites declare (``differences`` reads these fields).
INFO = {"protocol": pk.VERSION, "robots": {"master": {"name": "panda", "sha256": "a"},
                                           "slave": {"name": "panda", "sha256": "a"}},
        "task": "position", "dt": 0.001, "parameters": {"gains": {"Ks": 60.0}}, "fingerprint": "f"}
LEAD_NS = int(hs.LEAD * 1e9)


def _kinds(net, src):
    return [pk.decode(data, len(data), KEY)[0].kind for _, s, _, data in net.sent if s == src]


def _slave(net, clock, offset_ns, info=INFO):
    """The slave's responder answering at the slave's address, on the slave's clock (as
    ``listen`` does with each authentic datagram)."""
    now = clock.site(offset_ns)
    responder = hs.Responder(KEY, info, now_ns=now)

    def handle(transport, data, sender):
        header, _ = pk.decode(data, len(data), KEY)
        if header is not None:
            reply = responder.handle(header, pk.payload(data, header), sender, now())
            if reply is not None:
                transport.send(reply, sender)

    net.transport(SLAVE, handle)
    return responder


def _connect(offset_ns=OFFSET_NS, out=D, back=D, drop=None, info=INFO, wait=10.0):
    clock = FakeClock()
    net = FakeNetwork(clock, D)
    net.set_delay(MASTER, SLAVE, out)
    net.set_delay(SLAVE, MASTER, back)
    net.drop = drop
    responder = _slave(net, clock, offset_ns, info)
    me = net.transport(MASTER)
    begin = clock.ns
    shake = hs.connect(me, KEY, INFO, SLAVE, wait, now_ns=clock.site(0))
    return shake, responder, net, begin


# -- the session ---------------------------------------------------------------------------

def test_session_id_depends_on_the_key_and_both_nonces():
    """A packet of another run must be refused: the session changes with either site's
    nonce (a restarted master, or a slave that answered another master) and with the key,
    and both sites derive the same number from the same nonces."""
    a, b, c = bytes(8), bytes([1] * 8), bytes([2] * 8)
    base = hs.session_id(KEY, a, b)
    assert hs.session_id(KEY, a, b) == base and 0 <= base < 2 ** 64
    assert hs.session_id(KEY, c, b) != base           # the master's nonce
    assert hs.session_id(KEY, a, c) != base           # the slave's nonce
    assert hs.session_id(bytes(32), a, b) != base     # the key
    assert len({hs.session_id(KEY, bytes([i] * 8), bytes([j] * 8)) for i in range(8) for j in range(8)}) == 64


def test_both_sites_agree_on_the_session_of_the_nonces_exchanged():
    shake, responder, _, _ = _connect()
    assert shake.nonce_m != shake.nonce_s
    assert shake.session == hs.session_id(KEY, shake.nonce_m, shake.nonce_s)
    assert responder.pending[MASTER] == (shake.nonce_m, shake.nonce_s, shake.session)
    assert responder.start_session == shake.session


# -- the clock and the start -------------------------------------------------------------

@pytest.mark.parametrize("offset_ns", [OFFSET_NS, -20_000_000, 0])
def test_start_is_one_instant_on_both_clocks(offset_ns):
    """The slave's clock ``offset_ns`` ahead of the master's, 1 ms each way: NTP's offset is
    exact when both ways take the same time, so the measured offset is the declared one,
    the round trip 2 ms, one sample per answer (WELCOME and each PONG); the master proposes
    LEAD after its last round trip, and the start the slave receives (its own clock) is
    that instant plus the offset: step 0 begins at one true instant at both sites."""
    shake, responder, net, begin = _connect(offset_ns)
    assert shake.clock.best_offset == offset_ns
    assert shake.clock.best_rtt == 2 * D
    assert shake.clock.samples == hs.PINGS + 1
    assert shake.start_ns == begin + (hs.PINGS + 1) * 2 * D + LEAD_NS
    assert responder.start_ns == shake.start_ns + offset_ns
    assert _kinds(net, MASTER) == [pk.HELLO] + [pk.PING] * hs.PINGS + [pk.START]
    assert _kinds(net, SLAVE) == [pk.WELCOME] + [pk.PONG] * hs.PINGS + [pk.STARTED]


def test_asymmetric_ways_err_by_half_their_difference():
    """0.4 ms out, 1.6 ms back: NTP takes the ways as equal, so the offset errs by half
    their difference (0.6 ms, RFC 5905), and the slave's step 0 comes that much before
    the master's in true time: within half the round trip, as the module promises."""
    out, back = 400_000, 1_600_000
    shake, responder, _, _ = _connect(OFFSET_NS, out, back)
    error = (back - out) // 2
    assert shake.clock.best_rtt == out + back
    assert shake.clock.best_offset == OFFSET_NS - error
    slave_start_true = responder.start_ns - OFFSET_NS
    assert shake.start_ns - slave_start_true == error <= shake.clock.best_rtt / 2


def test_lost_packets_are_resent_and_the_clock_stays_exact():
    """The first HELLO and the third PING lost: each is sent again after RESEND, the
    handshake completes, the lost round trip gives no sample, the offset is still exact."""
    lost = {"hello": 1, "ping": 3}
    seen = {"hello": 0, "ping": 0}

    def drop(src, dst, data):
        kind = {pk.HELLO: "hello", pk.PING: "ping"}.get(pk.decode(data, len(data), KEY)[0].kind)
        if kind is None:
            return False
        seen[kind] += 1
        return seen[kind] == lost[kind]

    shake, responder, net, _ = _connect(drop=drop)
    assert _kinds(net, MASTER).count(pk.HELLO) == 2 and _kinds(net, MASTER).count(pk.PING) == hs.PINGS + 1
    assert shake.clock.samples == hs.PINGS + 1 and shake.clock.best_offset == OFFSET_NS
    assert responder.start_ns == shake.start_ns + OFFSET_NS


def test_a_master_that_differs_is_refused_with_the_difference():
    with pytest.raises(HandshakeError, match=r"10\.0\.0\.2:47000 refused: dt: slave 0.002 s, master 0.001 s"):
        _connect(info={**INFO, "dt": 0.002})


def test_no_slave_gives_up_after_wait_seconds_of_its_clock():
    clock = FakeClock()
    net = FakeNetwork(clock, D)
    me = net.transport(MASTER)
    begin = clock.ns
    with pytest.raises(HandshakeError, match=r"no answer from the slave at 10\.0\.0\.2:47000 within 1 s"):
        hs.connect(me, KEY, INFO, SLAVE, 1.0, now_ns=clock.site(0))
    assert 1_000_000_000 <= clock.ns - begin <= 1_000_000_000 + int(hs.RESEND * 1e9)
    assert 2 <= _kinds(net, MASTER).count(pk.HELLO) <= 1.0 / hs.RESEND + 1   # resent every RESEND s, not flooded


# -- the slave's side ------------------------------------------------------------------------

def _master_script(net, clock, *, then="start", start_ns=123_456_789):
    """The test plays the master: HELLO now; on WELCOME, START (or a DATA packet: a master
    whose STARTED was lost has begun). Returns the WELCOMEs it received (header, body)."""
    got = []

    def handle(transport, data, sender):
        header, _ = pk.decode(data, len(data), KEY)
        if header is None or header.kind != pk.WELCOME:
            return
        got.append((header, json.loads(bytes(pk.payload(data, header)))))
        if then == "start":
            body = json.dumps({"start_ns": start_ns}).encode()
            transport.send(pk.encode(KEY, pk.START, header.session, 0, clock.ns, 0, 0, body), sender)
        else:
            transport.send(pk.encode(KEY, pk.DATA, header.session, 0, clock.ns, 0, 0, bytes(8)), sender)

    me = net.transport(MASTER, handle)
    hello = json.dumps({"info": INFO, "nonce": bytes([7] * 8).hex()}).encode()
    me.send(pk.encode(KEY, pk.HELLO, 99, 0, clock.ns, 0, 0, hello), SLAVE)
    return got


def test_listen_returns_the_proposed_start_and_counts_what_it_refused():
    """Garbage and a packet of another key reach the slave first: each is counted under
    its cause. The WELCOME echoes the HELLO's stamp (t1) and the slave's own clock at its
    arrival (t2, 37.5 ms ahead), NTP's timestamps; the START's instant is returned as is
    (it is already the slave's clock), with the session of both nonces."""
    clock = FakeClock()
    net = FakeNetwork(clock, D)
    net.put(STRANGER, SLAVE, b"garbage")
    net.put(STRANGER, SLAVE, bytes(40))
    net.put(STRANGER, SLAVE, pk.encode(bytes(32), pk.HELLO, 1, 0, 1, 0, 0, b"{}"))
    hello_at = clock.ns
    welcomes = _master_script(net, clock, start_ns=987_654_321)
    rejected: dict[str, int] = {}
    shake, responder = hs.listen(net.transport(SLAVE), KEY, INFO, 5.0, rejected, now_ns=clock.site(OFFSET_NS))
    assert rejected == {"short": 2, "tag": 1}
    (header, body), = welcomes
    assert header.echo_t1 == hello_at and header.echo_t2 == hello_at + D + OFFSET_NS
    assert body["nonce_m"] == bytes([7] * 8).hex()
    assert shake.start_ns == 987_654_321 and shake.peer == MASTER
    assert shake.session == header.session == hs.session_id(KEY, bytes([7] * 8), shake.nonce_s)


def test_listen_starts_at_a_data_packet_of_the_session():
    """The master began (the slave's STARTED was lost): its first DATA of the session
    starts the slave at that packet's arrival on the slave's clock."""
    clock = FakeClock()
    net = FakeNetwork(clock, D)
    sent_at = clock.ns
    _master_script(net, clock, then="data")
    shake, _ = hs.listen(net.transport(SLAVE), KEY, INFO, 5.0, now_ns=clock.site(OFFSET_NS))
    assert shake.start_ns == sent_at + 3 * D + OFFSET_NS      # HELLO, WELCOME, DATA: three ways
    assert shake.session == hs.session_id(KEY, bytes([7] * 8), shake.nonce_s)


def test_listen_refuses_a_master_that_differs():
    clock = FakeClock()
    net = FakeNetwork(clock, D)
    _master_script(net, clock)
    with pytest.raises(HandshakeError, match=r"refused the master at 10\.0\.0\.1:47001: dt: slave 0.002 s"):
        hs.listen(net.transport(SLAVE), KEY, {**INFO, "dt": 0.002}, 5.0, now_ns=clock.site(OFFSET_NS))
    refusal = [data for _, src, _, data in net.sent if src == SLAVE]
    assert len(refusal) == 1 and pk.decode(refusal[0], len(refusal[0]), KEY)[0].kind == pk.REFUSE
