"""The whole control law of one step, composed from the parts (one source of truth).

:func:`control_step` is the law (30) at one (t, q, v). :func:`step_kernel` wraps it with
what a step also needs (the frame Jacobians from Pinocchio's data, the sub-tasks and the
velocity field evaluated in the kernel, the checks) and writes every output into one
buffer: the controller calls it as numpy code (backend "numpy") or compiled by numba
(backend "numba", through :func:`step_kernel_at`, which reads the array inputs in place),
the same function either way. Its inputs are only what Pinocchio gives at (q, v), the
sub-task and velocity-field values, the controller's own state and the gains: never the
user or environment forces.

Every flat vector the kernel reads or writes is laid out once, by name, in the
:class:`~redteleop.law.layout.Layout` specs below (:data:`STATE`, :data:`OUTPUT`,
:data:`GAINS`, :data:`ARM`, :data:`CONSTANTS`, :data:`FLAGS`, the parameters of the
shipped sub-task and field :data:`JOINT_LIMITS`, ``redteleop.fields.CIRCLE``) and the inputs read in
place by :data:`INPUTS`; offsets, sizes, Python views and the kernel's unpacking are all
derived from them. Adding a state entry or an output is one line in its spec.

A sub-task or velocity field runs inside the kernel through a jitable function of its
class (``jit_terms``) and a parameter vector: ``subtask_terms_1``, ``subtask_terms_2`` and
``field_terms`` below are the shipped ones (joint limits, circle); :func:`specialise`
builds the kernel for other functions (numba compiles, and caches, one kernel per
combination).

Where the time of a compiled step goes (benchmarks/control_rate.py): the three Pinocchio
calls on the combined model, then about twice as much in the kernel, half of it in the
J_f pseudo-inverse structure (20)-(28) of both arms. The kernel's cost is per operation,
not arithmetic: ~140 small-array allocations and some 360 reference-count updates per
step (numba's NRT_incref/NRT_decref alone are ~13 % of a kernel-only profile under
``perf``); fastmath changes nothing, and forming P and J_phi is no dearer than applying
them through their factors (measured: 4 % slower). Fewer, larger arrays (both arms
batched in one padded kernel) is the way down from here.
"""

from __future__ import annotations

import types
from typing import NamedTuple

import numpy as np

from .._jit import HAVE_NUMBA, all_finite, bmv, dot, jitable, matvec
from ..fields import circle_jit
from .coordinates import frame_jacobians, task_coordinates
from .feedback import clutch_coupling, clutch_ramp, reflect, saturate, slave_reference, tool_force, windup_mask
from .layout import InputSpec, Layout
from .nullspace import null_control, null_error_rate
from .observers import rise_estimate, signum
from .projector import arm_projector
from .subtask_control import activation, joint_limit_terms, smoothstep, subtask_control
from .target import target_acceleration, target_velocity
from .task_space import task_control, task_errors

# -- the layouts (one line per field) ----------------------------------------------------
#: The controller's state (``redteleop.controllers.paper.ControllerState``): every integral.
STATE = Layout("state", ("n1", "n2", "m"), [
    ("theta_f_hat", "N"), ("int_theta_f_tilde", "N"), ("int_sgn_theta_f_tilde", "N"),
    ("theta_f_tilde0", "N"), ("xi_d", "K"), ("eta_d", "K"), ("Phi", "m"), ("int_s_T", "K"),
    ("int_sgn_s_T", "K"), ("s_T0", "K"), ("t0", ()),
    # the clutch (redteleop.law.feedback): the slave's reference r = hold + kappa K_p (x_m -
    # anchor) and the coupling's ramp (kappa0, kappa1, t_switch)
    ("hold", "m"), ("anchor", "m"), ("clutch", "3")])
#: What one step writes: the torque, the paper's signals, the largest rotation angle.
OUTPUT = Layout("output", ("n1", "n2", "m"), [
    ("tau", "N"), ("F_hat", "N"), ("F_T_hat", "K"), ("e_T", "K"), ("s_T", "K"), ("e_N_dot", "N"),
    ("g", "N"), ("y_a", ()), ("sigma_min", ()), ("x", "K"), ("xi_d", "K"), ("angle", ()),
    # redteleop.law.feedback: the estimated tool-point forces (master's operator, slave's
    # environment), the clutch coupling, 1 while a limit froze the task observer
    ("f_hat", "K"), ("kappa", ()), ("frozen", ())])
