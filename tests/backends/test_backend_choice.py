"""Choosing the backend: an unknown name is one error naming the choices; backend="numba"
with REDTELEOP_NUMBA=0 is a warning and the numpy path."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from redteleop import RedteleopError, RedundantTeleopController, Teleoperator
from redteleop.law.jit import HAVE_NUMBA

from tests.controllers._fixtures import panda_fixture  # noqa: F401 - pytest fixtures, used as arguments
from tests.law._fixtures import DT
from tests.sim._fixtures import assert_names


def test_unknown_backend(panda):
    with pytest.raises(RedteleopError) as err:
        RedundantTeleopController(panda, 1e-3, backend="gpu")
    assert_names(err.value, "'gpu'", "'numba'", "'numpy'")


def test_numba_disabled_with_numba_backend_runs_numpy(monkeypatch):
    """REDTELEOP_NUMBA=0 with backend="numba": a warning and the numpy path, not an
    error from deep inside the step."""
    monkeypatch.setenv("REDTELEOP_NUMBA", "0")
    rt.controllers.law_model._WARNED.clear()
    tele = Teleoperator("panda", "panda")
    if not HAVE_NUMBA:
        pytest.skip("numba not installed")
    with pytest.warns(rt.FastPathWarning, match="REDTELEOP_NUMBA=0"):
        ctrl = RedundantTeleopController(tele, DT, backend="numba")
    assert ctrl.backend == "numpy" and not ctrl.fast_path
    ctrl.reset(tele.q_home)
    assert np.all(np.isfinite(ctrl.step(0.0, tele.q_home, np.zeros(tele.nv))))


def test_the_backend_variable_says_what_auto_means(monkeypatch):
    """REDTELEOP_BACKEND=numpy: backend="auto" runs the numpy law (an explicit backend is
    kept); a value that is no backend is one error naming the variable and the choices."""
    tele = Teleoperator("panda", "panda")
    monkeypatch.setenv("REDTELEOP_BACKEND", "numpy")
    assert RedundantTeleopController(tele, DT).backend == "numpy"
    assert RedundantTeleopController(tele, DT, backend="numpy").backend == "numpy"
    monkeypatch.setenv("REDTELEOP_BACKEND", "cuda")
    with pytest.raises(rt.RedteleopError, match="REDTELEOP_BACKEND='cuda': must be 'auto', 'numba' or 'numpy'"):
        RedundantTeleopController(tele, DT)
