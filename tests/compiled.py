"""Which tests run the compiled step.

The suite checks the law's behaviour on the numpy path (the same law functions, run as
plain numpy code: ``tests/conftest.py`` sets ``REDTELEOP_NUMBA=0`` for each test when the
caller did not set it) and the compiled path where the compiled path is what a test is
about. Such a test is marked :data:`compiled`: it runs with ``REDTELEOP_NUMBA=1`` (numba's
kernels, compiled once per run and cached), and is skipped where numba is missing or the
caller asked for the numpy path (``REDTELEOP_NUMBA=0 pytest``). ``REDTELEOP_NUMBA=1
pytest`` runs every test on the compiled path (every kernel the suite touches compiles).

The compiled tests use the kernels the shipped scenarios need (panda/panda, each task,
each observer) wherever the sizes are not what they test, so a cold run compiles few."""

from __future__ import annotations

import pytest

#: A test of the compiled path: runs with numba (module docstring).
compiled = pytest.mark.compiled

#: The two backends of one law, the compiled one marked.
BACKENDS = ["numpy", pytest.param("numba", marks=compiled)]
