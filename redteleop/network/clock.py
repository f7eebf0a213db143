"""The other site's clock: round trip and offset from NTP's four timestamps.

A packet that left the other site at t3 (its clock) echoes t1, when this site sent the
packet it answers (this site's clock), and t2, when that one arrived there (its clock);
it arrives here at t4. Then (RFC 5905, section 8)

    round trip  delta = (t4 - t1) - (t3 - t2)
    offset      theta = ((t2 - t1) + (t3 - t4)) / 2     (the other clock minus this one)

and theta is exact when both directions take the same time; its error is at most delta / 2.
:class:`ClockFilter` keeps the sample of least round trip among the last
:data:`WINDOW` (NTP's clock filter: a queued packet inflates delta and biases theta, the
fastest one is the best estimate), so the one-way delay of every packet is
t4 - (t3 - theta).
"""

from __future__ import annotations

import numpy as np

#: Samples the filter keeps (at 1 kHz: the last quarter of a second).
WINDOW = 256


class ClockFilter:
    """The offset and round trip estimates (ns) of the other site's clock."""

    def __init__(self, window: int = WINDOW) -> None:
        self.rtt = np.full(window, np.inf)
        self.offset = np.zeros(window)
        self.i = 0
        self.samples = 0
        #: The current estimates (ns): the least-round-trip sample of the window.
        self.best_offset = 0.0
        self.best_rtt = float("nan")
        self.last_rtt = float("nan")

    def add(self, t1: int, t2: int, t3: int, t4: int) -> bool:
        """One sample (ns); False (ignored) when it is impossible (a negative round trip)."""
        rtt = (t4 - t1) - (t3 - t2)
        if rtt < 0 or t1 <= 0:
            return False
        theta = ((t2 - t1) + (t3 - t4)) / 2.0
        j = self.i % len(self.rtt)
        self.rtt[j], self.offset[j] = rtt, theta
        self.i += 1
        self.samples += 1
        self.last_rtt = float(rtt)
        best = int(np.argmin(self.rtt))
        self.best_offset, self.best_rtt = float(self.offset[best]), float(self.rtt[best])
        return True

    def one_way(self, t3: int, t4: int) -> float:
        """The one-way delay (ns) of a packet sent at t3 (the other clock), received at t4."""
        return t4 - (t3 - self.best_offset)

    def local(self, t_other: int) -> float:
        """A time of the other clock on this one (ns)."""
        return t_other - self.best_offset
