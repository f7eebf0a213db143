"""The payloads of the two sites as declared layouts (redteleop.network.layouts): offsets
derived from the fields, pack / unpack / refs round trips for any arm and task, a payload
of another length refused (by the layout with one error, by a site as a "size" datagram
that reaches no torque), the bytes the same as the hand-counted payloads they replace
(each old formula written out here), and a handshake that refuses a peer whose layout
differs."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from redteleop.errors import HandshakeError, PacketError
from redteleop.network import handshake as hs
from redteleop.network import layouts
from redteleop.network import packets as pk
from redteleop.network.channel import MASTER_TO_SLAVE, SLAVE_TO_MASTER
from redteleop.network.clock import ClockFilter
from redteleop.network.layouts import MASTER_PACKET, MASTER_STATE, SLAVE_PACKET, SLAVE_STATE, PacketLayout
from redteleop.network.link import SiteLink
from tests.network.fakes import FakeClock, FakeNetwork

DT = 1e-3
KEY = bytes(range(32))
SESSION = 0x5E55_1011_0000_0002
MASTER, SLAVE = ("10.0.0.1", 47001), ("10.0.0.2", 47000)
#: (n, m) of arms and tasks the layouts must serve: a 1-joint arm, a position task, a pose task.
DIMS = [(1, 1), (3, 3), (7, 3), (7, 6), (12, 6)]


@pytest.fixture(scope="module")
def tele():
    return rt.Teleoperator("panda", "panda")


def _random(layout, n, m, rng):
    fmt = layout.at(n, m)
    return {name: (rng.standard_normal() if isinstance(where, int) else rng.standard_normal(fmt.sizes[name]))
            for name, where in fmt.slices.items()}


# -- the declaration -------------------------------------------------------------------------

def test_offsets_are_derived_from_the_fields_in_order():
    master, slave = MASTER_PACKET.at(7, 3), SLAVE_PACKET.at(6, 3)
    assert master.slices == {"q": slice(0, 7), "v": slice(7, 14), "E_in": 14, "clutch": 15, "t": 16}
    assert (master.size, master.nbytes) == (17, 136)
    assert slave.slices == {"q": slice(0, 6), "v": slice(6, 12), "E_in": 12, "f_e": slice(13, 16), "stamp": 16,
                            "t": 17}
    assert (slave.size, slave.nbytes) == (18, 144)
    assert slave.slice("stamp") == slice(16, 17) and slave.slice("f_e") == slice(13, 16)
    with pytest.raises(PacketError, match=r"no field 'clutch'; its fields are q, v, E_in, f_e, stamp, t"):
        slave.slice("clutch")


@pytest.mark.parametrize("n,m", DIMS)
def test_the_link_packets_are_the_channel_payloads_and_the_step_time(n, m):
    """One declaration: a link's packet is the TwoSites payload of the same site with the
    sender's step time after it, at the same offsets."""
    for state, packet in ((MASTER_STATE, MASTER_PACKET), (SLAVE_STATE, SLAVE_PACKET)):
        a, b = state.at(n, m), packet.at(n, m)
        assert b.slices == {**a.slices, "t": a.size} and b.size == a.size + 1
        assert packet.names == (*state.names, "t") and packet.version == state.version


def test_the_accessors_are_named_after_the_layout():
    assert MASTER_PACKET.Fields.__name__ == "MasterPacketFields"
    assert SLAVE_STATE.Fields._fields == ("q", "v", "E_in", "f_e", "stamp")


@pytest.mark.parametrize("fields,word", [
    ([], "no fields"),
    ([("q", "n"), ("q", "m")], "fields declared twice: q"),
    ([("q", "k")], "unknown name 'k'"),
    ([("q", "n +")], "field q"),
    ([("q", 0)], "an integer >= 1"),
    ([("q", 1.5)], "field q's size"),
    ([("q", ("n",))], "field q's size"),
    ([("_q", "n")], "identifier"),
    ([("q",)], r"a field is \(name, size\)"),
])
def test_a_bad_declaration_is_refused_at_once(fields, word):
    with pytest.raises(PacketError, match=word):
        PacketLayout("probe", fields)


