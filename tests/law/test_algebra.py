"""The small-matrix algebra of the law (``redteleop.law.algebra``): each primitive's
compiled loops write what its numpy body writes, for row- and column-major inputs
(Pinocchio's are column-major), at the specialised sizes and at others (the general
loops), writing every entry of ``out``; the SPD inverse and the smallest eigenvalue hold
near the cases that break naive versions."""

from __future__ import annotations

import numpy as np
import pytest

from redteleop.law import algebra
from redteleop.law.jit import jitable

from tests.compiled import compiled

#: each primitive against its own compiled loops (small functions, compiled in seconds)
pytestmark = compiled


def _compiled(name):
    import numba

    f = getattr(algebra, name)
    return numba.njit(lambda *a: f(*a))


@pytest.mark.parametrize("name,out,shapes", [
    ("matmul_into", (3, 7), [(3, 7), (7, 7)]), ("matmul_into", (7, 7), [(7, 3), (3, 7)]),
    ("matmul_into", (6, 6), [(6, 6), (6, 6)]), ("matmul_into", (5, 4), [(5, 9), (9, 4)]),
    ("sub_matmul_into", (3, 7), [(3, 7), (3, 7), (7, 7)]), ("sub_matmul_into", (4, 5), [(4, 5), (4, 5), (5, 5)]),
    ("add_matmul_into", (7, 3), [(7, 3), (7, 3), (3, 3)]),
    ("eye_sub_matmul_into", (7, 7), [(7, 3), (3, 7)]), ("sym_into", (6, 6), [(6, 6)]), ("sym_into", (5, 5), [(5, 5)]),
    ("matvec_into", (7,), [(7, 7), (7,)]), ("matvec_into", (9,), [(9, 9), (9,)]),
    ("sub_matvec_into", (6,), [(6,), (6, 6), (6,)]),
    ("bmv_into", (13,), [(7, 7), (6, 6), (13,)]), ("bmv_into", (13,), [(5, 5), (8, 4), (9,)]),
    ("spd_inverse_into", (6, 6), [(6, 6)]), ("spd_inverse_into", (5, 5), [(5, 5)])])
def test_compiled_primitives_write_what_numpy_writes(name, out, shapes, rng):
    args = [rng.standard_normal(s) for s in shapes]
    if name == "spd_inverse_into":
        args = [args[0] @ args[0].T + np.eye(shapes[0][0])]
    want = np.full(out, np.nan)
    getattr(algebra, name)(want, *args)
    assert np.isfinite(want).all()
    for a in (args, [np.asfortranarray(x) if x.ndim == 2 else x for x in args]):
        got = np.full(out, np.nan)
        _compiled(name)(got, *a)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n", [3, 5, 6, 7, 9])  # 5, 9: outside the specialised sizes
def test_spd_inverse_and_smallest_eigenvalue(n, rng):
    import numba

    inv = numba.njit(lambda A: _inv(A))
    eig = numba.njit(lambda A, ws: algebra.eigvalsh_min_ws(A, ws))
    for trial in range(200):
        X = rng.standard_normal((n, 14)) * rng.uniform(0.05, 5.0, size=(n, 1))
        if trial % 5 == 0:       # nearly rank deficient: a small, well separated eigenvalue
            X[-1] = X[0] + 1e-6 * rng.standard_normal(14)
        A = X @ X.T
        if trial % 7 == 0:       # a (nearly) double eigenvalue
            Qm = np.linalg.qr(rng.standard_normal((n, n)))[0]
            A = Qm @ np.diag(np.r_[2.0, 2.0 + 1e-10, np.linspace(3.0, 5.0, n - 2)]) @ Qm.T
        scale = np.linalg.norm(A, 2)
        assert abs(eig(A, np.empty((n + 4, n))) - np.linalg.eigvalsh(A)[0]) <= 1e-14 * scale
        B = A + np.eye(n)
        np.testing.assert_allclose(inv(B), np.linalg.inv(B), rtol=0, atol=1e-12 * np.linalg.cond(B))
    assert np.isnan(inv(-np.eye(n))).all(), "not positive definite: NaN, so sigma_min reports it"


def _inv(A):
    out = np.empty(A.shape)
    algebra.spd_inverse_into(out, A)
    return out


_inv = jitable(_inv)


def test_plant_primitives_equal_numpy(rng):
    """The plant's compiled update uses axpy_into and all_within: the same numbers as numpy
    (bit for bit: one multiply and one add per entry), and a NaN or a bound exceeded by one
    entry fails the check as it does in numpy."""
    x, y = rng.standard_normal(9), rng.standard_normal(9)
    got, want = np.full(9, np.nan), np.full(9, np.nan)
    _compiled("axpy_into")(got, x, 0.37, y)
    algebra.axpy_into(want, x, 0.37, y)
    np.testing.assert_array_equal(got, want)
    bound = np.abs(x) + 0.1
    over = x.copy()
    over[4] = bound[4] * 1.01
    for probe, expected in ((x, True), (-bound, True), (over, False), (np.where(np.arange(9) == 4, np.nan, x), False)):
        assert _compiled("all_within")(probe, bound) is expected
        assert algebra.all_within(probe, bound) is expected
