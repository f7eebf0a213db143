"""The J_f = J M^-1 pseudo-inverse structure of one arm, (17), (20)-(28).

J_f, M and everything built on them are block diagonal over the two arms, so each arm is
handled on its own and the blocks are stacked by the caller (``redteleop.model``).
"""

from __future__ import annotations

import numpy as np

from .._jit import add_matmul, eigvalsh_min, jitable, matmul, spd_inverse, sub_matmul, sym


@jitable
def arm_projector(M, C, J, J_dot):
    """Pseudo-inverse structure of one arm.

    M: inertia (n x n, armature included); C: Coriolis matrix, so M_dot = C + C^T;
    J, J_dot: task Jacobian (m x n) and its time variation.

    Returns (Minv, M_dot, Jf, Jf_dot, Jf_pinv, Jf_pinv_dot, P, J_phi, sigma_min) with
    Jf = J M^-1 (17), Jf_dot = J_dot M^-1 - Jf M_dot M^-1,
    Jf_pinv = Jf^T (Jf Jf^T)^-1 (20), P = I - Jf_pinv Jf (23)-(27),
    d/dt Jf_pinv = Jf_dot^T A^-1 - Jf^T A^-1 (Jf_dot Jf^T + Jf Jf_dot^T) A^-1,
    J_phi = d/dt(Jf_pinv) Jf + Jf_pinv Jf_dot Jf_pinv Jf (28),
    sigma_min the smallest singular value of Jf (Remark 2).
    """
    n = M.shape[0]
    Minv = spd_inverse(M)  # Cholesky: M is positive definite (armature included)
    M_dot = sym(C)                                                         # C + C^T
    Jf = matmul(J, Minv)                                                   # (17)
    Jf_dot = matmul(sub_matmul(J_dot, Jf, M_dot), Minv)
    A = matmul(Jf, Jf.T)
    sigma_min = np.sqrt(max(eigvalsh_min(A), 0.0))
    Ainv = spd_inverse(A)
    Jf_pinv = matmul(Jf.T, Ainv)                                           # (20)
    P = sub_matmul(np.eye(n), Jf_pinv, Jf)
    B = matmul(Jf_dot, Jf.T)  # Jf_dot Jf^T; its transpose is Jf Jf_dot^T
    Jf_pinv_dot = matmul(sub_matmul(Jf_dot.T, Jf_pinv, sym(B)), Ainv)
    # (28) grouped as (Jf_pinv_dot + Jf_pinv (Jf_dot Jf_pinv)) Jf, with Jf_dot Jf_pinv =
    # B A^-1: the same product through m x m factors instead of n x n ones
    J_phi = matmul(add_matmul(Jf_pinv_dot, Jf_pinv, matmul(B, Ainv)), Jf)
    return Minv, M_dot, Jf, Jf_dot, Jf_pinv, Jf_pinv_dot, P, J_phi, sigma_min
