"""Fakes of what the two sites' code meets outside itself: a clock that each site reads as
its own (one true time plus a declared offset per site) and an in-process network of fake
transports (the ``redteleop.network.transport.Transport`` protocol) whose datagrams take a
declared one-way delay per direction. Nothing depends on the machine's speed: time moves
only when a test (or a transport's ``wait``) moves it, so every stamp, offset and timeout
is an exact number of nanoseconds chosen by the test."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

#: Where the true time starts (ns): far from 0, which the link reads as "no stamp yet".
T0_NS = 1_000_000_000_000
#: The declared offset of the tests: the slave's clock 37.5 ms ahead of the master's.
OFFSET_NS = 37_500_000

Address = Any
Handler = Callable[["FakeTransport", bytes, Address], None]


class FakeClock:
    """The true time (ns); :meth:`site` gives a site's own ``perf_counter_ns``."""

    def __init__(self, start_ns: int = T0_NS) -> None:
        self.ns = int(start_ns)

    def advance(self, ns: int) -> None:
        if ns < 0:
            raise ValueError("a clock does not go back")
        self.ns += int(ns)

    def advance_to(self, ns: int) -> None:
        self.advance(int(ns) - self.ns)

    def site(self, offset_ns: int = 0) -> Callable[[], int]:
        """The clock of a site that reads ``offset_ns`` ahead of the true time."""
        return lambda: self.ns + int(offset_ns)


class FakeNetwork:
    """Datagrams between fake transports, each arriving ``delay_ns`` after it was sent
    (per direction: :meth:`set_delay`), in order of arrival (ties in order of sending).
    ``drop(src, dst, data)`` may lose a datagram; every datagram sent is kept in
    :attr:`sent` as (time, src, dst, data). An endpoint with a ``handler`` answers what
    reaches it at its arrival instant (the other site, played by the test)."""

    def __init__(self, clock: FakeClock, delay_ns: int = 1_000_000) -> None:
        self.clock = clock
        self.delay_ns = int(delay_ns)
        self.delays: dict[tuple[Address, Address], int] = {}
        self.endpoints: dict[Address, FakeTransport] = {}
        self.in_flight: list[tuple[int, int, Address, Address, bytes]] = []   # (arrival, order, dst, src, data)
        self.sent: list[tuple[int, Address, Address, bytes]] = []
        self.drop: Callable[[Address, Address, bytes], bool] | None = None
        self._order = 0

    def transport(self, address: Address, handler: Handler | None = None) -> FakeTransport:
        t = FakeTransport(self, address, handler)
        self.endpoints[address] = t
        return t

    def set_delay(self, src: Address, dst: Address, delay_ns: int) -> None:
        self.delays[(src, dst)] = int(delay_ns)

    def put(self, src: Address, dst: Address, data: bytes, delay_ns: int | None = None) -> None:
        """Send ``data`` from ``src`` (any address, also one with no transport: a stranger)."""
        data = bytes(data)
        self.sent.append((self.clock.ns, src, dst, data))
        if self.drop is not None and self.drop(src, dst, data):
            return
        delay = self.delays.get((src, dst), self.delay_ns) if delay_ns is None else int(delay_ns)
        self.in_flight.append((self.clock.ns + delay, self._order, dst, src, data))
        self._order += 1
        self.in_flight.sort()

    def _take(self, dst: Address) -> tuple[Address, bytes] | None:
        for i, (arrival, _, to, src, data) in enumerate(self.in_flight):
            if arrival <= self.clock.ns and to == dst:
                del self.in_flight[i]
                return src, data
        return None

    def _serve(self) -> None:
        """The handlers answer every datagram that has reached them by now."""
        while True:
            due = next(((to, ep) for arrival, _, to, _, _ in self.in_flight
                        if arrival <= self.clock.ns and (ep := self.endpoints.get(to)) is not None
                        and ep.handler is not None), None)
            if due is None:
                return
            to, ep = due
            src, data = self._take(to)
            ep.handler(ep, data, src)

    def waiting(self, dst: Address) -> bool:
        self._serve()
        return any(arrival <= self.clock.ns and to == dst for arrival, _, to, _, _ in self.in_flight)

    def run_until(self, dst: Address, deadline_ns: int) -> bool:
        """Move the true time to the first arrival at ``dst`` (handlers answering on the
        way) or to ``deadline_ns``; True when a datagram waits at ``dst``."""
        while True:
            if self.waiting(dst):
                return True
            arrivals = [a for a, _, to, _, _ in self.in_flight if a > self.clock.ns]
            nxt = min(arrivals, default=None)
            if nxt is None or nxt > deadline_ns:
                self.clock.advance_to(max(deadline_ns, self.clock.ns))
                return self.waiting(dst)
            self.clock.advance_to(nxt)


class FakeTransport:
    """One site's end of a :class:`FakeNetwork` (the ``Transport`` protocol)."""

    def __init__(self, network: FakeNetwork, address: Address, handler: Handler | None = None) -> None:
        self.network, self.address, self.handler = network, address, handler
        self.closed = False

    def send(self, data: memoryview | bytes, address: Address) -> None:
        self.network.put(self.address, address, bytes(data))

    def receive_into(self, buf: bytearray) -> tuple[int, Address] | None:
        self.network._serve()
        got = self.network._take(self.address)
        if got is None:
            return None
        src, data = got
        n = min(len(data), len(buf))   # a datagram longer than the buffer is cut, as recvfrom_into does
        buf[:n] = data[:n]
        return n, src

    def wait(self, timeout: float) -> bool:
        """Block (in true time) until a datagram waits here or ``timeout`` s have passed (at
        least 1 ns: a real wait takes time, and a loop that waits out a deadline ends)."""
        return self.network.run_until(self.address, self.network.clock.ns + max(1, math.ceil(timeout * 1e9)))

    def close(self) -> None:
        self.closed = True
