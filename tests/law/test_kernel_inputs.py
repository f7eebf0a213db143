"""The arrays the compiled step reads in place (``redteleop.law.layouts.INPUTS``) are
checked against their named spec: a wrong shape or memory order is a ShapeError naming the
input, not a kernel reading past its end."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from redteleop import Teleoperator


def test_kernel_inputs_are_checked_by_name():
    """The arrays read in place are checked against the named spec: a wrong shape or
    memory order is a ShapeError naming the input, not a kernel reading past its end."""
    from redteleop.law.layouts import COMMANDS, CONSTANTS, INPUTS, STATE, WORK

    tele = Teleoperator("panda", "ur5")
    data = tele.model.createData()
    n1, n2 = tele.n
    arrays = {"C": data.C, "J": data.J, "dJ": data.dJ, "Ag": data.Ag,
              "R_joint1": np.eye(3, order="F"), "p_joint1": np.zeros(3), "sub1": np.zeros(2 * n1 + 1),
              "R_joint2": np.eye(3, order="F"), "p_joint2": np.zeros(3), "sub2": np.zeros(2 * n2 + 1),
              "phi": np.zeros(3), "dphi": np.zeros((3, 3)), "work": WORK.zeros(n1, n2, 3),
              "state": STATE.zeros(n1, n2, 3), "commands": COMMANDS.zeros(n1, n2, 3),
              "consts": CONSTANTS.zeros(n1, n2, 3, 4, 0, 0)}
    dims = (n1, n2, 3, 4, 0, 0)
    check = lambda a, *d: INPUTS.check(a, *d, error=rt.ShapeError)  # noqa: E731
    assert len(check(arrays, *dims)) == len(INPUTS.names)
    with pytest.raises(rt.ShapeError, match="kernel input sub2"):
        check({**arrays, "sub2": np.zeros(2 * n1 + 1)}, *dims)
    with pytest.raises(rt.ShapeError, match="kernel input R_joint1: expected a column-major"):
        check({**arrays, "R_joint1": np.eye(3)[:, [0, 2, 1]].copy()}, *dims)
    with pytest.raises(rt.ShapeError, match="kernel input consts"):  # sized by the parameter lengths
        check(arrays, n1, n2, 3, 5, 0, 0)
