"""Start-up: the commands that need no simulation (help, list, every input error) load
none of the heavy libraries (Pinocchio, numba, SciPy, matplotlib), so they answer in a
fraction of a second (timings: benchmarks, not here); ``python -m redteleop``; Ctrl-C at
any moment of a run is one line, exit 130."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

HEAVY = ("pinocchio", "numba", "scipy", "matplotlib", "mujoco", "dask")

#: Run ``main(argv)`` in a fresh interpreter, then print which heavy libraries it loaded.
PROBE = """
import sys
from redteleop.cli import main
status = main(sys.argv[1:])
sys.stdout.flush()
print("LOADED", sorted({m.split(".")[0] for m in sys.modules} & set(%r)), status)
""" % (HEAVY,)


def probe(*argv: str) -> tuple[subprocess.CompletedProcess, list[str], int]:
    proc = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, timeout=120)
    last = [line for line in proc.stdout.splitlines() if line.startswith("LOADED")]
    assert last, (proc.stdout, proc.stderr)
    words = last[-1].split(" ", 1)[1]
    loaded, status = words.rsplit(" ", 1)
    return proc, eval(loaded), int(status)


@pytest.mark.parametrize("argv", [["list"], ["list", "wall-contact"], ["list", "--long"]])
def test_list_loads_no_heavy_library(argv):
    proc, loaded, status = probe(*argv)
    assert status == 0 and loaded == [], (loaded, proc.stderr)
    assert "free-motion" in proc.stdout or "wall-contact" in proc.stdout


@pytest.mark.parametrize("argv, words", [
    (["run", "free-motoin"], "unknown scenario 'free-motoin': did you mean 'free-motion'?"),
    (["run", "free-motion", "--set", "gains.Ks=-1"],
     "--set gains.Ks=-1: setting: scenario key [gains] Ks: expected a positive number, got -1"),
    (["run", "free-motion", "--set", "gains.kss=1"], "--set gains.kss=1: setting 'gains.kss': unknown key 'kss' "
                                                     "in [gains]; did you mean 'Ks'?"),
    (["run", "free-motion", "--dt", "-1"], "--dt -1.0: setting: scenario key dt: expected a positive number"),
    (["run", "free-motion", "--master", "pandaa"], "unknown robot 'pandaa': did you mean 'panda'?"),
    (["run", "free-motion", "--out", "no/such/folder/run.npz"],
     "cannot write the log to no/such/folder/run.npz: the folder no/such/folder does not exist"),
    (["run", "free-motion", "--plot", "no/such/folder/run.png"], "the folder no/such/folder does not exist"),
])
def test_input_errors_before_any_heavy_import(argv, words):
    """One line on stderr naming the flag and the problem, exit 2, and nothing heavy loaded:
    the error comes before the build (no robot model, no compile)."""
    proc, loaded, status = probe(*argv)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert status == 2 and len(lines) == 1 and words in lines[0], proc.stderr
    assert loaded == [], loaded


def test_python_dash_m_redteleop():
    proc = subprocess.run([sys.executable, "-m", "redteleop", "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "usage: redteleop" in proc.stdout, proc.stderr


def test_import_redteleop_is_light():
    code = f"import sys, redteleop; print(sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r})))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip() == "[]", proc.stdout + proc.stderr


@pytest.mark.parametrize("delay", [0.3, 0.8, 1.5, 3.0])
def test_ctrl_c_at_any_moment_is_one_line(delay):
    """SIGINT while the run imports, builds, compiles or simulates: one stderr line, exit
    130 (or the run had already finished: exit 0)."""
    proc = subprocess.Popen([sys.executable, "-m", "redteleop", "run", "free-motion", "--duration", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=600)
    if proc.returncode == 0:
        return
    if proc.returncode == -signal.SIGINT:
        # the signal came while the interpreter itself was starting (a loaded machine can
        # take seconds), before Python installs its handler: the default action ends the
        # process, nothing is printed and nothing had been computed
        assert err == "", err
        return
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("redteleop: compil")]
    assert proc.returncode == 130, err
    assert len(lines) == 1 and lines[0].startswith("redteleop: interrupted"), err
