"""Issue 16: gains that meet Theorems 1 and 2, the condition report, the gain advisor.

The forces are the study's own (``benchmarks/gains_study.py``): a 100 N/m hand moving 2 cm
at 0.1-0.27 Hz on the master and a 1.5-3 N sinusoidal push (0.6-1.3 rad/s) on the slave's
tool point, both persistent, smooth, and not a shipped scenario's.

Thresholds, from the physics of the law:
- e_T decays like exp(-t) (44), (45) once the observer (64) converges, so over the last
  quarter of an 8 s run (t > 6 s, e^-6 ~ 1/400 of a start of ~0.1) the errors are at the
  observers' discrete-time floor (~1e-4 at dt = 1e-3, the sgn chatter). 2e-3 rad and
  5e-3 m (the issue's bars) are an order of magnitude above that floor and below what a
  violated Theorem 2 leaves: with beta3 = 2 on rows whose bound is ~10 the estimate of
  F_T_bar lags its orientation rows and e_2's orientation stalls near 1e-2 rad.
- The report compares gains with bounds measured on the same log, so "held" / "violated"
  are the theorems' inequalities, not thresholds of ours.
"""

from __future__ import annotations

import shlex

import numpy as np
import pytest

from benchmarks.gains_study import OLD_GAINS, run
from redteleop import Gains, Log, RedundantTeleopController, Teleoperator
from redteleop.controllers.paper import check_gains, task_rows
from redteleop.errors import GainError, RedteleopError
from redteleop.analysis.conditions import condition_report, format_conditions, rate_bound
from redteleop.analysis.metrics import error_parts
from redteleop.studies.tune import tune

PAIRS = [("panda", "panda"), ("panda", "xarm7")]


@pytest.fixture(scope="module", params=PAIRS, ids=["-".join(p) for p in PAIRS])
def pose_runs(request):
    """Old and new default gains on the same pose-task run."""
    master, slave = request.param
    return {label: run(master, slave, "pose", gains) for label, gains in
            (("old", Gains(**OLD_GAINS)), ("new", Gains()))}


def test_new_defaults_converge_in_rotation(pose_runs):
    """With the default gains, the orientation parts of e_1 and e_2 reach the discrete-time
    floor (late RMS < 2e-3 rad) and the position parts stay < 5e-3 m; with the old defaults
    the orientation part of e_2 stalls above 2e-3 rad (so the bar tells them apart)."""
    tele, log = pose_runs["new"]
    e = error_parts(log, tele.m)
    assert e["e2_orientation_late_rms"] < 2e-3 and e["e1_orientation_late_rms"] < 2e-3, e
    assert e["e2_position_late_rms"] < 5e-3 and e["e1_position_late_rms"] < 5e-3, e
    tele, log = pose_runs["old"]
    assert error_parts(log, tele.m)["e2_orientation_late_rms"] > 2e-3


def test_report_flags_the_old_defaults(pose_runs, tmp_path):
    """The old beta3 = 2 violates Theorem 2 (70) on the orientation rows of this run; the
    new defaults meet every condition the report evaluates on theirs. A saved and loaded
    log gives the same report (gains, teleoperator and delta from its metadata)."""
    tele, log = pose_runs["old"]
    old = condition_report(log, tele)
    assert condition_report(Log.load(log.save(tmp_path / "old.npz"))) == old
    violated = {c.name for c in old if not c.held}
    assert any("beta3 >" in name and "orientation" in name for name in violated), format_conditions(old)
    for c in old:
        assert c.margin == pytest.approx(c.lhs - c.rhs) and c.held == (c.lhs > c.rhs)
    tele, log = pose_runs["new"]
    new = condition_report(log, tele)
    assert all(c.held for c in new), format_conditions(new)
    assert "VIOLATED" in format_conditions(old) and "VIOLATED" not in format_conditions(new)


def test_advisor_gains_pass_check_gains_and_the_report():
    """The advisor's gains pass check_gains at the scenario's dt and every condition on a
    run of the scenario they were tuned on (the advisor's own verifying run, rerun here),
    with its margin over the bounds it sized them on."""
    from redteleop.sim import scenario as scn

    advice = tune("joint-limit", task="pose", duration=4.0)
    check_gains(advice.gains, 1e-3, 6)
    setup = scn.build(scn.apply_settings(scn.load_scenario("joint-limit"),
                                         [scn.parse_setting(s) for s in advice.settings]))
    assert setup.tele.task == "pose" and setup.duration == 4.0
    assert setup.controller.gains.beta3 == advice.gains.beta3  # the flags give exactly those gains
    log = scn.run(setup, progress=False)
    report = condition_report(log, setup.tele)
    assert all(c.held for c in report), format_conditions(report)