#: Outputs that are the kernel's bookkeeping, not signals of the paper (not logged).
INTERNAL_OUTPUTS = ("angle",)
#: The gains of :func:`control_step` (``redteleop.controllers.paper.Gains.vector``).
GAINS = Layout("gains", ("m",), [
    ("Kf1", ()), ("beta_f", ()), ("KT1", ()), ("beta_T", "K"), ("K_N", ()), ("K_g", ()),
    ("k1", ()), ("k2", ()), ("sign_epsilon", ()), ("gamma", ()), ("subtask_ramp", ()),
    ("jphi_on", ()), ("B_T", "K"), ("C_T", "K")])
#: Teleoperation beyond the paper (redteleop.law.feedback): force reflection k_f, the
#: torque limits (inf for none), task-force limit (N, inf for none), clutch target (1
#: engaged, 0 released) and engaging ramp (s), k_p per task row, and an environment force
#: given from outside. The controller's clutch() and reflect_force() write in place.
TELEOP = Layout("teleop", ("n1", "n2", "m"), [
    ("k_f", ()), ("tau_max", "N"), ("f_max", ()), ("clutch_target", ()), ("clutch_ramp", ()),
    ("kp", "m"),
    # the environment force to reflect when it comes from elsewhere (f_e_given = 1): the
    # slave site's own estimate, received over the network (redteleop.network)
    ("f_e_given", ()), ("f_e_in", "m")])
#: Per arm: the end-effector frame's placement on its joint, the home placement, and the
#: support mask (the Jacobian columns getFrameJacobian keeps).
ARM = Layout("arm", ("n",), [
    ("R_frame", ("3", "3")), ("p_frame", "3"), ("p_home", "3"), ("R_home", ("3", "3")), ("support", "n")])
#: Parameters of the joint-limit sub-task in the kernel (``redteleop.subtasks.JointLimits``).
JOINT_LIMITS = Layout("joint_limits", ("n",), [
    ("lower", "n"), ("upper", "n"), ("scale", "n"), ("hess_diag", "n")])
#: Everything constant of one controller, packed once: p1, p2, pf are the lengths of the
#: parameter vectors of the master's and slave's sub-task and of the field.
CONSTANTS = Layout("constants", ("n1", "n2", "m", "p1", "p2", "pf"), [
    ("dt", ()), ("delta", ()), ("angle_limit", ()), ("gains", "gains_size(m)"),
    ("teleop", "teleop_size(n1, n2, m)"), ("arm1", "arm_size(n1)"), ("arm2", "arm_size(n2)"),
    ("subtask1", "p1"), ("subtask2", "p2"), ("field", "pf")], parts=(GAINS, ARM, TELEOP))
#: Integer flags and sizes: the task, the arms' sizes, the parameter lengths and where
#: each sub-task and the field are evaluated (the SUB_* and FIELD_* codes).
FLAGS = Layout("flags", (), [
    ("pose", ()), ("n1", ()), ("n2", ()), ("p1", ()), ("p2", ()), ("pf", ()),
    ("subtask1", ()), ("subtask2", ()), ("field", ())], dtype=np.int64)
#: The arrays :func:`step_kernel_at` reads in place (addresses in this order): the combined
#: model's M, C, g, data.J, data.dJ (both arms, block diagonal), per arm the end-effector's
#: parent joint rotation and translation and the caller-evaluated sub-task [rho, grad,
#: hess_v]; then the caller-evaluated phi, dphi. True: column-major (Pinocchio's Eigen).
INPUTS = InputSpec(("n1", "n2", "m"), [
    ("M", ("N", "N"), True), ("C", ("N", "N"), True), ("g", "N", False), ("J", ("6", "N"), True),
    ("dJ", ("6", "N"), True),
    ("R_joint1", ("3", "3"), True), ("p_joint1", "3", False), ("sub1", "2 * n1 + 1", False),
    ("R_joint2", ("3", "3"), True), ("p_joint2", "3", False), ("sub2", "2 * n2 + 1", False),
    ("phi", "m", False), ("dphi", ("m", "m"), False)])

