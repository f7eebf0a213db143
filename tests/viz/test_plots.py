"""The run figure: its panels hold the logged signals, and logs without the paper's
signals (baselines) still plot."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from redteleop import plots  # noqa: E402
from redteleop.sim import scenario as scn  # noqa: E402
from redteleop.analysis.metrics import error_norms  # noqa: E402
from redteleop.sim.simulation import BASE_KEYS, Log  # noqa: E402


@pytest.fixture(scope="module")
def run():
    """A short real run with the assist contour (gamma = 1)."""
    setup = scn.build(scn.load_scenario("assist-circle"), duration=0.3)
    return setup, scn.run(setup)


def _axes(fig) -> dict:
    return {ax.get_gid(): ax for ax in fig.axes if ax.get_gid() in plots.PANELS}


def test_figure_has_every_panel_and_writes_a_png(run, tmp_path):
    setup, log = run
    out = tmp_path / "run.png"
    fig = plots.plot_run(log, setup.tele, out, scene=setup.scene)
    assert plots.panel_titles(fig) == plots.PANELS
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    axes = _axes(fig)
    for key, ax in axes.items():
        assert ax.get_xlabel() and ax.get_ylabel(), f"panel {key} has no axis labels"
        # the legend on the panel or on its twin (the sub-task panel's right axis)
        twins = [a for a in fig.axes if a.get_position().bounds == ax.get_position().bounds]
        assert any(a.get_legend() is not None for a in twins), f"panel {key} has no legend"
    assert axes["errors"].get_yscale() == "log" and axes["e_N_dot"].get_yscale() == "log"


def test_panels_plot_the_logged_signals(run):
    setup, log = run
    tele = setup.tele
    fig = plots.plot_run(log, tele, scene=setup.scene)
    axes = _axes(fig)
    e1, e2 = error_norms(log, tele.m)
    lines = {ln.get_label(): ln for ln in axes["errors"].get_lines()}
    k = len(log["t"]) - 1   # the figure keeps the last row
    e1_line = next(ln for lab, ln in lines.items() if lab.startswith("||e1||"))
    e2_line = next(ln for lab, ln in lines.items() if lab.startswith("||e2||"))
    assert e1_line.get_ydata()[-1] == pytest.approx(e1[k])
    assert e2_line.get_ydata()[-1] == pytest.approx(e2[k])
    # per joint of each arm: F, the raw F_hat and its 50 ms running mean
    for key, n in (("F_master", tele.n[0]), ("F_slave", tele.n[1])):
        assert len(axes[key].get_lines()) == 3 * n
    # the slave's mean lines end on the mean of F_hat over the last 50 ms of steps
    width = int(round(plots.FORCE_MEAN_WINDOW / setup.dt))
    means = [ln for ln in axes["F_slave"].get_lines() if ln.get_linestyle() == "-" and ln.get_alpha() is None]
    np.testing.assert_allclose([ln.get_ydata()[-1] for ln in means],
                               log["F_hat"][-width:, tele.slices[1]].mean(axis=0), rtol=1e-9, atol=1e-12)
    # the master's F lines (dashed) end on the logged F
    dashed = [ln for ln in axes["F_master"].get_lines() if ln.get_linestyle() == "--"]
    np.testing.assert_allclose([ln.get_ydata()[-1] for ln in dashed], log["F"][-1, :tele.n[0]])
    # the assist contour is drawn in the front view, in master task coordinates
    contour = next(ln for ln in axes["paths_yz"].get_lines() if ln.get_label().startswith("assist contour"))
    rel = setup.scene["contour"] - setup.tele.home_placements[0].translation
    np.testing.assert_allclose(contour.get_xdata()[:-1], rel[:, 1])


def test_baseline_log_still_plots(run, tmp_path):
    """A log with the base keys only (what a baseline controller logs)."""
    setup, log = run
    base = Log({k: log[k] for k in BASE_KEYS}, log.meta, setup.tele)
    fig = plots.plot_run(base, setup.tele, tmp_path / "base.png")
    assert plots.panel_titles(fig) == plots.PANELS
    axes = _axes(fig)
    for key in ("F_T", "e_N_dot"):
        assert not axes[key].get_lines(), key
        assert any("not in this log" in t.get_text() for t in axes[key].texts), key
    labels = [ln.get_label() for ln in axes["errors"].get_lines()]
    assert any(lab.startswith("||e2||") for lab in labels) and not any(lab.startswith("||e1||") for lab in labels)


def test_saved_log_plots_with_its_scene(run, tmp_path):
    """After a save/load the scene in meta holds lists; the figure reads it from there."""
    setup, log = run
    saved = Log.load(log.save(tmp_path / "run.npz"))
    fig = plots.plot_run(saved, setup.tele)
    labels = [ln.get_label() for ln in _axes(fig)["paths_yz"].get_lines()]
    assert any(lab.startswith("assist contour") for lab in labels)
