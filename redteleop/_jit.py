"""One source of truth for the law, two ways to run it.

Every part of the control law is a plain function over numpy arrays decorated with
:func:`jitable`. Called from Python it runs as ordinary numpy code. When numba is
installed, ``numba.extending.register_jitable`` also lets compiled code call it, so the
composed step (``redteleop.law.step_kernel``) is compiled once (:func:`compile_law`) into
the fast path without a second copy of the law.

The law's small-matrix algebra goes through the primitives below (:func:`matmul`,
:func:`matvec`, :func:`dot`, :func:`spd_inverse`, :func:`eigvalsh_min`, and the
kinematic :func:`shift_jacobians`). From Python they
are numpy (one call each, numpy's per-call overhead is the cost); inside compiled code
``numba.extending.overload`` swaps in plain loops, because numba's own ``@`` and
``np.linalg`` go through BLAS/LAPACK wrappers whose set-up costs more than the 7 x 7
arithmetic itself. Same formulas, results equal to rounding (the tests check 1e-9).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Callable

import numpy as np

try:  # numba is optional (extra "fast")
    import numba
    from numba.extending import overload as _overload
    from numba.extending import register_jitable as _register_jitable

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised on installs without numba
    numba = None
    HAVE_NUMBA = False

#: Files whose code the compiled kernel contains: the cache folder is keyed by all of them.
_LAW_MODULES = ("_jit.py", "coordinates.py", "projector.py", "observers.py", "target.py",
                "task.py", "nullspace.py", "subtask_law.py", "assist.py", "law.py")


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


def matvec(A, x):
    """A @ x for a 2-D A and a 1-D x."""
    return A @ x


def dot(x, y):
    """x . y for 1-D arrays."""
    return x @ y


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


if HAVE_NUMBA:
    @_overload(matmul, jit_options={"fastmath": False})
    def _matmul_loops(A, B):
        def impl(A, B):
            n, p = A.shape
            m = B.shape[1]
            out = np.empty((n, m))
            for i in range(n):
                j = 0
                while j + 4 <= m:  # four independent sums: the adds pipeline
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
                    out[i, j] = s0
                    out[i, j + 1] = s1
                    out[i, j + 2] = s2
                    out[i, j + 3] = s3
                    j += 4
                while j < m:
                    s = 0.0
                    for k in range(p):
                        s += A[i, k] * B[k, j]
                    out[i, j] = s
                    j += 1
            return out
        return impl

    @_overload(matvec, jit_options={"fastmath": False})
    def _matvec_loops(A, x):
        def impl(A, x):
            n, p = A.shape
            out = np.empty(n)
            for i in range(n):
                s = 0.0
                for k in range(p):
                    s += A[i, k] * x[k]
                out[i] = s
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
            n = A.shape[0]
            L = np.zeros((n, n))
            for j in range(n):                     # Cholesky, lower triangle of A
                s = A[j, j]
                for k in range(j):
                    s -= L[j, k] * L[j, k]
                if not s > 0.0:                    # not positive definite (or NaN)
                    return np.full((n, n), np.nan)
                d = np.sqrt(s)
                L[j, j] = d
                for i in range(j + 1, n):
                    s = A[i, j]
                    for k in range(j):
                        s -= L[i, k] * L[j, k]
                    L[i, j] = s / d
            Li = np.zeros((n, n))                  # L^-1, lower triangular
            for j in range(n):
                Li[j, j] = 1.0 / L[j, j]
                for i in range(j + 1, n):
                    s = 0.0
                    for k in range(j, i):
                        s -= L[i, k] * Li[k, j]
                    Li[i, j] = s / L[i, i]
            out = np.empty((n, n))                 # L^-T L^-1, symmetric
            for i in range(n):
                for j in range(i, n):
                    s = 0.0
                    for k in range(j, n):
                        s += Li[k, i] * Li[k, j]
                    out[i, j] = s
                    out[j, i] = s
            return out
        return impl

    @_overload(shift_jacobians, jit_options={"fastmath": False})
    def _shift_jacobians_loops(J, J_dot, support, p, v):
        def impl(J, J_dot, support, p, v):
            n = J.shape[1]
            J6 = np.empty((6, n))
            J6d = np.empty((6, n))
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
            return J6, J6d
        return impl

    @_overload(eigvalsh_min, jit_options={"fastmath": False})
    def _eigvalsh_min_jacobi(A):
        # Cyclic Jacobi: for the 3 x 3 / 6 x 6 A = J_f J_f^T it converges in a few sweeps
        # and is as accurate as LAPACK's syevd (more, for the small eigenvalues).
        def impl(A):
            n = A.shape[0]
            a = np.empty((n, n))
            for i in range(n):
                for j in range(n):
                    a[i, j] = A[i, j]
            for _sweep in range(30):
                rotated = False
                for p in range(n - 1):
                    for q in range(p + 1, n):
                        apq = a[p, q]
                        app = a[p, p]
                        aqq = a[q, q]
                        # negligible next to the diagonal: the eigenvalues move by
                        # O(apq^2 / gap), below rounding (also ends the loop on NaN)
                        if not abs(apq) > 1e-18 * (abs(app) + abs(aqq)):
                            continue
                        rotated = True
                        theta = (aqq - app) / (2.0 * apq)
                        if abs(theta) > 1e150:
                            t = 0.5 / theta
                        else:
                            t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                            if theta < 0.0:
                                t = -t
                        c = 1.0 / np.sqrt(t * t + 1.0)
                        s = t * c
                        for k in range(n):
                            akp = a[k, p]
                            akq = a[k, q]
                            a[k, p] = c * akp - s * akq
                            a[k, q] = s * akp + c * akq
                        for k in range(n):
                            apk = a[p, k]
                            aqk = a[q, k]
                            a[p, k] = c * apk - s * aqk
                            a[q, k] = s * apk + c * aqk
                if not rotated:
                    break
            lo = a[0, 0]
            for p in range(1, n):
                if a[p, p] < lo:
                    lo = a[p, p]
            return lo
        return impl


# -- compilation and its on-disk cache -------------------------------------------------
def _cache_dir() -> str:
    """A cache folder keyed by the law's sources, so an edit never runs stale code.

    numba's own cache only watches the file of the compiled function, not the files of the
    functions it inlines; keying the folder by all of them closes that gap.
    """
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for name in _LAW_MODULES:
        digest.update((here / name).read_bytes())
    digest.update(numba.__version__.encode())
    base = os.environ.get("XDG_CACHE_HOME", str(Path.home() / ".cache"))
    return str(Path(base) / "redteleop" / f"numba-{digest.hexdigest()[:16]}")


def compile_law(func: Callable) -> Callable:
    """Compile ``func`` with numba (cached on disk); return it unchanged without numba."""
    if not HAVE_NUMBA or numba_disabled():
        return func
    old = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = _cache_dir()
    try:
        return numba.njit(cache=True, fastmath=False, nogil=True)(func)
    finally:
        numba.config.CACHE_DIR = old
