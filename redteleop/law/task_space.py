"""Task-space controller: the transformation S (42), (43), the errors e_T, s_T (44)-(48)
and the task-space control u_T (58) with u_T_bar (61).

S = [[I, 0], [I, -I]] is its own inverse, so S^-1 y = [y_1; y_1 - y_2] is applied
without forming S.

Note for tuning: with (61), s_T_dot = F_T_hat - F_T_bar (62) and e_T_dot = s_T - e_T, so
once the observer has converged e_T decays at the fixed rate 1/s set by (44), (45),
whatever the gains.
"""

from __future__ import annotations

import numpy as np

from .._jit import jitable


@jitable
def apply_S(y):
    """S y (= S^-1 y) for y = [y_1; y_2] of length 2m."""
    m = y.shape[0] // 2
    out = np.empty_like(y)
    for i in range(m):
        out[i] = y[i]
        out[m + i] = y[i] - y[m + i]
    return out


@jitable
def task_errors(x, x_dot, xi_d, xi_d_dot):
    """e_T = xi_d - x_bar = [xi_1 - x_m; x_s - x_m] (46)-(48), its rate and s_T (45)."""
    m = x.shape[0] // 2
    e = np.empty(2 * m)
    e_dot = np.empty(2 * m)
    for i in range(m):
        e[i] = xi_d[i] - x[i]
        e[m + i] = x[m + i] - x[i]
        e_dot[i] = xi_d_dot[i] - x_dot[i]
        e_dot[m + i] = x_dot[m + i] - x_dot[i]
    return e, e_dot, e_dot + e


@jitable
def task_control(Jf_dot_theta_f, eta_d_dot, F_T_hat, phi_dot, gamma, e_T, s_T):
    """u_T of (58) with u_T_bar = s_T - e_T (61).

    Uses -B_T eta_d - C_T lambda_d = eta_d_dot - F_T_hat (52) and xi_2_ddot = lower half
    of eta_d_dot.
    """
    m = e_T.shape[0] // 2
    y = eta_d_dot - F_T_hat + (s_T - e_T)
    for i in range(m):
        y[i] += gamma * phi_dot[i]
        y[m + i] -= eta_d_dot[m + i]
    return apply_S(y) - Jf_dot_theta_f