def test_per_row_gains_layout():
    """beta3, beta4 take a scalar, 2m values or the task default (position rows, orientation
    rows); check_gains names a bad one."""
    g = Gains()
    assert task_rows(6) == ("position",) * 3 + ("orientation",) * 3 + ("position",) * 3 + ("orientation",) * 3
    pos, ori = g.diagonal("beta3", 6)[[0, 3]]
    assert ori > pos and np.all(g.diagonal("beta3", 3) == pos)
    assert np.all(Gains(beta3=7.0).diagonal("beta3", 6) == 7.0)
    tele = Teleoperator("panda", "panda", task="position")
    with pytest.raises(GainError, match="beta4.*6 diagonal entries"):
        RedundantTeleopController(tele, 1e-3, Gains(beta4=[1.0] * 12))
    with pytest.raises(GainError, match="gain beta3 must be a positive number or a list of positive numbers"):
        RedundantTeleopController(tele, 1e-3, Gains(beta3=[1.0, 1.0, -1.0, 1.0, 1.0, 1.0]))


def test_rate_bound_of_a_sinusoid():
    """sup|x_dot| + sup|x_ddot| of a sin(w t) is a w + a w^2, through the chatter of a
    step-rate square wave of 1e-3 (what the sgn terms add) and within the window's bias."""
    dt, w, a = 1e-3, 1.3, 2.0
    t = np.arange(0.0, 10.0, dt)
    x = a * np.sin(w * t) + 1e-3 * (-1.0) ** np.arange(len(t))
    got = rate_bound(x[:, None], dt)[0]
    assert got == pytest.approx(a * w + a * w * w, rel=0.02)
    with pytest.raises(RedteleopError, match="fewer than"):
        rate_bound(x[:10, None], dt)


def test_scalar_and_per_row_gains_give_the_same_torques():
    """A scalar beta3, beta4 and 2m copies of it are the same law: equal torques, bit for
    bit, over a closed-loop pose run (the kernel reads the per-row slice either way)."""
    from redteleop import simulate
    from redteleop.forces import SpringOperator

    tele = Teleoperator("panda", "panda", task="pose")
    taus = []
    for gains in (Gains(beta3=3.0, beta4=0.5), Gains(beta3=[3.0] * 12, beta4=[0.5] * 12)):
        log = simulate(tele, RedundantTeleopController(tele, 1e-3, gains), tele.q_home + 0.05, None, 0.3, 1e-3,
                       SpringOperator(tele.master), progress=False)
        taus.append(log["tau"])
    assert np.array_equal(*taus)


def test_cli_run_prints_the_conditions_and_tune_prints_the_flags(capsys):
    """``redteleop run`` prints the report after its summary (and says why not on a run
    shorter than the derivative window); ``redteleop tune`` prints the verified report and
    the --set flags, which ``run`` accepts; a margin <= 1 is one line, exit 2."""
    from redteleop import cli

    assert cli.main(["run", "joint-limit", "--duration", "0.05"]) == 0
    assert "conditions: not evaluated" in capsys.readouterr().out
    assert cli.main(["tune", "joint-limit", "--duration", "2", "--task", "pose"]) == 0
    out = capsys.readouterr().out
    # the pose task's 17 conditions, less the implicit joint observer's explicit-Euler one,
    # plus its sliding set's: 2 arms and 4 blocks of rows
    assert "VIOLATED" not in out and "22 of 22 held (observer implicit)" in out
    command = shlex.split(out.strip().splitlines()[-1])
    assert command[:3] == ["redteleop", "run", "joint-limit"]
    flags = command[4::2]
    assert flags[:2] == ["task=pose", "duration=2"] and flags[2].startswith("gains.beta1=")
    assert flags[3].startswith("gains.beta3=[")
    assert cli.main(command[1:]) == 0
    assert "22 of 22 held (observer implicit)" in capsys.readouterr().out
    assert cli.main(["tune", "joint-limit", "--margin", "0.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "margin must be a number > 1" in err[0]
