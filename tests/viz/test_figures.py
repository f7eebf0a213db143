"""Every kind of figure renders (Agg) and says what it shows: titles, axis labels with
units, legend entries; and no legend covers the data it would hide.

The overlap check here is independent of the placement code (``redteleop.plots.layout``):
it walks every drawn curve in display coordinates at sub-pixel steps and asks whether any
point falls inside a legend's box."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")
pd = pytest.importorskip("pandas")

from redteleop import plots  # noqa: E402
from redteleop.plots.layout import BACKGROUND, LEGEND_SIZE  # noqa: E402
from redteleop.sim import scenario as scn  # noqa: E402
from redteleop.sim.simulation import Log  # noqa: E402


def _points(line) -> np.ndarray:
    """The curve of a Line2D in display coordinates, every segment cut into <= 0.5 px steps
    (a segment crossing a legend with both ends outside it still hits it)."""
    xy = line.get_transform().transform(np.asarray(line.get_path().vertices, dtype=float))
    out = [xy]
    for p, q in zip(xy[:-1], xy[1:]):
        if not (np.isfinite(p).all() and np.isfinite(q).all()):
            continue
        k = int(np.ceil(np.hypot(*(q - p)) / 0.5))
        if k > 1:
            s = np.linspace(0.0, 1.0, k + 1)[1:-1, None]
            out.append(p + s * (q - p))
    pts = np.vstack(out)
    return pts[np.isfinite(pts).all(axis=1)]


def legend_overlaps(fig) -> list[str]:
    """'panel: artist' for every data artist a legend covers (gid BACKGROUND excluded)."""
    fig.canvas.draw()
    bad = []
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is None:
            continue
        box = leg.get_window_extent().shrunk(0.98, 0.98)
        same = [a for a in fig.axes if a.get_position().bounds == ax.get_position().bounds]
        for other in same:
            clip = other.bbox
            for line in other.get_lines():
                if line.get_gid() == BACKGROUND or not line.get_visible():
                    continue
                pts = _points(line)
                seen = pts[(pts[:, 0] >= clip.x0) & (pts[:, 0] <= clip.x1) & (pts[:, 1] >= clip.y0)
                           & (pts[:, 1] <= clip.y1)]
                if np.any((seen[:, 0] > box.x0) & (seen[:, 0] < box.x1) & (seen[:, 1] > box.y0)
                          & (seen[:, 1] < box.y1)):
                    bad.append(f"{ax.get_gid() or ax.get_title()}: {line.get_label()}")
            for patch in other.patches:
                if patch.get_gid() != BACKGROUND and patch.get_visible() and patch.get_window_extent().overlaps(box):
                    bad.append(f"{ax.get_gid() or ax.get_title()}: patch {patch.get_label()}")
    return bad


def legend_texts(fig, key: str) -> list[str]:
    """Legend entries of the panel ``key`` (its legend may sit on a twin axes)."""
    ax = next(a for a in fig.axes if a.get_gid() == key)
    out = []
    for a in fig.axes:
        if a.get_position().bounds == ax.get_position().bounds and a.get_legend() is not None:
            out += [t.get_text() for t in a.get_legend().get_texts()]
    return out


def _check_legend_sizes(fig) -> None:
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is not None:
            assert all(t.get_fontsize() >= LEGEND_SIZE for t in leg.get_texts()), ax.get_gid()


@pytest.fixture(scope="module")
def free_run():
    setup = scn.build(scn.load_scenario("free-motion"), duration=0.6)
    return setup, scn.run(setup, progress=False)


@pytest.fixture(scope="module")
def two_site_run():
    sc = scn.apply_settings(scn.load_scenario("free-motion"),
                            [("channel.delay", 0.05), ("channel.loss", 0.05), ("channel.jitter", 0.005),
                             ("channel.passivity", True)])
    setup = scn.build(sc, duration=0.6)
    return setup, scn.run(setup, progress=False)


@pytest.fixture(scope="module")
def mujoco_run():
    pytest.importorskip("mujoco")
    setup = scn.build(scn.load_scenario("rigid-contact-feedback"), duration=0.5)
    return setup, scn.run(setup, progress=False)


def test_run_figure_texts_and_legends(free_run, tmp_path):
    setup, log = free_run
    fig = plots.plot_run(log, setup.tele, tmp_path / "run.png")
    assert plots.panel_titles(fig) == plots.PANELS
    axes = {ax.get_gid(): ax for ax in fig.axes if ax.get_gid() in plots.PANELS}
    for key, ax in axes.items():
        assert ax.get_xlabel() and ax.get_ylabel(), key
        assert legend_texts(fig, key), f"panel {key} has no legend"
    # every panel in a row of its own or beside another: no empty cell in the grid
    assert sorted({k for row in plots.LAYOUT for k in row}) == sorted(plots.PANELS)
    assert not [ax for ax in fig.axes if not ax.axison]
    assert legend_texts(fig, "F_master")[:7] == [f"joint {j}" for j in range(1, 8)]
    paths = legend_texts(fig, "paths_xy")
    assert "operator's hand target" in paths and "start (each arm's colour)" in paths and "end" in paths
    assert not any("o start" in t.get_text() for ax in fig.axes for t in ax.texts)
    sub = legend_texts(fig, "subtask")
    assert any(t.startswith("master: min joint-limit margin") for t in sub)
    assert any(t.startswith("slave: min joint-limit margin") for t in sub)
    _check_legend_sizes(fig)
    assert not legend_overlaps(fig)


def test_both_margins_are_visible_when_equal(free_run):
    """The master's margin line is wider than the slave's drawn over it: where the two
    arms have the same margin both still show."""
    setup, log = free_run
    fig = plots.plot_run(log, setup.tele)
    sub = next(ax for ax in fig.axes if ax.get_gid() == "subtask")
    twin = next(a for a in fig.axes if a is not sub and a.get_position().bounds == sub.get_position().bounds)
    lines = {ln.get_label().split(":")[0]: ln for ln in twin.get_lines()}
    assert lines["master"].get_linewidth() > 2 * lines["slave"].get_linewidth()
    assert lines["slave"].get_zorder() >= lines["master"].get_zorder()
    assert lines["slave"].get_linestyle() == "--"


def test_plot_of_the_saved_log_is_the_run_figure(free_run, tmp_path):
    """``redteleop plot LOG`` and ``run --plot`` call plots.figures with the log alone: the
    saved log draws the same artists, the operator's hand target included."""
    setup, log = free_run
    saved = Log.load(log.save(tmp_path / "run.npz"))
    a = plots.plot_run(log, setup.tele)
    b = plots.plot_run(saved, None)
    for key in plots.PANELS:
        assert legend_texts(a, key) == legend_texts(b, key), key
    hand = [next(ln for ln in ax.get_lines() if ln.get_label() == "operator's hand target")
            for ax in (next(x for x in f.axes if x.get_gid() == "paths_yz") for f in (a, b))]
    np.testing.assert_allclose(hand[0].get_ydata(), hand[1].get_ydata())
    # and the hand is where the run's operator put it
    expected = np.array([setup.operator.hand(float(t)) for t in log["t"][:: max(len(log["t"]) // 400, 1)]])
    np.testing.assert_allclose(hand[0].get_ydata(), expected[:, 2] - setup.tele.home_placements[0].translation[2])


def test_mujoco_objects_in_the_path_panels(mujoco_run):
    """The table of rigid-contact-feedback: a box outline in both views, a square view
    of at least MIN_PATH_SPAN though the tool only moves down."""
    setup, log = mujoco_run
    fig = plots.plot_run(log, setup.tele)
    obj = setup.scene["objects"][0]
    home = setup.tele.home_placements[1].translation
    for key, (a, b) in (("paths_xy", (0, 1)), ("paths_yz", (1, 2))):
        ax = next(x for x in fig.axes if x.get_gid() == key)
        boxes = [p for p in ax.patches if p.get_label().startswith("box ")]
        assert len(boxes) == 1, key
        x0, y0 = boxes[0].get_xy()
        assert x0 == pytest.approx(obj["position"][a] - home[a] - obj["size"][a] / 2)
        assert y0 == pytest.approx(obj["position"][b] - home[b] - obj["size"][b] / 2)
        lo, hi = ax.get_xlim()
        assert hi - lo >= plots.MIN_PATH_SPAN - 1e-12
        assert ax.get_xlim()[1] - ax.get_xlim()[0] == pytest.approx(ax.get_ylim()[1] - ax.get_ylim()[0])
    assert not legend_overlaps(fig)


def test_two_site_figures_name_the_channel_and_the_sites(two_site_run, tmp_path):
    setup, log = two_site_run
    files = plots.figures(log, setup.tele, tmp_path / "net.png")
    assert [f.name for f in files] == ["net.png", "net_network.png"]
    fig = plots.plot_run(log, setup.tele)
    title = fig.get_suptitle()
    for text in ("delay 50 ms", "jitter 5 ms", "loss 5 %", "passivity controller on"):
        assert text in title, title
    titles = plots.panel_titles(fig)
    assert "master site's observer" in titles["F_master"] and "slave site's observer" in titles["F_slave"]
    net = plots.plot_network(log, setup.tele)
    assert "delay 50 ms" in net.get_suptitle() and "passivity controller on" in net.get_suptitle()
    received = legend_texts(net, "received")
    assert any(t.startswith("master joint ") for t in received)
    assert not any("q[" in t for t in received)
    j = int(next(t for t in received if t.startswith("master joint ")).split()[2].rstrip(","))
    assert 1 <= j <= setup.tele.n[0]
    for f in (fig, net):
        _check_legend_sizes(f)
        assert not legend_overlaps(f)


def test_passivity_damping_is_marked_where_it_acts(two_site_run):
    """A shaded span per stretch of steps where a site's damper acted, each within the
    times the log records alpha_pc > 0 for that site."""
    setup, log = two_site_run
    alpha = np.asarray(log["alpha_pc"])
    t = np.asarray(log["t"])
    fig = plots.plot_run(log, setup.tele)
    for key, site in (("F_master", 0), ("F_slave", 1)):
        ax = next(x for x in fig.axes if x.get_gid() == key)
        spans = [p for p in ax.patches if p.get_gid() == BACKGROUND]
        on = alpha[:, site] > 0
        assert bool(spans) == bool(on.any()), key
        for p in spans:
            a, b = p.get_x(), p.get_x() + p.get_width()
            inside = on[(t >= a) & (t <= b)]
            assert inside.any() and on[t < a].sum() + inside.sum() + on[t > b].sum() == on.sum()
    assert alpha.any(), "the passivity controller never acted: this run tests nothing"


def _gain_table() -> "pd.DataFrame":
    rows = []
    for Ks in (20.0, 50.0, 150.0):
        for beta1 in (0.5, 2.0, 8.0):
            rows.append({"gains.Ks": Ks, "gains.beta1": beta1, "status": "ok",
                         "F_hat_rel_err_late": 0.1 / Ks * beta1, "e2_late_rms": 1e-3})
    return pd.DataFrame(rows)


def _stiffness_table() -> "pd.DataFrame":
    rng = np.random.default_rng(0)
    k = rng.uniform(50.0, 500.0, 12)
    # a metric that hardly changes: 1 % noise around 0.3 N m
    return pd.DataFrame({"operator.stiffness": k, "status": "ok", "F_hat_rel_err_late": 0.05 - 5e-5 * k,
                         "F_hat_err_late_rms": 0.3 * (1 + 0.01 * rng.standard_normal(12))})


def test_sweep_line_has_units_and_sensible_limits():
    fig = plots.plot_sweep(_stiffness_table(), x="operator.stiffness", y=["F_hat_rel_err_late", "F_hat_err_late_rms"])
    left, right = fig.axes
    assert left.get_xlabel() == "operator's hand stiffness (N/m)"
    assert right.get_ylabel() == "force estimate error ||F_hat - F||, late RMS (N m)"
    assert "F_hat_err_late_rms" not in right.get_title()
    # a 1 % spread is drawn from zero, not stretched over the whole axis
    lo, hi = right.get_ylim()
    assert lo == 0.0 and hi >= 0.3
    assert not legend_overlaps(fig)


def test_sweep_heatmap_and_hist_texts():
    heat = plots.plot_sweep(_gain_table(), x="gains.Ks", y=["F_hat_rel_err_late"], hue="gains.beta1", kind="heatmap")
    ax = heat.axes[0]
    assert ax.get_xlabel().startswith("Ks (37)") and ax.get_ylabel().startswith("beta1 (37)")
    assert ax.get_title(loc="left").startswith("force estimate error")
    hist = plots.plot_sweep(_stiffness_table(), x="F_hat_rel_err_late", hue=None, bins=5)
    assert hist.axes[0].get_ylabel() == "runs" and hist.axes[0].get_xlabel().startswith("force estimate error")
    line = plots.plot_sweep(_gain_table(), x="gains.Ks", y="F_hat_rel_err_late", hue="gains.beta1", logy=True)
    assert [t.get_text() for t in line.axes[0].get_legend().get_texts()] == [
        f"beta1 (37) = {b:g}" for b in (0.5, 2.0, 8.0)]
    _check_legend_sizes(line)
    assert not legend_overlaps(line)


def test_html_replay_names_the_master_and_shows_the_time(mujoco_run, tmp_path):
    pytest.importorskip("meshcat")
    from redteleop import viz

    setup, log = mujoco_run
    path = viz.write_html_replay(log, tmp_path / "replay.html", meshes="collision", fps=10)
    html = path.read_text(encoding="utf-8")
    overlay = html[html.index("<div id='redteleop-overlay'"):]
    assert "master panda: the operator's arm" in overlay and "slave panda" in overlay
    assert "redteleop-time" in overlay and "viewer.animator" in overlay
    assert "MuJoCo objects" in overlay
    # after meshcat's scripts (the clock reads its viewer), before the end of the body
    assert html.index("var viewer = new MeshCat.Viewer") < html.index("<div id='redteleop-overlay'") < html.rindex(
        "</body>")
