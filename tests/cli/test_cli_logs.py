"""``redteleop summary LOG`` and ``redteleop plot LOG --out FIG`` work from a saved log
alone (no rerun): the table equals the one the run printed, the figure has every panel;
``--log-every`` thins the saved log."""

from __future__ import annotations

import numpy as np
import pytest

from redteleop import Log, cli
from redteleop.plots import PANELS, panel_titles, plot_run


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """One short wall-contact run saved with --out, and the table it printed."""
    import contextlib
    import io

    path = tmp_path_factory.mktemp("logs") / "run.npz"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli.main(["run", "wall-contact", "--duration", "0.4", "--out", str(path)]) == 0
    return path, out.getvalue()


def test_summary_of_a_saved_log_equals_the_run_table(saved, capsys):
    """The saved log re-derives F_T_bar from its recorded teleoperator: the same table,
    digit for digit, as the one the run printed from the live log."""
    path, printed = saved
    assert cli.main(["summary", str(path)]) == 0
    table = capsys.readouterr().out.strip().splitlines()
    assert table == printed.strip().splitlines()[:-1]  # all but "log saved to ..."
    assert any(line.startswith("||F_T_hat - F_T_bar||") for line in table)


def test_plot_of_a_saved_log(saved, tmp_path, capsys):
    path, _ = saved
    fig_path = tmp_path / "fig.png"
    assert cli.main(["plot", str(path), "--out", str(fig_path)]) == 0
    assert fig_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"figure saved to {fig_path}" in capsys.readouterr().out
    fig = plot_run(Log.load(path), None)  # the loaded log's own teleoperator
    assert panel_titles(fig) == PANELS


def test_summary_and_plot_refuse_bad_logs(tmp_path, capsys):
    bare = tmp_path / "bare.npz"
    Log({"t": np.arange(3.0), **{k: np.zeros((3, 2)) for k in ("q", "v", "tau", "F", "F_T", "F_T_bar", "xdot")}},
        {}).save(bare)
    cases = [(["summary", str(bare)], "records no teleoperator"),
             (["plot", str(bare), "--out", str(tmp_path / "f.png")], "records no teleoperator"),
             (["plot", str(tmp_path / "gone.npz"), "--out", str(tmp_path / "f.png")], "log file not found")]
    for argv, fault in cases:
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("redteleop: LogError: ") and fault in err[0], err


def test_log_every_thins_the_saved_log(tmp_path, capsys):
    """--log-every 10: rows at every 10th step, the same states as the full run's rows."""
    full, thin = tmp_path / "full.npz", tmp_path / "thin.npz"
    assert cli.main(["run", "free-motion", "--duration", "0.2", "--out", str(full)]) == 0
    assert cli.main(["run", "free-motion", "--duration", "0.2", "--out", str(thin), "--log-every", "10"]) == 0
    a, b = Log.load(full), Log.load(thin)
    assert b.steps == 20 and b.meta["log_every"] == 10
    for key in ("t", "q", "v", "tau", "F", "F_hat", "x", "xi_d", "y_a"):
        assert np.array_equal(b[key], a[key][::10]), key


def test_rerun_from_a_thinned_log_keeps_its_thinning(tmp_path):
    """run --from reads the metadata only, and reruns with the log_every it records: the
    same rows again."""
    thin, again = tmp_path / "thin.npz", tmp_path / "again.npz"
    assert cli.main(["run", "free-motion", "--duration", "0.1", "--out", str(thin), "--log-every", "5"]) == 0
    assert cli.main(["run", "--from", str(thin), "--out", str(again)]) == 0
    a, b = Log.load(thin), Log.load(again)
    assert b.meta["log_every"] == 5 and b.steps == a.steps == 20
    assert np.array_equal(a["q"], b["q"]) and np.array_equal(a["F_hat"], b["F_hat"])
