"""The condition report's rows: for each theorem's condition, the component it names as
binding (the one with the least margin, on bounds whose components disagree), the numbers
it compares, the control step it checks explicit Euler against (logs that record dt, and
older ones that do not), and the window over which it measures the forces' rates."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from redteleop.analysis.conditions import (Bounds, Condition, Report, condition_report, conditions, control_dt,
                                           explain, measure_bounds, row_blocks, row_labels)
from redteleop.law.params import Gains
from redteleop.sim.simulation import Log

#: arms of different n (3 master joints, 2 slave joints): a slice of the wrong arm shows
N = (3, 2)
#: the Euler gains distinct from one another, so that a swapped row shows
EULER = {"Ks": 40.0, "K_T": 60.0, "K_N": 12.0}


def rows(report, theorem: str) -> list[Condition]:
    return [c for c in report if c.theorem == theorem]


def one(report, name: str) -> Condition:
    found = [c for c in report if c.name == name]
    assert len(found) == 1, [c.name for c in report]
    return found[0]


# -- the binding component, on hand-picked bounds whose components disagree ------------------

#: Theorem 1 and the sliding set per joint: the largest bound is never the first, last or
#: smallest one, and the slave's is its own first joint (not the run's largest).
F = np.array([4.0, 9.0, 1.0, 7.0, 2.0])
F_STEP = np.array([3.0, 1.0, 8.0, 6.0, 9.0])
#: Theorem 2 (m = 3): per block, the row of least margin is neither the largest bound,
#: the smallest beta3 nor the smallest bound, and beta3 + beta4 binds on another row
BETA3 = (10.0, 6.0, 4.0, 12.0, 5.0, 3.0)
BETA4 = (1.0, 9.0, 0.5, 5.0, 0.1, 3.0)
F_T_BAR = np.array([8.0, 5.0, 1.0, 9.0, 4.2, 0.5])
F_T_BAR_STEP = np.array([2.0, 15.5, 1.0, 16.0, 0.5, 7.0])


def hand_report(observer: str = "paper") -> Report:
    gains = Gains(beta1=8.5, beta2=0.5, beta3=BETA3, beta4=BETA4, observer=observer, **EULER)
    return conditions(gains, Bounds(F, F_T_BAR, 0.3, F_STEP, F_T_BAR_STEP), N, 3, 1e-3, 0.05)


@pytest.mark.parametrize("observer", ["paper", "implicit"])
def test_theorem_1_names_each_arms_joint_with_the_largest_bound(observer):
    """beta1 and beta1 + beta2 share a left side, so the least margin is the largest bound
    sup|F_dot_j| + sup|F_ddot_j|: the master's joint 2 (9), the slave's joint 1 (7, its own
    first joint, numbered within the slave)."""
    report = hand_report(observer)
    for c in rows(report, "Theorem 1 (41)") + rows(report, "Theorem 1, sgn gain of (37)"):
        arm = "master" if "master" in c.name else "slave"
        assert (c.where, c.rhs) == {"master": ("master joint 2", 9.0), "slave": ("slave joint 1", 7.0)}[arm], c
    assert [c.lhs for c in rows(report, "Theorem 1 (41)")] == [8.5, 8.5]
    assert [c.lhs for c in rows(report, "Theorem 1, sgn gain of (37)")] == [9.0, 9.0]
    # beta1 = 8.5 < 9 on the master, > 7 on the slave; beta1 + beta2 = 9 is not > 9
    assert [c.held for c in rows(report, "Theorem 1 (41)")] == [False, True]
    assert [c.held for c in rows(report, "Theorem 1, sgn gain of (37)")] == [False, True]


@pytest.mark.parametrize("label, block, where, lhs, rhs", [
    ("beta3", "e1 position", "e1 position y", 6.0, 5.0),              # margins 2, 1, 3
    ("beta3 + beta4", "e1 position", "e1 position x", 11.0, 8.0),     # margins 3, 10, 3.5
    ("beta3", "e2 position", "e2 position y", 5.0, 4.2),              # margins 3, 0.8, 2.5
    ("beta3 + beta4", "e2 position", "e2 position y", 5.1, 4.2),      # margins 8, 0.9, 5.5
])
def test_theorem_2_names_the_row_of_least_margin_in_each_block(label, block, where, lhs, rhs):
    """Per-row beta3, beta4: the binding row of a block is the one whose gain beats its
    bound by the least, not the one with the largest bound or the smallest gain."""
    c = one(hand_report(), f"{label} > sup|dF_T_bar| + sup|d2F_T_bar| ({block})")
    assert (c.where, c.lhs, c.rhs) == (where, pytest.approx(lhs), rhs)
    assert c.margin == pytest.approx(lhs - rhs) and c.held


@pytest.mark.parametrize("name, where, lhs, rhs", [
    ("beta1 + beta2 > max|F_k - F_k-1| / dt (master joints)", "master joint 3", 9.0, 8.0),
    ("beta1 + beta2 > max|F_k - F_k-1| / dt (slave joints)", "slave joint 2", 9.0, 9.0),
    ("beta3 + beta4 > max|dF_T_bar per step| / dt (e1 position)", "e1 position y", 15.0, 15.5),   # margins 9, -0.5, 3.5
    ("beta3 + beta4 > max|dF_T_bar per step| / dt (e2 position)", "e2 position z", 6.0, 7.0),     # margins 1, 4.6, -1
])
def test_the_sliding_set_names_its_own_binding_component(name, where, lhs, rhs):
    """The implicit observers' condition reads the raw rates per step (F_step, F_T_bar_step),
    whose binding components are not those of Theorems 1 and 2's smoothed bounds."""
    c = one(hand_report("implicit"), name)
    assert (c.theorem.endswith("sliding set"), c.where, c.lhs, c.rhs) == (True, where, pytest.approx(lhs), rhs)
    assert c.held == (lhs > rhs)


