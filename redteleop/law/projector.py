"""The J_f = J M^-1 pseudo-inverse structure of one arm, (17), (20)-(28).

J_f, M and everything built on them are block diagonal over the two arms, so each arm is
handled on its own and the blocks are stacked by the caller (``redteleop.model``).
"""

from __future__ import annotations

import numpy as np

from .._jit import (add_matmul_into, eigvalsh_min_ws, eye_sub_matmul_into, jitable, matmul_into, spd_inverse_into,
                    sub_matmul_into, sym_into)
from .layout import Layout

#: What :func:`arm_projector_into` computes for one arm (n joints, m task rows), and its
#: scratch: A = J_f J_f^T, its inverse, B = J_f_dot J_f^T and the temporaries (T_*).
PROJECTOR = Layout("projector", ("n", "m"), [
    ("Minv", ("n", "n")), ("M_dot", ("n", "n")), ("Jf", ("m", "n")), ("Jf_dot", ("m", "n")),
    ("Jf_pinv", ("n", "m")), ("Jf_pinv_dot", ("n", "m")), ("P", ("n", "n")), ("J_phi", ("n", "n")),
    ("A", ("m", "m")), ("Ainv", ("m", "m")), ("B", ("m", "m")), ("T_mm", ("m", "m")), ("T_mn", ("m", "n")),
    ("T_nm", ("n", "m")), ("eig", ("m + 4", "m"))])
unpack_projector = PROJECTOR.unpack


@jitable
def arm_projector_into(d, M, C, J, J_dot):
    """Pseudo-inverse structure of one arm into ``d`` (its :data:`PROJECTOR` data).

    M: inertia (n x n, armature included); C: Coriolis matrix, so M_dot = C + C^T;
    J, J_dot: task Jacobian (m x n) and its time variation.

    Writes Minv, M_dot, Jf = J M^-1 (17), Jf_dot = J_dot M^-1 - Jf M_dot M^-1,
    Jf_pinv = Jf^T (Jf Jf^T)^-1 (20), P = I - Jf_pinv Jf (23)-(27),
    d/dt Jf_pinv = Jf_dot^T A^-1 - Jf^T A^-1 (Jf_dot Jf^T + Jf Jf_dot^T) A^-1,
    J_phi = d/dt(Jf_pinv) Jf + Jf_pinv Jf_dot Jf_pinv Jf (28); returns sigma_min, the
    smallest singular value of Jf (Remark 2).
    """
    spd_inverse_into(d.Minv, M)  # Cholesky: M is positive definite (armature included)
    sym_into(d.M_dot, C)                                                   # C + C^T
    matmul_into(d.Jf, J, d.Minv)                                           # (17)
    sub_matmul_into(d.T_mn, J_dot, d.Jf, d.M_dot)
    matmul_into(d.Jf_dot, d.T_mn, d.Minv)
    matmul_into(d.A, d.Jf, d.Jf.T)
    sigma_min = np.sqrt(max(eigvalsh_min_ws(d.A, d.eig), 0.0))
    spd_inverse_into(d.Ainv, d.A)
    matmul_into(d.Jf_pinv, d.Jf.T, d.Ainv)                                 # (20)
    eye_sub_matmul_into(d.P, d.Jf_pinv, d.Jf)
    matmul_into(d.B, d.Jf_dot, d.Jf.T)  # Jf_dot Jf^T; its transpose is Jf Jf_dot^T
    sym_into(d.T_mm, d.B)
    sub_matmul_into(d.T_nm, d.Jf_dot.T, d.Jf_pinv, d.T_mm)
    matmul_into(d.Jf_pinv_dot, d.T_nm, d.Ainv)
    # (28) grouped as (Jf_pinv_dot + Jf_pinv (Jf_dot Jf_pinv)) Jf, with Jf_dot Jf_pinv =
    # B A^-1: the same product through m x m factors instead of n x n ones
    matmul_into(d.T_mm, d.B, d.Ainv)
    add_matmul_into(d.T_nm, d.Jf_pinv_dot, d.Jf_pinv, d.T_mm)
    matmul_into(d.J_phi, d.T_nm, d.Jf)
    return sigma_min


projector_size = PROJECTOR.size_jit


@jitable
def arm_projector(M, C, J, J_dot):
    """(Minv, M_dot, Jf, Jf_dot, Jf_pinv, Jf_pinv_dot, P, J_phi, sigma_min) of one arm:
    :func:`arm_projector_into` on fresh arrays."""
    n = M.shape[0]
    m = J.shape[0]
    d = unpack_projector(np.zeros(projector_size(n, m)), n, m)
    sigma_min = arm_projector_into(d, M, C, J, J_dot)
    # copies: in compiled code the views carry no reference to the buffer
    return (d.Minv.copy(), d.M_dot.copy(), d.Jf.copy(), d.Jf_dot.copy(), d.Jf_pinv.copy(), d.Jf_pinv_dot.copy(),
            d.P.copy(), d.J_phi.copy(), sigma_min)