# The generated functions the kernel calls (compiled code reaches module globals only).
unpack_state, unpack_gains, unpack_arm = STATE.unpack, GAINS.unpack, ARM.unpack
unpack_constants, unpack_flags, write_output = CONSTANTS.unpack, FLAGS.unpack, OUTPUT.write
unpack_joint_limits, inputs_at, unpack_teleop = JOINT_LIMITS.unpack, INPUTS.at, TELEOP.unpack

#: Where a sub-task is evaluated: by the caller (in Python, into ``sub_i``), in the kernel
#: (its class's ``jit_terms``), or nowhere (rho = 0).
SUB_CALLER, SUB_KERNEL, SUB_NONE = 0, 1, 2
#: The velocity field: none (gamma = 0), in the kernel (``jit_terms``), by the caller.
FIELD_NONE, FIELD_KERNEL, FIELD_CALLER = 0, 1, 2
#: Kernel status codes.
OK, BAD_INPUT, SINGULAR, ROTATION, NONFINITE = 0, 1, 2, 3, 4


def state_size(n1, n2, m):
    return STATE.size(n1, n2, m)


def output_size(n1, n2, m):
    """tau, F_hat, F_T_hat, e_T, s_T, e_N_dot, g, y_a, sigma_min, x, xi_d, angle, f_hat,
    kappa, frozen (:data:`OUTPUT`)."""
    return OUTPUT.size(n1, n2, m)


class ArmTerms(NamedTuple):
    """One arm's inputs of :func:`control_step`: Pinocchio's M (armature included) and
    Coriolis matrix C, the frame Jacobian J6 and its time variation (LOCAL_WORLD_ALIGNED),
    the frame placement (p, R), the home placement (p_home, R_home), and the sub-task's
    value rho, gradient grad and Hessian-times-velocity hess_v."""

    M: np.ndarray
    C: np.ndarray
    J6: np.ndarray
    J6d: np.ndarray
    p: np.ndarray
    R: np.ndarray
    p_home: np.ndarray
    R_home: np.ndarray
    rho: float
    grad: np.ndarray
    hess_v: np.ndarray