def test_bad_names_versions_and_dimensions_are_refused():
    with pytest.raises(PacketError, match="identifier"):
        PacketLayout("two words", [("q", "n")])
    with pytest.raises(PacketError, match="version must be an integer >= 1"):
        PacketLayout("probe", [("q", "n")], version=0)
    with pytest.raises(PacketError, match="n must be an integer >= 1, got 0"):
        MASTER_PACKET.at(0, 3)
    with pytest.raises(PacketError, match="m must be an integer >= 1, got 2.0"):
        MASTER_PACKET.at(7, 2.0)
    with pytest.raises(PacketError, match="field q has size n - 2 = -1"):
        PacketLayout("probe", [("q", "n - 2")]).at(1, 1)


# -- pack, unpack, refs ----------------------------------------------------------------------

@pytest.mark.parametrize("layout", [MASTER_STATE, SLAVE_STATE, MASTER_PACKET, SLAVE_PACKET], ids=lambda x: x.name)
@pytest.mark.parametrize("n,m", DIMS)
def test_pack_then_unpack_gives_every_field_back(layout, n, m):
    rng = np.random.default_rng(1000 * n + m)
    fmt = layout.at(n, m)
    values = _random(layout, n, m, rng)
    vec = fmt.pack(**values)
    assert vec.shape == (fmt.size,) and vec.dtype == np.float64
    for got in (fmt.unpack(vec), fmt.unpack(vec.tobytes()), fmt.unpack(memoryview(bytearray(vec.tobytes())))):
        assert got._fields == layout.names
        for name, want in values.items():
            value = getattr(got, name)
            assert np.shape(value) == np.shape(want) and np.array_equal(value, want), name
    # refs write in place, and a scalar is a 1-value view
    out = fmt.zeros()
    refs = fmt.refs(out)
    for name, want in values.items():
        getattr(refs, name)[:] = want
    assert np.array_equal(out, vec)
    assert fmt.unpack(vec).q.base is vec        # views, not copies


@pytest.mark.parametrize("n,m", DIMS)
def test_the_bytes_are_those_of_the_hand_counted_payloads(n, m):
    """For random values, each layout's payload equals, byte for byte, the one the link and
    TwoSites built by hand before the layouts (the old expressions, written out)."""
    rng = np.random.default_rng(n * 31 + m)
    q, v, f = rng.standard_normal(n), rng.standard_normal(n), rng.standard_normal(m)
    E, clutch, stamp, t = rng.standard_normal(4)
    # the link (link.py, after_step): tx = zeros(2n + 3) or zeros(2n + m + 3)
    old = np.zeros(2 * n + 3)
    old[:n], old[n:2 * n], old[2 * n], old[2 * n + 1], old[-1] = q, v, E, clutch, t
    new = MASTER_PACKET.at(n, m).pack(q=q, v=v, E_in=E, clutch=clutch, t=t)
    assert new.tobytes() == old.tobytes()
    link = np.zeros(2 * n + m + 3)
    link[:n], link[n:2 * n], link[2 * n] = q, v, E
    link[2 * n + 1:2 * n + 1 + m], link[2 * n + 1 + m], link[-1] = f, stamp, t
    new = SLAVE_PACKET.at(n, m).pack(q=q, v=v, E_in=E, f_e=f, stamp=stamp, t=t)
    assert new.tobytes() == link.tobytes()
    # TwoSites (sites.py, step): concatenations
    old = np.concatenate([q, v, [E], [clutch]])
    assert MASTER_STATE.at(n, m).pack(q=q, v=v, E_in=E, clutch=clutch).tobytes() == old.tobytes()
    old = np.concatenate([q, v, [E], f, [stamp]])
    assert SLAVE_STATE.at(n, m).pack(q=q, v=v, E_in=E, f_e=f, stamp=stamp).tobytes() == old.tobytes()
    # and the old reads of a received payload are the fields
    got = SLAVE_PACKET.at(n, m).unpack(link.tobytes())
    assert (got.E_in, got.stamp, got.t) == (link[2 * n], link[2 * n + 1 + m], link[-1])
    assert np.array_equal(got.f_e, link[2 * n + 1:2 * n + 1 + m]) and np.array_equal(got.v, link[n:2 * n])
    assert np.array_equal(got.q, link[:n])


