"""The rough edges a new user meets in the first hour: gains of the wrong type, the
``list`` and ``--help`` texts, the summary table's layout and units, option help texts,
no progress bar off a terminal."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from redteleop import GainError, Gains, cli
from redteleop.controllers.paper import check_gains
from redteleop.sim import scenario as scn
from redteleop.analysis.metrics import LABEL_WIDTH, format_summary, summary


@pytest.mark.parametrize("kwargs, fault", [
    ({"B_T": "abc"}, "gain B_T must be a positive number or a list of positive numbers, got 'abc'"),
    ({"B_T": "8"}, "gain B_T must be a positive number or a list of positive numbers, got '8'"),
    ({"C_T": [16.0, "x"]}, "gain C_T"),
    ({"Ks": True}, "gain Ks must be a positive number, got True"),
    ({"observers": "no"}, "gain observers must be True or False, got 'no'"),
    ({"k": "ab"}, "gain k must be two positive numbers"),
])
def test_gains_of_the_wrong_type(kwargs, fault):
    with pytest.raises(GainError, match=fault.replace("(", r"\(").replace(")", r"\)")):
        Gains(**kwargs)


def test_numpy_scalar_gains_are_numbers():
    """np.float32(50) is a number: accepted, stored as a float, and passes check_gains."""
    g = Gains(Ks=np.float32(50), K_N=np.int64(10), observers=np.bool_(False))
    assert g.Ks == 50.0 and type(g.Ks) is float and g.observers is False
    check_gains(g, 1e-3, 3)


def test_list_shortens_at_word_boundaries(capsys):
    assert cli.main(["list"]) == 0
    for line in capsys.readouterr().out.splitlines()[1:]:
        if not line.startswith("  "):
            continue
        name, text = line.split(maxsplit=1)
        full = " ".join(scn.load_scenario(name)["description"].split())
        shown = text.removesuffix(" ...")
        assert full.startswith(shown), (shown, full)
        assert len(full) == len(shown) or full[len(shown)] in " .;,", f"cut mid-word: {shown!r}"


def test_help_has_no_markup_and_every_option_a_help_text(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "`" not in capsys.readouterr().out
    parser = cli._parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in subs.choices.items():
        for action in sub._actions:
            if not isinstance(action, argparse._HelpAction):
                assert action.help, f"redteleop {name} {action.dest}: no help text"


@pytest.fixture(scope="module")
def pose_run():
    setup = scn.build(scn.load_scenario("free-motion"), task="pose", duration=0.2)
    return setup, scn.run(setup, progress=False)


def test_summary_table_is_aligned_with_units(pose_run):
    """Two blocks, each row as wide as its block's header (every value under a header of
    its own kind: the signals' initial / final / late RMS, then one figure per line); the
    pose task's errors are labelled (m, rad); the table says what "late" is."""
    setup, log = pose_run
    lines = format_summary(summary(log, setup.tele), "title").splitlines()
    gap = lines.index("")
    header, rows, foot = lines[1], lines[2:gap], lines[-1]
    header2, rows2 = lines[gap + 1], lines[gap + 2:-1]
    assert header.split() == ["signal", "initial", "final", "late", "RMS"] and header2.split() == ["figure", "value"]
    assert all(len(r) == len(header) for r in rows), [r for r in rows if len(r) != len(header)]
    assert all(len(r) == len(header2) for r in rows2), [r for r in rows2 if len(r) != len(header2)]
    assert all(len(r[:LABEL_WIDTH].rstrip()) < LABEL_WIDTH for r in rows + rows2)  # labels never run into values
    assert rows[0].startswith("||e1|| tracking (m, rad)") and rows[1].startswith("||e2|| coordination (m, rad)")
    assert foot == "(late: the last 25 % of the run's rows)"


def test_no_progress_bar_off_a_terminal(capfd):
    """5000 steps (where the bar would start) from a script whose stderr is not a tty."""
    import redteleop

    setup = scn.build(scn.load_scenario("free-motion"), duration=5.0)
    redteleop.simulate(setup.tele, setup.controller, setup.q0, duration=5.0, operator=setup.operator)
    assert capfd.readouterr().err == ""


def test_benchmark_help_runs_nothing():
    """``live_view.py --help`` prints its usage and exits, without starting a viewer."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "benchmarks" / "live_view.py"
    proc = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and proc.stdout.startswith("usage:") and "--browser" in proc.stdout
    assert "display of both arms" not in proc.stdout and "http" not in proc.stdout
