"""Shared fixtures: the six Teleoperators (built once per session) and a seeded rng; and,
under pytest-xdist (``make test`` runs two workers), one compile per kernel across workers."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import redteleop

#: (master, slave, task) combinations every model test runs on.
COMBOS = [(master, slave, task)
          for master, slave in (("panda", "panda"), ("panda", "xarm7"), ("panda", "ur5"))
          for task in ("position", "pose")]


@pytest.fixture(scope="session", params=COMBOS, ids=["-".join(c) for c in COMBOS])
def tele(request) -> redteleop.Teleoperator:
    master, slave, task = request.param
    return redteleop.Teleoperator(master, slave, task=task)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


def pytest_configure(config) -> None:
    if os.environ.get("PYTEST_XDIST_WORKER") is not None:
        _one_compile_per_kernel_across_workers()


def _one_compile_per_kernel_across_workers() -> None:
    """Two workers that need one compiled step (the same kernel functions and sizes) at
    the same time would both compile it (about 75 s each, numba compiles in the process
    that asks): here the compile of each kernel holds a file lock in its cache folder, so
    the second worker waits for the first and then loads the cached kernel. Only the
    order of who compiles changes; what is compiled and run is the library's."""
    import fcntl

    from redteleop.backends import compile as backend_compile
    from redteleop.backends import step

    compile_law = step.compile_law

    def locked(func, sources=backend_compile.LAW_SOURCES, extra=b"", **options):
        folder = Path(backend_compile.cache_dir(sources, extra + (b"inline" if options.get("inline") else b"")))
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / f".{func.__name__}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            return compile_law(func, sources, extra, **options)

    step.compile_law = locked
