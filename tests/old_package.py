"""Run one script against an older commit of the package and against this checkout, each
in a process of its own on the numpy path, and load what each saved: the tests that say a
new feature at its default leaves the law's torques bit for bit as they were (both runs on
this machine, in this run, so bit for bit is what the platform promises)."""

from __future__ import annotations

import io
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np

from tests.paths import ROOT


def old_and_new(script: str, commit: str, tmp_path: Path) -> tuple[dict, dict]:
    """(old, new): the arrays ``script`` saved (``np.savez(sys.argv[1], ...)``) when run with
    the package at ``commit`` (from ``git archive``) and with this checkout's."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "redteleop", "robots"],
                             capture_output=True, check=True).stdout
    old = tmp_path / "old"
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(old, filter="data")
    path = tmp_path / "run.py"
    path.write_text(script)
    out = {}
    for name, package in (("old", old), ("new", ROOT)):
        env = {"PYTHONPATH": str(package), "REDTELEOP_NUMBA": "0", "PATH": "/usr/bin:/bin"}
        subprocess.run([sys.executable, str(path), str(tmp_path / f"{name}.npz")], check=True, env=env,
                       cwd=tmp_path, capture_output=True, timeout=900)
        with np.load(tmp_path / f"{name}.npz") as arrays:
            out[name] = {key: arrays[key] for key in arrays.files}
    return out["old"], out["new"]
