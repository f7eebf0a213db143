"""The summary table (``redteleop.analysis.metrics.format_summary``): rows aligned under
their block's header, units in the labels, and what "late" means said."""

from __future__ import annotations

import pytest

from redteleop.analysis.metrics import LABEL_WIDTH, format_summary, summary
from redteleop.sim import scenario as scn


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
