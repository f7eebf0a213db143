"""One source of truth for the law, two ways to run it.

Every part of the control law is a plain function over numpy arrays decorated with
:func:`jitable`. Called from Python it runs as ordinary numpy code. When numba is
installed, ``numba.extending.register_jitable`` also lets compiled code call it, so the
composed step (``redteleop.law.kernel.step_kernel``) is compiled once (:func:`compile_law`) into
the fast path without a second copy of the law.

The law's small-matrix algebra goes through the primitives below (:func:`matmul` and its
fused :func:`sub_matmul`, :func:`add_matmul`, :func:`sym`, :func:`matvec`,
:func:`sub_matvec`, :func:`bmv`, :func:`dot`, :func:`spd_inverse`, :func:`eigvalsh_min`,
and the kinematic :func:`shift_jacobians`). From Python they
are numpy (one call each, numpy's per-call overhead is the cost); inside compiled code
``numba.extending.overload`` swaps in plain loops, because numba's own ``@`` and
``np.linalg`` go through BLAS/LAPACK wrappers whose set-up costs more than the 7 x 7
arithmetic itself. Same formulas, results equal to rounding (the tests check 1e-9).

Each has a destination-passing twin (``matmul_into(out, A, B)``, ...) that the kernel
uses: from Python it is the functional form with the result copied into ``out`` (so the
numpy path computes the same numbers bit for bit), in compiled code a loop that allocates
nothing.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import CacheWarning

try:  # numba is optional (extra "fast")
    import numba
    from numba.core import cgutils as _cgutils
    from numba.core import types as _types
    from numba.extending import intrinsic as _intrinsic
    from numba.extending import overload as _overload
    from numba.extending import register_jitable as _register_jitable

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised on installs without numba
    numba = None
    HAVE_NUMBA = False

#: Where the compiled kernel's code comes from (files or folders of the package, every
#: ``.py`` below a folder): the cache folder is keyed by all of them, so a new law module
#: is covered without being listed.
_LAW_SOURCES = ("_jit.py", "law", "fields")


def jitable(func: Callable) -> Callable:
    """Mark a law function: plain Python when called from Python, inlinable by numba."""
    if HAVE_NUMBA:
        return _register_jitable(func)
    return func


def numba_disabled() -> bool:
    """``REDTELEOP_NUMBA=0`` forces the pure-numpy path everywhere."""
    return os.environ.get("REDTELEOP_NUMBA", "1").strip().lower() in {"0", "false", "no", "off"}


# -- small-matrix primitives: numpy from Python, loops in compiled code -----------------
def matmul(A, B):
    """A @ B for 2-D arrays."""
    return A @ B


def sub_matmul(X, A, B):
    """X - A @ B for 2-D arrays."""
    return X - A @ B


def add_matmul(X, A, B):
    """X + A @ B for 2-D arrays."""
    return X + A @ B


def sym(X):
    """X + X^T for a square X."""
    return X + X.T


def matvec(A, x):
    """A @ x for a 2-D A and a 1-D x."""
    return A @ x


def sub_matvec(x, A, y):
    """x - A @ y for a 2-D A and 1-D x, y."""
    return x - A @ y


def all_finite(x):
    """No NaN and no infinity in the 1-D x."""
    return bool(np.isfinite(x).all())


def dot(x, y):
    """x . y for 1-D arrays."""
    return x @ y


def bmv(A1, A2, x):
    """blkdiag(A1, A2) @ x: a block-diagonal matrix of the two arms on a stacked vector."""
    k = A1.shape[1]
    return np.concatenate((A1 @ x[:k], A2 @ x[k:]))


def spd_inverse(A):
    """Inverse of a symmetric positive definite matrix through its Cholesky factor
    (A^-1 = L^-T L^-1); all NaN when A is not numerically positive definite (a singular
    J_f J_f^T), so the caller's sigma_min check reports it."""
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        return np.full(A.shape, np.nan)
    Li = np.linalg.inv(L)
    return Li.T @ Li


def eigvalsh_min(A):
    """Smallest eigenvalue of a symmetric matrix."""
    return np.linalg.eigvalsh(A)[0]


