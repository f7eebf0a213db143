"""Lock-step comparison of controllers on one logged trajectory, shared by the tests that
check the law against the literal reference (``benchmarks/reference.py``) and the numpy
step against the compiled one.

Every step starts every follower from the leader's stored state (``state.vector`` copied,
the reference through ``load_state``) and steps it on the logged (t, q, v): a difference is
then the difference of one step, never an accumulated drift."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np


def worst_torque_difference(lead: Any, others: Sequence[Any], ref: Any, log: Any,
                            events: Iterable[tuple[float, str, float]] = ()) -> float:
    """Largest |tau - tau_lead| (N m) over every step of ``log`` and every follower.

    ``events`` are (t, setter, value): at the step whose time is within half a period of
    t, every controller gets ``setter(value)`` (a live k_f or k_p change), so all of them
    ramp the same change from the same state."""
    events = tuple(events)
    T, Q, V = log["t"], log["q"], log["v"]
    half = 0.5 * float(T[1] - T[0]) if len(T) > 1 else 0.0
    for c in (lead, *others, ref):
        c.reset(Q[0], V[0], T[0])
    worst = 0.0
    for k in range(len(T)):
        for at, setter, value in events:
            if abs(T[k] - at) < half:
                for c in (lead, *others, ref):
                    getattr(c, setter)(value)
        for c in others:
            c.state.vector[:] = lead.state.vector
        ref.load_state(lead.state)
        tau = lead.step(T[k], Q[k], V[k])
        for c in (*others, ref):
            worst = max(worst, float(np.max(np.abs(c.step(T[k], Q[k], V[k]) - tau))))
    return worst
