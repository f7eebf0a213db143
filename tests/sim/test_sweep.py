"""Sweeps (``redteleop.sweep``, ``redteleop sweep``): the same rows on 1 or 2 local workers,
on a cluster of separate ``dask scheduler`` / ``dask worker`` processes, and from
``redteleop run --set`` alone; resume after a real SIGINT; diverging runs are rows; bad
keys are refused before anything runs.

Runs are 1 s at dt = 1e-3 (the metrics' equality does not depend on the duration)."""

from __future__ import annotations

import os
import shlex
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
distributed = pytest.importorskip("distributed")

import redteleop as rt  # noqa: E402
from redteleop import cli  # noqa: E402
from redteleop.errors import ScenarioError, SweepError  # noqa: E402
from redteleop.sim import sweep as sw  # noqa: E402
from redteleop.analysis.metrics import summary  # noqa: E402
from tests.paths import ROOT  # noqa: E402
from tests.compiled import compiled  # noqa: E402

#: sweeps of the shipped free-motion scenario in worker processes: on its shipped kernel,
#: which the suite compiles anyway (each worker loads it from the cache)
pytestmark = compiled

GRID = {"scenario": "free-motion", "duration": 1.0, "dt": 1e-3,
        "grid": {"gains.Ks": [30.0, 60.0], "operator.stiffness": [100.0, 150.0, 250.0]}}
#: Columns that depend on where and when a run ran, not on what it computed.
WHERE_WHEN = ("wall_time", "cpu_time", "worker")


def same_rows(a, b) -> None:
    """Every column but wall / CPU time and worker equal, floats bit for bit (NaN == NaN)."""
    assert list(a["run"]) == list(b["run"])
    cols = [c for c in a.columns if c not in WHERE_WHEN]
    assert sorted(cols) == sorted(c for c in b.columns if c not in WHERE_WHEN)
    for c in cols:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        if x.dtype.kind == "f":
            assert np.array_equal(x, y, equal_nan=True), c
        else:
            assert list(x) == list(y), c


def metric_columns(df) -> list[str]:
    return [c for c in df.columns if c not in sw.ROW_COLUMNS and c not in sw.load_spec(GRID).params]


@pytest.fixture(scope="module")
def client2():
    """A LocalCluster of 2 single-threaded worker processes, for the tests that need one."""
    from dask.distributed import Client

    cluster = sw.local_cluster(2)
    client = Client(cluster)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="module")
def one_worker():
    """The 2 x 3 grid on the embedded default cluster with 1 worker: the reference."""
    return rt.sweep(GRID, workers=1, progress=False)


def test_grid_on_two_workers_equals_one_worker(one_worker, client2, tmp_path):
    """6 rows, all ok, the parameters in columns named by their dotted keys; the 2-worker
    run (written to --out and read back) equals the 1-worker run bit for bit: a run's
    result depends on its parameters only, not on the process it ran in."""
    df = rt.sweep(GRID, client=client2, out=tmp_path / "out", progress=False)
    assert len(df) == 6 and set(df["status"]) == {"ok"} and set(df["message"]) == {""}
    assert {"gains.Ks", "operator.stiffness", "seed", "wall_time", "e2_late_rms", "F_hat_rel_err_late"} <= set(df)
    assert sorted(zip(df["gains.Ks"], df["operator.stiffness"])) == sorted(
        (k, s) for k in GRID["grid"]["gains.Ks"] for s in GRID["grid"]["operator.stiffness"])
    assert df["seed"].nunique() == 6
    assert len(set(df["worker"])) == 2, "both workers ran rows"
    same_rows(df, one_worker)
    same_rows(sw.load_results(tmp_path / "out"), one_worker)
    # rerunning on a complete --out runs nothing and returns the same table
    again = rt.sweep(GRID, client=object(), out=tmp_path / "out", progress=False)
    same_rows(again, one_worker)


def test_every_row_is_reproduced_by_redteleop_run_set(one_worker, tmp_path):
    """``redteleop run free-motion --set KEY=VALUE ...`` (run_command's arguments) logs a run
    whose summary equals the row's metrics bit for bit."""
    tele = rt.Teleoperator("panda", "panda", task="position")
    for _, row in one_worker.iterrows():
        args = shlex.split(sw.run_command(GRID, row))[1:]
        assert args[:2] == ["run", "free-motion"] and f"seed={row['seed']}" in args
        out = tmp_path / f"run{row['run']}.npz"
        assert cli.main([*args, "--out", str(out)]) == 0
        s = summary(rt.Log.load(out), tele)
        assert set(s) == set(metric_columns(one_worker))
        for key, value in s.items():
            assert np.array_equal(value, row[key], equal_nan=True), (row["run"], key)


