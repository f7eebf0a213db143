"""A log's time axis: the time vector ``Log.load`` accepts (finite, strictly increasing;
every other one refused with a LogError naming the file), and the knot rows along it at
which configuration-dependent matrices are evaluated and splined
(``redteleop.analysis.knots``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from redteleop import Log, LogError
from redteleop.analysis.knots import knot_rows, spline_apply, splined_products

ROWS = 12
NV = 4


def saved(tmp_path: Path, t) -> Path:
    """A log of len(t) rows with every required array, saved by the library's own writer
    (which checks nothing about t: the check is the reader's)."""
    t = np.asarray(t, dtype=float)
    rng = np.random.default_rng(0)
    arrays = {"t": t, **{k: rng.standard_normal((len(t), NV)) for k in ("q", "v", "tau", "F")}}
    return Log(arrays, {"dt": 1e-3}).save(tmp_path / "log.npz")


def steady(rows: int = ROWS) -> np.ndarray:
    return np.arange(rows) * 1e-3


def with_(t: np.ndarray, **rows) -> np.ndarray:
    t = t.copy()
    for k, v in rows.items():
        t[int(k[1:])] = v
    return t


T = steady()
MALFORMED = {
    "repeated first": with_(T, r1=T[0]),
    "repeated middle": with_(T, r6=T[5]),
    "repeated last": with_(T, r11=T[10]),
    "reversed": T[::-1].copy(),
    "one step back": with_(T, r6=T[5] - 1e-4),
    "constant": np.full(ROWS, 0.25),
    "two rows, repeated": np.array([0.5, 0.5]),
    "nan first": with_(T, r0=np.nan),
    "nan middle": with_(T, r6=np.nan),
    "nan last": with_(T, r11=np.nan),
    "inf last": with_(T, r11=np.inf),
    "-inf first": with_(T, r0=-np.inf),
    "inf first": with_(T, r0=np.inf),
}


@pytest.mark.parametrize("name", list(MALFORMED))
def test_a_malformed_time_vector_is_refused(tmp_path, name):
    """Row k is the state at t_k: two rows at one time, time running back, or a time that
    is not a number make every rate of the log (diff(x) / diff(t)) infinite or meaningless."""
    path = saved(tmp_path, MALFORMED[name])
    with pytest.raises(LogError) as err:
        Log.load(path)
    assert str(path) in str(err.value) and "'t' is not finite and strictly increasing" in str(err.value)


@pytest.mark.parametrize("t", [
    np.cumsum(np.random.default_rng(3).uniform(1e-4, 1e-2, ROWS)),   # uneven steps
    np.array([0.0, 1e-9, 1.0, 1.0 + 1e-9, 2e3]),                     # steps nine decades apart
    np.array([-5.0, -1.0, 0.0, 3.0]),                                # a run that starts before 0
    np.nextafter(0.0, 1.0) * np.arange(6),                           # the smallest steps there are
    np.array([7.0]),                                                 # one row: nothing to compare
], ids=["uneven", "decades", "negative start", "denormal steps", "one row"])
def test_an_increasing_time_vector_is_accepted_as_it_is(tmp_path, t):
    """Strictly increasing is all the reader asks: uneven steps (a run logged with a
    changing dt, or cut and merged) load, bit for bit."""
    assert np.array_equal(Log.load(saved(tmp_path, t))["t"], t)


# -- knot rows -------------------------------------------------------------------------------

@pytest.mark.parametrize("K, stride, want", [
    (10, 3, [0, 3, 6, 9]),        # the last row is a multiple: not repeated
    (11, 3, [0, 3, 6, 9, 10]),    # the last row added: a short last segment
    (5, 1, [0, 1, 2, 3, 4]),
    (5, 0, [0, 1, 2, 3, 4]),      # a stride under 1 is every row
    (4, 10, [0, 3]),
    (1, 4, [0]),
    (0, 4, []),
])
def test_knot_rows_are_every_stride_th_row_and_the_last(K, stride, want):
    assert knot_rows(K, stride).tolist() == want


def cubic_matrices(x: np.ndarray) -> np.ndarray:
    """A 2 x 3 matrix whose entries are cubics in x (per knot: shape (len(x), 2, 3))."""
    x = np.asarray(x, dtype=float).reshape(-1)
    coef = np.arange(24, dtype=float).reshape(4, 2, 3) / 7.0 - 1.0
    return sum(coef[p] * (x[:, None, None] / 10.0) ** p for p in range(4))


@pytest.mark.parametrize("K, stride", [(61, 6), (64, 6), (23, 7), (9, 2)])
def test_spline_apply_reproduces_a_cubic_matrix_exactly(K, stride):
    """A not-a-knot cubic spline through the knots of a matrix whose entries are cubics in
    the row is that matrix: out[k] = A(k) X[k] at every row (to rounding), the short last
    segment included (K - 1 not a multiple of the stride)."""
    from scipy.interpolate import CubicSpline

    knots = knot_rows(K, stride)
    X = np.random.default_rng(K).standard_normal((K, 3))
    out = np.empty((K, 2))
    spline_apply(CubicSpline(knots, cubic_matrices(knots), axis=0), knots, X, out)
    want = np.einsum("kij,kj->ki", cubic_matrices(np.arange(K)), X)
    assert np.allclose(out, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())


def test_splined_products_places_knots_by_the_rows_spacing():
    """Rows 5 ms apart and knots 0.02 s apart: every 4th row is evaluated (the spline of a
    cubic of q = t is exact), and each evaluation gets the configurations of those rows."""
    t = np.arange(41) * 5e-3
    q = t[:, None] * 100.0
    X = np.random.default_rng(1).standard_normal((41, 3))
    seen = []

    def matrices(qk):
        seen.append(qk[:, 0].copy())
        return cubic_matrices(qk[:, 0])

    out = splined_products(t, q, X, matrices, spacing=0.02)
    assert np.array_equal(seen[0], q[::4, 0])
    assert np.allclose(out, np.einsum("kij,kj->ki", cubic_matrices(q[:, 0]), X), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("rows, spacing", [(41, 0.0), (41, -1.0), (7, 0.02)])
def test_splined_products_evaluates_every_row_without_a_spline(rows, spacing):
    """spacing <= 0, or fewer than 4 knots (7 rows at 4 rows a knot: 0, 4, 6): every row is
    evaluated, so a matrix that is no polynomial (sin of q) is applied exactly."""
    t = np.arange(rows) * 5e-3
    q = np.sin(t)[:, None] * 3.0
    X = np.random.default_rng(2).standard_normal((rows, 2))

    def matrices(qk):
        return np.stack([np.sin(7 * qk[:, 0]), np.cos(qk[:, 0])], axis=-1)[:, None, :] * np.ones((1, 3, 1))

    out = splined_products(t, q, X, matrices, spacing=spacing)
    assert np.array_equal(out, np.einsum("kij,kj->ki", matrices(q), X))
