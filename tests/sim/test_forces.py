"""The hidden forces are smooth (Assumption 2: F, F_dot, F_ddot bounded)."""

from __future__ import annotations

import numpy as np
import pytest

from redteleop import Teleoperator
from redteleop.forces import FreeSpace, SoftWall, SpringOperator


@pytest.fixture(scope="module")
def tele():
    return Teleoperator("panda", "panda")


def _second_difference_bound(f, ts):
    """max |f''| estimated by second differences along ts."""
    vals = np.array([f(t) for t in ts])
    h = ts[1] - ts[0]
    return np.abs(vals[2:] - 2 * vals[1:-1] + vals[:-2]).max() / h**2, np.abs(vals).max()


def test_operator_is_smooth_from_t0(tele):
    op = SpringOperator(tele.master)
    q, v = tele.master.q_home, np.zeros(7)
    ts = np.linspace(0.0, 3.0, 3001)
    d2, fmax = _second_difference_bound(lambda t: op(t, q, v), ts)
    # hand target = start + ramp(t) (offset + A sin(2 pi f t)): |F''| <= K |J| (A (2 pi f)^2 + ramp terms)
    assert np.isfinite(d2) and d2 < 50.0 * fmax + 50.0
    assert np.allclose(op(0.0, q, v), 0.0, atol=1e-12), "the hand starts at the end-effector"


def test_wall_force_is_smooth_across_contact(tele):
    arm = tele.slave
    home = arm.frame_placement(arm.q_home).translation
    wall = SoftWall(arm, point=home + [0.0, 0.0, 0.0], normal=[-1.0, 0.0, 0.0], stiffness=400.0, damping=0.0,
                    eps=0.003)
    depth = np.linspace(-0.02, 0.02, 4001)
    f = np.array([wall.normal_force(home + [d, 0.0, 0.0], np.zeros(3)) for d in depth])
    h = depth[1] - depth[0]
    d1 = np.diff(f) / h
    d2 = np.diff(f, 2) / h**2
    assert np.all(f >= 0) and np.all(np.diff(f) >= 0), "pushes out, more the deeper"
    assert d1.max() <= 400.0 + 1e-6                       # slope = k * sigmoid <= k
    assert np.abs(d2).max() <= 400.0 / (4 * 0.003) * 1.01  # k/eps * sigmoid' <= k/(4 eps)
    assert f[-1] == pytest.approx(400.0 * 0.02, rel=0.02)  # a spring once well in contact


def test_free_space(tele):
    assert not FreeSpace(tele.slave)(0.0, tele.slave.q_home, np.ones(7)).any()