def shift_jacobians(J, J_dot, support, p, v):
    """World-frame (spatial, at the world origin) joint Jacobian J = [J_lin; J_ang] and its
    time variation, moved to the point p: the LOCAL_WORLD_ALIGNED Jacobian of a frame at p,
    J6 = [J_lin - [p]x J_ang; J_ang], and J6_dot = [J_lin_dot - [p]x J_ang_dot -
    [p_dot]x J_ang; J_ang_dot] with p_dot = J6_lin v. Columns where ``support`` is 0 (joints
    that do not move the frame) are zero. Returns (J6, J6_dot)."""
    Js = J * support
    Jds = J_dot * support
    ang, ang_dot = Js[3:], Jds[3:]
    lin = Js[:3] + np.cross(ang, p, axis=0)         # -[p]x w = w x p
    lin_dot = Jds[:3] + np.cross(ang_dot, p, axis=0) + np.cross(ang, lin @ v, axis=0)
    return np.vstack((lin, ang)), np.vstack((lin_dot, ang_dot))



# -- the same primitives writing into a given array (the kernel's work buffer) ---------
# From Python each is its functional twin above with the result copied into ``out``
# (the numpy path computes the same numbers, bit for bit); in compiled code, loops that
# allocate nothing. ``out`` must not share memory with an input.
def matmul_into(out, A, B):
    """out = A @ B."""
    out[...] = A @ B


def sub_matmul_into(out, X, A, B):
    """out = X - A @ B."""
    out[...] = X - A @ B


def add_matmul_into(out, X, A, B):
    """out = X + A @ B."""
    out[...] = X + A @ B


def eye_sub_matmul_into(out, A, B):
    """out = I - A @ B (square)."""
    out[...] = np.eye(out.shape[0]) - A @ B


def sym_into(out, X):
    """out = X + X^T."""
    out[...] = X + X.T


def matvec_into(out, A, x):
    """out = A @ x."""
    out[...] = A @ x


def sub_matvec_into(out, x, A, y):
    """out = x - A @ y."""
    out[...] = x - A @ y


def bmv_into(out, A1, A2, x):
    """out = blkdiag(A1, A2) @ x."""
    out[...] = bmv(A1, A2, x)


def spd_inverse_into(out, A):
    """out = A^-1 for a symmetric positive definite A (all NaN when it is not)."""
    out[...] = spd_inverse(A)


def eigvalsh_min_ws(A, ws):
    """Smallest eigenvalue of a symmetric n x n A; ``ws`` is an (n + 4) x n scratch array
    for the compiled QL iteration (unused from Python)."""
    return eigvalsh_min(A)


def shift_jacobians_into(J6, J6_dot, J, J_dot, support, p, v):
    """(J6, J6_dot) = :func:`shift_jacobians` (J, J_dot, support, p, v)."""
    J6[...], J6_dot[...] = shift_jacobians(J, J_dot, support, p, v)


def tanh_into(out, e, eps):
    """out = tanh(e / eps)."""
    out[...] = np.tanh(e / eps)


def sign_into(out, e):
    """out = sgn(e)."""
    out[...] = np.sign(e)


def axpy_into(out, x, alpha, y):
    """out = x + alpha y for 1-D x, y."""
    out[...] = x + alpha * y


def all_within(x, bound):
    """|x_i| <= bound_i for every i (False at a NaN)."""
    return bool(np.all(np.abs(x) <= bound))



#: Sizes the compiled products are specialised for: both task dimensions (m = 3, 6) and
#: the joint counts of the shipped arms (6, 7). A loop whose trip counts are constants is
#: unrolled and vectorised by LLVM (a 7 x 7 x 7 product: 140 -> 80 ns, 3 x 7 x 7: 76 -> 37
#: ns); any other size runs the general loops, with the same results to rounding.
SPECIALISED_SIZES = (3, 6, 7)


