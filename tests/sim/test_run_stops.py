"""Hard conditions during a run (divergence, a torque beyond the limit, a force model that
raises or returns NaN or the wrong shape, sigma_min(J_f) < delta) stop it with an error
naming the time, the step and the quantity, and the log up to that step kept."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop
from redteleop import DivergenceError, ShapeError, SingularityError
from redteleop.sim import scenario as scn

from tests.sim._fixtures import assert_names


def _assert_partial_log(err, quantity: str) -> None:
    log = err.log
    assert log is not None and "t" in log and log.steps > 0
    assert err.quantity.startswith(quantity)
    assert err.step >= 0 and np.isfinite(err.time)
    assert_names(err, "t = ", f"step {err.step}")
    assert log.steps <= err.step + 1
    assert np.all(np.diff(log["t"]) > 0) and log["t"][-1] <= err.time
    for key in ("q", "v", "tau"):
        assert np.isfinite(log[key][-1]).all(), key


DIVERGING = {"dt": 0.2, "duration": 2.0,
             # low gains pass check_gains at dt = 0.2; the plant's explicit step does not hold
             "gains": {"Ks": 1.0, "K_T": 1.0, "K_N": 1.0, "B_T": 2.0, "C_T": 1.0}}


def test_forced_divergence_keeps_the_partial_log():
    sc = scn.load_scenario("free-motion")
    setup = scn.build(sc, dt=DIVERGING["dt"], duration=DIVERGING["duration"], gains=DIVERGING["gains"])
    with pytest.raises(DivergenceError) as err:
        scn.run(setup)
    e = err.value
    _assert_partial_log(e, "v[")
    j = int(e.quantity[2:-1])
    assert_names(e, f"|v[{j}]|", "rad/s", "3 x the velocity limit")
    assert e.step < round(DIVERGING["duration"] / DIVERGING["dt"])  # stopped early
    assert e.log.steps == e.step  # rows 0 .. step-1: every state before the bad one
    assert e.log.meta["scenario"]["dt"] == DIVERGING["dt"]  # the partial log records its run
    assert np.all(np.abs(e.log["v"]) <= 3.0 * np.tile(setup.tele.velocity_limit, (e.log.steps, 1)))


def test_velocity_factor_is_configurable():
    """The same diverging run with a looser envelope gets further before it stops."""
    sc = scn.load_scenario("free-motion")
    kwargs = dict(dt=DIVERGING["dt"], duration=DIVERGING["duration"], gains=DIVERGING["gains"])
    steps = []
    for factor in (1.0, 3.0):
        setup = scn.build({**sc, "limits": {"velocity_factor": factor}}, **kwargs)
        with pytest.raises(DivergenceError) as err:
            scn.run(setup)
        assert_names(err.value, f"{factor:g} x the velocity limit")
        steps.append(err.value.step)
    assert steps[0] <= steps[1]


def test_torque_beyond_limit():
    setup = scn.build({**scn.load_scenario("free-motion"), "limits": {"torque_factor": 0.01}}, duration=0.05)
    with pytest.raises(DivergenceError) as err:
        scn.run(setup)
    e = err.value
    _assert_partial_log(e, "tau[")
    j = int(e.quantity[4:-1])
    assert_names(e, f"|tau[{j}]|", "N m", "0.01 x the effort limit", f"{setup.tele.effort_limit[j]:.3g}")
    assert e.log.steps == e.step + 1  # the row with the offending torque is kept
    assert abs(e.log["tau"][-1, j]) > 0.01 * setup.tele.effort_limit[j]


def test_non_finite_force_names_the_force_model():
    """A force model that returns NaN from t = 0.02 s stops the run at that step, before
    the NaN reaches the state, with an error naming the model; the log keeps the rows
    before it."""
    setup = scn.build(scn.load_scenario("free-motion"), duration=0.05)
    n = setup.tele.master.n

    def bad_hand(t, q, v):
        return np.full(n, np.nan) if t >= 0.02 - 1e-12 else np.zeros(n)

    with pytest.raises(redteleop.ForceModelError) as err:
        redteleop.simulate(setup.tele, setup.controller, setup.q0, duration=0.05, operator=bad_hand)
    e = err.value
    _assert_partial_log(e, "F")
    assert_names(e, "bad_hand", "non-finite force", "panda", "t = 0.0200 s", "step 20")
    assert e.step == 20 and e.log.steps == 20 and np.isfinite(e.log["F"]).all()


def test_force_callable_that_raises_names_it():
    """An exception inside a user's force callable is a ForceModelError naming the
    callable, the original error, the time and the step, with the rows before it."""
    setup = scn.build(scn.load_scenario("free-motion"), duration=0.05)
    n = setup.tele.master.n

    def broken_hand(t, q, v):
        if t >= 0.03 - 1e-12:
            raise ZeroDivisionError("division by zero in my model")
        return np.zeros(n)

    with pytest.raises(redteleop.ForceModelError) as err:
        redteleop.simulate(setup.tele, setup.controller, setup.q0, duration=0.05, operator=broken_hand)
    e = err.value
    assert_names(e, "broken_hand", "ZeroDivisionError", "division by zero in my model", "t = 0.0300 s", "step 30")
    assert e.step == 30 and e.log.steps == 30
    assert isinstance(e.__cause__, ZeroDivisionError)


def test_singularity_during_a_run():
    """delta between the largest and smallest sigma_min(J_f) of a run that stretches the
    master: the rerun with that delta stops at the first step below it (Remark 2)."""
    sc = scn.load_scenario("free-motion")
    sc["operator"].update(offset=[0.5, 0.0, -0.2], ramp=0.3)  # pull the hand far out
    log = scn.run(scn.build(sc, duration=0.4))
    sigma = log["sigma_min"]
    assert sigma.min() < sigma[0] - 0.02, "the probe run must lower sigma_min"
    delta = float(0.5 * (sigma[0] + sigma.min()))
    first = int(np.flatnonzero(sigma < delta)[0])
    with pytest.raises(SingularityError) as err:
        scn.run(scn.build({**sc, "limits": {"delta": delta}}, duration=0.4))
    e = err.value
    assert e.step == first and e.delta == pytest.approx(delta)
    assert e.sigma_min < delta and e.quantity == "sigma_min(J_f)"
    assert_names(e, "sigma_min(J_f)", f"delta = {delta:.3g}", "Remark 2", f"t = {log['t'][first]:.4f} s",
                 f"step {first}")
    assert e.log.steps == first and np.all(e.log["sigma_min"] >= delta)
    # the kept rows are the same run: identical up to the stop
    assert np.array_equal(e.log["q"], log["q"][:first])


def test_error_raised_inside_a_run_carries_the_log():
    """Any RedteleopError during the run (here a force model of the wrong shape from step
    10) carries the log and names the step."""
    setup = scn.build(scn.load_scenario("free-motion"), duration=0.05)
    n = setup.tele.master.n

    def wrong_shape(t, q, v):
        return np.zeros(n if t < 0.01 - 1e-12 else n + 1)

    with pytest.raises(ShapeError) as err:
        redteleop.simulate(setup.tele, setup.controller, setup.q0, duration=0.05, operator=wrong_shape)
    e = err.value
    assert e.step == 10 and e.log.steps == 10
    assert_names(e, "force model", f"({n},)", "step 10", "t = 0.0100 s")
