"""The whole control law of one step, composed from the parts (one source of truth).

:func:`control_step` is the law (30) at one (t, q, v). :func:`step_kernel` wraps it with
what a step also needs (the frame Jacobians from Pinocchio's data, the joint-limit
sub-task, the circle assist field, the checks) and writes every output into one buffer:
the controller calls it as numpy code (backend "numpy") or compiled by numba (backend
"numba", through :func:`step_kernel_at`, which reads the array inputs in place), the same
function either way. Its inputs are only what Pinocchio gives at (q, v), the sub-task and
velocity-field values, the controller's own state and the gains: never the user or
environment forces.

Where the time of a compiled step goes (benchmarks/control_rate.py): the three Pinocchio
calls on the combined model, then about twice as much in the kernel, half of it in the
J_f pseudo-inverse structure (20)-(28) of both arms. The kernel's cost is per operation,
not arithmetic: ~140 small-array allocations and some 360 reference-count updates per
step (numba's NRT_incref/NRT_decref alone are ~13 % of a kernel-only profile under
``perf``); fastmath changes nothing, and forming P and J_phi is no dearer than applying
them through their factors (measured: 4 % slower). Fewer, larger arrays (both arms
batched in one padded kernel) is the way down from here.

State layout (flat, see ``redteleop.controllers.paper.ControllerState``), N = n1 + n2, K = 2m:
theta_f_hat[N], int theta_f_tilde[N], int sgn theta_f_tilde[N], theta_f_tilde(t0)[N],
xi_d[K], eta_d[K], Phi = int phi[m], int s_T[K], int sgn s_T[K], s_T(t0)[K], t0.

Gains vector layout (``redteleop.controllers.paper.Gains.vector``):
[K_s + 1, beta_1 + beta_2, K_T + 1, max_i (beta_3 + beta_4)_i, K_N, K_g, k_1, k_2,
 sign_epsilon, gamma, subtask_ramp, J_phi term on/off], then B_T (2m), C_T (2m) and the
 per-row sgn gain beta_3 + beta_4 of (64) (2m; the law reads these rows, the scalar slot
 only keeps the layout).
"""

from __future__ import annotations

import numpy as np

from .._jit import HAVE_NUMBA, address_as_voidptr, all_finite, bmv, dot, jitable, matvec, numba
from ..fields import circle_field
from .coordinates import frame_jacobians, task_coordinates
from .nullspace import null_control, null_error_rate
from .observers import rise_estimate, signum
from .projector import arm_projector
from .subtask_control import activation, joint_limit_terms, smoothstep, subtask_control
from .feedback import clutch_coupling, clutch_ramp, reflect, saturate, slave_reference, tool_force, windup_mask
from .target import target_acceleration, target_velocity
from .task_space import task_control, task_errors

N_SCALAR_GAINS = 12


#: Head of the teleoperation vector (``redteleop.law.feedback``): k_f, torque limit on (0/1),
#: task-force limit (N, inf for none), clutch target (1 engaged, 0 declutched), clutch
#: ramp (s); then k_p per task row (m) and the torque limits (n1 + n2).
N_TELEOP = 5


@jitable
def teleop_size(n1, n2, m):
    return N_TELEOP + m + n1 + n2


@jitable
def state_size(n1, n2, m):
    return 4 * (n1 + n2) + 5 * (2 * m) + m + 1 + 2 * m + 3


