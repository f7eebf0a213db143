"""The emulated channel's delivery rule (redteleop.network.channel), packet by packet
against its documented draws: each packet draws (u_loss, u_jit) from its direction's
stream of ``default_rng(seed).spawn(2)``; it is lost when u_loss < loss, else it arrives
at t + delay + jitter u_jit; one that would arrive no earlier than a newer packet is stale;
the receiver holds the newest arrived packet (the initial value before any); a site sends
at most ``rate`` packets per second on the schedule t0 + n / rate. An independent model of
that rule predicts, at every step, what is held and the exact counts."""

from __future__ import annotations

import math

import numpy as np
import pytest

import redteleop as rt
from redteleop.network.channel import MASTER_TO_SLAVE, SLAVE_TO_MASTER

DT = 1e-3
#: The channel's "same instant" (a fraction of a step: the stamps are sums of floats).
TOL = 1e-6 * DT


def _model(seed, direction, delay, jitter, loss, send_steps, steps):
    """What the documented rule gives: per step k (receive after that step's send), the
    index of the packet held (-1: the initial value) and the counts (sent, lost, stale,
    delivered). Also how often one send made several packets stale and one receive
    delivered several (the cases a loop that handles one packet per call gets wrong)."""
    rng = np.random.default_rng(seed).spawn(2)[direction]
    n = len(send_steps)
    sent_at = np.asarray(send_steps)
    draws = np.array([rng.random(2) for _ in range(n)]).reshape(n, 2)
    lost = draws[:, 0] < loss
    arrival = sent_at * DT + delay + jitter * draws[:, 1]
    never = steps + 1
    # stale: a later packet that got through arrives no later (it is sent while this one
    # still flies, as it arrives after that send); it is stale from that packet's send on
    stale_at = np.full(n, never)
    stalers = np.zeros(n, dtype=int)
    for i in np.flatnonzero(~lost):
        later = np.flatnonzero((np.arange(n) > i) & ~lost & (arrival <= arrival[i]))
        if later.size:
            stale_at[i] = sent_at[later[0]]
            stalers[later[0]] += 1
    # delivered at the first step whose receive time (plus the same-instant margin) reaches it
    arrive_at = np.full(n, never)
    for i in np.flatnonzero(~lost & (stale_at == never)):
        k = max(int(sent_at[i]), math.ceil((arrival[i] - TOL) / DT) - 1)
        while k * DT + TOL < arrival[i]:
            k += 1
        arrive_at[i] = k
    held, counts = np.full(steps, -1), np.zeros((steps, 4), dtype=int)
    for k in range(steps):
        arrived = np.flatnonzero(arrive_at <= k)
        held[k] = arrived.max() if arrived.size else -1
        counts[k] = ((sent_at <= k).sum(), (lost & (sent_at <= k)).sum(), (stale_at <= k).sum(), arrived.size)
    per_step = np.bincount(arrive_at[arrive_at < steps], minlength=steps)
    return held, counts, int((stalers >= 2).sum()), int((per_step >= 2).sum())


def _run(channel, direction, send_steps, steps):
    """Send packet i (payload [i]) at its step, receive every step: (held index, counts)."""
    channel.reset(0.0, DT, np.array([-1.0]), np.array([-1.0]))
    todo = dict((k, i) for i, k in enumerate(send_steps))
    held, counts = np.empty(steps, dtype=int), np.empty((steps, 4), dtype=int)
    for k in range(steps):
        t = k * DT
        if k in todo:
            assert channel.send(direction, t, np.array([float(todo[k])]))
        got = channel.receive(direction, t)
        i = int(got.payload[0])
        assert got.stamp == (send_steps[i] * DT if i >= 0 else 0.0)   # the stamp is its packet's send time
        held[k], counts[k] = i, tuple(channel.counts(direction))
    return held, counts


