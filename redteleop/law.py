"""The whole control law of one step, composed from the parts (one source of truth).

:func:`control_step` runs as numpy code when called directly, and is what
``redteleop.controller`` compiles with numba for the fast path (``redteleop._jit``). Its
inputs are only what Pinocchio gives at (q, v), the sub-task and velocity-field values,
the controller's own state and the gains: never the user or environment forces.

State layout (flat, see ``redteleop.controller.ControllerState``), N = n1 + n2, K = 2m:
theta_f_hat[N], int theta_f_tilde[N], int sgn theta_f_tilde[N], theta_f_tilde(t0)[N],
xi_d[K], eta_d[K], Phi = int phi[m], int s_T[K], int sgn s_T[K], s_T(t0)[K], t0.

Gains vector layout (``redteleop.controller.Gains.vector``):
[K_s + 1, beta_1 + beta_2, K_T + 1, beta_3 + beta_4, K_N, K_g, k_1, k_2, sign_epsilon,
 gamma, subtask_ramp, J_phi term on/off], then B_T (2m) and C_T (2m).
"""

from __future__ import annotations

import numpy as np

from ._jit import jitable
from .coordinates import task_coordinates
from .nullspace import null_control, null_error_rate
from .observers import rise_estimate, signum
from .projector import arm_projector
from .subtask_law import activation, smoothstep, subtask_control
from .target import target_acceleration, target_velocity
from .task import task_control, task_errors

N_SCALAR_GAINS = 12


@jitable
def state_size(n1, n2, m):
    return 4 * (n1 + n2) + 5 * (2 * m) + m + 1