def test_the_sliding_set_is_the_implicit_observers_only():
    assert not [c for c in hand_report("paper") if "sliding set" in c.theorem]
    assert len([c for c in hand_report("implicit") if "sliding set" in c.theorem]) == 2 + 2


@pytest.mark.parametrize("m", [3, 6])
@pytest.mark.parametrize("seed", range(4))
def test_every_reported_component_has_the_least_margin_of_its_group(m, seed):
    """On random per-component bounds and gains, every row the report names is, of the
    components it stands for (an arm's joints, a block's rows), one with the least margin,
    its lhs and rhs that component's gain and bound."""
    rng = np.random.default_rng(seed)
    beta3, beta4 = tuple(rng.uniform(1, 10, 2 * m)), tuple(rng.uniform(0, 3, 2 * m))
    gains = Gains(beta3=beta3, beta4=beta4, observer="implicit")
    bounds = Bounds(*[rng.uniform(0, 10, k) for k in (sum(N), 2 * m)], 0.3, *[rng.uniform(0, 12, k) for k in (sum(N), 2 * m)])
    report = conditions(gains, bounds, N, m, 1e-3, 0.05)
    blocks = dict(row_blocks(m))
    labels = row_labels(m)
    sums = np.add(beta3, beta4)
    checked = 0
    for c in report:
        if c.theorem.startswith(("Theorem 1", "implicit (37)")):
            arm, j = c.where.split(" joint ")
            group = np.arange(N[0]) if arm == "master" else N[0] + np.arange(N[1])
            b = bounds.F if c.theorem.startswith("Theorem 1") else bounds.F_step
            assert c.rhs == b[group[int(j) - 1]] == b[group].max(), c
        elif c.theorem.startswith(("Theorem 2", "implicit (64)")):
            group = blocks[c.name[c.name.rindex("(") + 1:-1]]
            i = labels.index(c.where)
            beta = np.asarray(beta3) if c.name.startswith("beta3 >") else sums
            b = bounds.F_T_bar if c.theorem.startswith("Theorem 2") else bounds.F_T_bar_step
            assert i in group and (c.lhs, c.rhs) == (pytest.approx(beta[i]), b[i]), c
            assert c.margin == pytest.approx(np.min(beta[group] - b[group])), c
        else:
            continue
        checked += 1
    assert checked == 2 * 2 + 2 * len(blocks) + 2 + len(blocks)  # per arm: 2 + 1; per block: 2 + 1


