"""Shared fixtures: the six Teleoperators (built once per session) and a seeded rng."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop

#: (master, slave, task) combinations every model test runs on.
COMBOS = [(master, slave, task)
          for master, slave in (("panda", "panda"), ("panda", "xarm7"), ("panda", "ur5"))
          for task in ("position", "pose")]


@pytest.fixture(scope="session", params=COMBOS, ids=["-".join(c) for c in COMBOS])
def tele(request) -> redteleop.Teleoperator:
    master, slave, task = request.param
    return redteleop.Teleoperator(master, slave, task=task)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)
