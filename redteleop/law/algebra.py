"""The small-matrix algebra of the law: one function per operation, numpy from Python,
allocation-free loops in compiled code.

Each primitive writes its result into a given array (``matmul_into(out, A, B)``, ...): from
Python it is the numpy expression copied into ``out`` (the numpy path computes the released
law's numbers bit for bit); inside compiled code ``numba.extending.overload`` swaps in plain
loops, because numba's own ``@`` and ``np.linalg`` go through BLAS/LAPACK wrappers whose
set-up costs more than the 7 x 7 arithmetic itself, and because the kernel allocates
nothing. Same formulas, results equal to rounding (the tests check 1e-9). ``out`` must not
share memory with an input. The loops with literal trip counts are generated
(``redteleop/law/_loops.py``).
"""

from __future__ import annotations

import numpy as np

from ._loops import gemm_into, gemv_into, spd_inverse_loops
from .jit import HAVE_NUMBA, jitable

if HAVE_NUMBA:
    from numba.extending import overload


def all_finite(x):
    """No NaN and no infinity in the 1-D x."""
    return bool(np.isfinite(x).all())


def dot(x, y):
    """x . y for 1-D arrays."""
    return x @ y


def all_within(x, bound):
    """|x_i| <= bound_i for every i (False at a NaN)."""
    return bool(np.all(np.abs(x) <= bound))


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
    """out = blkdiag(A1, A2) @ x: a block-diagonal matrix of the two arms on a stacked vector."""
    k = A1.shape[1]
    out[...] = np.concatenate((A1 @ x[:k], A2 @ x[k:]))


def spd_inverse_into(out, A):
    """out = A^-1 for a symmetric positive definite A, through its Cholesky factor
    (A^-1 = L^-T L^-1); all NaN when A is not numerically positive definite (a singular
    J_f J_f^T), so the caller's sigma_min check reports it."""
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        out[...] = np.nan
        return
    Li = np.linalg.inv(L)
    out[...] = Li.T @ Li


def eigvalsh_min_ws(A, ws):
    """Smallest eigenvalue of a symmetric n x n A; ``ws`` is an (n + 4) x n scratch array
    for the compiled QL iteration (unused from Python)."""
    return np.linalg.eigvalsh(A)[0]


def shift_jacobians_into(J6, J6_dot, J, J_dot, support, p, v):
    """World-frame (spatial, at the world origin) joint Jacobian J = [J_lin; J_ang] and its
    time variation, moved to the point p: the LOCAL_WORLD_ALIGNED Jacobian of a frame at p,
    J6 = [J_lin - [p]x J_ang; J_ang], and J6_dot = [J_lin_dot - [p]x J_ang_dot -
    [p_dot]x J_ang; J_ang_dot] with p_dot = J6_lin v. Columns where ``support`` is 0 (joints
    that do not move the frame) are zero."""
    Js = J * support
    Jds = J_dot * support
    ang, ang_dot = Js[3:], Jds[3:]
    lin = Js[:3] + _cross_columns(ang, p)         # -[p]x w = w x p
    J6[:3], J6[3:] = lin, ang
    J6_dot[:3] = Jds[:3] + _cross_columns(ang_dot, p) + _cross_columns(ang, lin @ v)
    J6_dot[3:] = ang_dot


def _cross_columns(a, b):
    """a x b for each column of the 3 x k ``a`` and the 3-vector ``b``: np.cross(a, b,
    axis=0)'s products and differences in its order (so the same bits), without its axis
    handling, which cost more than the rest of the numpy step's Jacobian work."""
    out = np.empty_like(a)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def tanh_into(out, e, eps):
    """out = tanh(e / eps)."""
    out[...] = np.tanh(e / eps)


def sign_into(out, e):
    """out = sgn(e)."""
    out[...] = np.sign(e)


def axpy_into(out, x, alpha, y):
    """out = x + alpha y for 1-D x, y."""
    out[...] = x + alpha * y