def test_a_payload_of_another_length_is_refused_with_one_error():
    fmt = MASTER_PACKET.at(7, 3)
    good = fmt.zeros()
    with pytest.raises(PacketError, match=r"master_packet \(n = 7, m = 3\): payload of 128 bytes, expected 136 "
                                          r"\(17 float64: q 7, v 7, E_in 1, clutch 1, t 1\)"):
        fmt.unpack(good.tobytes()[:-8])
    with pytest.raises(PacketError, match="payload of 137 bytes, expected 136"):
        fmt.unpack(good.tobytes() + b"\0")
    with pytest.raises(PacketError, match=r"expected 17 float64 values .*got float64 of shape \(18,\)"):
        fmt.unpack(np.zeros(18))
    with pytest.raises(PacketError, match="got float32"):
        fmt.unpack(good.astype(np.float32))
    with pytest.raises(PacketError, match="float64 vector or bytes, got list"):
        fmt.unpack(list(good))
    converted = fmt.pack(q=[1] * 7, v=np.ones(7, dtype=np.float32), E_in=2, clutch=np.float32(1.0), t=np.int64(3))
    assert np.array_equal(converted, np.r_[np.ones(14), 2.0, 1.0, 3.0]) and converted.dtype == np.float64
    with pytest.raises(PacketError, match=r"field q takes 7 values, got shape \(6,\)"):
        fmt.pack(q=np.zeros(6), v=np.zeros(7), E_in=0.0, clutch=1.0, t=0.0)
    with pytest.raises(PacketError, match=r"field clutch takes one number, got shape \(1,\)"):
        fmt.pack(q=np.zeros(7), v=np.zeros(7), E_in=0.0, clutch=[1.0], t=0.0)
    with pytest.raises(PacketError, match=r"missing fields \['t'\], unknown fields \['time'\]"):
        fmt.pack(q=np.zeros(7), v=np.zeros(7), E_in=0.0, clutch=1.0, time=0.0)


# -- the sites use them ----------------------------------------------------------------------

def _site(tele, role, clock, net, reflection=0.0):
    ctrl = rt.RedundantTeleopController(tele, DT, reflection=reflection, backend="numpy")
    ctrl.reset(tele.q_home, np.zeros(tele.nv), 0.0)
    ctrl.step(0.0, tele.q_home, np.zeros(tele.nv))    # the slave's packet carries its f_hat
    me, peer = (MASTER, SLAVE) if role == "master" else (SLAVE, MASTER)
    shake = hs.Handshake(SESSION, peer, ClockFilter(), clock.ns, b"m" * 8, b"s" * 8)
    link = SiteLink(role, ctrl, KEY, net.transport(me), shake, timeout=0.05, compensation="none",
                    now_ns=clock.site(0))
    link.prepare(tele.q_home, np.zeros(tele.nv), 0.0)
    return link, ctrl