@jitable
def control_step(t, dt, pose, gains, state,
                 v1, M1, C1, g1, J61, J6d1, p1, R1, ph1, Rh1, rho1, grad1, hv1,
                 v2, M2, C2, g2, J62, J6d2, p2, R2, ph2, Rh2, rho2, grad2, hv2,
                 phi, dphi):
    """Torque (30) at (t, q, v) and the state advanced by dt (in place).

    Per arm i: v_i, Pinocchio's M_i (armature included), Coriolis matrix C_i, gravity g_i,
    frame Jacobian J6_i and its time variation (LOCAL_WORLD_ALIGNED), frame placement
    (p_i, R_i), home placement (ph_i, Rh_i), and the sub-task value rho_i, gradient grad_i
    and Hessian-times-velocity hv_i. phi, dphi: velocity field and its Jacobian at xi_1.

    Returns (tau, F_hat, F_T_hat, e_T, s_T, e_N_dot, g, y_a, sigma_min, x, xi_d, angle_max).
    """
    n1 = v1.shape[0]
    n2 = v2.shape[0]
    N = n1 + n2
    m = phi.shape[0]
    K = 2 * m
    Kf1 = gains[0]
    beta_f = gains[1]
    KT1 = gains[2]
    beta_T = gains[3]
    K_N = gains[4]
    K_g = gains[5]
    k1 = gains[6]
    k2 = gains[7]
    eps = gains[8]
    gamma = gains[9]
    ramp_T = gains[10]
    jphi_on = gains[11]
    B_T = gains[N_SCALAR_GAINS:N_SCALAR_GAINS + K]
    C_T = gains[N_SCALAR_GAINS + K:N_SCALAR_GAINS + 2 * K]

    o = 0
    theta_f_hat = state[o:o + N]
    o += N
    int_tf = state[o:o + N]
    o += N
    int_sgn_f = state[o:o + N]
    o += N
    tf0 = state[o:o + N]
    o += N
    xi_d = state[o:o + K]
    o += K
    eta_d = state[o:o + K]
    o += K
    Phi = state[o:o + m]
    o += m
    int_sT = state[o:o + K]
    o += K
    int_sgn_T = state[o:o + K]
    o += K
    sT0 = state[o:o + K]
    o += K
    t0 = state[o]

    # Model: task coordinates (4)-(9) and the J_f structure (17), (20)-(28), per arm.
    x1, J1, Jd1, ang1 = task_coordinates(pose, p1, R1, J61, J6d1, v1, ph1, Rh1)
    x2, J2, Jd2, ang2 = task_coordinates(pose, p2, R2, J62, J6d2, v2, ph2, Rh2)
    Minv1, Md1, Jf1, Jfd1, Jfp1, Jfpd1, P1, Jphi1, s1 = arm_projector(M1, C1, J1, Jd1)
    Minv2, Md2, Jf2, Jfd2, Jfp2, Jfpd2, P2, Jphi2, s2 = arm_projector(M2, C2, J2, Jd2)
    tf1 = M1 @ v1
    tf2 = M2 @ v2
    theta_f = np.concatenate((tf1, tf2))                                   # (16)

    # Joint-space force observer (33), (37).
    tf_tilde = theta_f_hat - theta_f
    F_hat = rise_estimate(tf_tilde, tf0, int_tf, int_sgn_f, Kf1 - 1.0, beta_f)

    # Task space: target velocity (51), errors (46)-(48), (45), observer (64),
    # target acceleration (52), (53), control (58), (61).
    x = np.concatenate((x1, x2))
    x_dot = np.concatenate((J1 @ v1, J2 @ v2))
    xi_dot = target_velocity(eta_d, gamma, phi)
    e_T, e_T_dot, s_T = task_errors(x, x_dot, xi_d, xi_dot)
    F_T_hat = rise_estimate(s_T, sT0, int_sT, int_sgn_T, KT1 - 1.0, beta_T)
    eta_dot, lam = target_acceleration(xi_d, eta_d, Phi, F_T_hat, B_T, C_T, gamma)
    phi_dot = dphi @ xi_dot[:m]
    Jfd_tf = np.concatenate((Jfd1 @ tf1, Jfd2 @ tf2))
    u_T = task_control(Jfd_tf, eta_dot, F_T_hat, phi_dot, gamma, e_T, s_T)

    # Sub-task (77)-(83), started with a C2 ramp.
    y1, dy1, dyr1 = activation(rho1, grad1, hv1, v1, k1)
    y2, dy2, dyr2 = activation(rho2, grad2, hv2, v2, k2)
    y_a = y1 + y2
    y_a_dot = dy1 @ v1 + dy2 @ v2
    rs, rs_dot = smoothstep(t, t0, ramp_T)
    gs1, gsd1 = subtask_control(y_a, y_a_dot, dy1, dyr1, Minv1, Md1, K_g, rs, rs_dot)
    gs2, gsd2 = subtask_control(y_a, y_a_dot, dy2, dyr2, Minv2, Md2, K_g, rs, rs_dot)

    # Null space (71), (75), the auxiliary input (50) and the torque (30):
    # T = u + (N - M_dot) theta_dot = u + g - C^T theta_dot.
    eN1 = null_error_rate(P1, gs1, tf1)
    eN2 = null_error_rate(P2, gs2, tf2)
    uN1 = null_control(jphi_on * Jphi1, gs1, gsd1, tf1, eN1, F_hat[:n1], K_N)
    uN2 = null_control(jphi_on * Jphi2, gs2, gsd2, tf2, eN2, F_hat[n1:], K_N)
    u1 = Jfp1 @ u_T[:m] + P1 @ uN1
    u2 = Jfp2 @ u_T[m:] + P2 @ uN2
    u = np.concatenate((u1, u2))
    tau = np.concatenate((u1 + g1 - C1.T @ v1, u2 + g2 - C2.T @ v2))

    xi_d_now = xi_d.copy()
    # Advance the controller's integrals by dt (explicit Euler, the plant's step).
    theta_f_hat += dt * (u + F_hat)                                        # (32)
    int_tf += dt * tf_tilde
    int_sgn_f += dt * signum(tf_tilde, eps)
    xi_d += dt * xi_dot
    eta_d += dt * eta_dot
    Phi += dt * phi
    int_sT += dt * s_T
    int_sgn_T += dt * signum(s_T, eps)

    return (tau, F_hat, F_T_hat, e_T, s_T, np.concatenate((eN1, eN2)),
            np.concatenate((gs1, gs2)), y_a, min(s1, s2), x, xi_d_now, max(ang1, ang2))
