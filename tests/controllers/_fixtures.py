"""The Panda/Panda teleoperator and a numpy-path controller on it, built once per module:
the set-up of the input-error tests of the controller, its gains, its backend and ``simulate``."""

from __future__ import annotations

import pytest

import redteleop
from redteleop import RedundantTeleopController


# named with name=: a test module imports the functions, its tests take "panda" and
# "controller" as arguments without shadowing an imported name
@pytest.fixture(scope="module", name="panda")
def panda_fixture():
    return redteleop.Teleoperator("panda", "panda")


@pytest.fixture(scope="module", name="controller")
def controller_fixture(panda):
    return RedundantTeleopController(panda, 1e-3, backend="numpy")
