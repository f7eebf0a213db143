"""Gains of the wrong type (``redteleop.Gains``) are one GainError naming the gain and
what it must be; numpy scalars are numbers."""

from __future__ import annotations

import numpy as np
import pytest

from redteleop import GainError, Gains
from redteleop.controllers.paper import check_gains


@pytest.mark.parametrize("kwargs, fault", [
    ({"B_T": "abc"}, "gain B_T must be a positive number or a list of positive numbers, got 'abc'"),
    ({"B_T": "8"}, "gain B_T must be a positive number or a list of positive numbers, got '8'"),
    ({"C_T": [16.0, "x"]}, "gain C_T"),
    ({"Ks": True}, "gain Ks must be a positive number, got True"),
    ({"observers": "no"}, "gain observers must be True or False, got 'no'"),
    ({"k": "ab"}, "gain k must be two positive numbers"),
])
def test_gains_of_the_wrong_type(kwargs, fault):
    with pytest.raises(GainError, match=fault.replace("(", r"\(").replace(")", r"\)")):
        Gains(**kwargs)


def test_numpy_scalar_gains_are_numbers():
    """np.float32(50) is a number: accepted, stored as a float, and passes check_gains."""
    g = Gains(Ks=np.float32(50), K_N=np.int64(10), observers=np.bool_(False))
    assert g.Ks == 50.0 and type(g.Ks) is float and g.observers is False
    check_gains(g, 1e-3, 3)
