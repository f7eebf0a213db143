"""The knot rows along a log's time axis at which configuration-dependent matrices are
evaluated, and the cubic spline between them (``redteleop.analysis.knots``)."""

from __future__ import annotations

import numpy as np
import pytest

from redteleop.analysis.knots import knot_rows, spline_apply, splined_products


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