@pytest.mark.parametrize("role", ["master", "slave"])
def test_a_site_sends_the_bytes_of_the_hand_counted_packet(tele, role):
    clock = FakeClock()
    net = FakeNetwork(clock)
    link, ctrl = _site(tele, role, clock, net)
    rng = np.random.default_rng(7)
    for k in range(1, 4):
        q = tele.q_home + 0.1 * rng.standard_normal(tele.nv)
        v, tau = rng.standard_normal(tele.nv), rng.standard_normal(tele.nv)
        link.reference_stamp = 0.25 * k
        link.after_step(k, k * DT, q, v, tau)
        header, cause = pk.decode(net.sent[-1][3], len(net.sent[-1][3]), KEY)
        assert cause == "" and header.seq == k - 1
        n, m, own = len(q[link.own]), tele.m, link.own
        if role == "master":   # link.py before the layouts: tx = zeros(2n + 3)
            old = np.zeros(2 * n + 3)
            old[2 * n + 1] = 1.0 if ctrl.engaged else 0.0
        else:                  # tx = zeros(2n + m + 3)
            old = np.zeros(2 * n + m + 3)
            old[2 * n + 1:2 * n + 1 + m] = np.asarray(ctrl.signals()["f_hat"])[m:]
            old[2 * n + 1 + m] = link.reference_stamp
        old[:n], old[n:2 * n], old[2 * n], old[-1] = q[own], v[own], link.E[0], k * DT
        assert bytes(pk.payload(net.sent[-1][3], header)) == old.tobytes()


def test_a_short_payload_is_counted_and_reaches_no_torque(tele):
    """Two slaves receive the same valid master packet; one also a packet one value short
    (authentic: the right key, session and the next seq). It is counted under "size", the
    seq it carried is not used up, and both slaves' next torques are the same, bit for bit."""
    fmt = MASTER_PACKET.at(tele.n[0], tele.m)
    n = tele.n[0]
    good = fmt.pack(q=tele.q_home[:n] + 0.05, v=np.full(n, 0.01), E_in=0.0, clutch=1.0, t=DT)
    short = fmt.pack(q=tele.q_home[:n] - 0.2, v=np.full(n, -0.3), E_in=0.0, clutch=0.0, t=DT)[:-1]
    taus, links = [], []
    for extra in ([], [short]):
        clock = FakeClock()
        net = FakeNetwork(clock, 1000)
        link, ctrl = _site(tele, "slave", clock, net)
        for seq, payload in enumerate([good, *extra]):
            net.put(MASTER, SLAVE, pk.encode(KEY, pk.DATA, SESSION, seq, 1, 0, 0, payload.tobytes()))
        clock.advance(1_000_000)
        q, v = tele.q_home.copy(), np.zeros(tele.nv)
        link.before_step(1, DT, q, v)
        assert np.array_equal(q[link.other], good[:n]) and np.array_equal(v[link.other], good[n:2 * n])
        taus.append(np.array(ctrl.step(DT, q, v)))
        links.append(link)
    assert links[0].rejected["size"] == 0 and links[1].rejected["size"] == 1
    assert sum(links[1].rejected.values()) == 1 and links[1].last_seq == 0 and links[1].received == 1
    assert links[1].ctrl.engaged
    assert np.array_equal(taus[0], taus[1])


def test_two_sites_send_their_declared_payloads(tele):
    """TwoSites' channel carries, byte for byte, the concatenations it built by hand."""
    ts = rt.TwoSites.paper(tele, DT, backend="numpy")
    sent: list[tuple[int, np.ndarray]] = []
    send = ts.channel.send
    ts.channel.send = lambda direction, t, payload: sent.append((direction, np.array(payload))) or send(
        direction, t, payload)
    rng = np.random.default_rng(3)
    ts.reset(tele.q_home, np.zeros(tele.nv), 0.0)
    s1, s2, m = *tele.slices, tele.m
    for k in range(3):
        t = k * DT
        q = tele.q_home + 0.05 * rng.standard_normal(tele.nv)
        v = 0.1 * rng.standard_normal(tele.nv)
        E_in = ts._E_in.copy()
        sent.clear()
        ts.step(t, q, v)
        f_e = np.asarray(ts.sites[1].signals()["f_hat"])[m:]
        assert [d for d, _ in sent] == [MASTER_TO_SLAVE, SLAVE_TO_MASTER]
        assert sent[0][1].tobytes() == np.concatenate([q[s1], v[s1], [E_in[0]], [1.0]]).tobytes()
        assert sent[1][1].tobytes() == np.concatenate([q[s2], v[s2], [E_in[1]], f_e, [t]]).tobytes()