def _sized_loops(register, general):
    """(gemm_into, gemv_into): out = X + c A B and out = X + c A y (X None: the product
    alone), with a branch of literal trip counts for each pair of sizes in
    :data:`SPECIALISED_SIZES` (the reduction and the columns of B; the reduction of y) and
    the general loops otherwise. Generated source, since numba specialises on types, not
    on shapes, and a constant passed to a separate function does not reach its loops."""
    store = ("if X is None:\n{i}    out[{ix}] = s\n{i}else:\n{i}    out[{ix}] = X[{ix}] + c * s")
    gemm = ["def gemm_into(out, X, c, A, B):", "    n, p = A.shape", "    m = B.shape[1]"]
    for k, (P, M) in enumerate((P, M) for P in SPECIALISED_SIZES for M in SPECIALISED_SIZES):
        gemm += [f"    {'if' if k == 0 else 'elif'} p == {P} and m == {M}:", "        for i in range(n):",
                 f"            for j in range({M}):", "                s = 0.0", f"                for k in range({P}):",
                 "                    s += A[i, k] * B[k, j]",
                 "                " + store.format(i=" " * 16, ix="i, j")]
    gemm += ["    else:", "        _gemm_any(out, X, c, A, B)"]
    gemv = ["def gemv_into(out, X, c, A, y):", "    n, p = A.shape"]
    for k, P in enumerate(SPECIALISED_SIZES):
        gemv += [f"    {'if' if k == 0 else 'elif'} p == {P}:", "        for i in range(n):", "            s = 0.0",
                 f"            for k in range({P}):", "                s += A[i, k] * y[k]",
                 "            " + store.format(i=" " * 12, ix="i")]
    gemv += ["    else:", "        _gemv_any(out, X, c, A, y)"]
    namespace = dict(general)
    exec(compile("\n".join(gemm + [""] + gemv) + "\n", "<sized loops>", "exec"), namespace)  # noqa: S102
    return register(namespace["gemm_into"]), register(namespace["gemv_into"])

