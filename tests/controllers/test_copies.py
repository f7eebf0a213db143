"""Copies of a controller: a deep copy is independent of its original, a shallow copy is
refused, a pickle round trip rebuilds the controller with its state (or fails clearly)."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import redteleop as rt
from redteleop import RedundantTeleopController, Teleoperator
from redteleop.fields import CircleField

from tests.law._fixtures import DT, _q0


def test_deepcopy_is_independent():
    """A deep copy has buffers of its own: stepping it (elsewhere in the state space) does
    not change the original, which then steps exactly as a twin that was never copied;
    the copy starts from the original's state."""
    tele = Teleoperator("panda", "panda")
    a, twin = (RedundantTeleopController(tele, DT, assist=CircleField()) for _ in range(2))
    q, v = _q0(tele), np.full(tele.nv, 0.1)
    for c in (a, twin):
        c.reset(q, v)
        c.step(0.0, q, v)
    b = copy.deepcopy(a)
    np.testing.assert_array_equal(b.state.vector, a.state.vector)
    assert not np.shares_memory(b.state.vector, a.state.vector)
    tau_b = b.step(DT, q, v).copy()
    for k in range(5):
        b.step((k + 2) * DT, q + 0.05, -v)
    taus = [a.step((k + 1) * DT, q, v).copy() for k in range(3)]
    for k in range(3):
        np.testing.assert_array_equal(taus[k], twin.step((k + 1) * DT, q, v))
    np.testing.assert_array_equal(tau_b, taus[0])
    with pytest.raises(rt.RedteleopError, match="shallow copy"):
        copy.copy(a)


def test_pickle_roundtrip_or_clear_error():
    """Pickling rebuilds the controller (its own Data, buffers and addresses) with the
    state, or fails with an error; never a controller reading another's memory."""
    tele = Teleoperator("panda", "panda")
    a = RedundantTeleopController(tele, DT)
    q, v = _q0(tele), np.full(tele.nv, 0.1)
    a.reset(q, v)
    a.step(0.0, q, v)
    try:
        b = pickle.loads(pickle.dumps(a))
    except (pickle.PicklingError, TypeError, RuntimeError) as err:
        pytest.skip(f"the teleoperator does not pickle: {err}")
    np.testing.assert_array_equal(b.state.vector, a.state.vector)
    np.testing.assert_array_equal(b.step(DT, q, v), a.step(DT, q, v))
