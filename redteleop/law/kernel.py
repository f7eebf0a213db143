"""The whole control law of one step, composed from the parts (one source of truth).

:func:`control_step` is the law (30) at one (t, q, v). :func:`step_kernel` wraps it with
what a step also needs (the frame Jacobians from Pinocchio's data, the sub-tasks and the
velocity field evaluated in the kernel, the checks) and writes every output into one
buffer. The same function runs as numpy code and, compiled by numba
(``redteleop.backends``), as the fast path through :func:`step_kernel_at`, which reads the
array inputs in place. Its inputs are only what Pinocchio gives at (q, v), the sub-task
and velocity-field values, the controller's own state, its commands and the model's
constants: never the user or environment forces.

Every flat vector the kernel reads or writes is declared once, by name, in
``redteleop.law.layouts``; the accessors it calls (``unpack_state``, ...) are generated
from those declarations into ``redteleop.law._layouts``.

A sub-task or velocity field runs inside the kernel through a kernel function of its
class and a parameter vector. ``subtask_terms_1``, ``subtask_terms_2`` and ``field_terms``
below are placeholders that the backend binds to a controller's functions
(``redteleop.backends.step.specialise``), together with the sizes (n1, n2, m)
(:data:`FIXED_N1`, ...), so that every loop of a compiled step has literal bounds once the
law is inlined into it.

The step allocates nothing of its own: every intermediate has a named place in the work
buffer (``WORK``, with the per-arm ``ARM_WORK``, ``COORDINATES`` and ``PROJECTOR`` data),
the parts of the law write into it (the ``*_into`` functions, and the primitives of
``redteleop.law.algebra``), and the compiled step reads a controller data's buffers at
fixed addresses, as views numba does not reference-count. It makes one Pinocchio call,
computeCoriolisMatrix on the combined model, and forms M(q) and g(q) from that call's data
(``redteleop.law.dynamics``); the numpy backend calls crba and computeGeneralizedGravity as
well, and runs at run-time sizes.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._layouts import (inputs_at, refs_output, unpack_arm, unpack_arm_work, unpack_commands, unpack_constants,
                       unpack_coordinates, unpack_flags, unpack_gains, unpack_projector, unpack_state, unpack_work)
from .algebra import all_finite, bmv_into, dot, matvec_into
from .coordinates import frame_jacobians_into, task_coordinates_into
from .dynamics import joint_space_into
from .feedback import (clutch_coupling, clutch_ramp, coupling_transfer_into, reanchor_into, reflect_into,
                       reflection_weight, saturate_into, septic, slave_reference_into, tool_force_into)
from .jit import HAVE_NUMBA, jitable
from .nullspace import null_control_into
from .observers import (IMPLICIT, PAPER, joint_observer_advance_into, rise_estimate_into, rise_estimate_rows_into,
                        rise_implicit_into, rise_implicit_rows_into, task_observer_advance_into)
from .projector import arm_projector_into
from .subtask_control import activation_into, smoothstep, subtask_control_into
from .target import target_acceleration_into, target_advance_into, target_velocity_into
from .task_space import task_control_into, task_errors_into

#: Where a sub-task is evaluated: by the caller (in Python, into ``sub_i``), in the kernel
#: (its class's kernel function), or nowhere (rho = 0).
SUB_CALLER, SUB_KERNEL, SUB_NONE = 0, 1, 2
#: The velocity field: none (gamma = 0), in the kernel (its kernel function), by the caller.
FIELD_NONE, FIELD_KERNEL, FIELD_CALLER = 0, 1, 2
#: Kernel status codes.
OK, BAD_INPUT, SINGULAR, ROTATION, NONFINITE = 0, 1, 2, 3, 4
#: The sizes (n1, n2, m) fixed at compile time; 0: read from the flags at run time (the
#: numpy backend). ``redteleop.backends.step.specialise`` binds a controller's sizes.
FIXED_N1, FIXED_N2, FIXED_M = 0, 0, 0
#: The observers' discretisation (``redteleop.law.observers``: PAPER, IMPLICIT), a
#: compile-time choice the backend binds per model (``Gains.observer``) for both backends:
#: the other discretisation's code is then not in the step at all (a branch on a run-time
#: code, even never taken, slowed the compiled step through its code layout:
#: ``benchmarks/results/measurements.md``). Unbound: the paper's.
FIXED_OBSERVER = PAPER


class ArmInputs(NamedTuple):
    """One arm's inputs of :func:`control_step`: Pinocchio's M (armature included) and
    Coriolis matrix C, the home placement (p_home, R_home), the sub-task's value rho,
    gradient grad and Hessian-times-velocity hess_v, and the arm's data in the work buffer:
    its ``COORDINATES`` (frame placement and Jacobians already filled), ``PROJECTOR`` and
    ``ARM_WORK`` views."""

    M: np.ndarray
    C: np.ndarray
    p_home: np.ndarray
    R_home: np.ndarray
    rho: float
    grad: np.ndarray
    hess_v: np.ndarray
    coordinates: tuple
    projector: tuple
    work: tuple


@jitable
def control_step(t, pose, consts, commands, state, out, work, v, g_grav1, g_grav2, arm1, arm2, phi, dphi, observer):
    """Torque (30) at (t, q, v) and the paper's signals, written into ``out`` (layout
    ``OUTPUT``); the state (``STATE``) advanced by dt in place. ``consts`` is the model's
    constants (``CONSTANTS``, unpacked: dt, gamma, the gains vector ``GAINS``, the clutch's
    ramp, the limits), ``commands`` the data's ``COMMANDS`` (reflection k_f, K_p, the
    clutch's target, a received environment force, a known added torque); ``work`` is the step's ``WORK`` data,
    where every intermediate goes (layouts: ``redteleop.law.layouts``). Returns
    (sigma_min, angle).

    v is stacked over both arms, g_grav1, g_grav2 are the arms' gravity torques; arm1,
    arm2 are :class:`ArmInputs`. phi, dphi: velocity field and its Jacobian at xi_1. Every
    stacked matrix of the paper is block diagonal, blkdiag(A_1, A_2), and is applied as
    such (``bmv_into``). ``observer`` is the observers' discretisation (PAPER, IMPLICIT of
    ``redteleop.law.observers``). At k_f = 0, k_p = 1, engaged, no limit reached and the
    PAPER observer the torque is the paper's law bit for bit.
    """
    M1, C1, ph1, Rh1, rho1, grad1, hv1, coords1, proj1, arm_work1 = arm1
    M2, C2, ph2, Rh2, rho2, grad2, hv2, coords2, proj2, arm_work2 = arm2
    n1 = M1.shape[0]
    n2 = M2.shape[0]
    N = n1 + n2
    m = phi.shape[0]
    dt = consts.dt
    gains = unpack_gains(consts.gains, m)
    cmds = unpack_commands(commands, n1, n2, m)
    st = unpack_state(state, n1, n2, m)
    outs = refs_output(out, n1, n2, m)
    hold = st.hold
    anchor = st.anchor
    clutch = st.clutch   # kappa0, kappa1, t_switch
    kp = cmds.motion_scale
    gamma = consts.gamma
    eps = gains.sign_epsilon
    on = gains.observers
    v1 = v[:n1]
    v2 = v[n1:]

    # Model: task coordinates (4)-(9) and the J_f structure (17), (20)-(28), per arm.
    J1, Jd1, ang1 = task_coordinates_into(coords1, pose, v1, ph1, Rh1)
    J2, Jd2, ang2 = task_coordinates_into(coords2, pose, v2, ph2, Rh2)
    s1 = arm_projector_into(proj1, M1, C1, J1, Jd1)
    s2 = arm_projector_into(proj2, M2, C2, J2, Jd2)
    theta_f = work.theta_f
    bmv_into(theta_f, M1, M2, v)                                           # (16)

    # Joint-space force observer (33), (37).
    tf_tilde = work.tf_tilde
    for i in range(N):
        tf_tilde[i] = st.theta_f_hat[i] - theta_f[i]
    F_hat = outs.F_hat
    implicit = observer == IMPLICIT
    if implicit:  # backward Euler: theta_f_tilde at this sample and the integrals advanced
        rise_implicit_into(tf_tilde, st.theta_f_tilde0, st.int_theta_f_tilde, st.int_sgn_theta_f_tilde,
                           gains.Ks, gains.beta1 + gains.beta2, on, dt)
    rise_estimate_into(F_hat, tf_tilde, st.theta_f_tilde0, st.int_theta_f_tilde, st.int_sgn_theta_f_tilde,
                       gains.Ks, gains.beta1 + gains.beta2, on)

    # Task space: target velocity (51), errors (46)-(48), (45), observer (64),
    # target acceleration (52), (53), control (58), (61).
    x = outs.x
    for i in range(m):
        x[i] = coords1.x[i]
        x[m + i] = coords2.x[i]
    x_dot = work.x_dot
    bmv_into(x_dot, J1, J2, v)
    # The clutch and the motion scale (redteleop.law.feedback): a change of the clutch's
    # target or of k_p re-anchors the slave's reference and ramps the coupling kappa, or
    # K_p, from its present value. A release moves the reference to the slave, its jump of
    # s_T taken into the observer's offset (release_jump): the slave holds where it stands
    # and the torque does not jump; otherwise r does not jump.
    kp_from = st.kp_from
    kp_to = st.kp_to
    reanchor_into(hold, anchor, clutch, kp_from, kp_to, st.kp_switch, st.s_T0, st.s_T_prev, t, cmds.clutch_target, kp,
                  x, consts.clutch_ramp, implicit)
    kappa, kappa_dot, kappa_ddot = clutch_coupling(t, clutch[0], clutch[1], clutch[2],
                                                   clutch_ramp(consts.clutch_ramp, clutch[1]))
    rk, rk_dot, rk_ddot = septic(t, st.kp_switch[0], consts.clutch_ramp)
    slave_reference_into(work.r, work.r_dot, work.a_ff, work.kpk, coords1.x, x_dot[:m], hold, anchor, kp_from, kp_to,
                         rk, rk_dot, rk_ddot, kappa, kappa_dot, kappa_ddot)
    # k_f moves along the same ramp after a live change (the reflected force fades in or out)
    refl = st.reflect
    if cmds.reflection != refl[1]:
        k_now, _, _ = clutch_coupling(t, refl[0], refl[1], refl[2], consts.clutch_ramp)
        refl[0] = k_now
        refl[1] = cmds.reflection
        refl[2] = t
    k_f, _, _ = clutch_coupling(t, refl[0], refl[1], refl[2], consts.clutch_ramp)
    xi_dot = work.xi_dot
    target_velocity_into(xi_dot, st.eta_d, gamma, phi)
    e_T = outs.e_T
    s_T = outs.s_T
    task_errors_into(e_T, work.e_T_dot, s_T, x, x_dot, st.xi_d, xi_dot, work.r, work.r_dot)
    F_T_hat = outs.F_T_hat
    rise_estimate_rows_into(F_T_hat, s_T, st.s_T0, st.int_s_T, st.int_sgn_s_T, gains.K_T, gains.beta3, gains.beta4, on)
    if implicit:  # the multiplier solved against s_T one step on; into sgn_K for the integral
        rise_implicit_rows_into(F_T_hat, work.sgn_K, s_T, st.s_T_prev, st.F_T_hat_prev, gains.beta3, gains.beta4, on, dt)
    # The tool-point forces the joint-space estimate implies, and the reflection (52'),
    # weighted by the clutch's coupling.
    f_h = outs.f_hat[:m]
    f_e = outs.f_hat[m:]
    tool_force_into(arm_work1.A, arm_work1.Ainv, f_h, arm_work1.f_tmp, proj1.Jf, J1, F_hat[:n1])
    tool_force_into(arm_work2.A, arm_work2.Ainv, f_e, arm_work2.f_tmp, proj2.Jf, J2, F_hat[n1:])
    f_ref = cmds.f_e_in if cmds.f_e_given != 0.0 else f_e
    reflect_into(work.F_T_in, arm_work1.f_tmp, F_T_hat, arm_work1.A, f_ref, k_f * reflection_weight(kappa))
    eta_dot = work.eta_dot
    target_acceleration_into(eta_dot, work.lam, st.xi_d, st.eta_d, st.Phi, work.F_T_in, gains.B_T, gains.C_T, gamma)
    matvec_into(work.phi_dot, dphi, xi_dot[:m])
    bmv_into(work.Jfd_tf, proj1.Jf_dot, proj2.Jf_dot, theta_f)
    task_control_into(work.u_T, work.y_T, work.Jfd_tf, eta_dot, F_T_hat, work.phi_dot, gamma, e_T, s_T, work.kpk, work.a_ff)

    # Sub-task (77)-(83), started with a C2 ramp.
    y1 = activation_into(arm_work1.dy, arm_work1.dy_rate, rho1, grad1, hv1, v1, gains.k[0])
    y2 = activation_into(arm_work2.dy, arm_work2.dy_rate, rho2, grad2, hv2, v2, gains.k[1])
    y_a = y1 + y2
    y_a_dot = dot(arm_work1.dy, v1) + dot(arm_work2.dy, v2)
    rs, rs_dot = smoothstep(t, st.t0, gains.subtask_ramp)
    g_sub = outs.g
    g_sub_dot = work.g_dot
    subtask_control_into(g_sub[:n1], g_sub_dot[:n1], arm_work1.JsbT, arm_work1.JsbT_dot, arm_work1.tmp_n,
                         y_a, y_a_dot, arm_work1.dy, arm_work1.dy_rate,
                         proj1.Minv, proj1.M_dot, gains.K_g, rs, rs_dot)
    subtask_control_into(g_sub[n1:], g_sub_dot[n1:], arm_work2.JsbT, arm_work2.JsbT_dot, arm_work2.tmp_n,
                         y_a, y_a_dot, arm_work2.dy, arm_work2.dy_rate,
                         proj2.Minv, proj2.M_dot, gains.K_g, rs, rs_dot)

    # Null space (71), (75), the auxiliary input (50) and the torque (30):
    # T = u + (N - M_dot) theta_dot = u + g(q) - C^T theta_dot.
    w_N = work.w_N
    for i in range(N):
        w_N[i] = g_sub[i] - theta_f[i]
    e_N_dot = outs.e_N_dot
    bmv_into(e_N_dot, proj1.P, proj2.P, w_N)                                    # (71)
    null_control_into(work.u_N, work.tmp_N, proj1.J_phi, proj2.J_phi, w_N, gains.jphi_term, g_sub_dot, e_N_dot, F_hat, gains.K_N)
    u = work.u
    tmp = work.tmp_N
    bmv_into(u, proj1.Jf_pinv, proj2.Jf_pinv, work.u_T)
    bmv_into(tmp, proj1.P, proj2.P, work.u_N)
    for i in range(N):
        u[i] = u[i] + tmp[i]
    sigma = min(s1, s2)
    angle = max(ang1, ang2)
    tau_cmd = work.tau_cmd
    bmv_into(tmp, C1.T, C2.T, v)
    for i in range(n1):
        tau_cmd[i] = u[i] + g_grav1[i] - tmp[i]
    for i in range(n2):
        tau_cmd[n1 + i] = u[n1 + i] + g_grav2[i] - tmp[n1 + i]
    tau = outs.tau
    clipped = saturate_into(tau, tau_cmd, consts.tau_max)
    if clipped:  # the observer (32) integrates the input the arms received
        for i in range(N):
            u[i] = u[i] + (tau[i] - tau_cmd[i])
    if cmds.tau_given != 0.0:  # a known torque on top of the law's: applied, and in (32)
        for i in range(N):
            tau[i] += cmds.tau_in[i]
            u[i] += cmds.tau_in[i]
    frozen = clipped or dot(f_e, f_e) > consts.f_max * consts.f_max

    # The step's scalar signals and xi_d, then the controller's integrals advanced by dt
    # (explicit Euler, the plant's step).
    outs.y_a[0] = y_a
    outs.sigma_min[0] = sigma
    outs.angle[0] = angle
    outs.kappa[0] = kappa
    outs.k_f[0] = k_f
    outs.k_p[0] = kp_from[0] + (kp_to[0] - kp_from[0]) * rk
    outs.frozen[0] = 1.0 if frozen else 0.0
    K = 2 * m
    for i in range(K):
        outs.xi_d[i] = st.xi_d[i]

    joint_observer_advance_into(st.theta_f_hat, st.int_theta_f_tilde, st.int_sgn_theta_f_tilde, work.sgn_N, theta_f,
                                tf_tilde, u, F_hat, eps, dt, implicit)
    target_advance_into(st.xi_d, st.eta_d, st.Phi, xi_dot, eta_dot, phi, dt)
    task_observer_advance_into(st.int_s_T, st.int_sgn_s_T, st.s_T_prev, st.F_T_hat_prev, work.sgn_K, s_T, F_T_hat, eps,
                               dt, frozen, implicit)
    # a moving coupling kappa K_p moves the coordination rows' force by F_T_1 d(kappa K_p)
    coupling_transfer_into(st.int_s_T, st.F_T_hat_prev, F_T_hat, kp_from, kp_to, rk, rk_dot, kappa, kappa_dot,
                           gains.K_T, on, dt, implicit)
    return sigma, angle



# -- the kernel functions of the sub-tasks and the field: placeholders -------------------
@jitable
def no_subtask_into(q, v, params, grad, hess_v):
    """rho = 0: the placeholder the backend replaces by a sub-task's kernel function
    (q, v, params, grad, hess_v) -> rho, writing grad and hess_v in place."""
    for j in range(grad.shape[0]):
        grad[j] = 0.0
        hess_v[j] = 0.0
    return 0.0


@jitable
def no_field_into(xi_1, params, phi, dphi, work):
    """phi = 0: the placeholder the backend replaces by a field's kernel function
    (xi_1, params, phi, dphi, work) -> None, writing phi, dphi in place."""
    for i in range(phi.shape[0]):
        phi[i] = 0.0
        for j in range(phi.shape[0]):
            dphi[i, j] = 0.0


subtask_terms_1 = no_subtask_into
subtask_terms_2 = no_subtask_into
field_terms = no_field_into


@jitable
def step_kernel(t, q, v, consts, commands, flags, state, out, work,
                M1, C1, g1, Jw1, Jwd1, Rj1, pj1, sub1,
                M2, C2, g2, Jw2, Jwd2, Rj2, pj2, sub2, phi_in, dphi_in):
    """One control step: the torque (30) and the signals into ``out``, the state advanced.

    ``consts``, ``commands`` and ``flags`` are laid out by ``CONSTANTS``, ``COMMANDS`` and
    ``FLAGS``, ``work`` by ``WORK`` (the step's scratch). Per arm i, from Pinocchio's data after
    computeCoriolisMatrix at (q, v) on the combined model (and, on the numpy backend, crba
    and computeGeneralizedGravity; the compiled step forms M_i, g_i itself, see
    :func:`step_kernel_at`): arm i's blocks M_i, C_i, g_i of M, C, g and its columns Jw_i, Jwd_i of the world
    joint Jacobians data.J, data.dJ, the parent joint's placement (Rj_i, pj_i); sub_i =
    [rho, grad, hess_v] of the sub-task when the caller evaluates it; phi_in, dphi_in the
    velocity field when the caller evaluates it.

    Returns a status: OK, BAD_INPUT (non-finite q or v: nothing computed, state kept),
    SINGULAR (sigma_min(J_f) < delta, Remark 2), ROTATION (pose coordinate near pi) or
    NONFINITE (non-finite torque); ``out`` holds the step's values in every case but
    BAD_INPUT.
    """
    if not (all_finite(q) and all_finite(v)):
        return BAD_INPUT
    f = unpack_flags(flags)
    n1 = FIXED_N1 if FIXED_N1 else f.n1
    n2 = FIXED_N2 if FIXED_N2 else f.n2
    N = n1 + n2
    pose = FIXED_M == 6 if FIXED_M else f.pose != 0
    m = 6 if pose else 3
    c = unpack_constants(consts, n1, n2, m, f.p1, f.p2, f.pf)
    b1 = unpack_arm(c.arm1, n1)
    b2 = unpack_arm(c.arm2, n2)
    w = unpack_work(work, n1, n2, m)
    arm_work1 = unpack_arm_work(w.arm1, n1, m)
    arm_work2 = unpack_arm_work(w.arm2, n2, m)
    coords1 = unpack_coordinates(arm_work1.coordinates, n1, m)
    coords2 = unpack_coordinates(arm_work2.coordinates, n2, m)

    q1 = q[:n1]
    v1 = v[:n1]
    q2 = q[n1:]
    v2 = v[n1:]
    frame_jacobians_into(coords1, Rj1, pj1, b1.R_frame, b1.p_frame, Jw1, Jwd1, b1.support, v1)
    frame_jacobians_into(coords2, Rj2, pj2, b2.R_frame, b2.p_frame, Jw2, Jwd2, b2.support, v2)
    # a sub-task: in the kernel, the caller's [rho, grad, hess_v], or none (rho = 0)
    if f.subtask1 == SUB_KERNEL:
        rho1, grad1, hv1 = subtask_terms_1(q1, v1, c.subtask1, arm_work1.grad, arm_work1.hess_v), arm_work1.grad, arm_work1.hess_v
    elif f.subtask1 == SUB_NONE:
        rho1, grad1, hv1 = 0.0, w.zeros[:n1], w.zeros[:n1]
    else:
        rho1, grad1, hv1 = sub1[0], sub1[1:n1 + 1], sub1[n1 + 1:2 * n1 + 1]
    if f.subtask2 == SUB_KERNEL:
        rho2, grad2, hv2 = subtask_terms_2(q2, v2, c.subtask2, arm_work2.grad, arm_work2.hess_v), arm_work2.grad, arm_work2.hess_v
    elif f.subtask2 == SUB_NONE:
        rho2, grad2, hv2 = 0.0, w.zeros[:n2], w.zeros[:n2]
    else:
        rho2, grad2, hv2 = sub2[0], sub2[1:n2 + 1], sub2[n2 + 1:2 * n2 + 1]
    if f.field == FIELD_KERNEL:
        field_terms(unpack_state(state, n1, n2, m).xi_d[:m], c.field, w.phi, w.dphi, w.field_work)
        phi, dphi = w.phi, w.dphi
    else:
        phi, dphi = phi_in, dphi_in

    sigma, angle = control_step(
        t, pose, c, commands, state, out, w, v, g1, g2,
        ArmInputs(M1, C1, b1.p_home, b1.R_home, rho1, grad1, hv1, coords1,
                  unpack_projector(arm_work1.projector, n1, m), arm_work1),
        ArmInputs(M2, C2, b2.p_home, b2.R_home, rho2, grad2, hv2, coords2,
                  unpack_projector(arm_work2.projector, n2, m), arm_work2),
        phi, dphi, FIXED_OBSERVER)
    if sigma < c.delta:
        return SINGULAR
    if angle > c.angle_limit:
        return ROTATION
    if not all_finite(out[:N]):
        return NONFINITE
    return OK


def step_kernel_at(t, q, v, flags, out, addresses):
    """:func:`step_kernel` on its array inputs read in place at ``addresses`` (an int64
    vector, see ``INPUTS``): the combined Pinocchio data, cut into each arm's blocks, and
    the controller data's buffers (work, state, commands) and its model's constants, whose
    memory the data owns for as long as it lives. It spares the compiled call the unboxing
    of 16 arrays (about 0.1 us each) at every step, and views of that memory carry no reference count (numba counts
    references to arrays it got from Python, atomically, at every view and every call: on
    the kernel's hundreds of views that was a quarter of the step). So q, v are copied
    into the work buffer first and the outputs are written there and copied to ``out``
    last. M(q) and g(q) are formed here from computeCoriolisMatrix's data
    (``redteleop.law.dynamics``): the step makes that one Pinocchio call. Compiled code
    only (it makes views from raw addresses)."""
    f = unpack_flags(flags)
    n1 = FIXED_N1 if FIXED_N1 else f.n1
    n2 = FIXED_N2 if FIXED_N2 else f.n2
    m = FIXED_M if FIXED_M else (6 if f.pose != 0 else 3)
    x = inputs_at(addresses, n1, n2, m, f.p1, f.p2, f.pf)
    w = unpack_work(x.work, n1, n2, m)
    N = n1 + n2
    for i in range(N):
        w.q[i] = q[i]
        w.v[i] = v[i]
    c = unpack_constants(x.consts, n1, n2, m, f.p1, f.p2, f.pf)
    b1 = unpack_arm(c.arm1, n1)
    b2 = unpack_arm(c.arm2, n2)
    aw1 = unpack_arm_work(w.arm1, n1, m)
    aw2 = unpack_arm_work(w.arm2, n2, m)
    C, J, dJ, Ag = x.C, x.J, x.dJ, x.Ag
    joint_space_into(aw1.M, aw1.g_grav, J[:, :n1], Ag[:, :n1], b1.ancestor, b1.armature, c.gravity)
    joint_space_into(aw2.M, aw2.g_grav, J[:, n1:], Ag[:, n1:], b2.ancestor, b2.armature, c.gravity)
    status = step_kernel(
        t, w.q, w.v, x.consts, x.commands, flags, x.state, w.out, x.work,
        aw1.M, C[:n1, :n1], aw1.g_grav, J[:, :n1], dJ[:, :n1], x.R_joint1, x.p_joint1, x.sub1,
        aw2.M, C[n1:, n1:], aw2.g_grav, J[:, n1:], dJ[:, n1:], x.R_joint2, x.p_joint2, x.sub2,
        x.phi, x.dphi)
    if status != BAD_INPUT:
        for i in range(out.shape[0]):
            out[i] = w.out[i]
    return status


if not HAVE_NUMBA:  # pragma: no cover
    step_kernel_at = None  # type: ignore[assignment]
