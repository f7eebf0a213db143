"""The other site's clock (redteleop.network.clock.ClockFilter): NTP's round trip and
offset of four timestamps (RFC 5905 section 8) with the offset's sign declared, the map of
the other clock onto this one, the least round trip among the last ``window`` samples,
and the samples it must ignore. Every expected value is computed from the definitions."""

from __future__ import annotations

import math

import pytest

from redteleop.network.clock import WINDOW, ClockFilter
from tests.network.fakes import OFFSET_NS

T1 = 5_000_000_000


def _sample(offset, out, back, hold=50_000, t1=T1):
    """(t1, t2, t3, t4) of one exchange: this site sends at t1 (its clock), the packet takes
    ``out`` ns, waits ``hold`` ns there, comes back in ``back`` ns; the other clock reads
    ``offset`` ns ahead of this one."""
    t2 = t1 + out + offset
    t3 = t2 + hold
    t4 = t3 - offset + back
    return t1, t2, t3, t4


@pytest.mark.parametrize("offset", [OFFSET_NS, -OFFSET_NS])
@pytest.mark.parametrize("out, back", [(300_000, 300_000), (100_000, 700_000), (900_000, 100_000)])
def test_offset_is_the_other_clock_minus_this_one(offset, out, back):
    """theta = ((t2 - t1) + (t3 - t4)) / 2 is the declared offset up to half the ways'
    difference, with its sign (the other clock ahead: positive); delta = the time on the
    wire, the other site's hold taken out."""
    f = ClockFilter()
    assert f.add(*_sample(offset, out, back))
    assert f.best_rtt == out + back == f.last_rtt
    assert f.best_offset == offset - (back - out) / 2
    assert abs(f.best_offset - offset) <= f.best_rtt / 2


@pytest.mark.parametrize("offset", [OFFSET_NS, -OFFSET_NS])
def test_local_puts_a_time_of_the_other_clock_on_this_one(offset):
    """With equal ways the offset is exact, so the other clock's stamps land on this
    clock where they happened: t2 (arrival there) at t1 + out, and the one-way delay of
    the answer sent at t3 and received at t4 is the way back."""
    out = back = 400_000
    t1, t2, t3, t4 = _sample(offset, out, back)
    f = ClockFilter()
    f.add(t1, t2, t3, t4)
    assert f.local(t2) == t1 + out
    assert f.local(t3) == t4 - back
    assert f.one_way(t3, t4) == back


def test_the_least_round_trip_of_the_last_window_wins():
    """A queued packet inflates the round trip and biases theta: the estimate is the
    sample of least round trip among the last ``window`` (a better one that left the
    window no longer counts). Each sample's own offset names which one was chosen."""
    window = 4
    rtts = [500, 100, 400, 300, 350, 600, 200, 900, 800, 700, 650, 640]
    f = ClockFilter(window)
    for i, rtt in enumerate(rtts):
        offset = 1000 * (i + 1)                 # sample i's offset, ns (out = back = rtt / 2)
        assert f.add(*_sample(offset, rtt // 2, rtt // 2, t1=T1 + 10**6 * i))
        last = rtts[max(0, i - window + 1):i + 1]
        best = max(0, i - window + 1) + last.index(min(last))
        assert (f.best_rtt, f.best_offset) == (rtts[best], 1000 * (best + 1)), i
        assert f.samples == i + 1 and f.last_rtt == rtt
    assert ClockFilter().rtt.shape == (WINDOW,)


def test_impossible_samples_are_ignored():
    """A negative round trip cannot happen (a stale echo), and t1 = 0 is a packet that
    echoes nothing yet: both are refused and change nothing; a zero round trip is possible
    (both sites on one clock tick) and counts."""
    f = ClockFilter()
    assert f.best_offset == 0.0 and math.isnan(f.best_rtt) and f.samples == 0
    t1, t2, t3, _ = _sample(OFFSET_NS, 1000, 1000)
    assert not f.add(t1, t2, t3, t1 - 1 + (t3 - t2))          # round trip -1 ns
    assert not f.add(0, t2, t3, t3 + 5000)                    # nothing echoed
    assert f.samples == 0 and f.best_offset == 0.0 and math.isnan(f.best_rtt) and math.isnan(f.last_rtt)
    assert f.add(*_sample(OFFSET_NS, 0, 0))
    assert f.samples == 1 and f.best_rtt == 0 and f.best_offset == OFFSET_NS