@jitable
def control_step(t, dt, pose, gains, state, out, v, g_grav,
                 M1, C1, J61, J6d1, p1, R1, ph1, Rh1,
                 M2, C2, J62, J6d2, p2, R2, ph2, Rh2,
                 rho1, grad1, hv1, rho2, grad2, hv2, phi, dphi, tp):
    """Torque (30) at (t, q, v) and the paper's signals, written into ``out`` (layout of
    :func:`output_size`); the state advanced by dt in place. Returns (sigma_min, angle).

    v and g_grav are stacked over both arms. Per arm i: Pinocchio's M_i (armature
    included) and Coriolis matrix C_i, the frame Jacobian J6_i and its time variation
    (LOCAL_WORLD_ALIGNED), the frame placement (p_i, R_i), the home placement (ph_i, Rh_i),
    and the sub-task value rho_i, gradient grad_i and Hessian-times-velocity hv_i. phi,
    dphi: velocity field and its Jacobian at xi_1. Every stacked matrix of the paper is
    block diagonal, blkdiag(A_1, A_2), and is applied as such (``bmv``). tp: the
    teleoperation vector (force reflection, motion scaling, clutch, limits; see
    ``N_TELEOP``), which leaves the paper's law bit for bit at k_f = 0, k_p = 1, engaged
    and no limit reached.
    """
    n1 = M1.shape[0]
    N = v.shape[0]
    m = phi.shape[0]
    K = 2 * m
    Kf1 = gains[0]
    beta_f = gains[1]
    KT1 = gains[2]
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
    beta_T = gains[N_SCALAR_GAINS + 2 * K:N_SCALAR_GAINS + 3 * K]   # (64), one per row of s_T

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
    o += 1
    hold = state[o:o + m]
    o += m
    anchor = state[o:o + m]
    o += m
    clutch = state[o:o + 3]   # kappa0, kappa1, t_switch

    k_f = tp[0]
    limits_on = tp[1] > 0.5
    f_max = tp[2]
    kp = tp[N_TELEOP:N_TELEOP + m]
    tau_max = tp[N_TELEOP + m:N_TELEOP + m + N]

    # Model: task coordinates (4)-(9) and the J_f structure (17), (20)-(28), per arm.
    x1, J1, Jd1, ang1 = task_coordinates(pose, p1, R1, J61, J6d1, v[:n1], ph1, Rh1)
    x2, J2, Jd2, ang2 = task_coordinates(pose, p2, R2, J62, J6d2, v[n1:], ph2, Rh2)
    Minv1, Md1, Jf1, Jfd1, Jfp1, Jfpd1, P1, Jphi1, s1 = arm_projector(M1, C1, J1, Jd1)
    Minv2, Md2, Jf2, Jfd2, Jfp2, Jfpd2, P2, Jphi2, s2 = arm_projector(M2, C2, J2, Jd2)
    theta_f = bmv(M1, M2, v)                                               # (16)

    # Joint-space force observer (33), (37).
    tf_tilde = theta_f_hat - theta_f
    F_hat = rise_estimate(tf_tilde, tf0, int_tf, int_sgn_f, Kf1 - 1.0, beta_f)

    # Task space: target velocity (51), errors (46)-(48), (45), observer (64),
    # target acceleration (52), (53), control (58), (61).
    x = np.concatenate((x1, x2))
    x_dot = bmv(J1, J2, v)
    # The clutch (redteleop.law.feedback): a change of its target re-anchors the slave's
    # reference where it stands (no jump of e_2) and ramps the coupling kappa.
    if tp[3] != clutch[1]:
        kap, _, _ = clutch_coupling(t, clutch[0], clutch[1], clutch[2], clutch_ramp(tp[4], clutch[1]))
        for i in range(m):
            hold[i] += kap * kp[i] * (x[i] - anchor[i])
            anchor[i] = x[i]
        clutch[0] = kap
        clutch[1] = tp[3]
        clutch[2] = t
    kappa, kappa_dot, kappa_ddot = clutch_coupling(t, clutch[0], clutch[1], clutch[2], clutch_ramp(tp[4], clutch[1]))
    r, r_dot, a_ff = slave_reference(x1, x_dot[:m], hold, anchor, kp, kappa, kappa_dot, kappa_ddot)
    xi_dot = target_velocity(eta_d, gamma, phi)
    e_T, e_T_dot, s_T = task_errors(x, x_dot, xi_d, xi_dot, r, r_dot)
    F_T_hat = rise_estimate(s_T, sT0, int_sT, int_sgn_T, KT1 - 1.0, beta_T)
    # The tool-point forces the joint-space estimate implies, and the reflection (52').
    A1, f_h = tool_force(Jf1, J1, F_hat[:n1])
    A2, f_e = tool_force(Jf2, J2, F_hat[n1:])
    F_T_in = reflect(F_T_hat, A1, f_e, k_f * kappa)
    eta_dot, lam = target_acceleration(xi_d, eta_d, Phi, F_T_in, B_T, C_T, gamma)
    phi_dot = matvec(dphi, xi_dot[:m])
    u_T = task_control(bmv(Jfd1, Jfd2, theta_f), eta_dot, F_T_hat, phi_dot, gamma, e_T, s_T,
                       kappa * kp, a_ff)

    # Sub-task (77)-(83), started with a C2 ramp.
    y1, dy1, dyr1 = activation(rho1, grad1, hv1, v[:n1], k1)
    y2, dy2, dyr2 = activation(rho2, grad2, hv2, v[n1:], k2)
    y_a = y1 + y2
    y_a_dot = dot(dy1, v[:n1]) + dot(dy2, v[n1:])
    rs, rs_dot = smoothstep(t, t0, ramp_T)
    gs1, gsd1 = subtask_control(y_a, y_a_dot, dy1, dyr1, Minv1, Md1, K_g, rs, rs_dot)
    gs2, gsd2 = subtask_control(y_a, y_a_dot, dy2, dyr2, Minv2, Md2, K_g, rs, rs_dot)
    g = np.concatenate((gs1, gs2))
    g_dot = np.concatenate((gsd1, gsd2))

    # Null space (71), (75), the auxiliary input (50) and the torque (30):
    # T = u + (N - M_dot) theta_dot = u + g(q) - C^T theta_dot.
    w = g - theta_f
    e_N_dot = null_error_rate(P1, P2, w)
    u_N = null_control(Jphi1, Jphi2, w, jphi_on, g_dot, e_N_dot, F_hat, K_N)
    u = bmv(Jfp1, Jfp2, u_T) + bmv(P1, P2, u_N)
    tau_cmd = u + g_grav - bmv(C1.T, C2.T, v)
    tau, clipped = saturate(tau_cmd, tau_max, limits_on)
    out[:N] = tau
    if clipped:  # the observer (32) integrates the input the arms received
        u = u + (tau - tau_cmd)
    frozen = clipped or dot(f_e, f_e) > f_max * f_max

    # The signals of the step, then the controller's integrals advanced by dt (explicit
    # Euler, the plant's step).
    o = N
    out[o:o + N] = F_hat
    o += N
    out[o:o + K] = F_T_hat
    o += K
    out[o:o + K] = e_T
    o += K
    out[o:o + K] = s_T
    o += K
    out[o:o + N] = e_N_dot
    o += N
    out[o:o + N] = g
    o += N
    out[o] = y_a
    out[o + 1] = min(s1, s2)
    o += 2
    out[o:o + K] = x
    o += K
    out[o:o + K] = xi_d
    o += K
    out[o] = max(ang1, ang2)
    o += 1
    out[o:o + m] = f_h
    out[o + m:o + 2 * m] = f_e
    o += 2 * m
    out[o] = kappa
    out[o + 1] = 1.0 if frozen else 0.0

    theta_f_hat += dt * (u + F_hat)                                        # (32)
    int_tf += dt * tf_tilde
    int_sgn_f += dt * signum(tf_tilde, eps)
    xi_d += dt * xi_dot
    eta_d += dt * eta_dot
    Phi += dt * phi
    if frozen:  # anti-windup: no row of (64) grows |F_T_hat| while a limit is reached
        advance = windup_mask(F_T_hat, s_T, True)
        int_sT += dt * (advance * s_T)
        int_sgn_T += dt * (advance * signum(s_T, eps))
    else:
        int_sT += dt * s_T
        int_sgn_T += dt * signum(s_T, eps)
    return min(s1, s2), max(ang1, ang2)


