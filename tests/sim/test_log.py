"""Log: row k holds the state at t_k and the torque computed from it; save/load round-trip
exactly, with the scenario, gains and versions recorded."""

from __future__ import annotations

import numpy as np
import pytest

from redteleop import Log
from redteleop.analysis.contact import tool_forces
from redteleop.sim.simulation import KNOT_SPACING
from redteleop.sim import scenario as scn
from redteleop.law.task_space import apply_S_into


def apply_S(y):
    out = np.empty_like(y)
    apply_S_into(out, y, np.ones(len(y) // 2))
    return out

REQUIRED = ("t", "q", "v", "tau", "F", "F_hat", "x", "xi_d", "F_T_bar", "F_T_hat", "e_N_dot", "y_a")


@pytest.fixture(scope="module")
def run():
    setup = scn.build(scn.load_scenario("wall-contact"), duration=0.3)
    return setup, scn.run(setup, progress=False)


def test_required_keys_and_shapes(run):
    setup, log = run
    tele = setup.tele
    K = int(round(0.3 / setup.dt))
    for key in REQUIRED:
        assert key in log, key
        assert len(log[key]) == K, key
    assert log["q"].shape == (K, tele.nv) and log["F_T_bar"].shape == (K, 2 * tele.m)
    assert np.allclose(np.diff(log["t"]), setup.dt)
    assert np.array_equal(log["q"][0], setup.q0)


def test_F_T_bar_is_S_Jf_F(run):
    """At a knot row (where J and J M^-1 are evaluated) F_T = J_f F and F_T_bar = S J_f F
    to rounding; and deriving every row (spacing 0) gives the same at any row."""
    setup, log = run
    tele = setup.tele
    stride = int(round(KNOT_SPACING / setup.dt))
    k = stride * (len(log["t"]) // (2 * stride))
    every = Log(dict(log._arrays), log.meta, tele)._derive(0, spacing=0)
    for row, derived in ((k, log), (k + stride // 2, every)):
        snap = tele.compute(log["q"][row], log["v"][row])
        assert np.allclose(derived["F_T"][row], snap.Jf @ log["F"][row], rtol=1e-10, atol=1e-12)
        assert np.allclose(derived["F_T_bar"][row], apply_S(snap.Jf @ log["F"][row]), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name", ["free-motion", "rigid-contact-feedback"])
def test_derived_rows_between_knots(name):
    """The spline through the knots against every row evaluated (the log's derived keys
    and the summary's tool-point forces), over a run's first 2 s
    (the release off the start pose, the fastest motion; on the table, the impact, where
    v jumps): within 1e-4 of the signal's largest value, below what any printed figure of
    the summary or the condition report resolves (relative errors >= 1e-3, bounds at a
    1.5 margin). A spline through values 0.02 s apart whose fourth derivative is of the
    motion's own rate (< 1 Hz here) is far closer; the bound holds the impact's kink."""
    setup = scn.build(scn.load_scenario(name), duration=2.0)
    log = scn.run(setup, progress=False)
    exact = Log(dict(log._arrays), log.meta, setup.tele)._derive(0, spacing=0)
    for key in ("F_T", "F_T_bar", "xdot"):
        assert np.max(np.abs(log[key] - exact[key])) < 1e-4 * np.max(np.abs(exact[key])), key
    # the summary's tool-point forces and velocity, the same way
    splined, every = tool_forces(log, setup.tele), tool_forces(log, setup.tele, spacing=0.0)
    for got, want in zip(splined[1:], every[1:]):
        assert np.max(np.abs(got - want)) <= 1e-4 * np.max(np.abs(want))   # free motion: no contact, 0


def test_row_k_torque_is_computed_from_row_k_state(run):
    setup, log = run
    c = scn.build(setup.scenario).controller
    c.reset(log["q"][0], log["v"][0], log["t"][0])
    for k in range(5):
        assert np.array_equal(c.step(log["t"][k], log["q"][k], log["v"][k]), log["tau"][k])


def test_save_load_round_trip_exact(run, tmp_path):
    _, log = run
    path = log.save(tmp_path / "run.npz")
    back = Log.load(path)
    assert set(back) == set(log)
    for key in log:
        assert np.array_equal(back[key], log[key]), key
        assert back[key].dtype == log[key].dtype
    assert back.meta["scenario"]["name"] == "wall-contact"
    assert back.meta["gains"] == log.meta["gains"]
    assert {"redteleop", "pinocchio", "numpy"} <= set(back.meta["versions"])
    assert back.meta["robot_files"]["panda"].startswith("# Franka")
