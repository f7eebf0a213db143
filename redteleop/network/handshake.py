"""The handshake of two sites before any torque: do they run the same teleoperator, and
where is the other site's clock.

The master sends HELLO (its :func:`site_info` and a nonce) until the slave answers. The
slave compares the two descriptions (:func:`differences`): protocol version, robots (names
and the robot files' contents), task, dt, the layouts of both sites' data packets
(``redteleop.network.layouts``: field names, sizes, version) and every declared parameter
(``Gains``, ``Teleop``, ``SafetyLimits``, the start configuration and the scenario's
sub-task and assist tables), and answers REFUSE naming what differs (both sites then stop
with that line) or WELCOME with its own nonce. The run's session number is derived from the two
nonces under the key, so a packet of another run is refused. The master then measures the
clock with :data:`PINGS` round trips (``redteleop.network.clock``) and proposes a start
instant :data:`LEAD` s ahead (START, in the slave's clock); the slave confirms (STARTED),
so both loops' step k begins at the same instant, give or take the offset's error
(half the least round trip).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import secrets
import time
from typing import Any, Callable, NamedTuple

import numpy as np

from ..errors import HandshakeError, HandshakeTimeout
from . import layouts
from . import packets as pk
from .clock import ClockFilter
from .transport import Address, Transport

#: Clock round trips of the handshake.
PINGS = 16
#: How far ahead (s) the master proposes the start of both loops.
LEAD = 1.0
#: How often (s) a site repeats an unanswered handshake packet.
RESEND = 0.2


def _clocks(now_ns: Callable[[], int] | None) -> tuple[Callable[[], int], Callable[[], float]]:
    """(the ns clock of the packets' stamps, the s clock of the deadlines): perf_counter_ns
    and monotonic, or both read from ``now_ns`` (a test's fake clock)."""
    if now_ns is None:
        return time.perf_counter_ns, time.monotonic
    return now_ns, lambda: now_ns() * 1e-9


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def site_info(controller: Any, q0: np.ndarray, extra: dict | None = None) -> dict[str, Any]:
    """What the two sites must agree on, JSON-safe: the protocol, the robots (names, robot
    files' SHA-256), the task, dt, the data packets' layouts at these arms
    (:func:`redteleop.network.layouts.describe`), and the declared parameters of the
    controller's model (``to_dict()``), the start configuration ``q0`` and ``extra``
    (scenario tables). The fingerprint covers all but the protocol."""
    model = controller.model
    tele = model.tele
    params = {"gains": model.gains.to_dict(), "teleop": model.teleop.to_dict(),
              "limits": model.limits.to_dict() if model.limits is not None else None,
              "initial": [float(x) for x in np.asarray(q0, dtype=float)]}
    params.update(extra or {})
    robots = {role: {"name": arm.spec.name, "sha256": _digest(arm.spec.file.read_text())}
              for role, arm in zip(("master", "slave"), tele.arms)}
    packets = layouts.describe(tele.n[0], tele.n[1], tele.m)
    info = {"protocol": pk.VERSION, "robots": robots, "task": tele.task, "dt": float(model.dt), "packets": packets,
            "parameters": params}
    info["fingerprint"] = _digest(json.dumps({"robots": robots, "task": tele.task, "dt": info["dt"],
                                              "packets": packets, "parameters": params}, sort_keys=True))
    return info


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: d}


def differences(mine: dict, theirs: dict, me: str, them: str) -> list[str]:
    """What differs between two :func:`site_info` descriptions, one phrase each."""
    out: list[str] = []
    if mine.get("protocol") != theirs.get("protocol"):
        return [f"protocol version: {me} {mine.get('protocol')}, {them} {theirs.get('protocol')}"]
    for role in ("master", "slave"):
        a, b = mine["robots"][role], theirs.get("robots", {}).get(role, {})
        if a.get("name") != b.get("name"):
            out.append(f"{role} robot: {me} {a.get('name')}, {them} {b.get('name')}")
        elif a.get("sha256") != b.get("sha256"):
            out.append(f"{role} robot file ({a.get('name')}): its contents differ")
    if mine.get("task") != theirs.get("task"):
        out.append(f"task: {me} {mine.get('task')}, {them} {theirs.get('task')}")
    if mine.get("dt") != theirs.get("dt"):
        out.append(f"dt: {me} {mine.get('dt'):g} s, {them} {theirs.get('dt')} s")
    if not out:   # other robots or another task make other packets: that difference says it
        out.extend(layouts.differences(mine.get("packets"), theirs.get("packets"), me, them))
    if not out and mine.get("fingerprint") != theirs.get("fingerprint"):
        a, b = _flat(mine.get("parameters", {})), _flat(theirs.get("parameters", {}))
        keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        shown = ", ".join(f"{k} ({me} {a.get(k)}, {them} {b.get(k)})" for k in keys[:4])
        more = f" and {len(keys) - 4} more" if len(keys) > 4 else ""
        out.append(f"parameters: {shown}{more}" if keys else "parameter fingerprint")
    return out


def session_id(key: bytes, nonce_m: bytes, nonce_s: bytes) -> int:
    """The run's session number (64 bits) from the two nonces, under the key."""
    return int.from_bytes(hmac.digest(key, b"session" + nonce_m + nonce_s, "sha256")[:8], "little")


def _json(data: Any) -> bytes:
    return json.dumps(data, separators=(",", ":")).encode()


def _read_json(view: memoryview) -> Any:
    try:
        return json.loads(bytes(view).decode())
    except (UnicodeDecodeError, ValueError):
        return None


class Handshake(NamedTuple):
    """What a handshake agreed: the session, the peer's address, the clock filter (with
    the handshake's samples), the local perf_counter_ns of step 0, and the nonces."""

    session: int
    peer: Address
    clock: ClockFilter
    start_ns: int
    nonce_m: bytes
    nonce_s: bytes


class Responder:
    """The slave's side of the handshake, also answered during the run (a restarted
    master): :meth:`handle` takes every authentic handshake packet and returns the reply
    to send (or None). ``now_ns``: the clock of its stamps (default perf_counter_ns)."""

    def __init__(self, key: bytes, info: dict, *, now_ns: Callable[[], int] | None = None) -> None:
        self.key, self.info = key, info
        self.now_ns = _clocks(now_ns)[0]
        self.pending: dict[Any, tuple[bytes, bytes, int]] = {}   # address -> (nonce_m, nonce_s, session)
        self.refused: str = ""
        self.start_ns: int | None = None
        self.start_session: int | None = None

    def handle(self, header: pk.Header, body: memoryview, address: Address, now: int) -> bytes | None:
        key = self.key
        if header.kind == pk.HELLO:
            hello = _read_json(body)
            if not isinstance(hello, dict) or not isinstance(hello.get("info"), dict):
                return None
            try:
                nonce_m = bytes.fromhex(str(hello.get("nonce", "")))
            except ValueError:
                return None
            diff = differences(self.info, hello["info"], "slave", "master")
            if diff:
                self.refused = "; ".join(diff)
                return pk.encode(key, pk.REFUSE, header.session, 0, now, header.t_tx, now,
                                 _json({"message": self.refused}))
            old = self.pending.get(address)
            nonce_s = old[1] if old is not None and old[0] == nonce_m else secrets.token_bytes(8)
            session = session_id(key, nonce_m, nonce_s)
            self.pending[address] = (nonce_m, nonce_s, session)
            return pk.encode(key, pk.WELCOME, session, 0, self.now_ns(), header.t_tx, now,
                             _json({"nonce_m": nonce_m.hex(), "nonce_s": nonce_s.hex()}))
        known = self.pending.get(address)
        if known is None or header.session != known[2]:
            return None
        if header.kind == pk.PING:
            return pk.encode(key, pk.PONG, header.session, 0, self.now_ns(), header.t_tx, now)
        if header.kind == pk.START:
            start = _read_json(body)
            if isinstance(start, dict) and isinstance(start.get("start_ns"), int):
                self.start_ns, self.start_session = int(start["start_ns"]), header.session
            return pk.encode(key, pk.STARTED, header.session, 0, self.now_ns(), header.t_tx, now)
        return None


def listen(transport: Transport, key: bytes, info: dict, wait: float | None,
           rejected: dict[str, int] | None = None, *,
           now_ns: Callable[[], int] | None = None) -> tuple[Handshake, Responder]:
    """The slave's blocking handshake: wait (at most ``wait`` s; None: forever) for a
    master, answer it, return once it has proposed the start. A master that differs is
    refused and the error raised here names what differs. ``now_ns``: the site's clock
    (default perf_counter_ns, and monotonic for the wait)."""
    buf = bytearray(pk.MAX_PACKET + 1)
    clock_ns, monotonic = _clocks(now_ns)
    responder = Responder(key, info, now_ns=clock_ns)
    deadline = None if wait is None else monotonic() + wait
    rejected = {} if rejected is None else rejected
    while True:
        left = 0.5 if deadline is None else deadline - monotonic()
        if left <= 0:
            raise HandshakeTimeout(f"no master within {wait:g} s")
        if not transport.wait(min(left, 0.5)):
            continue
        got = transport.receive_into(buf)
        if got is None:
            continue
        n, address = got
        now = clock_ns()
        header, cause = pk.decode(buf, n, key)
        if header is None:
            rejected[cause] = rejected.get(cause, 0) + 1
            continue
        if header.kind == pk.DATA:   # the master started (our STARTED was lost): start now
            known = responder.pending.get(address)
            if known is not None and header.session == known[2]:
                return (Handshake(known[2], address, ClockFilter(), now, known[0], known[1]), responder)
            continue
        reply = responder.handle(header, pk.payload(buf, header), address, now)
        if reply is not None:
            transport.send(reply, address)
        if responder.refused:
            raise HandshakeError(f"refused the master at {address[0]}:{address[1]}: {responder.refused}")
        if responder.start_ns is not None:
            nonce_m, nonce_s, session = responder.pending[address]
            return Handshake(session, address, ClockFilter(), responder.start_ns, nonce_m, nonce_s), responder


def connect(transport: Transport, key: bytes, info: dict, peer: Address, wait: float,
            pings: int = PINGS, lead: float = LEAD, *, now_ns: Callable[[], int] | None = None) -> Handshake:
    """The master's blocking handshake with the slave at ``peer`` (module docstring).
    ``now_ns``: the site's clock (default perf_counter_ns, and monotonic for the wait)."""
    buf = bytearray(pk.MAX_PACKET + 1)
    clock_ns, monotonic = _clocks(now_ns)
    nonce_m = secrets.token_bytes(8)
    hello_session = int.from_bytes(nonce_m, "little")
    hello = _json({"info": info, "nonce": nonce_m.hex()})
    clock = ClockFilter()
    deadline = monotonic() + wait

    def exchange(make, accept) -> Any:
        sent = -1.0
        while True:
            now_s = monotonic()
            if now_s > deadline:
                raise HandshakeTimeout(f"no answer from the slave at {peer[0]}:{peer[1]} within {wait:g} s")
            if now_s - sent >= RESEND:
                transport.send(make(), peer)
                sent = now_s
            if not transport.wait(min(RESEND, deadline - now_s)):
                continue
            got = transport.receive_into(buf)
            if got is None:
                continue
            n, address = got
            t4 = clock_ns()
            header, _ = pk.decode(buf, n, key)
            if header is None or address != peer:
                continue
            result = accept(header, pk.payload(buf, header), t4)
            if result is not None:
                return result

    def on_welcome(header, body, t4):
        if header.kind == pk.REFUSE:
            message = _read_json(body)
            text = message.get("message") if isinstance(message, dict) else None
            raise HandshakeError(f"the slave at {peer[0]}:{peer[1]} refused: {text or 'no reason given'}")
        if header.kind != pk.WELCOME:
            return None
        welcome = _read_json(body)
        if not isinstance(welcome, dict) or welcome.get("nonce_m") != nonce_m.hex():
            return None
        try:
            nonce_s = bytes.fromhex(str(welcome.get("nonce_s")))
        except ValueError:
            return None
        if header.session != session_id(key, nonce_m, nonce_s):
            return None
        clock.add(header.echo_t1, header.echo_t2, header.t_tx, t4)
        return nonce_s

    nonce_s = exchange(lambda: pk.encode(key, pk.HELLO, hello_session, 0, clock_ns(), 0, 0, hello),
                       on_welcome)
    session = session_id(key, nonce_m, nonce_s)

    def on_pong(header, body, t4):
        if header.kind == pk.PONG and header.session == session:
            return clock.add(header.echo_t1, header.echo_t2, header.t_tx, t4) or None
        return None

    for _ in range(pings):
        exchange(lambda: pk.encode(key, pk.PING, session, 0, clock_ns()), on_pong)
    start_ns = clock_ns() + int(lead * 1e9)
    start_slave = int(start_ns + clock.best_offset)
    exchange(lambda: pk.encode(key, pk.START, session, 0, clock_ns(), 0, 0,
                               _json({"start_ns": start_slave})),
             lambda header, body, t4: True if header.kind == pk.STARTED and header.session == session else None)
    return Handshake(session, peer, clock, start_ns, nonce_m, nonce_s)