def test_diverging_value_is_a_row(client2):
    """An operator spring of 1e7 N/m on the hand is far past the stability bound of the
    semi-implicit Euler step at dt = 1e-3 (omega dt >> 2): the run leaves the velocity
    envelope and is a ``diverged`` row with the message, while the rest of the sweep runs."""
    spec = {"scenario": "free-motion", "duration": 0.5, "grid": {"operator.stiffness": [150.0, 1e7]}}
    df = rt.sweep(spec, client=client2, progress=False)
    assert list(df["status"]) == ["ok", "diverged"]
    assert "DivergenceError" in df["message"][1] and "exceeds" in df["message"][1]
    assert df["t_end"][0] == pytest.approx(0.5 - 1e-3) and df["t_end"][1] < 0.5


class _NoCluster:
    """A client that fails the test if the sweep uses it."""

    def __getattr__(self, name):
        raise AssertionError(f"the sweep used its client ({name}) before refusing the spec")


@pytest.mark.parametrize("spec, words", [
    ({"scenario": "free-motion", "grid": {"gains.Kss": [1.0]}}, ["'Kss'", "gains.Kss"]),
    ({"scenario": "free-motion", "grid": {"opertor.stiffness": [1.0]}}, ["'opertor'"]),
    ({"scenario": "free-motion", "durtion": 2.0}, ["'durtion'"]),
    ({"scenario": "free-motion", "random": {"samples": 50, "operator.stiffness": {"normal": [10.0, 20.0]}}},
     ["operator", "stiffness", "a positive number", "sweep run"]),
    ({"scenario": "free-motion", "grid": {"gains.Ks": [30.0, -1.0]}}, ["sweep run 1", "Ks", "a positive number"]),
])
def test_bad_key_or_value_is_refused_before_any_run(spec, words, tmp_path):
    with pytest.raises(ScenarioError) as err:
        rt.sweep(spec, client=_NoCluster(), out=tmp_path / "out", progress=False)
    for w in words:
        assert w in str(err.value)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("spec, words", [
    ({"grid": {"gains.Ks": [1.0]}}, ["'scenario'"]),
    ({"scenario": "free-motion", "grid": {"gains.Ks": 30.0}}, ["[grid]", "gains.Ks", "non-empty list"]),
    ({"scenario": "free-motion", "random": {"operator.stiffness": {"uniform": [3.0, 1.0]}}}, ["low < high"]),
    ({"scenario": "free-motion", "random": {"operator.stiffness": {"beta": [3.0, 1.0]}}}, ["uniform", "normal"]),
    ({"scenario": "free-motion", "random": {"samples": 0}}, ["samples", "positive integer"]),
    ({"scenario": "free-motion", "grid": {"seed": [1, 2]}}, ["seed"]),
])
def test_bad_sweep_block_is_refused(spec, words):
    with pytest.raises(SweepError) as err:
        rt.sweep(spec, client=_NoCluster(), progress=False)
    for w in words:
        assert w in str(err.value)