if HAVE_NUMBA:
    @_register_jitable
    def _gemm(X, c, A, B):
        # X + c A B (X None: A B) into a new array (the loops: _gemm_into)
        out = np.empty((A.shape[0], B.shape[1]))
        _gemm_into(out, X, c, A, B)
        return out

    @_overload(matmul, jit_options={"fastmath": False})
    def _matmul_loops(A, B):
        return lambda A, B: _gemm(None, 1.0, A, B)

    @_overload(sub_matmul, jit_options={"fastmath": False})
    def _sub_matmul_loops(X, A, B):
        return lambda X, A, B: _gemm(X, -1.0, A, B)

    @_overload(add_matmul, jit_options={"fastmath": False})
    def _add_matmul_loops(X, A, B):
        return lambda X, A, B: _gemm(X, 1.0, A, B)

    @_overload(sym, jit_options={"fastmath": False})
    def _sym_loops(X):
        def impl(X):
            out = np.empty(X.shape)
            sym_into(out, X)
            return out
        return impl

    @_overload(all_finite, jit_options={"fastmath": False})
    def _all_finite_loop(x):
        def impl(x):
            for i in range(x.shape[0]):
                if not np.isfinite(x[i]):
                    return False
            return True
        return impl

    @_register_jitable
    def _gemv(X, c, A, y):
        # X + c A y (X None: A y) into a new vector (the loops: _gemv_into)
        out = np.empty(A.shape[0])
        _gemv_into(out, X, c, A, y)
        return out

    @_overload(sub_matvec, jit_options={"fastmath": False})
    def _sub_matvec_loops(x, A, y):
        return lambda x, A, y: _gemv(x, -1.0, A, y)

    @_overload(matvec, jit_options={"fastmath": False})
    def _matvec_loops(A, x):
        return lambda A, x: _gemv(None, 1.0, A, x)

    @_overload(bmv, jit_options={"fastmath": False})
    def _bmv_loops(A1, A2, x):
        def impl(A1, A2, x):
            out = np.empty(A1.shape[0] + A2.shape[0])
            bmv_into(out, A1, A2, x)
            return out
        return impl

    @_overload(dot, jit_options={"fastmath": False})
    def _dot_loops(x, y):
        def impl(x, y):
            s = 0.0
            for k in range(x.shape[0]):
                s += x[k] * y[k]
            return s
        return impl

    @_overload(spd_inverse, jit_options={"fastmath": False})
    def _spd_inverse_loops(A):
        def impl(A):
            out = np.empty(A.shape)
            spd_inverse_into(out, A)
            return out
        return impl

    @_overload(shift_jacobians, jit_options={"fastmath": False})
    def _shift_jacobians_loops(J, J_dot, support, p, v):
        def impl(J, J_dot, support, p, v):
            n = J.shape[1]
            J6 = np.empty((6, n))
            J6d = np.empty((6, n))
            shift_jacobians_into(J6, J6d, J, J_dot, support, p, v)
            return J6, J6d
        return impl

    @_register_jitable
    def _eigvalsh_min_ql(A):
        n = A.shape[0]
        return _eigvalsh_min_ql_ws(A, np.empty((n + 4, n)))

    @_register_jitable
    def _eigvalsh_min_ql_ws(A, ws):
        # Householder tridiagonalisation, then implicit QL on the tridiagonal matrix
        # (eigenvalues only, as LAPACK's sterf): accurate to rounding of |A|. ws: the
        # (n + 4) x n scratch (a copy of A, then d, e, w, p).
        n = A.shape[0]
        a = ws[:n]
        for i in range(n):
            for j in range(n):
                a[i, j] = A[i, j]
        d = ws[n]
        e = ws[n + 1]
        for i in range(n):
            e[i] = 0.0
        w = ws[n + 2]
        p = ws[n + 3]
        for k in range(n - 2):                  # zero a[k+2:, k] with H = I - beta w w^T
            sc = 0.0
            for i in range(k + 1, n):
                sc += a[i, k] * a[i, k]
            if sc == 0.0:
                e[k] = 0.0
                continue
            x0 = a[k + 1, k]
            alpha = -np.sqrt(sc) if x0 >= 0.0 else np.sqrt(sc)
            e[k] = alpha
            w[k + 1] = x0 - alpha
            for i in range(k + 2, n):
                w[i] = a[i, k]
            beta = 2.0 / (sc - x0 * x0 + w[k + 1] * w[k + 1])
            for i in range(k + 1, n):           # p = beta A w - (beta/2 w^T p) w
                s = 0.0
                for j in range(k + 1, n):
                    s += a[i, j] * w[j]
                p[i] = beta * s
            kk = 0.0
            for i in range(k + 1, n):
                kk += w[i] * p[i]
            kk *= 0.5 * beta
            for i in range(k + 1, n):
                p[i] -= kk * w[i]
            for i in range(k + 1, n):           # A <- A - w p^T - p w^T
                for j in range(k + 1, n):
                    a[i, j] -= w[i] * p[j] + p[i] * w[j]
        for i in range(n):
            d[i] = a[i, i]
        if n > 1:
            e[n - 2] = a[n - 1, n - 2]
        for l in range(n):                      # implicit QL with Wilkinson shifts
            for _it in range(60):
                m = l
                while m < n - 1:
                    if abs(e[m]) <= 2.220446049250313e-16 * (abs(d[m]) + abs(d[m + 1])):
                        break
                    m += 1
                if m == l:
                    break
                g = (d[l + 1] - d[l]) / (2.0 * e[l])
                r = np.sqrt(g * g + 1.0)
                g = d[m] - d[l] + e[l] / (g + (r if g >= 0.0 else -r))
                s = 1.0
                c = 1.0
                pp = 0.0
                i = m - 1
                underflow = False
                while i >= l:
                    f = s * e[i]
                    b = c * e[i]
                    r = np.sqrt(f * f + g * g)
                    e[i + 1] = r
                    if r == 0.0:
                        d[i + 1] -= pp
                        e[m] = 0.0
                        underflow = True
                        break
                    s = f / r
                    c = g / r
                    g = d[i + 1] - pp
                    r = (d[i] - g) * s + 2.0 * c * b
                    pp = s * r
                    d[i + 1] = g + pp
                    g = c * r - b
                    i -= 1
                if underflow:
                    continue
                d[l] -= pp
                e[l] = g
                e[m] = 0.0
        lo = d[0]
        for i in range(1, n):
            if d[i] < lo:
                lo = d[i]
        return lo

    @_register_jitable
    def _eigvalsh_min_3(A, ws):
        # Closed form (trigonometric) for the smallest root, then the Rayleigh quotient
        # of the null vector of A - lam I (a cross product of two of its rows): exact to
        # rounding unless lam is (nearly) a double eigenvalue, where QL takes over.
        a00, a01, a02 = A[0, 0], A[0, 1], A[0, 2]
        a11, a12, a22 = A[1, 1], A[1, 2], A[2, 2]
        p1 = a01 * a01 + a02 * a02 + a12 * a12
        if p1 == 0.0:
            return min(a00, min(a11, a22))
        q = (a00 + a11 + a22) / 3.0
        b00, b11, b22 = a00 - q, a11 - q, a22 - q
        p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
        det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
               + a02 * (a01 * a12 - b11 * a02))
        r = 0.5 * det / (p * p * p)
        r = min(1.0, max(-1.0, r))
        lam = q + 2.0 * p * np.cos(np.arccos(r) / 3.0 + 2.0943951023931957)
        r0 = (a00 - lam, a01, a02)
        r1 = (a01, a11 - lam, a12)
        r2 = (a02, a12, a22 - lam)
        best = -1.0
        x0 = x1 = x2 = 0.0
        for u, w in ((r0, r1), (r0, r2), (r1, r2)):
            c0 = u[1] * w[2] - u[2] * w[1]
            c1 = u[2] * w[0] - u[0] * w[2]
            c2 = u[0] * w[1] - u[1] * w[0]
            nc = c0 * c0 + c1 * c1 + c2 * c2
            if nc > best:
                best, x0, x1, x2 = nc, c0, c1, c2
        scale = (r0[0] * r0[0] + r0[1] * r0[1] + r0[2] * r0[2] + r1[0] * r1[0] + r1[1] * r1[1]
                 + r1[2] * r1[2] + r2[0] * r2[0] + r2[1] * r2[1] + r2[2] * r2[2])
        if not best > 1e-12 * scale * scale:
            return _eigvalsh_min_ql_ws(A, ws)
        Ax0 = a00 * x0 + a01 * x1 + a02 * x2
        Ax1 = a01 * x0 + a11 * x1 + a12 * x2
        Ax2 = a02 * x0 + a12 * x1 + a22 * x2
        return (x0 * Ax0 + x1 * Ax1 + x2 * Ax2) / best

    @_overload(eigvalsh_min, jit_options={"fastmath": False})
    def _eigvalsh_min_loops(A):
        def impl(A):
            if A.shape[0] == 3:
                return _eigvalsh_min_3(A, np.empty((7, 3)))
            return _eigvalsh_min_ql(A)
        return impl

    @_overload(eigvalsh_min_ws, jit_options={"fastmath": False})
    def _eigvalsh_min_ws_loops(A, ws):
        def impl(A, ws):
            if A.shape[0] == 3:
                return _eigvalsh_min_3(A, ws)
            return _eigvalsh_min_ql_ws(A, ws)
        return impl


    # -- the *_into primitives in compiled code: no allocation --------------------------
    @_register_jitable
    def _gemm_any(out, X, c, A, B):
        # out = X + c A B (X None: A B) at any sizes, four independent sums per pass
        n, p = A.shape
        m = B.shape[1]
        for i in range(n):
            j = 0
            while j + 4 <= m:
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                s3 = 0.0
                for k in range(p):
                    a = A[i, k]
                    s0 += a * B[k, j]
                    s1 += a * B[k, j + 1]
                    s2 += a * B[k, j + 2]
                    s3 += a * B[k, j + 3]
                if X is None:
                    out[i, j] = s0
                    out[i, j + 1] = s1
                    out[i, j + 2] = s2
                    out[i, j + 3] = s3
                else:
                    out[i, j] = X[i, j] + c * s0
                    out[i, j + 1] = X[i, j + 1] + c * s1
                    out[i, j + 2] = X[i, j + 2] + c * s2
                    out[i, j + 3] = X[i, j + 3] + c * s3
                j += 4
            while j < m:
                s = 0.0
                for k in range(p):
                    s += A[i, k] * B[k, j]
                if X is None:
                    out[i, j] = s
                else:
                    out[i, j] = X[i, j] + c * s
                j += 1

    @_overload(matmul_into, jit_options={"fastmath": False})
    def _matmul_into_loops(out, A, B):
        return lambda out, A, B: _gemm_into(out, None, 1.0, A, B)

    @_overload(sub_matmul_into, jit_options={"fastmath": False})
    def _sub_matmul_into_loops(out, X, A, B):
        return lambda out, X, A, B: _gemm_into(out, X, -1.0, A, B)

    @_overload(add_matmul_into, jit_options={"fastmath": False})
    def _add_matmul_into_loops(out, X, A, B):
        return lambda out, X, A, B: _gemm_into(out, X, 1.0, A, B)

    @_overload(eye_sub_matmul_into, jit_options={"fastmath": False})
    def _eye_sub_matmul_into_loops(out, A, B):
        def impl(out, A, B):
            _gemm_into(out, None, 1.0, A, B)
            n = out.shape[0]
            for i in range(n):
                for j in range(n):
                    out[i, j] = (1.0 if i == j else 0.0) - out[i, j]
        return impl

    @_overload(sym_into, jit_options={"fastmath": False})
    def _sym_into_loops(out, X):
        def impl(out, X):
            n = X.shape[0]
            for i in range(n):
                for j in range(n):
                    out[i, j] = X[i, j] + X[j, i]
        return impl

    @_register_jitable
    def _gemv_any(out, X, c, A, y):
        n, p = A.shape
        for i in range(n):
            s = 0.0
            for k in range(p):
                s += A[i, k] * y[k]
            if X is None:
                out[i] = s
            else:
                out[i] = X[i] + c * s

    _gemm_into, _gemv_into = _sized_loops(_register_jitable, {"_gemm_any": _gemm_any, "_gemv_any": _gemv_any})

    @_overload(matvec_into, jit_options={"fastmath": False})
    def _matvec_into_loops(out, A, x):
        return lambda out, A, x: _gemv_into(out, None, 1.0, A, x)

    @_overload(sub_matvec_into, jit_options={"fastmath": False})
    def _sub_matvec_into_loops(out, x, A, y):
        return lambda out, x, A, y: _gemv_into(out, x, -1.0, A, y)

    @_overload(bmv_into, jit_options={"fastmath": False})
    def _bmv_into_loops(out, A1, A2, x):
        def impl(out, A1, A2, x):
            n1, k1 = A1.shape
            _gemv_into(out[:n1], None, 1.0, A1, x[:k1])
            _gemv_into(out[n1:], None, 1.0, A2, x[k1:])
        return impl

    # One buffer X = out: the Cholesky factor L in its lower triangle, then L^-1 over it
    # (column j of L^-1 needs only columns >= j of L), then L^-T L^-1 row by row (row i
    # reads columns >= i of L^-1 and writes the upper triangle and, once column i is no
    # longer needed, its mirror). The Cholesky phase never reads the diagonal of L it
    # writes, so the diagonal holds the pivots' reciprocals instead (the inverse's diagonal
    # of L^-1), and no second buffer is needed. One source, compiled for each size of
    # SPECIALISED_SIZES with n a constant and once for any n.
    _SPD_INVERSE = """
def spd_inverse_{name}(out, A):
    n = {n}
    X = out
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= X[j, k] * X[j, k]
        if not s > 0.0:
            for a in range(n):
                for b in range(n):
                    X[a, b] = np.nan
            return
        rj = 1.0 / np.sqrt(s)
        X[j, j] = rj
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= X[i, k] * X[j, k]
            X[i, j] = s * rj
    for j in range(n):
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s += X[i, k] * X[k, j]
            X[i, j] = -s * X[i, i]
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.0
            for k in range(j, n):
                s += X[k, i] * X[k, j]
            X[i, j] = s
        s = 0.0
        for k in range(i, n):
            s += X[k, i] * X[k, i]
        X[i, i] = s
        for j in range(i + 1, n):
            X[j, i] = X[i, j]
"""
    _spd_namespace = {"np": np}
    for _n in (*SPECIALISED_SIZES, None):
        exec(compile(_SPD_INVERSE.format(name=_n or "any", n=_n or "A.shape[0]"),  # noqa: S102
                     "<spd inverse>", "exec"), _spd_namespace)
        _spd_namespace[f"spd_inverse_{_n or 'any'}"] = _register_jitable(_spd_namespace[f"spd_inverse_{_n or 'any'}"])
    exec(compile("def spd_inverse_into(out, A):\n    n = A.shape[0]\n"  # noqa: S102 - the size dispatch
                 + "".join(f"    {'el' if k else ''}if n == {n}:\n        spd_inverse_{n}(out, A)\n"
                           for k, n in enumerate(SPECIALISED_SIZES))
                 + "    else:\n        spd_inverse_any(out, A)\n", "<spd inverse>", "exec"), _spd_namespace)

    @_overload(spd_inverse_into, jit_options={"fastmath": False})
    def _spd_inverse_into_loops(out, A):
        return _spd_namespace["spd_inverse_into"]

    @_overload(shift_jacobians_into, jit_options={"fastmath": False})
    def _shift_jacobians_into_loops(J6, J6d, J, J_dot, support, p, v):
        def impl(J6, J6d, J, J_dot, support, p, v):
            n = J.shape[1]
            for j in range(n):
                s = support[j]
                for r in range(6):
                    J6[r, j] = J[r, j] * s
                    J6d[r, j] = J_dot[r, j] * s
                wx, wy, wz = J6[3, j], J6[4, j], J6[5, j]
                J6[0, j] += wy * p[2] - wz * p[1]
                J6[1, j] += wz * p[0] - wx * p[2]
                J6[2, j] += wx * p[1] - wy * p[0]
                ax, ay, az = J6d[3, j], J6d[4, j], J6d[5, j]
                J6d[0, j] += ay * p[2] - az * p[1]
                J6d[1, j] += az * p[0] - ax * p[2]
                J6d[2, j] += ax * p[1] - ay * p[0]
            px = 0.0
            py = 0.0
            pz = 0.0
            for j in range(n):
                px += J6[0, j] * v[j]
                py += J6[1, j] * v[j]
                pz += J6[2, j] * v[j]
            for j in range(n):
                wx, wy, wz = J6[3, j], J6[4, j], J6[5, j]
                J6d[0, j] += wy * pz - wz * py
                J6d[1, j] += wz * px - wx * pz
                J6d[2, j] += wx * py - wy * px
        return impl

    @_overload(tanh_into, jit_options={"fastmath": False})
    def _tanh_into_loop(out, e, eps):
        def impl(out, e, eps):
            for i in range(e.shape[0]):
                out[i] = np.tanh(e[i] / eps)
        return impl

    @_overload(sign_into, jit_options={"fastmath": False})
    def _sign_into_loop(out, e):
        def impl(out, e):
            for i in range(e.shape[0]):
                x = e[i]
                out[i] = 1.0 if x > 0.0 else (-1.0 if x < 0.0 else x)
        return impl

    @_overload(axpy_into, jit_options={"fastmath": False})
    def _axpy_into_loop(out, x, alpha, y):
        def impl(out, x, alpha, y):
            for i in range(x.shape[0]):
                out[i] = x[i] + alpha * y[i]
        return impl

    @_overload(all_within, jit_options={"fastmath": False})
    def _all_within_loop(x, bound):
        def impl(x, bound):
            for i in range(x.shape[0]):
                if not abs(x[i]) <= bound[i]:
                    return False
            return True
        return impl


    @_intrinsic
    def address_as_voidptr(typingctx, address):
        """The integer ``address`` as a void pointer, for ``numba.carray``/``farray``
        views of memory that the caller keeps alive."""
        if not isinstance(address, _types.Integer):
            return None

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], _cgutils.voidptr_t)

        return _types.voidptr(address), codegen
