"""Which tests run the compiled step.

The suite checks the law's behaviour on the numpy path (the same law functions, run as
plain numpy code: ``tests/conftest.py`` sets ``REDTELEOP_BACKEND=numpy`` for each test, so
``backend="auto"`` is numpy there and in its subprocesses, while the package's small
compiled helpers stay compiled), and the compiled path where the compiled path is what a
test is about. Such a test is marked :data:`compiled`: it runs with ``backend="auto"``
meaning numba (kernels compiled once per run and cached), and is skipped where numba is
missing or the caller turned it off (``REDTELEOP_NUMBA=0 pytest``).
``REDTELEOP_BACKEND=numba pytest`` runs every test's law compiled (every kernel any test
touches compiles).

The compiled tests use the kernels the shipped scenarios need (panda/panda, each task,
each observer) wherever the sizes are not what they test, so a cold run compiles few."""

from __future__ import annotations

import pytest

#: A test of the compiled path: runs with numba (module docstring).
compiled = pytest.mark.compiled

#: The two backends of one law, the compiled one marked.
BACKENDS = ["numpy", pytest.param("numba", marks=compiled)]