CASES = {
    # jitter of 20 steps reorders packets: overtaken ones, several at once, and bursts
    "jitter-loss-master-to-slave": dict(delay=0.005, jitter=0.02, loss=0.2, seed=3, direction=MASTER_TO_SLAVE),
    "jitter-loss-slave-to-master": dict(delay=0.005, jitter=0.02, loss=0.2, seed=3, direction=SLAVE_TO_MASTER),
    "jitter-only": dict(delay=0.0, jitter=0.008, loss=0.0, seed=11, direction=MASTER_TO_SLAVE),
    # a whole number of steps: each packet arrives exactly 5 steps later (the stamps' sums of floats)
    "fixed-delay": dict(delay=0.005, jitter=0.0, loss=0.0, seed=0, direction=SLAVE_TO_MASTER),
    "loss-only": dict(delay=0.0, jitter=0.0, loss=0.3, seed=5, direction=MASTER_TO_SLAVE),
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_the_newest_arrived_packet_is_held_with_exact_counts(case):
    """One packet per step for 1500 steps: at every step the packet held and the four
    counts are the documented rule's (the model above, from the same draws)."""
    c = CASES[case]
    steps = 1500
    send = list(range(steps))
    ch = rt.Channel(delay=c["delay"], jitter=c["jitter"], loss=c["loss"], seed=c["seed"])
    held, counts = _run(ch, c["direction"], send, steps)
    want, want_counts, multi_stale, multi_delivered = _model(c["seed"], c["direction"], c["delay"], c["jitter"],
                                                            c["loss"], send, steps)
    for k in range(steps):
        assert (held[k], tuple(counts[k])) == (want[k], tuple(want_counts[k])), k
    if c["jitter"] >= 10 * DT:   # the run did exercise what it guards
        assert multi_stale > 0 and multi_delivered > 0 and counts[-1, 2] > 0
    if c["loss"] > 0:
        assert counts[-1, 1] > 0
    if case == "fixed-delay":
        assert np.array_equal(held[5:], np.arange(steps - 5)) and np.all(held[:5] == -1)


def test_each_direction_draws_from_its_own_stream():
    """Both directions in use, at different steps: each link's packets follow its own
    stream (spawn index = direction) and its own delay of the pair, whatever the other
    direction sends."""
    steps, seed = 800, 9
    ch = rt.Channel(delay=(0.002, 0.011), jitter=0.006, loss=0.25, seed=seed)
    ch.reset(0.0, DT, np.array([-1.0]), np.array([-1.0]))
    sends = {MASTER_TO_SLAVE: list(range(0, steps)), SLAVE_TO_MASTER: list(range(0, steps, 3))}
    index = {d: {k: i for i, k in enumerate(s)} for d, s in sends.items()}
    held = {d: np.empty(steps, dtype=int) for d in sends}
    counts = {d: np.empty((steps, 4), dtype=int) for d in sends}
    for k in range(steps):
        for d in (SLAVE_TO_MASTER, MASTER_TO_SLAVE):
            if k in index[d]:
                ch.send(d, k * DT, np.array([float(index[d][k])]))
        for d in sends:
            held[d][k] = int(ch.receive(d, k * DT).payload[0])
            counts[d][k] = tuple(ch.counts(d))
    for d, delay in ((MASTER_TO_SLAVE, 0.002), (SLAVE_TO_MASTER, 0.011)):
        want, want_counts, _, _ = _model(seed, d, delay, 0.006, 0.25, sends[d], steps)
        assert np.array_equal(held[d], want), d
        assert np.array_equal(counts[d], want_counts), d


@pytest.mark.parametrize("rate", [300.0, 250.0, 1000.0 / 7.0])
def test_the_packet_rate_keeps_its_schedule(rate):
    """A site sends its n-th packet at the first step at or after t0 + n / rate (the
    schedule, not the last send plus a period, which would fall behind it): exactly
    ``rate`` packets per second, held between them."""
    steps = 1000
    ch = rt.Channel(rate=rate)
    ch.reset(0.0, DT, np.array([-1.0]), np.array([-1.0]))
    sent, held = [], []
    for k in range(steps):
        if ch.send(MASTER_TO_SLAVE, k * DT, np.array([float(k)])):
            sent.append(k)
        held.append(ch.receive(MASTER_TO_SLAVE, k * DT).payload[0])
    period = 1.0 / rate
    want = [math.ceil(n * period / DT - 1e-6) for n in range(steps) if math.ceil(n * period / DT - 1e-6) < steps]
    assert sent == want
    assert ch.counts(MASTER_TO_SLAVE).sent == len(want) == math.ceil(rate * steps * DT - 1e-9)
    assert held == [float(max(s for s in sent if s <= k)) for k in range(steps)]


def test_rate_and_jitter_together_follow_the_rule():
    """Rate-limited sends through jitter and loss: the steps that send are the schedule's,
    and what is held the rule's (the draws are per packet sent, not per step)."""
    steps, rate, seed = 1500, 400.0, 21
    period = 1.0 / rate
    send = sorted({math.ceil(n * period / DT - 1e-6) for n in range(steps)} & set(range(steps)))
    ch = rt.Channel(delay=0.003, jitter=0.015, loss=0.1, rate=rate, seed=seed)
    ch.reset(0.0, DT, np.array([-1.0]), np.array([-1.0]))
    index = {k: i for i, k in enumerate(send)}
    held, counts = np.empty(steps, dtype=int), np.empty((steps, 4), dtype=int)
    for k in range(steps):
        if ch.send(MASTER_TO_SLAVE, k * DT, np.array([float(index.get(k, -2))])):
            assert k in index
        else:
            assert k not in index
        held[k] = int(ch.receive(MASTER_TO_SLAVE, k * DT).payload[0])
        counts[k] = tuple(ch.counts(MASTER_TO_SLAVE))
    want, want_counts, _, _ = _model(seed, MASTER_TO_SLAVE, 0.003, 0.015, 0.1, send, steps)
    assert np.array_equal(held, want) and np.array_equal(counts, want_counts)