else:  # pragma: no cover
    address_as_voidptr = None


# -- compilation and its on-disk cache -------------------------------------------------
def _source_files(sources) -> list[Path]:
    here = Path(__file__).parent
    files = []
    for name in sources:
        path = here / name
        files.extend(sorted(path.rglob("*.py")) if path.is_dir() else [path])
    return files


def _cache_dir(sources=_LAW_SOURCES, extra: bytes = b"") -> str:
    """A cache folder keyed by the sources of the compiled code, so an edit never runs
    stale code.

    numba's own cache only watches the file of the compiled function, not the files of the
    functions it inlines; keying the folder by all of them closes that gap.
    """
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for path in _source_files(sources):
        digest.update(str(path.relative_to(here)).encode())
        digest.update(path.read_bytes())
    digest.update(numba.__version__.encode())
    digest.update(extra)
    base = os.environ.get("XDG_CACHE_HOME", str(Path.home() / ".cache"))
    return str(Path(base) / "redteleop" / f"numba-{digest.hexdigest()[:16]}")


#: LLVM's inlining threshold while the kernel compiles (:func:`compile_law` with
#: ``inline=True``): high enough that the whole law is inlined into the one compiled step,
#: so the sizes fixed at its top reach every loop as constants and no view crosses a call
#: (both measured in the closing note of issue 13). LLVM's own at -O3 is 250.
INLINE_THRESHOLD = 100_000


