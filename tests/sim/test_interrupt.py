"""A run the user stops keeps what it computed: Ctrl-C (SIGINT) and SIGTERM during
``redteleop run ... --out F`` save the partial log, print one line and exit 130 / 143; a
closed stdout does not cost the log. Real processes, real signals."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from redteleop import Log

# The real CLI in a real process; the only addition is a monitor that touches a flag
# file once the run is 200 steps in, so the signal lands inside the simulation loop.
DRIVER = """
import pathlib, sys
import redteleop.cli as cli
import redteleop.sim.scenario as scn

flag, argv = pathlib.Path(sys.argv[1]), sys.argv[2:]
run = scn.run

def flagged(setup, progress=None, monitor=None, log_every=1):
    def mark(k, t, q):
        if k == 200:
            flag.touch()
    return run(setup, progress, mark, log_every)

scn.run = flagged
sys.exit(cli.main(argv))
"""

LINE = re.compile(r"^redteleop: interrupted at t = (\d+\.\d+) s \(step (\d+)\); partial log saved to (.+)$")


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"])
def test_signal_saves_the_partial_log(tmp_path, sig, status):
    """The signal stops the run: exit 130 (SIGINT) / 143 (SIGTERM), one stderr line
    naming the time and step, and the log holds exactly the steps before it, finite and
    consistent with dt."""
    flag, out = tmp_path / "running", tmp_path / "partial.npz"
    proc = subprocess.Popen([sys.executable, "-c", DRIVER, str(flag), "run", "free-motion", "--duration", "600",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not flag.exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    os.kill(proc.pid, sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == status, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    match = LINE.match(lines[0])
    assert match, lines[0]
    t_stop, step = float(match.group(1)), int(match.group(2))
    assert match.group(3) == str(out) and stdout == ""
    log = Log.load(out)
    assert log.steps == step > 200
    assert abs(t_stop - step * 1e-3) < 1e-9 and log["t"][-1] < t_stop
    assert np.allclose(np.diff(log["t"]), 1e-3)
    assert all(np.isfinite(log[k]).all() for k in ("q", "v", "tau", "F", "F_hat", "x"))
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".part")] == []
    summary = subprocess.run([sys.executable, "-m", "redteleop.cli", "summary", str(out)], capture_output=True,
                             text=True, timeout=300)
    assert summary.returncode == 0 and f"partial: up to t = {log['t'][-1]:.4f} s" in summary.stdout.splitlines()[0]


def test_closed_stdout_still_writes_the_log(tmp_path):
    """``redteleop run ... --out F | true``: the reader is gone before the summary is
    printed; the log is written, the status is 0 and stderr stays silent."""
    out = tmp_path / "my.npz"
    cmd = (f"{sys.executable} -m redteleop.cli run free-motion --duration 0.2 --out {out} 2>{tmp_path / 'err'} "
           f"| true; echo ${{PIPESTATUS[0]}} > {tmp_path / 'status'}")
    subprocess.run(["bash", "-c", cmd], check=True, timeout=600, env={**os.environ, "PYTHONUNBUFFERED": "0"})
    assert (tmp_path / "status").read_text().strip() == "0"
    assert (tmp_path / "err").read_text() == ""
    assert Log.load(out).steps == 200


def test_interrupt_in_process_keeps_log(monkeypatch):
    """simulate attaches the rows before the interrupted step to the KeyboardInterrupt,
    as it does for a RedteleopError."""
    import redteleop
    from redteleop.sim import scenario as scn

    setup = scn.build(scn.load_scenario("free-motion"), duration=0.1)

    def stop(k, t, q):
        if k == 42:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as err:
        redteleop.simulate(setup.tele, setup.controller, setup.q0, duration=0.1, operator=setup.operator,
                           environment=setup.environment, monitor=stop)
    e = err.value
    assert e.step == 42 and e.log.steps == 42 and abs(e.time - 0.042) < 1e-12
    full = scn.run(scn.build(scn.load_scenario("free-motion"), duration=0.1))
    assert np.array_equal(e.log["q"], full["q"][:42]) and np.array_equal(e.log["F_hat"], full["F_hat"][:42])




def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_sigterm_on_view_stops_its_meshcat_server(tmp_path):
    """SIGTERM while ``redteleop view`` waits for a browser: exit 143, one line, and the
    meshcat server it started is gone (no orphan)."""
    from redteleop.sim import scenario as scn

    log = tmp_path / "run.npz"
    scn.run(scn.build(scn.load_scenario("free-motion"), duration=0.05), progress=False).save(log)
    proc = subprocess.Popen([sys.executable, "-m", "redteleop.cli", "view", str(log)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "BROWSER": "true"})
    lines = []
    while not any("waiting for a browser" in line for line in lines):  # meshcat's URL lines come first
        lines.append(proc.stdout.readline())
        assert lines[-1] and len(lines) < 10, (lines, proc.stderr.read() if proc.poll() is not None else "")
    servers = _children(proc.pid)
    assert servers, "view must have started its meshcat server"
    os.kill(proc.pid, signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert stderr.strip() == "redteleop: interrupted"
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in servers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in servers)
