"""The state given to the model (``Teleoperator.compute``): q or v of the wrong shape, not
numeric or not finite is a ShapeError / NonFiniteError naming the argument, the shapes and
the entry."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop
from redteleop import NonFiniteError, ShapeError


@pytest.fixture(scope="module")
def panda_panda():
    return redteleop.Teleoperator("panda", "panda")


@pytest.mark.parametrize("bad", ["short", "long", "2d"])
@pytest.mark.parametrize("which", ["q", "v"])
def test_state_of_wrong_shape(panda_panda, bad, which):
    tele = panda_panda
    nv = tele.nv
    arr = {"short": np.zeros(nv - 1), "long": np.zeros(nv + 1), "2d": np.zeros((1, nv))}[bad]
    q, v = tele.q_home, np.zeros(nv)
    args = (arr, v) if which == "q" else (q, arr)
    with pytest.raises(ShapeError) as err:
        tele.compute(*args)
    msg = str(err.value)
    assert msg.startswith(f"{which}:"), msg
    assert f"({nv},)" in msg and str(arr.shape) in msg, msg


def test_state_that_is_not_numeric(panda_panda):
    with pytest.raises(ShapeError, match=r"q: expected a numeric array of shape \(14,\)"):
        panda_panda.compute(["a"] * 14, np.zeros(14))


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("which", ["q", "v"])
def test_state_not_finite(panda_panda, which, value):
    tele = panda_panda
    q, v = tele.q_home.copy(), np.zeros(tele.nv)
    (q if which == "q" else v)[9] = value
    with pytest.raises(NonFiniteError) as err:
        tele.compute(q, v)
    msg = str(err.value)
    assert msg.startswith(f"{which}:") and "non-finite" in msg and "[9]" in msg, msg