@jitable
def control_step(t, dt, pose, gains, state, out, v, g_grav, arm1, arm2, phi, dphi, teleop):
    """Torque (30) at (t, q, v) and the paper's signals, written into ``out`` (layout
    :data:`OUTPUT`); the state (:data:`STATE`) advanced by dt in place. ``gains`` is laid
    out by :data:`GAINS`, ``teleop`` (force reflection, motion scaling, clutch, limits) by
    :data:`TELEOP`. Returns (sigma_min, angle).

    v and g_grav are stacked over both arms; arm1, arm2 are :class:`ArmTerms`. phi, dphi:
    velocity field and its Jacobian at xi_1. Every stacked matrix of the paper is block
    diagonal, blkdiag(A_1, A_2), and is applied as such (``bmv``). At k_f = 0, k_p = 1,
    engaged and no limit reached the torque is the paper's law bit for bit.
    """
    M1, C1, J61, J6d1, p1, R1, ph1, Rh1, rho1, grad1, hv1 = arm1
    M2, C2, J62, J6d2, p2, R2, ph2, Rh2, rho2, grad2, hv2 = arm2
    n1 = M1.shape[0]
    n2 = M2.shape[0]
    m = phi.shape[0]
    G = unpack_gains(gains, m)
    tp = unpack_teleop(teleop, n1, n2, m)
    st = unpack_state(state, n1, n2, m)
    hold = st.hold
    anchor = st.anchor
    clutch = st.clutch   # kappa0, kappa1, t_switch
    kp = tp.kp
    theta_f_hat = st.theta_f_hat
    int_tf = st.int_theta_f_tilde
    int_sgn_f = st.int_sgn_theta_f_tilde
    xi_d = st.xi_d
    eta_d = st.eta_d
    int_sT = st.int_s_T
    int_sgn_T = st.int_sgn_s_T
    Phi = st.Phi
    gamma = G.gamma
    eps = G.sign_epsilon

    # Model: task coordinates (4)-(9) and the J_f structure (17), (20)-(28), per arm.
    x1, J1, Jd1, ang1 = task_coordinates(pose, p1, R1, J61, J6d1, v[:n1], ph1, Rh1)
    x2, J2, Jd2, ang2 = task_coordinates(pose, p2, R2, J62, J6d2, v[n1:], ph2, Rh2)
    Minv1, Md1, Jf1, Jfd1, Jfp1, Jfpd1, P1, Jphi1, s1 = arm_projector(M1, C1, J1, Jd1)
    Minv2, Md2, Jf2, Jfd2, Jfp2, Jfpd2, P2, Jphi2, s2 = arm_projector(M2, C2, J2, Jd2)
    theta_f = bmv(M1, M2, v)                                               # (16)

    # Joint-space force observer (33), (37).
    tf_tilde = theta_f_hat - theta_f
    F_hat = rise_estimate(tf_tilde, st.theta_f_tilde0, int_tf, int_sgn_f, G.Kf1 - 1.0, G.beta_f)

    # Task space: target velocity (51), errors (46)-(48), (45), observer (64),
    # target acceleration (52), (53), control (58), (61).
    x = np.concatenate((x1, x2))
    x_dot = bmv(J1, J2, v)
    # The clutch (redteleop.law.feedback): a change of its target re-anchors the slave's
    # reference where it stands (no jump of e_2) and ramps the coupling kappa.
    if tp.clutch_target != clutch[1]:
        kap, _, _ = clutch_coupling(t, clutch[0], clutch[1], clutch[2], clutch_ramp(tp.clutch_ramp, clutch[1]))
        for i in range(m):
            hold[i] += kap * kp[i] * (x[i] - anchor[i])
            anchor[i] = x[i]
        clutch[0] = kap
        clutch[1] = tp.clutch_target
        clutch[2] = t
    kappa, kappa_dot, kappa_ddot = clutch_coupling(t, clutch[0], clutch[1], clutch[2],
                                                   clutch_ramp(tp.clutch_ramp, clutch[1]))
    r, r_dot, a_ff = slave_reference(x1, x_dot[:m], hold, anchor, kp, kappa, kappa_dot, kappa_ddot)
    xi_dot = target_velocity(eta_d, gamma, phi)
    e_T, e_T_dot, s_T = task_errors(x, x_dot, xi_d, xi_dot, r, r_dot)
    F_T_hat = rise_estimate(s_T, st.s_T0, int_sT, int_sgn_T, G.KT1 - 1.0, G.beta_T)
    # The tool-point forces the joint-space estimate implies, and the reflection (52').
    A1, f_h = tool_force(Jf1, J1, F_hat[:n1])
    A2, f_e = tool_force(Jf2, J2, F_hat[n1:])
    f_ref = tp.f_e_in if tp.f_e_given != 0.0 else f_e
    F_T_in = reflect(F_T_hat, A1, f_ref, tp.k_f * kappa)
    eta_dot, lam = target_acceleration(xi_d, eta_d, Phi, F_T_in, G.B_T, G.C_T, gamma)
    phi_dot = matvec(dphi, xi_dot[:m])
    u_T = task_control(bmv(Jfd1, Jfd2, theta_f), eta_dot, F_T_hat, phi_dot, gamma, e_T, s_T, kappa * kp, a_ff)

    # Sub-task (77)-(83), started with a C2 ramp.
    y1, dy1, dyr1 = activation(rho1, grad1, hv1, v[:n1], G.k1)
    y2, dy2, dyr2 = activation(rho2, grad2, hv2, v[n1:], G.k2)
    y_a = y1 + y2
    y_a_dot = dot(dy1, v[:n1]) + dot(dy2, v[n1:])
    rs, rs_dot = smoothstep(t, st.t0, G.subtask_ramp)
    gs1, gsd1 = subtask_control(y_a, y_a_dot, dy1, dyr1, Minv1, Md1, G.K_g, rs, rs_dot)
    gs2, gsd2 = subtask_control(y_a, y_a_dot, dy2, dyr2, Minv2, Md2, G.K_g, rs, rs_dot)
    g = np.concatenate((gs1, gs2))
    g_dot = np.concatenate((gsd1, gsd2))

    # Null space (71), (75), the auxiliary input (50) and the torque (30):
    # T = u + (N - M_dot) theta_dot = u + g(q) - C^T theta_dot.
    w = g - theta_f
    e_N_dot = null_error_rate(P1, P2, w)
    u_N = null_control(Jphi1, Jphi2, w, G.jphi_on, g_dot, e_N_dot, F_hat, G.K_N)
    u = bmv(Jfp1, Jfp2, u_T) + bmv(P1, P2, u_N)
    sigma = min(s1, s2)
    angle = max(ang1, ang2)
    tau_cmd = u + g_grav - bmv(C1.T, C2.T, v)
    tau, clipped = saturate(tau_cmd, tp.tau_max)
    if clipped:  # the observer (32) integrates the input the arms received
        u = u + (tau - tau_cmd)
    frozen = clipped or dot(f_e, f_e) > tp.f_max * tp.f_max
    frozen_flag = 1.0 if frozen else 0.0

    # The signals of the step, then the controller's integrals advanced by dt (explicit
    # Euler, the plant's step).
    write_output(out, n1, n2, m, tau=tau, F_hat=F_hat, F_T_hat=F_T_hat,
                 e_T=e_T, s_T=s_T, e_N_dot=e_N_dot, g=g, y_a=y_a, sigma_min=sigma, x=x, xi_d=xi_d,
                 angle=angle, f_hat=np.concatenate((f_h, f_e)), kappa=kappa, frozen=frozen_flag)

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
    return sigma, angle


