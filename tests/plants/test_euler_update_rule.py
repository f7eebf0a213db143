"""The built-in plant's update rule (``redteleop.plants.euler``): semi-implicit (symplectic)
Euler, told apart from explicit Euler."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from redteleop import Teleoperator
from redteleop.forces import SpringOperator
from redteleop.plants.euler import Plant


def test_plant_update_rule_is_semi_implicit_euler(rng):
    """The plant's step is v1 = v + dt a, q1 = q + dt v1 with a = aba(q, v, tau + F) (the
    symplectic Euler of the SPEC), not explicit Euler (q1 = q + dt v): at dt = 1e-2 the two
    differ by dt^2 |a| ~ 1e-4, far above the rounding tolerance."""
    tele = Teleoperator("panda", "xarm7")
    plant = Plant(tele, SpringOperator(tele.master, offset=(0.02, 0.0, 0.0)))
    data = tele.model.createData()
    dt = 1e-2
    for _ in range(3):
        q = tele.random_configuration(rng, 0.2)
        v = rng.standard_normal(tele.nv) * 0.5
        tau = rng.standard_normal(tele.nv) * 2.0
        F = plant.force(0.1, q, v)
        a = pin.aba(tele.model, data, q, v, tau + F).copy()
        q1, v1 = plant.step(q, v, tau, F, dt)
        np.testing.assert_allclose(v1, v + dt * a, rtol=0, atol=1e-12)
        np.testing.assert_allclose(q1, q + dt * (v + dt * a), rtol=0, atol=1e-14)
        assert np.max(np.abs(q1 - (q + dt * v))) > 1e-5  # explicit Euler is told apart
