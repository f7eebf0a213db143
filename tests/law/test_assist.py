"""The user-assist velocity field (51): exact Jacobian, bounded (Remark 5), and it draws
xi_1 onto the contour and circulates along it."""

from __future__ import annotations

import numpy as np
import pytest

from redteleop.fields import CircleField

H = 1e-6


@pytest.fixture
def field():
    return CircleField(center=(0.0, 0.08, 0.0), normal=(1.0, 0.2, 0.0), radius=0.08, speed=0.05,
                       gain=0.05, length=0.02)


def test_jacobian_against_finite_differences(field):
    rng = np.random.default_rng(0)
    for _ in range(100):
        xi = field.center + 0.2 * rng.standard_normal(3)
        phi, dphi = field(xi)
        fd = np.column_stack([(field(xi + H * e)[0] - field(xi - H * e)[0]) / (2 * H) for e in np.eye(3)])
        assert np.abs(dphi - fd).max() < 1e-6 * max(1.0, np.abs(fd).max())


def test_bounded(field):
    rng = np.random.default_rng(1)
    pts = field.center + rng.standard_normal((2000, 3)) * rng.choice([1e-3, 0.1, 10.0], size=(2000, 1))
    norms = np.array([np.linalg.norm(field(p)[0]) for p in pts])
    assert np.all(np.isfinite(norms))
    assert norms.max() <= field.speed + 2 * field.gain + 1e-12


def test_draws_onto_the_contour_and_circulates(field):
    """Integrate xi_dot = phi(xi) (the target system's (51) with eta_d = 0)."""
    rng = np.random.default_rng(2)
    n = field.normal
    for _ in range(3):
        xi = field.center + 0.15 * rng.standard_normal(3)
        for _ in range(12000):      # 24 s at 2 ms: ~5 time constants of the 0.4 m/s/m pull
            xi = xi + 2e-3 * field(xi)[0]
        r = xi - field.center
        h = n @ r
        radius = np.linalg.norm(r - h * n)
        assert abs(h) < 1e-3 and abs(radius - field.radius) < 2e-3
        # it keeps moving along the contour at about the commanded speed
        speed = np.linalg.norm(field(xi)[0])
        assert 0.5 * field.speed < speed <= field.speed + 1e-9


def test_pose_task_field_leaves_orientation_alone():
    f6 = CircleField(m=6)
    phi, dphi = f6(np.r_[0.01, 0.02, 0.03, 0.1, 0.2, 0.3])
    assert phi.shape == (6,) and dphi.shape == (6, 6)
    assert not phi[3:].any() and not dphi[3:].any() and not dphi[:, 3:].any()