# -- the shipped sub-task and field, as kernel functions ---------------------------------
@jitable
def joint_limit_jit(q, v, params):
    """``redteleop.subtasks.JointLimits`` in the kernel: params laid out by :data:`JOINT_LIMITS`."""
    p = unpack_joint_limits(params, q.shape[0])
    return joint_limit_terms(q, v, p.lower, p.upper, p.scale, p.hess_diag)


#: The kernel functions of the default kernel; :func:`specialise` swaps in others.
subtask_terms_1 = joint_limit_jit
subtask_terms_2 = joint_limit_jit
field_terms = circle_jit


@jitable
def _arm_subtask(kind, buf, n):
    # rho = 0 (NoSubTask), or buf: the caller-evaluated [rho, grad, hess_v]
    if kind == SUB_NONE:
        return 0.0, np.zeros(n), np.zeros(n)
    return buf[0], buf[1:n + 1], buf[n + 1:2 * n + 1]


@jitable
def step_kernel(t, q, v, consts, flags, state, out,
                M1, C1, g1, Jw1, Jwd1, Rj1, pj1, sub1,
                M2, C2, g2, Jw2, Jwd2, Rj2, pj2, sub2, phi_in, dphi_in):
    """One control step: the torque (30) and the signals into ``out``, the state advanced.

    ``consts`` and ``flags`` are laid out by :data:`CONSTANTS` and :data:`FLAGS`. Per arm
    i, straight from Pinocchio's data after computeCoriolisMatrix, crba and
    computeGeneralizedGravity at (q, v) on the combined model: arm i's blocks M_i, C_i,
    g_i of M, C, g and its columns Jw_i, Jwd_i of the world joint Jacobians data.J,
    data.dJ, the parent joint's placement (Rj_i, pj_i); sub_i = [rho, grad, hess_v] of the
    sub-task when the caller evaluates it; phi_in, dphi_in the velocity field when the
    caller evaluates it.

    Returns a status: OK, BAD_INPUT (non-finite q or v: nothing computed, state kept),
    SINGULAR (sigma_min(J_f) < delta, Remark 2), ROTATION (pose coordinate near pi) or
    NONFINITE (non-finite torque); ``out`` holds the step's values in every case but
    BAD_INPUT.
    """
    if not (all_finite(q) and all_finite(v)):
        return BAD_INPUT
    f = unpack_flags(flags)
    n1 = f.n1
    n2 = f.n2
    N = n1 + n2
    pose = f.pose != 0
    m = 6 if pose else 3
    c = unpack_constants(consts, n1, n2, m, f.p1, f.p2, f.pf)
    a1 = unpack_arm(c.arm1, n1)
    a2 = unpack_arm(c.arm2, n2)

    q1 = q[:n1]
    v1 = v[:n1]
    q2 = q[n1:]
    v2 = v[n1:]
    p1, R1, J61, J6d1 = frame_jacobians(Rj1, pj1, a1.R_frame, a1.p_frame, Jw1, Jwd1, a1.support, v1)
    p2, R2, J62, J6d2 = frame_jacobians(Rj2, pj2, a2.R_frame, a2.p_frame, Jw2, Jwd2, a2.support, v2)
    if f.subtask1 == SUB_KERNEL:
        rho1, grad1, hv1 = subtask_terms_1(q1, v1, c.subtask1)
    else:
        rho1, grad1, hv1 = _arm_subtask(f.subtask1, sub1, n1)
    if f.subtask2 == SUB_KERNEL:
        rho2, grad2, hv2 = subtask_terms_2(q2, v2, c.subtask2)
    else:
        rho2, grad2, hv2 = _arm_subtask(f.subtask2, sub2, n2)
    if f.field == FIELD_KERNEL:
        phi, dphi = field_terms(unpack_state(state, n1, n2, m).xi_d[:m], c.field)
    else:
        phi, dphi = phi_in, dphi_in

    sigma, angle = control_step(
        t, c.dt, pose, c.gains, state, out, v, np.concatenate((g1, g2)),
        ArmTerms(M1, C1, J61, J6d1, p1, R1, a1.p_home, a1.R_home, rho1, grad1, hv1),
        ArmTerms(M2, C2, J62, J6d2, p2, R2, a2.p_home, a2.R_home, rho2, grad2, hv2), phi, dphi, c.teleop)
    if sigma < c.delta:
        return SINGULAR
    if angle > c.angle_limit:
        return ROTATION
    if not all_finite(out[:N]):
        return NONFINITE
    return OK


