"""The wire of two sites on a real network, without a network: the packet codec (a fuzz
test of the decoder with hypothesis), the key file, the NTP clock filter and the
handshake's comparison. The two processes on localhost are tests/network/test_two_process.py."""

from __future__ import annotations

import os
import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from redteleop.errors import KeyFileError
from redteleop.network import packets as pk
from redteleop.network.clock import ClockFilter
from redteleop.network.handshake import differences
from redteleop.network.keys import keygen, load_key

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def _data(seq=7):
    return pk.encode(KEY, pk.DATA, 0x1234, seq, 111, 222, 333, memoryview(np.arange(5.0)).cast("B"))


def test_round_trip():
    raw = _data()
    header, cause = pk.decode(raw, len(raw), KEY)
    assert cause == "" and header == pk.Header(pk.DATA, 40, 0x1234, 7, 111, 222, 333)
    assert np.array_equal(np.frombuffer(pk.payload(raw, header), dtype=np.float64), np.arange(5.0))


def test_each_fault_has_its_cause():
    """Each check refuses what it is for, in the documented order."""
    raw = bytearray(_data())
    assert pk.decode(raw, len(raw), OTHER) == (None, "tag")              # another key
    flipped = bytearray(raw)
    flipped[pk.HEADER.size + 3] ^= 1                                      # a payload bit
    assert pk.decode(flipped, len(flipped), KEY) == (None, "tag")
    assert pk.decode(raw, len(raw) - 1, KEY) == (None, "length")         # truncated
    assert pk.decode(raw, 20, KEY) == (None, "short")
    assert pk.decode(b"XXXX" + raw[4:], len(raw), KEY) == (None, "magic")
    assert pk.decode(raw[:4] + bytes([pk.VERSION + 1]) + raw[5:], len(raw), KEY) == (None, "version")
    assert pk.decode(raw[:5] + bytes([99]) + raw[6:], len(raw), KEY) == (None, "kind")
    longer = raw + b"\0"
    assert pk.decode(longer, len(longer), KEY) == (None, "length")
    # a length field that points past the datagram reads nothing beyond it
    lying = raw[:6] + struct.pack("<H", 65535) + raw[8:]
    assert pk.decode(lying, len(lying), KEY) == (None, "length")


@settings(max_examples=1000, deadline=None)
@given(st.binary(max_size=pk.MAX_PACKET + 64))
def test_decoder_never_raises_on_garbage(blob):
    header, cause = pk.decode(blob, len(blob), KEY)
    assert header is None and cause in pk.CAUSES


@settings(max_examples=500, deadline=None)
@given(st.integers(0, 120), st.integers(0, 255), st.integers(0, 7))
def test_decoder_refuses_every_mutation(position, value, cut):
    """Any one byte changed, or any truncation, of an authentic packet is refused: a
    forged packet needs the key."""
    raw = bytearray(_data())
    position %= len(raw)
    if raw[position] == value:
        value ^= 0xFF
    raw[position] = value
    header, cause = pk.decode(raw, len(raw) - cut, KEY)
    assert header is None and cause in pk.CAUSES


def test_keygen_and_permissions(tmp_path):
    path = keygen(tmp_path / "site.key")
    assert oct(os.stat(path).st_mode & 0o777) == "0o600"
    key = load_key(path)
    assert len(key) == 32 and load_key(path) == key
    assert load_key(keygen(tmp_path / "other.key")) != key     # random
    with pytest.raises(KeyFileError, match="exists"):
        keygen(path)
    os.chmod(path, 0o644)
    with pytest.raises(KeyFileError, match=r"permissions 0644.*chmod 600"):
        load_key(path)
    os.chmod(path, 0o640)
    with pytest.raises(KeyFileError, match="permissions 0640"):
        load_key(path)
    keygen(path, force=True)   # replaced, and 0600 again
    assert oct(os.stat(path).st_mode & 0o777) == "0o600" and load_key(path) != key
    bad = tmp_path / "bad.key"
    bad.write_text("not hex")
    os.chmod(bad, 0o600)
    with pytest.raises(KeyFileError, match="hexadecimal"):
        load_key(bad)
    with pytest.raises(KeyFileError, match="keygen"):
        load_key(tmp_path / "missing.key")


def test_clock_filter_ntp():
    """The other clock 5 ms ahead, 100 us out and 300 us back: the offset is exact up to
    half the asymmetry, and the least round trip wins over a queued sample."""
    f = ClockFilter()
    off, out, back = 5_000_000, 100_000, 300_000
    t1 = 10_000_000
    t2 = t1 + out + off
    t3 = t2 + 50_000
    t4 = t3 - off + back
    assert f.add(t1, t2, t3, t4)
    assert f.best_rtt == out + back
    assert f.best_offset == off - (back - out) / 2
    # a queued sample (1 ms more on the way back) does not move the estimate
    assert f.add(t1 + 10**6, t2 + 10**6, t3 + 10**6, t4 + 2 * 10**6)
    assert f.best_rtt == out + back and abs(f.best_offset - off) == (back - out) / 2
    assert not f.add(t1, t2, t3, t1)   # a negative round trip is impossible: ignored
    # NTP takes the two ways as equal: the one-way delay is half the round trip
    assert f.one_way(t3, t4) == (out + back) / 2


def test_handshake_names_what_differs():
    base = {"protocol": 1, "robots": {"master": {"name": "panda", "sha256": "a"},
                                      "slave": {"name": "panda", "sha256": "b"}},
            "task": "position", "dt": 0.001, "parameters": {"gains": {"Ks": 60.0}}, "fingerprint": "f"}
    other = {**base, "dt": 0.002}
    assert differences(base, other, "slave", "master") == ["dt: slave 0.001 s, master 0.002 s"]
    other = {**base, "robots": {**base["robots"], "slave": {"name": "xarm7", "sha256": "c"}}}
    assert differences(base, other, "slave", "master") == ["slave robot: slave panda, master xarm7"]
    other = {**base, "parameters": {"gains": {"Ks": 80.0}}, "fingerprint": "g"}
    assert differences(base, other, "slave", "master") == ["parameters: gains.Ks (slave 60.0, master 80.0)"]
    assert differences(base, {**base, "protocol": 2}, "slave", "master")[0].startswith("protocol version")
    assert differences(base, dict(base), "slave", "master") == []