if HAVE_NUMBA:
    @overload(all_finite, jit_options={"fastmath": False})
    def _all_finite_loop(x):
        def impl(x):
            for i in range(x.shape[0]):
                if not np.isfinite(x[i]):
                    return False
            return True
        return impl

    @overload(dot, jit_options={"fastmath": False})
    def _dot_loop(x, y):
        def impl(x, y):
            s = 0.0
            for k in range(x.shape[0]):
                s += x[k] * y[k]
            return s
        return impl

    @jitable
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

    @jitable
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

    @overload(eigvalsh_min_ws, jit_options={"fastmath": False})
    def _eigvalsh_min_ws_loops(A, ws):
        def impl(A, ws):
            if A.shape[0] == 3:
                return _eigvalsh_min_3(A, ws)
            return _eigvalsh_min_ql_ws(A, ws)
        return impl

    @overload(matmul_into, jit_options={"fastmath": False})
    def _matmul_into_loops(out, A, B):
        return lambda out, A, B: gemm_into(out, None, 1.0, A, B)

    @overload(sub_matmul_into, jit_options={"fastmath": False})
    def _sub_matmul_into_loops(out, X, A, B):
        return lambda out, X, A, B: gemm_into(out, X, -1.0, A, B)

    @overload(add_matmul_into, jit_options={"fastmath": False})
    def _add_matmul_into_loops(out, X, A, B):
        return lambda out, X, A, B: gemm_into(out, X, 1.0, A, B)

    @overload(eye_sub_matmul_into, jit_options={"fastmath": False})
    def _eye_sub_matmul_into_loops(out, A, B):
        def impl(out, A, B):
            gemm_into(out, None, 1.0, A, B)
            n = out.shape[0]
            for i in range(n):
                for j in range(n):
                    out[i, j] = (1.0 if i == j else 0.0) - out[i, j]
        return impl

    @overload(sym_into, jit_options={"fastmath": False})
    def _sym_into_loops(out, X):
        def impl(out, X):
            n = X.shape[0]
            for i in range(n):
                for j in range(n):
                    out[i, j] = X[i, j] + X[j, i]
        return impl

    @overload(matvec_into, jit_options={"fastmath": False})
    def _matvec_into_loops(out, A, x):
        return lambda out, A, x: gemv_into(out, None, 1.0, A, x)

    @overload(sub_matvec_into, jit_options={"fastmath": False})
    def _sub_matvec_into_loops(out, x, A, y):
        return lambda out, x, A, y: gemv_into(out, x, -1.0, A, y)

    @overload(bmv_into, jit_options={"fastmath": False})
    def _bmv_into_loops(out, A1, A2, x):
        def impl(out, A1, A2, x):
            n1, k1 = A1.shape
            gemv_into(out[:n1], None, 1.0, A1, x[:k1])
            gemv_into(out[n1:], None, 1.0, A2, x[k1:])
        return impl

    @overload(spd_inverse_into, jit_options={"fastmath": False})
    def _spd_inverse_into_loops(out, A):
        return spd_inverse_loops

    @overload(shift_jacobians_into, jit_options={"fastmath": False})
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

    @overload(tanh_into, jit_options={"fastmath": False})
    def _tanh_into_loop(out, e, eps):
        def impl(out, e, eps):
            for i in range(e.shape[0]):
                out[i] = np.tanh(e[i] / eps)
        return impl

    @overload(sign_into, jit_options={"fastmath": False})
    def _sign_into_loop(out, e):
        def impl(out, e):
            for i in range(e.shape[0]):
                x = e[i]
                out[i] = 1.0 if x > 0.0 else (-1.0 if x < 0.0 else x)
        return impl

    @overload(axpy_into, jit_options={"fastmath": False})
    def _axpy_into_loop(out, x, alpha, y):
        def impl(out, x, alpha, y):
            for i in range(x.shape[0]):
                out[i] = x[i] + alpha * y[i]
        return impl

    @overload(all_within, jit_options={"fastmath": False})
    def _all_within_loop(x, bound):
        def impl(x, bound):
            for i in range(x.shape[0]):
                if not abs(x[i]) <= bound[i]:
                    return False
            return True
        return impl