def step_kernel_at(t, q, v, consts, flags, state, out, addresses):
    """:func:`step_kernel` on its array inputs read in place at ``addresses`` (an int64
    vector, see :data:`INPUTS`): the combined Pinocchio data, cut into each arm's blocks,
    and the controller's buffers, whose memory lives as long as the controller. It spares
    the compiled call the unboxing of 13 arrays (about 0.1 us each) at every step.
    Compiled code only (it makes views from raw addresses)."""
    f = unpack_flags(flags)
    n1 = f.n1
    n2 = f.n2
    x = inputs_at(addresses, n1, n2, 6 if f.pose != 0 else 3)
    M, C, g, J, dJ = x.M, x.C, x.g, x.J, x.dJ
    return step_kernel(
        t, q, v, consts, flags, state, out,
        M[:n1, :n1], C[:n1, :n1], g[:n1], J[:, :n1], dJ[:, :n1], x.R_joint1, x.p_joint1, x.sub1,
        M[n1:, n1:], C[n1:, n1:], g[n1:], J[:, n1:], dJ[:, n1:], x.R_joint2, x.p_joint2, x.sub2,
        x.phi, x.dphi)


def specialise(subtask_1=None, subtask_2=None, field=None):
    """(step_kernel, step_kernel_at) calling these kernel functions for the sub-tasks
    and the field (None: the shipped ones): the same code with other functions bound to
    ``subtask_terms_1``, ``subtask_terms_2`` and ``field_terms``. The defaults return the
    module's own functions."""
    hooks = {"subtask_terms_1": subtask_1 or joint_limit_jit, "subtask_terms_2": subtask_2 or joint_limit_jit,
             "field_terms": field or circle_jit}
    if all(globals()[k] is f for k, f in hooks.items()):
        return step_kernel, step_kernel_at
    namespace = dict(globals())
    namespace.update(hooks)
    kernel = jitable(types.FunctionType(step_kernel.__code__, namespace, "step_kernel"))
    namespace["step_kernel"] = kernel
    return kernel, types.FunctionType(step_kernel_at.__code__, namespace, "step_kernel_at")


if not HAVE_NUMBA:  # pragma: no cover
    step_kernel_at = None
