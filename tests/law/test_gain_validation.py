"""Gains and dt given to the controller: a value that is not positive (or negative where
zero is allowed), of the wrong length or type, an unknown name, or too high for explicit
integration at the dt (an unstable target system too) is one GainError naming the gain,
the value and the bound."""

from __future__ import annotations

import math

import pytest

from redteleop import GainError, Gains, RedundantTeleopController

from tests.controllers._fixtures import panda_fixture  # noqa: F401 - pytest fixtures, used as arguments
from tests.sim._fixtures import assert_names


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan, math.inf, "fast", None])
def test_controller_dt_not_positive(panda, dt):
    with pytest.raises(GainError) as err:
        RedundantTeleopController(panda, dt)
    assert_names(err.value, "dt", "positive", repr(float(dt)) if isinstance(dt, float) else repr(dt))


POSITIVE_GAINS = ["Ks", "beta1", "beta2", "K_T", "beta3", "beta4", "K_N"]


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan], ids=["zero", "negative", "nan"])
@pytest.mark.parametrize("name", POSITIVE_GAINS + ["B_T", "C_T"])
def test_gain_not_positive(panda, name, value):
    with pytest.raises(GainError) as err:
        RedundantTeleopController(panda, 1e-3, Gains(**{name: value}))
    assert_names(err.value, f"gain {name}", "positive")


@pytest.mark.parametrize("name", ["K_g", "sign_epsilon", "subtask_ramp"])
def test_gain_negative(panda, name):
    with pytest.raises(GainError) as err:
        RedundantTeleopController(panda, 1e-3, Gains(**{name: -0.5}))
    assert_names(err.value, f"gain {name}", ">= 0", "-0.5")


def test_gain_k_not_positive(panda):
    with pytest.raises(GainError) as err:
        RedundantTeleopController(panda, 1e-3, Gains(k=(1.0, 0.0)))
    assert_names(err.value, "gain k", "two positive numbers", "(1.0, 0.0)")


def test_gain_diagonal_wrong_length(panda):
    with pytest.raises(GainError) as err:
        RedundantTeleopController(panda, 1e-3, Gains(B_T=[1.0, 2.0]))
    assert_names(err.value, "B_T", "6 diagonal entries", "(2,)")


@pytest.mark.parametrize("name, dt, bound", [("Ks", 1e-3, "1999"), ("K_T", 1e-3, "1999"), ("K_N", 1e-3, "2000")])
def test_gain_too_high_for_explicit_integration(panda, name, dt, bound):
    """(K + 1) dt < 2 (pitfall 4): the message names the gain and the largest it can be."""
    ok = float(bound) - 1.0
    RedundantTeleopController(panda, dt, Gains(**{name: ok}))  # just inside the bound: accepted
    with pytest.raises(GainError) as err:
        RedundantTeleopController(panda, dt, Gains(**{name: float(bound) + 1.0}))
    assert_names(err.value, name, "explicit integration is unstable", ">= 2", f"dt = {dt:g}", bound)


def test_target_system_unstable_for_dt(panda):
    """|1 + dt lambda| < 1 for the roots of s^2 + B_T s + C_T (explicit Euler on (52))."""
    with pytest.raises(GainError) as err:
        RedundantTeleopController(panda, 1e-3, Gains(B_T=2500.0, C_T=1.0))
    assert_names(err.value, "target system", "B_T = 2500", "C_T = 1", ">= 1")


def test_gains_of_the_wrong_type(panda):
    with pytest.raises(GainError) as err:
        RedundantTeleopController(panda, 1e-3, {"Ks": 10.0})
    assert_names(err.value, "redteleop.Gains", "dict")


def test_unknown_gain_name():
    with pytest.raises(GainError) as err:
        Gains.from_dict({"Kp": 1.0})
    assert_names(err.value, "'Kp'", "Ks")