# -- the handshake covers them ---------------------------------------------------------------

@pytest.fixture(scope="module")
def info(tele):
    ctrl = rt.RedundantTeleopController(tele, DT, backend="numpy")
    return hs.site_info(ctrl, tele.q_home)


def _info_with(monkeypatch, tele, name, layout):
    with monkeypatch.context() as patch:
        patch.setattr(layouts, name, layout)
        return hs.site_info(rt.RedundantTeleopController(tele, DT, backend="numpy"), tele.q_home)


def test_the_fingerprint_covers_the_layouts(tele, info, monkeypatch):
    n1, n2 = tele.n
    assert info["packets"] == layouts.describe(n1, n2, tele.m)
    assert info["packets"]["master"] == {"name": "master_packet", "version": 1,
                                         "fields": [["q", n1], ["v", n1], ["E_in", 1], ["clutch", 1], ["t", 1]]}
    assert _info_with(monkeypatch, tele, "SLAVE_PACKET", SLAVE_PACKET)["fingerprint"] == info["fingerprint"]
    others = {"a version": SLAVE_STATE.extended("slave_packet", [("t", ())], version=2),
              "a field's name": SLAVE_STATE.extended("slave_packet", [("time", ())]),
              "the order": PacketLayout("slave_packet", [("v", "n"), ("q", "n"), ("E_in", ()), ("f_e", "m"),
                                                         ("stamp", ()), ("t", ())]),
              "a field more": SLAVE_PACKET.extended("slave_packet", [("spare", ())])}
    for what, layout in others.items():
        other = _info_with(monkeypatch, tele, "SLAVE_PACKET", layout)
        assert other["fingerprint"] != info["fingerprint"], what
        diff = hs.differences(info, other, "slave", "master")
        assert len(diff) == 1 and diff[0].startswith("slave packet: slave slave_packet v1 (q 7, v 7, E_in 1, "), what
    assert hs.differences(info, dict(info), "slave", "master") == []
    old = {k: v for k, v in info.items() if k != "packets"}   # a peer that declares no packets
    assert hs.differences(info, old, "slave", "master")[0].startswith("master packet: slave master_packet v1")
    assert hs.differences(info, old, "slave", "master")[1].endswith(", master none")


def test_peers_whose_layouts_differ_refuse_each_other(tele, info, monkeypatch):
    """The existing mismatch path: the slave refuses the HELLO, naming the payload, and the
    master's connect raises that line."""
    theirs = _info_with(monkeypatch, tele, "MASTER_PACKET", MASTER_STATE.extended("master_packet", [("t", ())],
                                                                                  version=2))
    clock = FakeClock()
    net = FakeNetwork(clock)
    responder = hs.Responder(KEY, info, now_ns=clock.site(0))

    def handle(transport, data, sender):
        header, _ = pk.decode(data, len(data), KEY)
        if header is not None:
            reply = responder.handle(header, pk.payload(data, header), sender, clock.ns)
            if reply is not None:
                transport.send(reply, sender)

    net.transport(SLAVE, handle)
    with pytest.raises(HandshakeError, match=r"10\.0\.0\.2:47000 refused: master packet: slave master_packet v1 "
                                             r"\(q 7, v 7, E_in 1, clutch 1, t 1\), master master_packet v2"):
        hs.connect(net.transport(MASTER), KEY, theirs, SLAVE, 5.0, now_ns=clock.site(0))
    assert responder.refused.startswith("master packet:")
