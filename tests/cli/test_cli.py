"""The command line: bad input is one line on stderr and exit status 2, never a
traceback; a bug keeps its traceback; a run that diverges saves its partial log."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import redteleop
from redteleop import cli
from redteleop.sim import scenario as scn


DIVERGING_TOML = """name = "diverging"
dt = 0.2
duration = 4.0
[operator]
type = "spring"
[gains]
Ks = 1.0
K_T = 1.0
K_N = 1.0
B_T = 2.0
C_T = 1.0
"""


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``python -m redteleop.cli ARGS`` in the interpreter running the tests."""
    return subprocess.run([sys.executable, "-m", "redteleop.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


def one_error_line(stderr: str, kind: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got {lines}"
    assert "Traceback" not in stderr
    assert lines[0].startswith(f"redteleop: {kind}: "), lines[0]
    return lines[0]


# -- in process: every bad input, exit status 2, one line naming it ------------------------

def _write(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


CASES = {
    "dt zero": (lambda p: ["run", "--dt", "0"], "ScenarioError", ["dt", "a positive number", "0.0"]),
    "dt negative": (lambda p: ["run", "--dt", "-0.001"], "ScenarioError", ["dt", "-0.001"]),
    "duration zero": (lambda p: ["run", "--duration", "0"], "ScenarioError", ["duration", "a positive number"]),
    "duration nan": (lambda p: ["run", "--duration", "nan"], "ScenarioError", ["duration", "nan"]),
    "dt too large for the gains": (lambda p: ["run", "--dt", "0.1"], "GainError", ["Ks", "dt = 0.1", ">= 2"]),
    "sign-epsilon negative": (lambda p: ["run", "--sign-epsilon", "-1"], "ScenarioError",
                              ["[gains] sign_epsilon", ">= 0"]),
    "unknown scenario": (lambda p: ["run", "nosuch"], "ScenarioError", ["'nosuch'", "free-motion"]),
    "missing scenario file": (lambda p: ["run", str(p / "gone.toml")], "ScenarioError", ["gone.toml", "not found"]),
    "scenario with unknown key": (lambda p: ["run", _write(p, "s.toml", 'name = "s"\n[operator]\nstiff = 3.0\n')],
                                  "ScenarioError", ["s.toml", "[operator]", "'stiff'"]),
    "scenario with wrong type": (lambda p: ["run", _write(p, "s.toml", 'name = "s"\nduration = "long"\n')],
                                 "ScenarioError", ["s.toml", "duration", "a positive number", "'long'"]),
    "unknown master": (lambda p: ["run", "--master", "nosuch"], "RobotConfigError", ["master", "'nosuch'", "panda"]),
    "unknown slave file": (lambda p: ["run", "--slave", str(p / "nosuch.toml")], "RobotConfigError",
                           ["slave", "nosuch.toml", "not found"]),
    "start outside joint limits": (
        lambda p: ["run", _write(p, "s.toml", 'name = "s"\n[initial]\nslave_offset = [0, 0, 0, 0, 0, 0, 3]\n')],
        "ScenarioError", ["[initial] slave_offset", "joint 6", "outside its joint limits"]),
    "missing log for --from": (lambda p: ["run", "--from", str(p / "gone.npz")], "LogError",
                               ["log file not found", "gone.npz"]),
    "--from a file that is not a log": (lambda p: ["run", "--from", _write(p, "x.npz", "not a log")],
                                        "LogError", ["x.npz", "not a redteleop log"]),
    "scenario and --from": (lambda p: ["run", "free-motion", "--from", str(p / "a.npz")], "RedteleopError",
                            ["'free-motion'", "--from", "not both"]),
    "view a missing log": (lambda p: ["view", str(p / "gone.npz")], "LogError", ["log file not found"]),
    "view a truncated log": (lambda p: ["view", _write(p, "cut.npz", "PK\x03\x04 cut")], "LogError",
                             ["cut.npz", "not a zip archive, or truncated"]),
    "a log too large to preallocate": (lambda p: ["run", "--duration", "1e5"], "RedteleopError",
                                       ["would take", "GB bound", "--log-every"]),
    "view --html a folder": (lambda p: ["view", str(p / "gone.npz"), "--html", str(p)], "RedteleopError",
                             ["a folder", "replay.html"]),
    "log-every zero": (lambda p: ["run", "--log-every", "0"], "RedteleopError", ["--log-every", ">= 1"]),
    "figure of an unknown format": (lambda p: ["run", "--plot", str(p / "f.xyz")], "RedteleopError",
                                    ["f.xyz", ".png"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_exit_2_one_line(tmp_path, capsys, case):
    argv, kind, parts = CASES[case]
    status = cli.main(argv(tmp_path))
    out, err = capsys.readouterr()
    assert status == 2
    line = one_error_line(err, kind)
    for part in parts:
        assert part in line, f"{part!r} not in {line!r}"


def test_argparse_errors_are_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["run", "--dt", "abc"])
    assert exc.value.code == 2
    assert "--dt" in capsys.readouterr().err


def test_bug_keeps_its_traceback(monkeypatch):
    """An unexpected exception is a bug: main lets it through (the interpreter prints it)."""
    def broken(args):
        return 1 / 0

    monkeypatch.setattr(cli, "_run", broken)
    with pytest.raises(ZeroDivisionError):
        cli.main(["run"])


def test_unwritable_out_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    status = cli.main(["run", "--duration", "0.01", "--out", str(blocker / "sub" / "log.npz")])
    assert status == 2
    line = one_error_line(capsys.readouterr().err, "RedteleopError")
    assert "cannot write the log" in line and "log.npz" in line


# -- real processes ------------------------------------------------------------------------

def test_process_bad_input(tmp_path):
    proc = run_cli("run", _write(tmp_path, "s.toml", 'name = "s"\nseed = 1.5\n'))
    assert proc.returncode == 2
    line = one_error_line(proc.stderr, "ScenarioError")
    assert "seed" in line and "an integer" in line and "1.5" in line
    assert proc.stdout == ""


def test_process_bug_shows_traceback():
    code = "import sys, redteleop.cli as c\nc._run = lambda args: 1 / 0\nsys.exit(c.main(['run']))\n"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1
    assert "Traceback" in proc.stderr and "ZeroDivisionError" in proc.stderr


def test_process_divergence_saves_partial_log(tmp_path):
    scenario = _write(tmp_path, "diverging.toml", DIVERGING_TOML)
    out = tmp_path / "partial.npz"
    proc = run_cli("run", scenario, "--out", str(out))
    assert proc.returncode == 2
    line = one_error_line(proc.stderr, "DivergenceError")
    assert "t = " in line and "step " in line and "|v[" in line and "velocity limit" in line
    assert "partial log" in line and str(out) in line
    log = redteleop.Log.load(out)
    step = int(line.split("(step ")[1].split(")")[0])
    assert 0 < log.steps == step < round(4.0 / 0.2)
    assert np.isfinite(log["q"]).all() and np.isfinite(log["v"]).all()
    assert log.meta["scenario"]["name"] == "diverging" and log.meta["scenario"]["dt"] == 0.2


def test_divergence_without_out_still_one_line(tmp_path, capsys):
    status = cli.main(["run", _write(tmp_path, "diverging.toml", DIVERGING_TOML)])
    assert status == 2
    line = one_error_line(capsys.readouterr().err, "DivergenceError")
    assert "partial log" not in line  # nowhere to save it; the error says where it stopped
    assert "step " in line


def test_list(capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    for name in scn.available_scenarios() + redteleop.available_robots():
        assert name in out
