"""Saving a log is atomic (``redteleop.sim.logfile.write``, README: "a temporary file,
fsync, rename: an interrupted or concurrent save leaves the old file or a complete new
one"): a writer process killed with SIGKILL at any point of a save, and a save that fails
with an OSError in the middle of the archive, leave the previous file complete, bit for
bit; killed after the rename, the new one. A saved log is as readable as any file the user
creates (the umask's mode, not the temporary file's private 0600)."""

from __future__ import annotations

import errno
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from redteleop import Log
from tests.paths import ROOT

NV, M = 14, 3
TELE = {"master": "panda.toml", "slave": "panda.toml", "task": "position",
        "bases": [np.eye(4).tolist(), np.eye(4).tolist()]}
#: Generous: the child imports redteleop (a few seconds on a loaded 2-core machine).
CHILD_TIMEOUT = 300.0


def make_log(rows: int, seed: int) -> Log:
    """A log with every required array and the derived ones (save derives nothing), its
    values depending on the seed."""
    rng = np.random.default_rng(seed)
    arrays = {"t": np.arange(rows) * 1e-3, **{k: rng.standard_normal((rows, NV)) for k in ("q", "v", "tau", "F")},
              **{k: rng.standard_normal((rows, 2 * M)) for k in ("x", "F_T", "F_T_bar", "xdot")}}
    return Log(arrays, {"dt": 1e-3, "teleoperator": TELE, "seed": seed})


def same_log(path: Path, log: Log) -> bool:
    back = Log.load(path)
    return back.meta["seed"] == log.meta["seed"] and all(np.array_equal(back[k], log[k]) for k in log)


#: The child: saves a new log over the path, stopped (it prints "stopped" and sleeps) at
#: one point of the save, where the parent kills it: inside the archive (the third array
#: being written), at the file's fsync (the archive complete in the temporary file), or at
#: the directory's fsync (after the rename).
CHILD = """
import os, sys, time
sys.path.insert(0, {root!r})
import numpy.lib.format as fmt
from tests.sim.test_atomic_save import make_log
point, path = sys.argv[1], sys.argv[2]
log = make_log(20000, seed=2)
def stop():
    print("stopped", flush=True)
    time.sleep(3600)
calls = {{"write_array": 0, "fsync": 0}}
real_write, real_fsync = fmt.write_array, os.fsync
def write_array(*args, **kwargs):
    calls["write_array"] += 1
    if point == "archive" and calls["write_array"] == 3:
        stop()
    return real_write(*args, **kwargs)
def fsync(fd):
    calls["fsync"] += 1
    if (point == "file-fsync" and calls["fsync"] == 1) or (point == "dir-fsync" and calls["fsync"] == 2):
        stop()
    return real_fsync(fd)
fmt.write_array, os.fsync = write_array, fsync
log.save(path)
print("finished", flush=True)
"""


def _wait_for_line(proc: subprocess.Popen, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 1.0)
        if ready:
            return proc.stdout.readline().strip()
        if proc.poll() is not None:
            return proc.stdout.readline().strip()
    return ""


@pytest.mark.parametrize("point, survivor", [("archive", "old"), ("file-fsync", "old"), ("dir-fsync", "new")])
def test_a_writer_killed_mid_save_leaves_a_complete_file(tmp_path, point, survivor):
    """A process saving a 20,000-row log over an existing one is killed (SIGKILL: no
    handler, no clean-up) while the archive is half written or complete but not yet
    renamed: the path still holds the old log, loadable and equal bit for bit; killed
    after the rename, the new one. At most the killed writer's hidden temporary file is
    left beside it (a kill cannot clean up), never under the log's own name."""
    path = tmp_path / "run.npz"
    old, new = make_log(300, seed=1), make_log(20000, seed=2)
    old.save(path)
    proc = subprocess.Popen([sys.executable, "-c", CHILD.format(root=str(ROOT)), point, str(path)],
                            stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        line = _wait_for_line(proc, CHILD_TIMEOUT)
        assert line == "stopped", (line, proc.poll())
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=CHILD_TIMEOUT) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert same_log(path, old if survivor == "old" else new)
    others = [p.name for p in tmp_path.iterdir() if p != path]
    assert len(others) <= (1 if survivor == "old" else 0), others
    assert all(name.startswith(".run.npz.") and name.endswith(".part") for name in others), others


@pytest.mark.parametrize("compress", [False, True])
def test_a_save_failing_mid_archive_keeps_the_old_file(tmp_path, monkeypatch, compress):
    """A disk that fills up (ENOSPC from numpy's array writer, on the third array of the
    archive): the error reaches the caller, the previous file is unchanged byte for byte
    and no temporary file is left (the writer removes its own)."""
    path = tmp_path / "run.npz"
    make_log(300, seed=1).save(path, compress=compress)
    before = path.read_bytes()
    real = np.lib.format.write_array
    calls = []

    def full(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(*args, **kwargs)

    monkeypatch.setattr(np.lib.format, "write_array", full)
    with pytest.raises(OSError) as err:
        make_log(5000, seed=2).save(path, compress=compress)
    assert err.value.errno == errno.ENOSPC and len(calls) == 3
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_a_saved_log_has_the_umask_mode(tmp_path):
    """The temporary file is created private (mkstemp's 0600); the saved log gets the mode
    any new file of the user gets, 0666 minus the umask (0644 under umask 022; 0660 under
    007), new and when it replaces an older one."""
    path = tmp_path / "run.npz"
    old_mask = os.umask(0o022)
    try:
        for mask, mode in ((0o022, 0o644), (0o007, 0o660)):
            os.umask(mask)
            make_log(50, seed=1).save(path)
            assert path.stat().st_mode & 0o777 == mode, oct(path.stat().st_mode)
    finally:
        os.umask(old_mask)