# -- the step kernel: one call per control step ----------------------------------------
#: Head of the constants vector of :func:`step_kernel`: dt, pose (0/1), delta (Remark 2),
#: largest rotation angle, joint-limit sub-task in the kernel (master, slave: 0/1), assist
#: mode (0 none, 1 circle field in the kernel, 2 phi given by the caller), n1, n2.
N_HEAD = 9
#: Circle field parameters: center (3), normal (3), radius, speed, gain, length, eps.
N_CIRCLE = 11
#: Kernel status codes.
OK, BAD_INPUT, SINGULAR, ROTATION, NONFINITE = 0, 1, 2, 3, 4


@jitable
def gains_size(m):
    return N_SCALAR_GAINS + 6 * m


@jitable
def arm_constants_size(n):
    return 24 + 5 * n


@jitable
def output_size(n1, n2, m):
    """tau, F_hat, F_T_hat, e_T, s_T, e_N_dot, g, y_a, sigma_min, x, xi_d, angle, f_hat
    (the estimated tool-point forces, master then slave), kappa (clutch coupling),
    frozen (1 while a limit froze the task observer's integrals)."""
    return 4 * (n1 + n2) + 5 * (2 * m) + 3 + 2 * m + 2


def pack_arm(R_frame, p_frame, p_home, R_home, support, joint_limits=None) -> np.ndarray:
    """One arm's block of the constants vector: the end-effector frame's placement on its
    joint, the home placement, the support mask and the joint-limit sub-task's
    (lower, upper, scale, hess_diag) (zeros when the sub-task is not the kernel's)."""
    n = len(support)
    jl = np.zeros((4, n)) if joint_limits is None else np.asarray(joint_limits, dtype=float)
    return np.concatenate([np.asarray(R_frame, dtype=float).ravel(), p_frame, p_home,
                           np.asarray(R_home, dtype=float).ravel(), support, jl.ravel()])