def test_remark_2_compares_the_runs_smallest_sigma_with_delta():
    c = one(hand_report(), "min sigma_min(J_f) > delta")
    assert (c.lhs, c.rhs, c.held, c.where) == (0.3, 0.05, True, "")
    no_sigma = conditions(Gains(), Bounds(F, F_T_BAR, float("nan")), N, 3, 1e-3, 0.05)
    assert not rows(no_sigma, "Remark 2")


def test_a_condition_at_equality_is_not_held():
    """The sufficient conditions are strict (beta1 > bound): beta1 equal to the largest bound
    is violated, with margin 0."""
    c = rows(conditions(Gains(beta1=9.0), Bounds(F, F_T_BAR, 0.3), N, 3, 1e-3, 0.05), "Theorem 1 (41)")[0]
    assert (c.lhs, c.rhs, c.margin, c.held) == (9.0, 9.0, 0.0, False)


# -- explicit Euler ----------------------------------------------------------------------------

#: (B_T, C_T) per row: s^2 + B s + C has roots -4 (double), -10 and -20, -1 +- 10 i, -1 (double)
TARGET = ((8.0, 30.0, 2.0, 8.0, 2.0, 8.0), (16.0, 200.0, 101.0, 16.0, 1.0, 16.0))


@pytest.mark.parametrize("observer", ["paper", "implicit"])
def test_explicit_euler_rows_at_the_control_step(observer):
    """2 > (K + 1) dt for each observer gain that explicit Euler integrates (not the implicit
    observer's K_s: backward Euler), 2 > K_N dt, and the target system's worst eigenvalue
    |1 + dt lambda| over the rows: at dt = 0.01, the complex pair -1 +- 10 i of row 3
    (|0.99 +- 0.1 i|), worse than the double root -1 of row 5 (0.99) and the others."""
    dt = 0.01
    gains = Gains(observer=observer, B_T=TARGET[0], C_T=TARGET[1], **EULER)
    report = conditions(gains, Bounds(F, F_T_BAR, 0.3), N, 3, dt, 0.05)
    euler = {c.name: c.rhs for c in rows(report, "explicit Euler")}
    want = {"2 > (K_T + 1) dt": 61 * dt, "2 > (K_N) dt": 12 * dt, "1 > |1 + dt lambda(B_T, C_T)|": np.hypot(1 - dt, 10 * dt)}
    if observer == "paper":
        want["2 > (Ks + 1) dt"] = 41 * dt
    assert euler == pytest.approx(want)
    assert all(c.lhs == (1.0 if "lambda" in c.name else 2.0) for c in rows(report, "explicit Euler"))


# -- the control step, and the rows' spacing ------------------------------------------------

ROW_DT = 5e-3
#: sin(w t) of each column scaled by its amplitude: the sup|x_dot| + sup|x_ddot| of a column is
#: amp (w + w^2), measured within the Savitzky-Golay window's 2 % bias (test_conditions.py)
W = 1.3
F_AMP = np.array([1.0, 3.0, 2.0, 0.5, 1.5])
F_T_BAR_AMP = np.array([0.2, 0.6, 0.4, 0.5, 0.1, 0.3])


def sine_log(meta: dict, row_dt: float = ROW_DT, duration: float = 10.0, ripple: float = 0.0) -> Log:
    """A log of sinusoidal forces (no teleoperator needed: F_T_bar is given) and the metadata
    given; ``ripple`` adds a 25 Hz sinusoid of that amplitude to every column."""
    t = np.arange(0.0, duration, row_dt)
    wave = np.sin(W * t)[:, None] + ripple * np.sin(2 * np.pi * 25.0 * t)[:, None]
    return Log({"t": t, "F": wave * F_AMP, "F_T_bar": wave * F_T_BAR_AMP}, meta)