@contextlib.contextmanager
def _inlining(threshold: int):
    """LLVM's inlining threshold raised to ``threshold`` for what compiles inside, then
    back to the value numba's optimisation level implies (250 at -O3, 225 below). It is a
    process-wide LLVM option: numba's compiler lock is held throughout, so no other
    thread's compilation runs with it (or restores it halfway through ours)."""
    import llvmlite.binding as llvm
    from numba.core.compiler_lock import global_compiler_lock

    default = 250 if int(numba.config.OPT) >= 3 else 225
    with global_compiler_lock:
        llvm.set_option("redteleop", f"-inline-threshold={int(threshold)}")
        try:
            yield
        finally:
            llvm.set_option("redteleop", f"-inline-threshold={default}")


def compile_law(func: Callable, sources: tuple[str, ...] = _LAW_SOURCES, extra: bytes = b"",
                signature=None, inline: bool = False) -> Callable:
    """Compile ``func`` with numba (cached on disk, in a folder keyed by ``sources``, the
    package files and folders its code comes from, and by ``extra``, e.g. the sources of
    user functions it calls); return it unchanged without numba. Given a ``signature``
    (numba argument types), compile for it now, else at the first call; ``inline``: with
    every function it calls inlined (:data:`INLINE_THRESHOLD`)."""
    if not HAVE_NUMBA or numba_disabled():
        return func
    old = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = _cache_dir(sources, extra + (b"inline" if inline else b""))
    try:
        dispatcher = numba.njit(cache=True, fastmath=False, nogil=True)(func)
    finally:
        numba.config.CACHE_DIR = old
    _self_healing(dispatcher)
    if signature is not None:
        with _inlining(INLINE_THRESHOLD) if inline else contextlib.nullcontext():
            dispatcher.compile(signature)
    return dispatcher


