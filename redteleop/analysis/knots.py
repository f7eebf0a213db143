"""Configuration-dependent matrices of a log's rows, evaluated at knot rows and splined
between them: J(q), M(q) move with the arm's configuration, slowly against the rows
(0.02 s against dt = 1e-3 .. 1e-5), while the forces they apply to chatter at the step
rate, so the matrices are evaluated at knots (Pinocchio, per row: the cost) and a cubic
spline gives each row's, applied to that row's own force or velocity."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

#: Simulated time between the rows at which configuration-dependent matrices (J(q),
#: J M^-1 (q)) are evaluated for a log's derived signals (s); a cubic spline through them
#: gives the rows between. Measured against
#: every row evaluated (shipped scenarios, dt = 1e-3): largest error 3e-6 of max |F_T_bar|
#: in free motion, 7e-6 at a rigid table's impact (where v jumps); 40 ms gave 2e-4 there.
KNOT_SPACING = 0.02


def knot_rows(K: int, stride: int) -> np.ndarray:
    """Every ``stride``-th row of ``K``, the last included."""
    return np.unique(np.concatenate([np.arange(0, K, max(1, stride)), [K - 1]])) if K else np.arange(0)


def spline_apply(spline: Any, knots: np.ndarray, X: np.ndarray, out: np.ndarray) -> None:
    """out[k] = A(k) X[k] for every row k, A the matrix-valued cubic ``spline`` over
    ``knot_rows`` (uniform but the last): per segment, Horner's rule on its polynomial
    coefficients applied to the segment's rows of X at once (no per-row matrix is formed)."""
    c = spline.c  # (4, segments, rows of A, columns of A), highest power first
    segments = len(knots) - 1
    stride = int(knots[1] - knots[0])
    uniform = (segments - 1) * stride  # the rows of the segments of length stride
    if uniform:
        Xg = X[:uniform].reshape(segments - 1, stride, X.shape[1])
        x = np.arange(stride, dtype=float)[None, :, None]
        ct = np.swapaxes(c[:, :-1], 2, 3)  # (4, segments, columns, rows): batched matmuls
        acc = Xg @ ct[0]
        for p in range(1, 4):
            acc = acc * x + Xg @ ct[p]
        out[:uniform] = acc.reshape(uniform, -1)
    last = X[uniform:]
    x = np.arange(len(last), dtype=float)[:, None]
    acc = last @ c[0, -1].T
    for p in range(1, 4):
        acc = acc * x + last @ c[p, -1].T
    out[uniform:] = acc


def splined_products(t: np.ndarray, q: np.ndarray, X: np.ndarray,
                     matrices: Callable[[np.ndarray], np.ndarray], spacing: float = KNOT_SPACING) -> np.ndarray:
    """out[k] = A(q[k]) X[k] for every row: ``matrices(q[knots])`` (knots x a x b) at rows
    ``spacing`` s apart, a cubic spline between them (every row when there are fewer than
    4 knots or ``spacing`` <= 0)."""
    K = len(q)
    row_dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    knots = knot_rows(K, max(1, int(round(spacing / row_dt))) if spacing > 0 else 1)
    if len(knots) < 4:
        knots = np.arange(K)
    A = matrices(q[knots])
    if len(knots) == K:
        return np.einsum("kij,kj->ki", A, X)
    from scipy.interpolate import CubicSpline  # scipy is slow to import: only here

    out = np.empty((K, A.shape[1]))
    spline_apply(CubicSpline(knots, A, axis=0), knots, X, out)
    return out