TELE = SimpleNamespace(n=N, m=3, delta=0.05)


def report_of(log: Log, **kwargs) -> Report:
    return condition_report(log, TELE, gains=kwargs.pop("gains", Gains(observer="paper", **EULER)), **kwargs)


@pytest.mark.parametrize("meta, dt", [
    ({"dt": 1e-3, "log_every": 5}, 1e-3),   # recorded: the rows are 5 steps apart
    ({"log_every": 5}, 1e-3),               # an older log without dt: rows' spacing / log_every
    ({"log_every": 1}, ROW_DT),
    ({}, ROW_DT),                           # older still: every step logged
    ({"dt": 1e-3}, 1e-3),                   # the recorded dt, whatever the rows' spacing
])
def test_euler_is_checked_at_the_control_step_of_old_and_new_logs(meta, dt):
    """The explicit-Euler rows use the control step, which is the rows' spacing only when
    every step was logged; the forces' rates use the rows' spacing (the same bounds in every
    case: the rows are the same)."""
    log = sine_log(meta)
    assert control_dt(log) == pytest.approx(dt)
    report = report_of(log)
    euler = {c.name: c.rhs for c in rows(report, "explicit Euler")}
    assert euler["2 > (Ks + 1) dt"] == pytest.approx(41 * dt) and euler["2 > (K_N) dt"] == pytest.approx(12 * dt)
    lam = 1.0 + dt * np.roots([1.0, 8.0, 16.0])  # the default B_T = 8, C_T = 16: a double root -4
    assert euler["1 > |1 + dt lambda(B_T, C_T)|"] == pytest.approx(np.max(np.abs(lam)))
    slave = one(report, "beta1 > sup|F_dot| + sup|F_ddot| (slave joints)")
    assert slave.rhs == pytest.approx(F_AMP[4] * (W + W * W), rel=0.02)


def test_rates_are_measured_at_the_rows_spacing():
    """Rows 5 ms apart from a run at dt = 1 ms (log_every = 5): the derivatives are taken over
    the rows' 5 ms, so every bound is amp (w + w^2), not five times off; the per-step rates
    likewise, max |sin(w t_k) - sin(w t_k-1)| / (5 ms) <= amp w."""
    bounds = measure_bounds(sine_log({"dt": 1e-3, "log_every": 5}))
    assert bounds.F == pytest.approx(F_AMP * (W + W * W), rel=0.02)
    assert bounds.F_T_bar == pytest.approx(F_T_BAR_AMP * (W + W * W), rel=0.02)
    assert bounds.F_step == pytest.approx(F_AMP * W, rel=1e-3)
    assert bounds.F_T_bar_step == pytest.approx(F_T_BAR_AMP * W, rel=1e-3)


def test_the_binding_rows_of_a_logged_run():
    """From the log's arrays to the report: the master's joint 2 and the slave's joint 2
    (the largest amplitudes) bind Theorem 1 and the sliding set; with scalar beta3 + beta4,
    the largest amplitude of each block binds Theorem 2 (e1 y, e2 x)."""
    gains = Gains(observer="implicit", beta3=2.0, beta4=0.5)
    report = condition_report(sine_log({"dt": 1e-3, "log_every": 5}), TELE, gains=gains)
    where = {c.name: c.where for c in report if c.where}
    for arm, joint in (("master", 2), ("slave", 2)):
        assert where[f"beta1 > sup|F_dot| + sup|F_ddot| ({arm} joints)"] == f"{arm} joint {joint}"
        assert where[f"beta1 + beta2 > max|F_k - F_k-1| / dt ({arm} joints)"] == f"{arm} joint {joint}"
    for block, row in (("e1 position", "e1 position y"), ("e2 position", "e2 position x")):
        assert where[f"beta3 > sup|dF_T_bar| + sup|d2F_T_bar| ({block})"] == row
        assert where[f"beta3 + beta4 > max|dF_T_bar per step| / dt ({block})"] == row