def _cache_entries(cache_file) -> list[Path]:
    """The files of one function's entry in numba's cache: its index
    (``name-line.pyXY.nbi``) and its data files (``name-line.pyXY.N.nbc``)."""
    index = Path(cache_file._index_path)
    stem = index.name[: -len(".nbi")]
    return [index, *Path(cache_file._cache_path).glob(f"{stem}.*.nbc")]


def _self_healing(dispatcher) -> None:
    """Make ``dispatcher``'s on-disk cache repair itself: an entry that fails to load
    (a truncated or empty ``.nbi``/``.nbc``: UnpicklingError, EOFError, ...) is deleted,
    with one warning line, and the function is compiled and cached afresh. numba itself
    writes each file to a temporary name and renames it (``_open_for_write``), so
    concurrent writers leave complete files; what it cannot survive is a file damaged
    afterwards (a full disk, a killed copy), which it would otherwise fail on in every
    later process. Also prints one line on a terminal when a cache miss starts a compile.

    Hooks numba's ``Cache.load_overload`` (numba 0.5x/0.6x layout); without that layout
    the dispatcher is left as numba made it."""
    cache = getattr(dispatcher, "_cache", None)
    cache_file = getattr(cache, "_cache_file", None)
    if cache_file is None or not hasattr(cache_file, "_index_path"):  # pragma: no cover - another numba
        return
    load = cache.load_overload
    name = dispatcher.py_func.__name__

    def load_overload(sig, target_context):
        try:
            data = load(sig, target_context)
        except Exception as err:  # any failure to read back our own cache: discard it
            for path in _cache_entries(cache_file):
                path.unlink(missing_ok=True)
            warnings.warn(f"the compiled-code cache of {name} in {cache_file._cache_path} was damaged "
                          f"({type(err).__name__}: {str(err)[:80]}); discarded, recompiling", CacheWarning,
                          stacklevel=2)
            data = None
        if data is None and sys.stderr is not None and sys.stderr.isatty():
            print(f"redteleop: compiling {name} with numba (once; cached in {cache_file._cache_path})...",
                  file=sys.stderr, flush=True)
        return data

    cache.load_overload = load_overload
