"""The summary table (``redteleop.analysis.metrics.format_summary``): rows aligned under
their block's header, units in the labels, and what "late" means said."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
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


def test_the_null_space_error_has_one_unit_in_the_table_and_the_figure():
    """e_N_dot = P (g - theta_f), (71), with theta_f = M theta_dot (16): a joint momentum, in
    N m s. The summary's row and the figure's axis say the same label, with that unit."""
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from redteleop.plots import panel_e_N_dot

    t = np.arange(5) * 1e-3
    log = {"t": t, "e_N_dot": np.ones((5, 4))}
    fig, ax = plt.subplots()
    panel_e_N_dot(ax, log, SimpleNamespace(slices=(slice(0, 2), slice(2, 4))))
    axis = ax.get_ylabel()
    plt.close(fig)
    table = format_summary({"e_N_dot_initial": 1.0, "e_N_dot_final": 1.0, "e_N_dot_late_rms": 1.0, "e_N_dot_max": 1.0})
    row = next(line for line in table.splitlines() if line.startswith("||e_N_dot||"))
    peak = next(line for line in table.splitlines() if line.startswith("max ||e_N_dot||"))
    assert axis == "||e_N_dot|| (N m s)"
    assert row[:LABEL_WIDTH].rstrip() == axis and peak[:LABEL_WIDTH].rstrip() == f"max {axis}"