def test_a_recorded_gains_table_without_observer_is_the_explicit_law():
    """A log made before ``observer`` existed ran the explicit law: its report has the
    (Ks + 1) dt row and no sliding set."""
    report = condition_report(sine_log({"dt": 1e-3, "gains": {"beta1": 9.0, **EULER}}), TELE)
    assert report.observer == "paper" and one(report, "2 > (Ks + 1) dt").rhs == pytest.approx(41e-3)
    assert not [c for c in report if "sliding set" in c.theorem]


# -- the measured window and the smoothing ---------------------------------------------------

def test_bounds_are_measured_on_the_tail_and_sigma_over_the_whole_run():
    """tail = 0.25 of a 10 s run: the forces' rates from t >= 7.5 s (a burst 10x larger that
    ends at 5 s is left out, the window's 0.2 s far from either), sigma_min the run's smallest
    (at its start, outside the tail: Remark 2 holds over the whole run)."""
    log = sine_log({"dt": ROW_DT})
    t = log["t"]
    burst = np.where(t < 5.0, 10.0, 1.0)[:, None]
    log._arrays["F"] = log["F"] * burst
    log._arrays["F_T_bar"] = log["F_T_bar"] * burst
    log._arrays["sigma_min"] = 0.5 + 0.1 * t
    bounds = measure_bounds(log, tail=0.25)
    assert bounds.F == pytest.approx(F_AMP * (W + W * W), rel=0.02)
    assert bounds.F_T_bar == pytest.approx(F_T_BAR_AMP * (W + W * W), rel=0.02)
    assert np.all(bounds.F_step <= F_AMP * W * (1 + 1e-9))
    assert bounds.sigma_min == 0.5


def test_the_per_step_rate_is_the_largest_jump_in_the_tail():
    """A force held constant but for a jump of 0.3 at t = 8 s: the rate 0.3 / (5 ms) = 60,
    exactly; a jump of 5 at t = 2 s, before the tail, is not counted."""
    log = sine_log({"dt": ROW_DT})
    F = log["F"].copy()
    t = log["t"]
    F[:, 1] = 1.0
    F[t >= 8.0, 1] += 0.3
    F[t >= 2.0, 1] += 5.0
    log._arrays["F"] = F
    assert measure_bounds(log).F_step[1] == pytest.approx(0.3 / ROW_DT, rel=1e-9)


def test_the_report_smooths_over_the_window_it_is_given():
    """A 25 Hz ripple (amplitude 1e-3, the sgn chatter's kind) on slow forces: the default
    0.2 s window (cutoff ~6 Hz) leaves the slow forces' bound (within 2 %); a 0.02 s window
    (cutoff ~60 Hz) passes the ripple, whose rates 1e-3 (157 + 157^2) ~ 25 more than double
    every bound."""
    log = sine_log({"dt": 1e-3}, row_dt=1e-3, ripple=1e-3)
    slave = "beta1 > sup|F_dot| + sup|F_ddot| (slave joints)"
    smooth = one(report_of(log), slave).rhs
    assert smooth == pytest.approx(F_AMP[4] * (W + W * W), rel=0.02)
    assert one(report_of(log, smoothing=0.02), slave).rhs > 2 * smooth


# -- the stated causes --------------------------------------------------------------------------

def test_a_cause_is_given_only_to_violated_force_rate_conditions():
    """A run with rigid contact (Assumption 2 broken): a violated Theorem 1 row is excused
    by it, a violated Euler row (a gain's fault, not the forces') and a held row are not."""
    log = Log({"t": np.arange(0.0, 10.0, 1e-3)}, {"scenario": {"plant": "mujoco", "objects": [{"type": "box"}]}})
    report = Report([Condition("rate", "Theorem 1 (41)", 1.0, 2.0, -1.0, False, "master joint 1"),
                     Condition("rate", "Theorem 2 (70)", 3.0, 2.0, 1.0, True, "e1 position x"),
                     Condition("euler", "explicit Euler", 2.0, 3.0, -1.0, False, "")], observer="paper")
    causes = [c.cause for c in explain(report, log)]
    assert "rigid contact" in causes[0] and causes[1:] == ["", ""]