@pytest.mark.parametrize("text, extra, kind, words", [
    ('scenario = "free-motion"\n[grid]\n"gains.Kss" = [1.0]\n', [], "ScenarioError", ["'Kss'"]),
    ('scenario = "free-motion\n', [], "SweepError", ["s.toml", "cannot read the sweep spec"]),
    ('scenario = "free-motion"\n', ["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "RedteleopError",
     ["--workers", "--scheduler", "not both"]),
    ('scenario = "free-motion"\n', ["--workers", "0"], "SweepError", ["workers", "positive integer"]),
])
def test_cli_bad_input_is_one_line(text, extra, kind, words, tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(text)
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "out"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"redteleop: {kind}: "), err
    for w in words:
        assert w in err[0]


def test_random_block_is_deterministic_and_crossed_with_the_grid():
    """Same spec, same runs; sample s draws the same values at every grid point; the
    draws stay in the uniform's bounds; every run has its own seed."""
    spec = {"scenario": "free-motion", "grid": {"gains.Ks": [30.0, 50.0]},
            "random": {"samples": 4, "seed": 7, "operator.stiffness": {"uniform": [100.0, 400.0]}}}
    runs = sw.load_spec(spec).runs()
    assert runs == sw.load_spec(spec).runs()
    assert [r.index for r in runs] == list(range(8))
    k = [r.params["operator.stiffness"] for r in runs]
    assert k[:4] == k[4:] and len(set(k)) == 4 and all(100.0 <= v < 400.0 for v in k)
    assert len({r.seed for r in runs}) == 8
    other = sw.load_spec({**spec, "random": {**spec["random"], "seed": 8}}).runs()
    assert [r.params for r in other] != [r.params for r in runs]


def test_out_of_another_spec_is_refused(tmp_path):
    store = sw.Store(tmp_path / "out")
    store.open(sw.load_spec(GRID))
    other = {**GRID, "duration": 2.0}
    with pytest.raises(SweepError, match="different sweep .*duration"):
        rt.sweep(other, client=_NoCluster(), out=tmp_path / "out", progress=False)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def test_resume_after_sigint(tmp_path):
    """SIGINT to ``redteleop sweep`` after some rows: exit 130 and a line giving the rows
    kept out of the total; the finished rows are on disk. The same command again says how
    many are done, runs only the missing rows (complete, no duplicates, the first attempt's
    parts untouched) and prints a table of every run. Each row simulates 5 s (about 0.1 s
    of wall time at 50k steps/s), so the seven rows after the first take far longer than
    the interrupt takes to land (with 1 s rows a fast machine finished all eight first)."""
    spec = tmp_path / "mc.toml"
    spec.write_text('scenario = "free-motion"\nduration = 5.0\n[random]\nsamples = 8\nseed = 3\n'
                    '"operator.stiffness" = { uniform = [100.0, 300.0] }\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "redteleop.cli", "sweep", str(spec), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 180
        while not (out.is_dir() and sw.Store(out).parts()):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no row within 180 s"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    first = {p.name: p.read_bytes() for p in sw.Store(out).parts()}
    done = sw.Store(out).done()
    assert 0 < len(done) < 8
    # the interrupt says how many of the total are kept; the rerun how many it skips
    assert f"interrupted; {len(done)} of 8 runs are in {out} ({8 - len(done)} left)" in stderr, stderr
    again = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{len(done)} of 8 runs already done in {out}, running {8 - len(done)}" in again.stderr
    table = [line.split() for line in again.stdout.splitlines()]
    assert table[0][:2] == ["run", "operator.stiffness"] and "e2_late_rms" in table[0]
    assert [int(row[0]) for row in table[1:9]] == list(range(8))   # one row per run, in order
    df = sw.Store(out).load()
    assert sorted(df["run"]) == list(range(8))
    assert set(df["status"]) == {"ok"}
    for name, data in first.items():
        assert (out / name).read_bytes() == data
    new = [p for p in sw.Store(out).parts() if p.name not in first]
    rerun = set(pd.concat([pd.read_parquet(p) for p in new])["run"])
    assert not rerun & done and rerun | done == set(range(8))


def test_cluster_of_separate_processes(one_worker):
    """A ``dask scheduler`` and a ``dask worker`` started here on 127.0.0.1 (free ports,
    torn down whatever happens) run the grid, given by address, with the same rows."""
    from dask.distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    sched = subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                             env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        worker = subprocess.Popen([*dask, "worker", address, "--host", "127.0.0.1", "--nworkers", "1",
                                   "--nthreads", "1", "--no-dashboard", "--death-timeout", "60"],
                                  env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(1, timeout=120)
        df = rt.sweep(GRID, client=address, progress=False)
        assert len(df) == len(one_worker) and set(df["status"]) == {"ok"}
        same_rows(df, one_worker)
    finally:
        for proc in (worker, sched):
            if proc is not None:
                _stop(proc)


def test_plot_sweep_draws_the_table():
    """The heatmap's cells are the median metric per (x, hue) cell of the ok rows, a
    diverged row is left out and counted in the title, the histogram counts every ok row,
    an unknown column is one clear error."""
    pytest.importorskip("matplotlib")
    from redteleop.plots import plot_sweep

    rng = np.random.default_rng(0)
    rows = [{"gains.Ks": k, "gains.beta1": b, "status": "ok", "err": float(rng.uniform(0.01, 1.0))}
            for k in (20.0, 50.0, 150.0) for b in (0.5, 2.0) for _ in range(3)]
    rows.append({"gains.Ks": 20.0, "gains.beta1": 0.5, "status": "diverged", "err": 1e9})
    df = pd.DataFrame(rows)
    fig = plot_sweep(df, x="gains.Ks", y="err", hue="gains.beta1", kind="heatmap")
    ok = df[df["status"] == "ok"]
    want = ok.pivot_table(index="gains.beta1", columns="gains.Ks", values="err", aggfunc="median").to_numpy()
    assert np.array_equal(fig.axes[0].images[0].get_array(), want)
    assert "1 diverged or failed" in fig._suptitle.get_text()
    hist = plot_sweep(df, x="err", bins=5)
    assert sum(p.get_height() for p in hist.axes[0].patches) == len(ok)
    with pytest.raises(rt.RedteleopError, match="no column 'nope'"):
        plot_sweep(df, x="nope", y="err")