def pack_constants(dt, pose, delta, angle_limit, gains, arms, jl_in_kernel, assist_mode,
                   n, circle=None, teleop=None) -> np.ndarray:
    """The constants vector of :func:`step_kernel` (packed once, at construction; the
    teleoperation block, see ``N_TELEOP``, is also changed in place by the controller's
    clutch)."""
    head = [float(dt), 1.0 if pose else 0.0, float(delta), float(angle_limit),
            1.0 if jl_in_kernel[0] else 0.0, 1.0 if jl_in_kernel[1] else 0.0, float(assist_mode),
            float(n[0]), float(n[1])]
    circle = np.zeros(N_CIRCLE) if circle is None else np.asarray(circle, dtype=float)
    assert len(head) == N_HEAD and circle.shape == (N_CIRCLE,)
    m = 6 if pose else 3
    if teleop is None:  # the paper's law: no reflection, k_p = 1, engaged, no limit
        teleop = np.concatenate([[0.0, 0.0, np.inf, 1.0, 0.0], np.ones(m), np.full(n[0] + n[1], np.inf)])
    assert len(teleop) == N_TELEOP + m + n[0] + n[1]
    return np.concatenate([head, circle, gains, teleop, arms[0], arms[1]])


def teleop_offset(m) -> int:
    """Where the teleoperation block starts in the constants vector."""
    return N_HEAD + N_CIRCLE + gains_size(m)


@jitable
def _arm_block(consts, o, n):
    R_frame = consts[o:o + 9].reshape((3, 3))
    p_frame = consts[o + 9:o + 12]
    p_home = consts[o + 12:o + 15]
    R_home = consts[o + 15:o + 24].reshape((3, 3))
    o += 24
    support = consts[o:o + n]
    lower = consts[o + n:o + 2 * n]
    upper = consts[o + 2 * n:o + 3 * n]
    scale = consts[o + 3 * n:o + 4 * n]
    hess_diag = consts[o + 4 * n:o + 5 * n]
    return R_frame, p_frame, p_home, R_home, support, lower, upper, scale, hess_diag


@jitable
def circle_assist(xi_1, circle, m):
    """``redteleop.fields.CircleField`` at xi_1 (the same field, evaluated in the kernel):
    it acts on the position, phi = 0 on the orientation coordinate of the pose task."""
    phi3, dphi3 = circle_field(xi_1[:3] - circle[0:3], circle[3:6], circle[6], circle[7],
                               circle[8], circle[9], circle[10])
    phi = np.zeros(m)
    dphi = np.zeros((m, m))
    phi[:3] = phi3
    dphi[:3, :3] = dphi3
    return phi, dphi


