"""Configurations the law must not use: sigma_min(J_f) below delta, near a singularity and
at one, and an orientation beyond the log3 limit are a SingularityError naming the values."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop
from redteleop import SingularityError


def _assert_singularity_message(err, sigma: float, delta: float) -> None:
    msg = str(err.value)
    assert f"{sigma:.3g}" in msg and f"{delta:.3g}" in msg and "delta" in msg, msg
    assert err.value.sigma_min == pytest.approx(sigma, rel=1e-12)
    assert err.value.delta == delta


def test_near_singular_stretched_panda():
    """Panda fully stretched (all joints 0, joint 4 at its upper limit -0.0698).

    Measured sigma_min(J_f) there: 0.179 (position task), so it is *not* below the default
    delta = 1e-3: the end-effector sits 0.088 m off the arm's axis (flange offset), which
    keeps the position Jacobian full rank. The test then raises delta above it.
    """
    tele = redteleop.Teleoperator("panda", "panda")
    q = tele.q_home.copy()
    q[tele.slices[0]] = 0.0
    q[3] = tele.upper[3]
    assert tele.upper[3] == pytest.approx(-0.0698)
    v = np.zeros(tele.nv)
    sigma = tele.compute(q, v, check=False).sigma_min
    sigma_home = tele.compute(tele.q_home, v).sigma_min
    assert sigma < sigma_home  # closer to a singularity than the home pose ...
    if sigma < tele.delta:     # ... but (measured) not below 1e-3
        delta = tele.delta
    else:
        delta = 1.5 * sigma
        tele = redteleop.Teleoperator("panda", "panda", delta=delta)
    with pytest.raises(SingularityError) as err:
        tele.compute(q, v)
    _assert_singularity_message(err, sigma, delta)
    tele.compute(tele.q_home, v)  # home stays accepted with the raised delta


def test_singular_ur5_wrist_with_default_delta():
    """A true singularity inside the limits: UR5 wrist (joint 5 = 0) in the pose task."""
    tele = redteleop.Teleoperator("panda", "ur5", task="pose")
    q = tele.q_home.copy()
    q[tele.n[0] + 4] = 0.0
    v = np.zeros(tele.nv)
    assert np.all(q >= tele.lower) and np.all(q <= tele.upper)
    sigma = tele.compute(q, v, check=False).sigma_min
    assert sigma < 1e-6
    with pytest.raises(SingularityError) as err:
        tele.compute(q, v)
    _assert_singularity_message(err, sigma, tele.delta)


def test_pose_rotation_beyond_limit():
    """The orientation coordinate log3 is refused near its singularity at pi."""
    from redteleop.law.coordinates import ROTATION_ANGLE_LIMIT

    tele = redteleop.Teleoperator("panda", "panda", task="pose")
    q = tele.q_home.copy()
    q[6] -= 3.05  # flange joint, 0.785 -> -2.265 (limit -2.897): 3.05 rad about the tool axis
    assert q[6] > tele.lower[6]
    snap = tele.compute(q, np.zeros(tele.nv), check=False)
    angle = np.linalg.norm(snap.x[3:6])
    assert angle > ROTATION_ANGLE_LIMIT
    with pytest.raises(SingularityError, match="rotated") as err:
        tele.compute(q, np.zeros(tele.nv))
    assert f"{angle:.3f}" in str(err.value)
