"""The condition report (offline diagnostic): the control step it checks explicit Euler
against, derivatives whose cost and value do not depend on dt, and the stated cause of a
violation whose theorem's assumptions the run does not meet."""

from __future__ import annotations

import numpy as np
import pytest

from redteleop.analysis.conditions import condition_report, format_conditions, known_causes, rate_bound
from redteleop.law.params import Gains
from redteleop.sim import scenario as scn
from redteleop.sim.simulation import Log


def test_log_every_changes_neither_dt_nor_verdicts():
    """A run logged every 40th step is checked at its control dt (Euler's (Ks + 1) dt =
    0.051 at dt = 1e-3, not 2.04 from the rows' 40 ms spacing) and every verdict is the
    one of the full log: the forces' content (< 6 Hz) is resolved by 25 Hz rows."""
    # the explicit observer: its Euler row (Ks + 1) dt is the one that reads dt (the implicit
    # observer's linear part is backward Euler, with no such row)
    setup = scn.build(scn.apply_settings(scn.load_scenario("free-motion"), {"gains.observer": "paper"}), duration=3.0)
    full = condition_report(scn.run(setup, progress=False), setup.tele)
    sparse = condition_report(scn.run(setup, progress=False, log_every=40), setup.tele)
    assert [c.held for c in sparse] == [c.held for c in full] and all(c.held for c in full), \
        format_conditions(sparse)
    euler = {c.name: c.rhs for c in sparse if c.theorem == "explicit Euler"}
    assert euler["2 > (Ks + 1) dt"] == pytest.approx((Gains().Ks + 1.0) * 1e-3)


@pytest.mark.parametrize("dt", [1e-5, 1e-4, 1e-3])
def test_rate_bound_is_the_same_at_any_dt(dt):
    """sup|x_dot| + sup|x_ddot| of a sin(w t) is a w + a w^2 at every dt, through a square
    wave at the step rate (the sgn chatter): the block means cancel it and keep the
    sinusoid (gain 1 - 4e-5 at 1 Hz), within the window's own bias (2 %)."""
    w, a = 1.3, 2.0
    t = np.arange(0.0, 10.0, dt)
    x = a * np.sin(w * t) + 1e-3 * (-1.0) ** np.arange(len(t))
    assert rate_bound(x[:, None], dt)[0] == pytest.approx(a * w + a * w * w, rel=0.02)


def _meta_log(scenario: dict, channel: dict | None = None, duration: float = 10.0) -> Log:
    t = np.arange(0.0, duration, 1e-3)
    meta = {"dt": 1e-3, "scenario": scenario, **({"channel": channel} if channel else {})}
    return Log({"t": t}, meta)


@pytest.mark.parametrize("scenario, channel, words", [
    ({"plant": "mujoco", "objects": [{"type": "box"}]}, None, "rigid contact is not a smooth force (Assumption 2)"),
    ({"environment": {"type": "wall", "stiffness": 20000.0}}, None, "a stiff wall (20000 N/m)"),
    ({}, {"delay": [0.1, 0.1], "passivity": True}, "the passivity damper is an input the law does not model"),
    ({}, {"delay": [0.1, 0.1], "passivity": False}, "the network's delay and loss"),
    ({"operator": {"type": "spring", "ramp": 6.0}}, None, "includes the operator's 6 s ramp: run 12 s or longer"),
    ({"clutch": {"declutched": [[6.0, 7.0]]}}, None, "includes a clutch change"),
])
def test_known_causes(scenario, channel, words):
    """Each assumption a run breaks is read from its metadata (10 s run, window t >= 5 s)."""
    assert any(words in cause for cause in known_causes(_meta_log(scenario, channel))), \
        known_causes(_meta_log(scenario, channel))


def test_a_smooth_run_has_no_cause():
    """A soft wall, a spring operator whose ramp ends before the window: nothing to excuse."""
    assert known_causes(_meta_log({"environment": {"type": "wall", "stiffness": 400.0},
                                   "operator": {"type": "spring", "ramp": 1.0}})) == []


def test_a_run_shorter_than_its_ramp_says_so_on_each_violated_line():
    """free-motion for 1 s: the measured window (t >= 0.5 s) is the operator's 1 s ramp,
    whose force rates the defaults are not sized for. Each VIOLATED line names that cause;
    the same run for 3 s holds every condition."""
    setup = scn.build(scn.load_scenario("free-motion"), duration=1.0)
    text = format_conditions(condition_report(scn.run(setup, progress=False), setup.tele))
    violated = [line for line in text.splitlines() if line.startswith("VIOLATED")]
    assert violated, text
    assert all("(expected: the measured window (t >= 0.5 s) includes the operator's 1 s ramp" in line
               for line in violated), text
    assert text.splitlines()[-1].endswith(f"{len(violated)} violated ({len(violated)} with a stated cause: "
                                          "the theorems' assumptions do not hold on this run)")


@pytest.mark.parametrize("rows, window", [(400, 41), (41, 41), (1000, 5)])
def test_savgol_derivatives_are_scipys(rows, window):
    """The report's own Savitzky-Golay derivatives are scipy's (mode "interp", the ends
    included) on noisy data, to rounding."""
    from scipy.signal import savgol_filter

    from redteleop.analysis.conditions import savgol_derivatives

    y = np.random.default_rng(1).standard_normal((rows, 3)).cumsum(axis=0)
    d1, d2 = savgol_derivatives(y, window, 0.005)
    for got, deriv in ((d1, 1), (d2, 2)):
        want = savgol_filter(y, window, 3, deriv=deriv, delta=0.005, axis=0)
        assert np.allclose(got, want, rtol=1e-8, atol=1e-8 * np.max(np.abs(want)))


@pytest.mark.parametrize("rows", [201, 202, 203, 204, 260])
def test_a_run_just_longer_than_the_window_is_measured(rows):
    """A run of at least the derivative window (201 steps of 0.2 s at dt 1e-3, e.g. a run
    interrupted early) is measured, not refused and not a traceback: its block means are
    fewer than round(smoothing / block dt) | 1, so the window shrinks to the blocks there
    are. The bound of sin(3t) is sup|x_dot| + sup|x_ddot| = 3 + 9 sin(3 t_end) (within the
    smoothing's bias, 20 %)."""
    t = np.arange(rows) * 1e-3
    bound = rate_bound(np.sin(3.0 * t)[:, None], 1e-3)
    want = 3.0 + 9.0 * np.sin(3.0 * t[-1])
    assert np.all(np.isfinite(bound)) and abs(bound[0] - want) < 0.2 * want, (bound, want)