@jitable
def step_kernel(t, q, v, consts, state, out,
                M1, C1, g1, Jw1, Jwd1, Rj1, pj1, sub1,
                M2, C2, g2, Jw2, Jwd2, Rj2, pj2, sub2, phi_in, dphi_in):
    """One control step: the torque (30) and the signals into ``out``, the state advanced.

    Per arm i, straight from Pinocchio's data after computeCoriolisMatrix, crba and
    computeGeneralizedGravity at (q, v) on the combined model: arm i's blocks M_i, C_i,
    g_i of M, C, g and its columns Jw_i, Jwd_i of the world joint Jacobians data.J,
    data.dJ, the parent joint's placement (Rj_i, pj_i);
    sub_i = [rho, grad, hess_v] of the sub-task when the kernel does not evaluate it
    itself; phi_in, dphi_in the velocity field when the caller evaluates it.

    Returns a status: OK, BAD_INPUT (non-finite q or v: nothing computed, state kept),
    SINGULAR (sigma_min(J_f) < delta, Remark 2), ROTATION (pose coordinate near pi) or
    NONFINITE (non-finite torque); ``out`` holds the step's values in every case but
    BAD_INPUT.
    """
    if not (all_finite(q) and all_finite(v)):
        return BAD_INPUT
    n1 = M1.shape[0]
    n2 = M2.shape[0]
    N = n1 + n2
    dt = consts[0]
    pose = consts[1] > 0.5
    m = 6 if pose else 3
    o = N_HEAD
    circle = consts[o:o + N_CIRCLE]
    o += N_CIRCLE
    gains = consts[o:o + gains_size(m)]
    o += gains_size(m)
    tp = consts[o:o + teleop_size(n1, n2, m)]
    o += teleop_size(n1, n2, m)
    Rf1, pf1, ph1, Rh1, sup1, lo1, hi1, sc1, hd1 = _arm_block(consts, o, n1)
    o += arm_constants_size(n1)
    Rf2, pf2, ph2, Rh2, sup2, lo2, hi2, sc2, hd2 = _arm_block(consts, o, n2)

    q1 = q[:n1]
    v1 = v[:n1]
    q2 = q[n1:]
    v2 = v[n1:]
    p1, R1, J61, J6d1 = frame_jacobians(Rj1, pj1, Rf1, pf1, Jw1, Jwd1, sup1, v1)
    p2, R2, J62, J6d2 = frame_jacobians(Rj2, pj2, Rf2, pf2, Jw2, Jwd2, sup2, v2)
    if consts[4] > 0.5:
        rho1, grad1, hv1 = joint_limit_terms(q1, v1, lo1, hi1, sc1, hd1)
    else:
        rho1, grad1, hv1 = sub1[0], sub1[1:n1 + 1], sub1[n1 + 1:2 * n1 + 1]
    if consts[5] > 0.5:
        rho2, grad2, hv2 = joint_limit_terms(q2, v2, lo2, hi2, sc2, hd2)
    else:
        rho2, grad2, hv2 = sub2[0], sub2[1:n2 + 1], sub2[n2 + 1:2 * n2 + 1]
    if consts[6] > 0.5 and consts[6] < 1.5:
        xo = 4 * N
        phi, dphi = circle_assist(state[xo:xo + m], circle, m)
    else:
        phi, dphi = phi_in, dphi_in

    sigma, angle = control_step(
        t, dt, pose, gains, state, out, v, np.concatenate((g1, g2)),
        M1, C1, J61, J6d1, p1, R1, ph1, Rh1,
        M2, C2, J62, J6d2, p2, R2, ph2, Rh2,
        rho1, grad1, hv1, rho2, grad2, hv2, phi, dphi, tp)
    if sigma < consts[2]:
        return SINGULAR
    if angle > consts[3]:
        return ROTATION
    if not all_finite(out[:N]):
        return NONFINITE
    return OK


#: The inputs of :func:`step_kernel_at`, read in place, in order: the combined model's M,
#: C, g, data.J, data.dJ (both arms, block diagonal), then per arm the end-effector's
#: parent joint rotation and translation and the sub-task buffer; then phi, dphi.
#: True: column-major (Pinocchio's Eigen matrices).
INPUT_LAYOUT = (True, True, False, True, True) + (True, False, False) * 2 + (False, False)

if HAVE_NUMBA:
    def step_kernel_at(t, q, v, consts, state, out, addresses):
        """:func:`step_kernel` on its array inputs read in place at ``addresses`` (an
        int64 vector, see :data:`INPUT_LAYOUT`): the combined Pinocchio data, cut into
        each arm's blocks, and the controller's buffers, whose memory lives as long as the
        controller. It spares the compiled call the unboxing of 13 arrays (about 0.1 us
        each) at every step."""
        n1 = int(consts[7])
        n2 = int(consts[8])
        N = n1 + n2
        m = 6 if consts[1] > 0.5 else 3
        f8 = np.float64
        a = addresses
        M = numba.farray(address_as_voidptr(a[0]), (N, N), f8)
        C = numba.farray(address_as_voidptr(a[1]), (N, N), f8)
        g = numba.carray(address_as_voidptr(a[2]), (N,), f8)
        J = numba.farray(address_as_voidptr(a[3]), (6, N), f8)
        dJ = numba.farray(address_as_voidptr(a[4]), (6, N), f8)
        return step_kernel(
            t, q, v, consts, state, out,
            M[:n1, :n1], C[:n1, :n1], g[:n1], J[:, :n1], dJ[:, :n1],
            numba.farray(address_as_voidptr(a[5]), (3, 3), f8), numba.carray(address_as_voidptr(a[6]), (3,), f8),
            numba.carray(address_as_voidptr(a[7]), (2 * n1 + 1,), f8),
            M[n1:, n1:], C[n1:, n1:], g[n1:], J[:, n1:], dJ[:, n1:],
            numba.farray(address_as_voidptr(a[8]), (3, 3), f8), numba.carray(address_as_voidptr(a[9]), (3,), f8),
            numba.carray(address_as_voidptr(a[10]), (2 * n2 + 1,), f8),
            numba.carray(address_as_voidptr(a[11]), (m,), f8), numba.carray(address_as_voidptr(a[12]), (m, m), f8))
