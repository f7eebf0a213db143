"""The wire format of two sites on a real network: authenticated datagrams.

Every packet is one datagram::

    header (48 bytes, little-endian)      payload (length bytes)     tag (32 bytes)
    magic "RTLP", version, kind, length,  floats (DATA) or JSON      HMAC-SHA256 under the
    session, seq, t_tx, echo_t1, echo_t2  (handshake)                shared key of
                                                                     header + payload

- ``session`` names the run the packet belongs to (the handshake derives it from a nonce
  of each site): a packet of another run, or of a master that was restarted, is refused;
- ``seq`` grows by one per packet and direction: a packet whose seq is not above the last
  accepted one is a replay (or arrived out of order) and is refused; a gap is a loss;
- ``t_tx`` the sender's clock (ns, ``time.perf_counter_ns``) when it sent the packet,
  ``echo_t1`` the t_tx of the last packet it received from the other site and
  ``echo_t2`` its own clock when that packet arrived: the four timestamps of NTP
  (RFC 5905 section 8), so every packet measures the round trip and the clock offset.

:func:`decode` checks a datagram in the order of cost (size, magic, version, kind,
length, then the tag with ``hmac.compare_digest``) and returns the reason of the first
check that fails; it reads nothing past the datagram's length and never raises, whatever
the bytes. What a tag cannot tell (the run, replay, the sender's address, a payload of the
wrong size or non-finite values) the receiving site checks (``redteleop.network.link``).
"""

from __future__ import annotations

import hashlib
import hmac
import struct
from typing import NamedTuple

MAGIC = b"RTLP"
#: The wire protocol's version; the handshake also refuses a peer of another version.
VERSION = 1
HEADER = struct.Struct("<4sBBHQQqqq")
TAG_SIZE = hashlib.sha256().digest_size
#: The largest payload (bytes): a handshake's JSON (both sites' declared parameters).
MAX_PAYLOAD = 8192
MAX_PACKET = HEADER.size + MAX_PAYLOAD + TAG_SIZE

#: Packet kinds.
HELLO, WELCOME, REFUSE, PING, PONG, START, STARTED, DATA = 1, 2, 3, 4, 5, 6, 7, 8
KINDS = {HELLO: "hello", WELCOME: "welcome", REFUSE: "refuse", PING: "ping", PONG: "pong", START: "start",
         STARTED: "started", DATA: "data"}

#: Why a datagram was refused, in the order a site checks (counted per cause).
CAUSES = ("short", "magic", "version", "kind", "length", "tag", "address", "session", "replay", "size",
          "nonfinite", "unexpected")


class Header(NamedTuple):
    kind: int
    length: int
    session: int
    seq: int
    t_tx: int
    echo_t1: int
    echo_t2: int


def tag(key: bytes, data: memoryview | bytes) -> bytes:
    """The HMAC-SHA256 of ``data`` under ``key``."""
    return hmac.digest(key, data, "sha256")


def encode_into(buf: bytearray, key: bytes, kind: int, session: int, seq: int, t_tx: int, echo_t1: int,
                echo_t2: int, payload: memoryview | bytes = b"") -> int:
    """Write a packet into ``buf`` (at least :data:`MAX_PACKET` bytes); returns its size."""
    n = len(payload)
    if n > MAX_PAYLOAD:
        raise ValueError(f"payload of {n} bytes exceeds {MAX_PAYLOAD}")
    HEADER.pack_into(buf, 0, MAGIC, VERSION, kind, n, session, seq, t_tx, echo_t1, echo_t2)
    end = HEADER.size + n
    buf[HEADER.size:end] = payload
    view = memoryview(buf)
    view[end:end + TAG_SIZE] = tag(key, view[:end])
    return end + TAG_SIZE


def encode(key: bytes, kind: int, session: int, seq: int, t_tx: int, echo_t1: int = 0, echo_t2: int = 0,
           payload: memoryview | bytes = b"") -> bytes:
    """A packet as bytes (:func:`encode_into`)."""
    buf = bytearray(HEADER.size + len(payload) + TAG_SIZE)
    n = encode_into(buf, key, kind, session, seq, t_tx, echo_t1, echo_t2, payload)
    return bytes(buf[:n])


def decode(data: memoryview | bytes | bytearray, nbytes: int, key: bytes) -> tuple[Header | None, str]:
    """(header, "") for an authentic packet in the first ``nbytes`` of ``data``, else
    (None, cause) with cause one of :data:`CAUSES` (module docstring). Never raises."""
    try:
        if nbytes < HEADER.size + TAG_SIZE or nbytes > len(data):
            return None, "short"
        view = memoryview(data)[:nbytes]
        magic, version, kind, length, session, seq, t_tx, e1, e2 = HEADER.unpack_from(view, 0)
        if magic != MAGIC:
            return None, "magic"
        if version != VERSION:
            return None, "version"
        if kind not in KINDS:
            return None, "kind"
        end = HEADER.size + length
        if end + TAG_SIZE != nbytes:
            return None, "length"
        if not hmac.compare_digest(tag(key, view[:end]), view[end:nbytes]):
            return None, "tag"
        return Header(kind, length, session, seq, t_tx, e1, e2), ""
    except Exception:   # a bound the checks above missed: refused, never raised
        return None, "short"


def payload(data: memoryview | bytes | bytearray, header: Header) -> memoryview:
    """The payload bytes of a decoded packet."""
    return memoryview(data)[HEADER.size:HEADER.size + header.length]
