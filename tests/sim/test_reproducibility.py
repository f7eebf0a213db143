"""The same scenario twice gives bit-identical logs; a log records what made it (scenario
with its overrides, gains, robot files, package versions, seed, backend) and
``redteleop run --from LOG`` reruns it to the identical log."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import redteleop
from redteleop.errors import ReproducibilityWarning
from redteleop.sim import scenario as scn
from redteleop.cli import main
from tests.paths import ROBOTS

DURATION = 0.3


def assert_identical(a, b) -> None:
    """Every array of two logs, bit for bit (derived ones included)."""
    assert sorted(a) == sorted(b)
    for key in a:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        assert x.dtype == y.dtype and x.shape == y.shape, key
        assert np.array_equal(x, y), f"{key} differs (max |diff| {np.max(np.abs(x - y)):.3g})"


@pytest.mark.parametrize("name", ["free-motion", "wall-contact", "assist-circle"])
def test_same_scenario_twice_is_bit_identical(name):
    sc = scn.load_scenario(name)
    logs = [scn.run(scn.build(sc, duration=DURATION)) for _ in range(2)]
    assert logs[0].steps == round(DURATION / sc["dt"])
    assert_identical(*logs)


def test_same_setup_twice_is_bit_identical():
    """Rerunning one built setup (the controller reset by simulate, the reset hook with
    xi_d0 installed and removed again) gives the same log."""
    sc = scn.load_scenario("free-motion")
    sc["initial"]["xi_d0"] = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0]
    setup = scn.build(sc, duration=0.1)
    first, second = scn.run(setup), scn.run(setup)
    assert_identical(first, second)
    assert np.array_equal(first["xi_d"][0], sc["initial"]["xi_d0"])
    assert "reset" not in vars(setup.controller)  # the hook does not outlive the run


def test_log_records_what_made_it(tmp_path):
    sc = scn.load_scenario("wall-contact")
    setup = scn.build(sc, dt=2e-3, duration=0.1, gains={"sign_epsilon": 0.01, "Ks": 20.0, "observer": "paper"},
                      backend="numpy")
    log = scn.run(setup)
    path = log.save(tmp_path / "run.npz")
    meta = redteleop.Log.load(path).meta
    rec = meta["scenario"]
    # the scenario with the overrides applied
    assert rec["dt"] == 2e-3 and rec["duration"] == 0.1
    assert rec["gains"]["sign_epsilon"] == 0.01 and rec["gains"]["Ks"] == 20.0
    assert rec["environment"] == sc["environment"] and rec["operator"] == sc["operator"]
    # the gains the controller ran with, in full
    assert meta["gains"] == setup.controller.gains.to_dict()
    assert meta["gains"]["Ks"] == 20.0 and meta["gains"]["K_T"] == redteleop.Gains().K_T
    # the robot files' text, the teleoperator, the versions, the seed, the backend
    assert meta["robot_files"]["panda"] == (ROBOTS / "panda.toml").read_text()
    assert Path(meta["teleoperator"]["master"]).resolve() == (ROBOTS / "panda.toml").resolve()
    assert meta["teleoperator"]["task"] == "position"
    for pkg in ("redteleop", "pinocchio", "numpy", "scipy", "python"):
        assert meta["versions"][pkg]
    assert meta["versions"]["numpy"] == np.__version__
    assert meta["seed"] == sc["seed"]
    assert meta["backend"] == "numpy"


def test_save_load_keeps_every_array(tmp_path):
    log = scn.run(scn.build(scn.load_scenario("free-motion"), duration=0.05))
    loaded = redteleop.Log.load(log.save(tmp_path / "run.npz"))
    assert_identical(log, loaded)


def test_from_log_rebuilds_the_run():
    sc = scn.load_scenario("joint-limit")
    log = scn.run(scn.build(sc, dt=2e-3, duration=0.1, gains={"sign_epsilon": 0.02, "observer": "paper"}))
    setup = scn.from_log(log)
    assert setup.dt == 2e-3 and setup.duration == 0.1
    assert setup.controller.gains.sign_epsilon == 0.02
    assert setup.controller.backend == log.meta["backend"]
    assert_identical(log, scn.run(setup))


def test_rerun_from_the_command_line(tmp_path, capsys):
    """``run NAME --out a.npz`` (with overrides), then ``run --from a.npz --out b.npz`` in
    a new process: identical arrays; the rerun used the recorded dt, duration, gains and
    backend without being told them again."""
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert main(["run", "free-motion", "--dt", "0.002", "--duration", str(DURATION),
                 "--sign-epsilon", "0.01", "--backend", "numpy", "--out", str(a)]) == 0
    capsys.readouterr()
    proc = subprocess.run([sys.executable, "-m", "redteleop.cli", "run", "--from", str(a), "--out", str(b)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "dt=0.002 s" in proc.stdout and "backend=numpy" in proc.stdout and "tanh eps=0.01" in proc.stdout
    log_a, log_b = redteleop.Log.load(a), redteleop.Log.load(b)
    assert log_b.steps == round(DURATION / 0.002)
    assert_identical(log_a, log_b)
    for key in ("scenario", "gains", "robot_files", "backend", "seed", "teleoperator"):
        assert log_a.meta[key] == log_b.meta[key], key


def test_rerun_with_an_override_records_it(tmp_path, capsys):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert main(["run", "free-motion", "--duration", "0.1", "--out", str(a)]) == 0
    assert main(["run", "--from", str(a), "--duration", "0.05", "--out", str(b)]) == 0
    capsys.readouterr()
    log_a, log_b = redteleop.Log.load(a), redteleop.Log.load(b)
    assert log_b.meta["scenario"]["duration"] == 0.05 and log_b.steps == log_a.steps // 2
    # the shorter rerun is the start of the longer run, bit for bit
    for key in ("q", "v", "tau", "F_hat"):
        assert np.array_equal(log_b[key], log_a[key][:log_b.steps])


def test_rerun_warns_when_robot_files_or_versions_differ():
    log = scn.run(scn.build(scn.load_scenario("free-motion"), duration=0.01))
    log.meta["robot_files"] = {"panda": "# an older panda.toml\n"}
    log.meta["versions"] = {**log.meta["versions"], "numpy": "0.0.1"}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scn.from_log(log)
    messages = [str(w.message) for w in caught if issubclass(w.category, ReproducibilityWarning)]
    assert any("panda.toml" in m and "differs" in m for m in messages), messages
    assert any(f"numpy {np.__version__}" in m and "numpy 0.0.1" in m for m in messages), messages


def test_rerun_of_matching_log_does_not_warn():
    log = scn.run(scn.build(scn.load_scenario("free-motion"), duration=0.01))
    with warnings.catch_warnings():
        warnings.simplefilter("error", ReproducibilityWarning)  # a warning fails the test
        setup = scn.from_log(log)
    assert setup.scenario["name"] == "free-motion" and setup.dt == log.meta["dt"]


def test_log_without_scenario_cannot_be_rerun(tmp_path, capsys):
    tele = redteleop.Teleoperator()
    ctrl = redteleop.RedundantTeleopController(tele, 1e-3)
    path = redteleop.simulate(tele, ctrl, tele.q_home, duration=0.01).save(tmp_path / "bare.npz")
    assert main(["run", "--from", str(path)]) == 2
    err = capsys.readouterr().err
    assert "ScenarioError" in err and "records no scenario" in err
