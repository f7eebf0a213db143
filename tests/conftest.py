"""Shared fixtures: the six Teleoperators (built once per session) and a seeded rng; the
numpy path by default and numba for the tests marked ``compiled`` (``tests/compiled.py``);
and, under pytest-xdist (``make test`` runs two workers), one compile per kernel across
workers."""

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


#: What the caller chose, if anything: REDTELEOP_NUMBA=0 (no numba anywhere: the compiled
#: tests are skipped) or REDTELEOP_BACKEND (what backend="auto" means, for every test). Kept
#: in a variable of its own for pytest-xdist's workers, which inherit this process's
#: environment, and the per-test setting below with it.
_CALLER = "_REDTELEOP_TESTS_CALLER"
os.environ.setdefault(_CALLER, "{}|{}".format(os.environ.get("REDTELEOP_NUMBA", "<unset>"),
                                              os.environ.get("REDTELEOP_BACKEND", "<unset>")))
CALLER_NUMBA, CALLER_BACKEND = (None if v == "<unset>" else v for v in os.environ[_CALLER].split("|"))


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "compiled: a test of the compiled step, run with numba (tests/compiled.py)")
    if os.environ.get("PYTEST_XDIST_WORKER") is not None:
        _one_compile_per_kernel_across_workers()


def pytest_collection_modifyitems(config, items) -> None:
    """The ``compiled`` tests are skipped where numba is off; where it is on, they are one
    pytest-xdist group (``make test`` runs ``--dist loadgroup``): one worker compiles the
    kernels one after another, paying numba's first compile in a process once and never
    waiting on the other's lock, while the other worker runs the numpy-path tests."""
    from redteleop.law.jit import HAVE_NUMBA, numba_disabled

    if HAVE_NUMBA and not numba_disabled():
        for item in items:
            if item.get_closest_marker("compiled") is not None:
                item.add_marker(pytest.mark.xdist_group("compiled"))
        return
    reason = "numba is not installed" if not HAVE_NUMBA else "REDTELEOP_NUMBA=0: the numpy path only"
    for item in items:
        if item.get_closest_marker("compiled") is not None:
            item.add_marker(pytest.mark.skip(reason=reason))


def pytest_runtest_setup(item) -> None:
    """A ``compiled`` test's law runs compiled (backend="auto" is numba); every other test's
    on the numpy path (REDTELEOP_BACKEND=numpy), unless the caller chose. Set per test,
    before its fixtures are made (a module fixture that a compiled test makes first is
    compiled: those tests assert their backend), and inherited by its subprocesses. The
    package's small compiled helpers (the plant's update, the force models, the log's
    Jacobians) are compiled in every test, as they are in every run of the package."""
    if CALLER_BACKEND is None:
        os.environ["REDTELEOP_BACKEND"] = "auto" if item.get_closest_marker("compiled") is not None else "numpy"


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
