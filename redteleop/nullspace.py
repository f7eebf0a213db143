"""Null-space controller (71), (75)."""

from __future__ import annotations

from ._jit import jitable, matvec


@jitable
def null_error_rate(P, g, theta_f):
    """e_N_dot = P (g - theta_f) (71)."""
    return matvec(P, g - theta_f)


@jitable
def null_control(J_phi, g, g_dot, theta_f, e_N_dot, F_hat, K_N):
    """u_N = -J_phi (g - theta_f) + g_dot + K_N e_N_dot - F_hat (75)."""
    return -matvec(J_phi, g - theta_f) + g_dot + K_N * e_N_dot - F_hat
