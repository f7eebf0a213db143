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

The step allocates nothing of its own: every intermediate has a named place in the work
buffer (:data:`WORK`, with the per-arm :data:`ARM_WORK`, ``COORDINATES`` and ``PROJECTOR``
data), the parts of the law write into it (the ``*_into`` functions, and the ``*_into``
primitives of ``redteleop._jit``), and the compiled step reads the controller's buffers
(work, state, constants) at fixed addresses, as views numba does not reference-count.
The compiled step is specialised: numba compiles one per (n1, n2, m) (:data:`FIXED_N1`,
...), with the whole law inlined into it (``redteleop._jit.compile_law``), so every loop
runs at literal sizes. It makes one Pinocchio call, computeCoriolisMatrix on the combined
model, and forms M(q) and g(q) from that call's data (``redteleop.law.dynamics``); the
numpy backend calls crba and computeGeneralizedGravity as well, and runs this module's own
functions at run-time sizes (what each costs: ``benchmarks/control_rate.py``). A sub-task's or field's kernel
function returns arrays (``jit_terms``): the shipped ones have in-place twins
(:func:`joint_limit_into`, ``redteleop.fields.circle_into``), a user's is wrapped
(:func:`subtask_into`, :func:`field_into`) and allocates what it returns.
"""

from __future__ import annotations

import hashlib
import marshal
import types
from typing import NamedTuple

import numpy as np

from .._jit import HAVE_NUMBA, all_finite, bmv_into, dot, jitable, matvec_into
from ..fields import circle_into, circle_jit
from .coordinates import COORDINATES, frame_jacobians_into, task_coordinates_into, unpack_coordinates
from .dynamics import joint_space_into
from .feedback import (clutch_coupling, clutch_ramp, reflect_into, saturate_into, slave_reference_into,
                       tool_force_into)
from .layout import InputSpec, Layout
from .nullspace import null_control_into
from .observers import rise_estimate_into, rise_estimate_rows_into, signum_into
from .projector import PROJECTOR, arm_projector_into, unpack_projector
from .subtask_control import activation_into, joint_limit_terms, joint_limit_terms_into, smoothstep, subtask_control_into
from .target import target_acceleration_into, target_velocity_into
from .task_space import task_control_into, task_errors_into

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
#: Per arm: the end-effector frame's placement on its joint, the home placement, the
#: support mask (the Jacobian columns getFrameJacobian keeps), and for M(q) in the kernel
#: (``redteleop.law.dynamics``) the kinematic tree (``ancestor``) and the rotor armature.
ARM = Layout("arm", ("n",), [
    ("R_frame", ("3", "3")), ("p_frame", "3"), ("p_home", "3"), ("R_home", ("3", "3")), ("support", "n"),
    ("ancestor", ("n", "n")), ("armature", "n")])
#: Parameters of the joint-limit sub-task in the kernel (``redteleop.subtasks.JointLimits``).
JOINT_LIMITS = Layout("joint_limits", ("n",), [
    ("lower", "n"), ("upper", "n"), ("scale", "n"), ("hess_diag", "n")])
#: Everything constant of one controller, packed once: p1, p2, pf are the lengths of the
#: parameter vectors of the master's and slave's sub-task and of the field; ``gravity`` is
#: the model's (linear, m/s^2).
CONSTANTS = Layout("constants", ("n1", "n2", "m", "p1", "p2", "pf"), [
    ("dt", ()), ("delta", ()), ("angle_limit", ()), ("gravity", "3"), ("gains", "gains_size(m)"),
    ("teleop", "teleop_size(n1, n2, m)"), ("arm1", "arm_size(n1)"), ("arm2", "arm_size(n2)"),
    ("subtask1", "p1"), ("subtask2", "p2"), ("field", "pf")], parts=(GAINS, ARM, TELEOP))
#: Integer flags and sizes: the task, the arms' sizes, the parameter lengths and where
#: each sub-task and the field are evaluated (the SUB_* and FIELD_* codes).
FLAGS = Layout("flags", (), [
    ("pose", ()), ("n1", ()), ("n2", ()), ("p1", ()), ("p2", ()), ("pf", ()),
    ("subtask1", ()), ("subtask2", ()), ("field", ())], dtype=np.int64)
#: The kernel's scratch for one arm: its task coordinates (``redteleop.law.coordinates``),
#: its J_f structure (``redteleop.law.projector``), the tool-point force's A and A^-1, the
#: sub-task's terms, and the compiled step's M(q), g(q) (``redteleop.law.dynamics``).
ARM_WORK = Layout("arm_work", ("n", "m"), [
    ("M", ("n", "n")), ("g_grav", "n"), ("coordinates", "coordinates_size(n, m)"), ("projector", "projector_size(n, m)"),
    ("A", ("m", "m")), ("Ainv", ("m", "m")), ("f_tmp", "m"), ("grad", "n"), ("hess_v", "n"),
    ("dy", "n"), ("dy_rate", "n"), ("JsbT", "n"), ("JsbT_dot", "n"), ("tmp_n", "n")],
    parts=(COORDINATES, PROJECTOR))
#: Every intermediate of one step, preallocated once per controller: the kernel allocates
#: nothing. Each entry is named for the quantity of the paper it holds.
WORK = Layout("work", ("n1", "n2", "m"), [
    ("arm1", "arm_work_size(n1, m)"), ("arm2", "arm_work_size(n2, m)"),
    ("theta_f", "N"), ("tf_tilde", "N"), ("sgn_N", "N"), ("x_dot", "K"), ("r", "m"), ("r_dot", "m"),
    ("a_ff", "m"), ("xi_dot", "K"), ("e_T_dot", "K"), ("F_T_in", "K"), ("eta_dot", "K"), ("lam", "K"),
    ("phi_dot", "m"), ("y_T", "K"), ("Jfd_tf", "K"), ("u_T", "K"), ("kpk", "m"), ("g_dot", "N"),
    ("w_N", "N"), ("u_N", "N"), ("tmp_N", "N"), ("u", "N"), ("tau_cmd", "N"), ("sgn_K", "K"), ("zeros", "N"),
    # the compiled step's own copies of q, v and of the outputs (see step_kernel_at)
    ("q", "N"), ("v", "N"), ("out", "output_size(n1, n2, m)"),
    # the velocity field's values and its kernel function's scratch (64 values)
    ("phi", "m"), ("dphi", ("m", "m")), ("field_work", "64")],
    parts=(ARM_WORK, OUTPUT))
#: The arrays :func:`step_kernel_at` reads in place (addresses in this order): what
#: computeCoriolisMatrix leaves in the combined model's data, C, data.J, data.dJ and data.Ag
#: (both arms, block diagonal; M and g follow from them, ``redteleop.law.dynamics``), per arm the end-effector's
#: parent joint rotation and translation and the caller-evaluated sub-task [rho, grad,
#: hess_v]; then the caller-evaluated phi, dphi, and the controller's own vectors: its
#: work buffer (:data:`WORK`), state (:data:`STATE`) and constants (:data:`CONSTANTS`).
#: True: column-major (Pinocchio's Eigen).
INPUTS = InputSpec(("n1", "n2", "m", "p1", "p2", "pf"), [
    ("C", ("N", "N"), True), ("J", ("6", "N"), True), ("dJ", ("6", "N"), True), ("Ag", ("6", "N"), True),
    ("R_joint1", ("3", "3"), True), ("p_joint1", "3", False), ("sub1", "2 * n1 + 1", False),
    ("R_joint2", ("3", "3"), True), ("p_joint2", "3", False), ("sub2", "2 * n2 + 1", False),
    ("phi", "m", False), ("dphi", ("m", "m"), False), ("work", "work_size(n1, n2, m)", False),
    ("state", "state_size(n1, n2, m)", False), ("consts", "constants_size(n1, n2, m, p1, p2, pf)", False)],
    parts=(WORK, STATE, CONSTANTS))

# The generated functions the kernel calls (compiled code reaches module globals only).
unpack_state, unpack_gains, unpack_arm = STATE.unpack, GAINS.unpack, ARM.unpack
unpack_constants, unpack_flags = CONSTANTS.unpack, FLAGS.unpack
unpack_joint_limits, inputs_at, unpack_teleop = JOINT_LIMITS.unpack, INPUTS.at, TELEOP.unpack
unpack_work, unpack_arm_work, output_refs = WORK.unpack, ARM_WORK.unpack, OUTPUT.refs

#: Where a sub-task is evaluated: by the caller (in Python, into ``sub_i``), in the kernel
#: (its class's ``jit_terms``), or nowhere (rho = 0).
SUB_CALLER, SUB_KERNEL, SUB_NONE = 0, 1, 2
#: The velocity field: none (gamma = 0), in the kernel (``jit_terms``), by the caller.
FIELD_NONE, FIELD_KERNEL, FIELD_CALLER = 0, 1, 2
#: Kernel status codes.
OK, BAD_INPUT, SINGULAR, ROTATION, NONFINITE = 0, 1, 2, 3, 4
#: The sizes (n1, n2, m) fixed at compile time; 0: read from the flags at run time (this
#: module's own kernel, which the numpy backend runs). :func:`specialise` binds a
#: controller's sizes, so that every view and loop of its compiled step has literal bounds
#: once the law is inlined into it (``redteleop._jit.compile_law``): numba compiles, and
#: caches, one kernel per (n1, n2, m).
FIXED_N1, FIXED_N2, FIXED_M = 0, 0, 0


def state_size(n1, n2, m):
    return STATE.size(n1, n2, m)


def output_size(n1, n2, m):
    """tau, F_hat, F_T_hat, e_T, s_T, e_N_dot, g, y_a, sigma_min, x, xi_d, angle, f_hat,
    kappa, frozen (:data:`OUTPUT`)."""
    return OUTPUT.size(n1, n2, m)


class ArmTerms(NamedTuple):
    """One arm's inputs of :func:`control_step`: Pinocchio's M (armature included) and
    Coriolis matrix C, the home placement (p_home, R_home), the sub-task's value rho,
    gradient grad and Hessian-times-velocity hess_v, and the arm's data in the work buffer:
    its :data:`~redteleop.law.coordinates.COORDINATES` (frame placement and Jacobians
    already filled), :data:`~redteleop.law.projector.PROJECTOR` and :data:`ARM_WORK`."""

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
def control_step(t, dt, pose, gains, state, out, w, v, g_grav1, g_grav2, arm1, arm2, phi, dphi, teleop):
    """Torque (30) at (t, q, v) and the paper's signals, written into ``out`` (layout
    :data:`OUTPUT`); the state (:data:`STATE`) advanced by dt in place. ``gains`` is laid
    out by :data:`GAINS`, ``teleop`` (force reflection, motion scaling, clutch, limits) by
    :data:`TELEOP`; ``w`` is the step's :data:`WORK` data, where every intermediate goes.
    Returns (sigma_min, angle).

    v is stacked over both arms, g_grav1, g_grav2 are the arms' gravity torques; arm1,
    arm2 are :class:`ArmTerms`. phi, dphi: velocity field and its Jacobian at xi_1. Every
    stacked matrix of the paper is block diagonal, blkdiag(A_1, A_2), and is applied as
    such (``bmv_into``). At k_f = 0, k_p = 1, engaged and no limit reached the torque is
    the paper's law bit for bit.
    """
    M1, C1, ph1, Rh1, rho1, grad1, hv1, c1, d1, a1 = arm1
    M2, C2, ph2, Rh2, rho2, grad2, hv2, c2, d2, a2 = arm2
    n1 = M1.shape[0]
    n2 = M2.shape[0]
    N = n1 + n2
    m = phi.shape[0]
    G = unpack_gains(gains, m)
    tp = unpack_teleop(teleop, n1, n2, m)
    st = unpack_state(state, n1, n2, m)
    o = output_refs(out, n1, n2, m)
    hold = st.hold
    anchor = st.anchor
    clutch = st.clutch   # kappa0, kappa1, t_switch
    kp = tp.kp
    gamma = G.gamma
    eps = G.sign_epsilon
    v1 = v[:n1]
    v2 = v[n1:]

    # Model: task coordinates (4)-(9) and the J_f structure (17), (20)-(28), per arm.
    J1, Jd1, ang1 = task_coordinates_into(c1, pose, v1, ph1, Rh1)
    J2, Jd2, ang2 = task_coordinates_into(c2, pose, v2, ph2, Rh2)
    s1 = arm_projector_into(d1, M1, C1, J1, Jd1)
    s2 = arm_projector_into(d2, M2, C2, J2, Jd2)
    theta_f = w.theta_f
    bmv_into(theta_f, M1, M2, v)                                           # (16)

    # Joint-space force observer (33), (37).
    tf_tilde = w.tf_tilde
    for i in range(N):
        tf_tilde[i] = st.theta_f_hat[i] - theta_f[i]
    F_hat = o.F_hat
    rise_estimate_into(F_hat, tf_tilde, st.theta_f_tilde0, st.int_theta_f_tilde, st.int_sgn_theta_f_tilde,
                       G.Kf1 - 1.0, G.beta_f)

    # Task space: target velocity (51), errors (46)-(48), (45), observer (64),
    # target acceleration (52), (53), control (58), (61).
    x = o.x
    for i in range(m):
        x[i] = c1.x[i]
        x[m + i] = c2.x[i]
    x_dot = w.x_dot
    bmv_into(x_dot, J1, J2, v)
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
    slave_reference_into(w.r, w.r_dot, w.a_ff, c1.x, x_dot[:m], hold, anchor, kp, kappa, kappa_dot, kappa_ddot)
    xi_dot = w.xi_dot
    target_velocity_into(xi_dot, st.eta_d, gamma, phi)
    e_T = o.e_T
    s_T = o.s_T
    task_errors_into(e_T, w.e_T_dot, s_T, x, x_dot, st.xi_d, xi_dot, w.r, w.r_dot)
    F_T_hat = o.F_T_hat
    rise_estimate_rows_into(F_T_hat, s_T, st.s_T0, st.int_s_T, st.int_sgn_s_T, G.KT1 - 1.0, G.beta_T)
    # The tool-point forces the joint-space estimate implies, and the reflection (52').
    f_h = o.f_hat[:m]
    f_e = o.f_hat[m:]
    tool_force_into(a1.A, a1.Ainv, f_h, a1.f_tmp, d1.Jf, J1, F_hat[:n1])
    tool_force_into(a2.A, a2.Ainv, f_e, a2.f_tmp, d2.Jf, J2, F_hat[n1:])
    f_ref = tp.f_e_in if tp.f_e_given != 0.0 else f_e
    reflect_into(w.F_T_in, a1.f_tmp, F_T_hat, a1.A, f_ref, tp.k_f * kappa)
    eta_dot = w.eta_dot
    target_acceleration_into(eta_dot, w.lam, st.xi_d, st.eta_d, st.Phi, w.F_T_in, G.B_T, G.C_T, gamma)
    matvec_into(w.phi_dot, dphi, xi_dot[:m])
    bmv_into(w.Jfd_tf, d1.Jf_dot, d2.Jf_dot, theta_f)
    for i in range(m):
        w.kpk[i] = kappa * kp[i]
    task_control_into(w.u_T, w.y_T, w.Jfd_tf, eta_dot, F_T_hat, w.phi_dot, gamma, e_T, s_T, w.kpk, w.a_ff)

    # Sub-task (77)-(83), started with a C2 ramp.
    y1 = activation_into(a1.dy, a1.dy_rate, rho1, grad1, hv1, v1, G.k1)
    y2 = activation_into(a2.dy, a2.dy_rate, rho2, grad2, hv2, v2, G.k2)
    y_a = y1 + y2
    y_a_dot = dot(a1.dy, v1) + dot(a2.dy, v2)
    rs, rs_dot = smoothstep(t, st.t0, G.subtask_ramp)
    g = o.g
    g_dot = w.g_dot
    subtask_control_into(g[:n1], g_dot[:n1], a1.JsbT, a1.JsbT_dot, a1.tmp_n, y_a, y_a_dot, a1.dy, a1.dy_rate,
                         d1.Minv, d1.M_dot, G.K_g, rs, rs_dot)
    subtask_control_into(g[n1:], g_dot[n1:], a2.JsbT, a2.JsbT_dot, a2.tmp_n, y_a, y_a_dot, a2.dy, a2.dy_rate,
                         d2.Minv, d2.M_dot, G.K_g, rs, rs_dot)

    # Null space (71), (75), the auxiliary input (50) and the torque (30):
    # T = u + (N - M_dot) theta_dot = u + g(q) - C^T theta_dot.
    w_N = w.w_N
    for i in range(N):
        w_N[i] = g[i] - theta_f[i]
    e_N_dot = o.e_N_dot
    bmv_into(e_N_dot, d1.P, d2.P, w_N)                                    # (71)
    null_control_into(w.u_N, w.tmp_N, d1.J_phi, d2.J_phi, w_N, G.jphi_on, g_dot, e_N_dot, F_hat, G.K_N)
    u = w.u
    tmp = w.tmp_N
    bmv_into(u, d1.Jf_pinv, d2.Jf_pinv, w.u_T)
    bmv_into(tmp, d1.P, d2.P, w.u_N)
    for i in range(N):
        u[i] = u[i] + tmp[i]
    sigma = min(s1, s2)
    angle = max(ang1, ang2)
    tau_cmd = w.tau_cmd
    bmv_into(tmp, C1.T, C2.T, v)
    for i in range(n1):
        tau_cmd[i] = u[i] + g_grav1[i] - tmp[i]
    for i in range(n2):
        tau_cmd[n1 + i] = u[n1 + i] + g_grav2[i] - tmp[n1 + i]
    tau = o.tau
    clipped = saturate_into(tau, tau_cmd, tp.tau_max)
    if clipped:  # the observer (32) integrates the input the arms received
        for i in range(N):
            u[i] = u[i] + (tau[i] - tau_cmd[i])
    frozen = clipped or dot(f_e, f_e) > tp.f_max * tp.f_max

    # The step's scalar signals and xi_d, then the controller's integrals advanced by dt
    # (explicit Euler, the plant's step).
    o.y_a[0] = y_a
    o.sigma_min[0] = sigma
    o.angle[0] = angle
    o.kappa[0] = kappa
    o.frozen[0] = 1.0 if frozen else 0.0
    K = 2 * m
    for i in range(K):
        o.xi_d[i] = st.xi_d[i]

    for i in range(N):
        st.theta_f_hat[i] += dt * (u[i] + F_hat[i])                        # (32)
        st.int_theta_f_tilde[i] += dt * tf_tilde[i]
    sgn = w.sgn_N
    signum_into(sgn, tf_tilde, eps)
    for i in range(N):
        st.int_sgn_theta_f_tilde[i] += dt * sgn[i]
    for i in range(K):
        st.xi_d[i] += dt * xi_dot[i]
        st.eta_d[i] += dt * eta_dot[i]
    for i in range(m):
        st.Phi[i] += dt * phi[i]
    sgn = w.sgn_K
    signum_into(sgn, s_T, eps)
    for i in range(K):
        # anti-windup: no row of (64) grows |F_T_hat| while a limit is reached
        if frozen and F_T_hat[i] * s_T[i] < 0.0:
            continue
        st.int_s_T[i] += dt * s_T[i]
        st.int_sgn_s_T[i] += dt * sgn[i]
    return sigma, angle


# -- the shipped sub-task and field, as kernel functions ---------------------------------
@jitable
def joint_limit_jit(q, v, params):
    """``redteleop.subtasks.JointLimits`` in the kernel: params laid out by :data:`JOINT_LIMITS`."""
    p = unpack_joint_limits(params, q.shape[0])
    return joint_limit_terms(q, v, p.lower, p.upper, p.scale, p.hess_diag)


@jitable
def joint_limit_into(q, v, params, grad, hess_v):
    """:func:`joint_limit_jit` writing grad and hess_v in place: returns rho. The kernel's
    form of the shipped sub-task, so that the step allocates nothing."""
    p = unpack_joint_limits(params, q.shape[0])
    return joint_limit_terms_into(grad, hess_v, q, v, p.lower, p.upper, p.scale, p.hess_diag)


_ADAPTED: dict = {}


def _function_digest(fn) -> str:
    """A name for ``fn`` that is the same in every process: its module, qualified name and
    bytecode."""
    fn = getattr(fn, "py_func", fn)
    digest = hashlib.sha256(f"{fn.__module__}.{fn.__qualname__}".encode())
    code = getattr(fn, "__code__", None)
    if code is not None:
        digest.update(marshal.dumps(code))
    return digest.hexdigest()[:12]


def _named(fn, name: str):
    """``fn`` under the qualified name ``name``. Every specialised copy of a kernel function
    needs a name of its own: numba's symbol for compiled code is its qualified name plus a
    per-process counter, so two copies with one name, compiled and cached by two processes,
    can load into a third under one symbol, and a call of one then runs the other's code
    (other sizes: wrong memory)."""
    fn.__name__ = fn.__qualname__ = name
    return fn


def _adapted(fn, source):
    """The jitable ``adapted`` defined by ``source`` around ``fn``, made once per pair. A
    plain (jitable) function ``fn`` is called through a copy under a name of its own
    (:func:`_named`, from its bytecode): two versions of a user's function with one name,
    e.g. redefined in a notebook, compiled into kernels by two processes, must not load
    into a third under one symbol."""
    if (fn, source) not in _ADAPTED:
        callee = fn
        if isinstance(fn, types.FunctionType):
            callee = jitable(_named(types.FunctionType(fn.__code__, fn.__globals__, fn.__name__, fn.__defaults__,
                                                       fn.__closure__), f"{fn.__name__}_{_function_digest(fn)}"))
        namespace = {"fn": callee}
        exec(compile(source, "<kernel function adapter>", "exec"), namespace)  # noqa: S102 - fixed source
        name = f"adapted_{_function_digest(fn)}_{hashlib.sha256(source.encode()).hexdigest()[:8]}"
        _ADAPTED[fn, source] = jitable(_named(namespace["adapted"], name))
    return _ADAPTED[fn, source]


def subtask_into(fn):
    """The kernel's in-place form (q, v, params, grad, hess_v) -> rho of a sub-task's
    kernel function ``fn`` (q, v, params) -> (rho, grad, hess_v): the shipped joint-limit
    function has its own (:func:`joint_limit_into`); any other is wrapped, once per
    function, in a copy of its results into the work buffer."""
    if fn is None or fn is joint_limit_jit:
        return joint_limit_into
    return _adapted(fn, "def adapted(q, v, params, grad, hess_v):\n"
                        "    rho, g, h = fn(q, v, params)\n"
                        "    for j in range(grad.shape[0]):\n"
                        "        grad[j] = g[j]\n"
                        "        hess_v[j] = h[j]\n"
                        "    return rho\n")


def field_into(fn):
    """The kernel's in-place form (xi_1, params, phi, dphi, work) -> None of a field's
    kernel function ``fn`` (xi_1, params) -> (phi, dphi), ``work`` 64 values of scratch:
    the shipped circle has its own (``redteleop.fields.circle_into``); any other is
    wrapped, once per function, in a copy of its results."""
    if fn is None or fn is circle_jit:
        return circle_into
    return _adapted(fn, "def adapted(xi_1, params, phi, dphi, work):\n"
                        "    p, d = fn(xi_1, params)\n"
                        "    for i in range(phi.shape[0]):\n"
                        "        phi[i] = p[i]\n"
                        "        for j in range(phi.shape[0]):\n"
                        "            dphi[i, j] = d[i, j]\n")


#: The kernel functions of the default kernel; :func:`specialise` swaps in others.
subtask_terms_1 = joint_limit_into
subtask_terms_2 = joint_limit_into
field_terms = circle_into


@jitable
def step_kernel(t, q, v, consts, flags, state, out, work,
                M1, C1, g1, Jw1, Jwd1, Rj1, pj1, sub1,
                M2, C2, g2, Jw2, Jwd2, Rj2, pj2, sub2, phi_in, dphi_in):
    """One control step: the torque (30) and the signals into ``out``, the state advanced.

    ``consts`` and ``flags`` are laid out by :data:`CONSTANTS` and :data:`FLAGS`, ``work``
    by :data:`WORK` (the step's scratch). Per arm i, from Pinocchio's data after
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
    aw1 = unpack_arm_work(w.arm1, n1, m)
    aw2 = unpack_arm_work(w.arm2, n2, m)
    c1 = unpack_coordinates(aw1.coordinates, n1, m)
    c2 = unpack_coordinates(aw2.coordinates, n2, m)

    q1 = q[:n1]
    v1 = v[:n1]
    q2 = q[n1:]
    v2 = v[n1:]
    frame_jacobians_into(c1, Rj1, pj1, b1.R_frame, b1.p_frame, Jw1, Jwd1, b1.support, v1)
    frame_jacobians_into(c2, Rj2, pj2, b2.R_frame, b2.p_frame, Jw2, Jwd2, b2.support, v2)
    # a sub-task: in the kernel, the caller's [rho, grad, hess_v], or none (rho = 0)
    if f.subtask1 == SUB_KERNEL:
        rho1, grad1, hv1 = subtask_terms_1(q1, v1, c.subtask1, aw1.grad, aw1.hess_v), aw1.grad, aw1.hess_v
    elif f.subtask1 == SUB_NONE:
        rho1, grad1, hv1 = 0.0, w.zeros[:n1], w.zeros[:n1]
    else:
        rho1, grad1, hv1 = sub1[0], sub1[1:n1 + 1], sub1[n1 + 1:2 * n1 + 1]
    if f.subtask2 == SUB_KERNEL:
        rho2, grad2, hv2 = subtask_terms_2(q2, v2, c.subtask2, aw2.grad, aw2.hess_v), aw2.grad, aw2.hess_v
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
        t, c.dt, pose, c.gains, state, out, w, v, g1, g2,
        ArmTerms(M1, C1, b1.p_home, b1.R_home, rho1, grad1, hv1, c1, unpack_projector(aw1.projector, n1, m), aw1),
        ArmTerms(M2, C2, b2.p_home, b2.R_home, rho2, grad2, hv2, c2, unpack_projector(aw2.projector, n2, m), aw2),
        phi, dphi, c.teleop)
    if sigma < c.delta:
        return SINGULAR
    if angle > c.angle_limit:
        return ROTATION
    if not all_finite(out[:N]):
        return NONFINITE
    return OK


def step_kernel_at(t, q, v, flags, out, addresses):
    """:func:`step_kernel` on its array inputs read in place at ``addresses`` (an int64
    vector, see :data:`INPUTS`): the combined Pinocchio data, cut into each arm's blocks,
    and the controller's buffers (work, state, constants), whose memory lives as long as
    the controller. It spares the compiled call the unboxing of 16 arrays (about 0.1 us
    each) at every step, and views of that memory carry no reference count (numba counts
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
        t, w.q, w.v, x.consts, flags, x.state, w.out, x.work,
        aw1.M, C[:n1, :n1], aw1.g_grav, J[:, :n1], dJ[:, :n1], x.R_joint1, x.p_joint1, x.sub1,
        aw2.M, C[n1:, n1:], aw2.g_grav, J[:, n1:], dJ[:, n1:], x.R_joint2, x.p_joint2, x.sub2,
        x.phi, x.dphi)
    if status != BAD_INPUT:
        for i in range(out.shape[0]):
            out[i] = w.out[i]
    return status


def specialise(subtask_1=None, subtask_2=None, field=None, sizes=None):
    """(step_kernel, step_kernel_at) calling these kernel functions for the sub-tasks
    and the field (None: the shipped ones) and, given ``sizes`` = (n1, n2, m), with those
    sizes fixed (:data:`FIXED_N1`, ...): the same code with other functions and constants
    bound to ``subtask_terms_1``, ``subtask_terms_2``, ``field_terms`` and the sizes. The
    defaults return the module's own functions."""
    hooks = {"subtask_terms_1": subtask_into(subtask_1), "subtask_terms_2": subtask_into(subtask_2),
             "field_terms": field_into(field)}
    if sizes is not None:
        n1, n2, m = (int(s) for s in sizes)
        if n1 < 1 or n2 < 1 or m not in (3, 6):
            raise ValueError(f"specialise: sizes must be (n1 >= 1, n2 >= 1, m = 3 or 6), got {sizes!r}")
        hooks.update(FIXED_N1=n1, FIXED_N2=n2, FIXED_M=m)
    if all(globals()[k] is f for k, f in hooks.items()):
        return step_kernel, step_kernel_at
    namespace = dict(globals())
    namespace.update(hooks)
    tag = "_".join([*(_function_digest(hooks[k]) for k in ("subtask_terms_1", "subtask_terms_2", "field_terms")),
                    *(str(hooks.get(k, 0)) for k in ("FIXED_N1", "FIXED_N2", "FIXED_M"))])
    kernel = jitable(_named(types.FunctionType(step_kernel.__code__, namespace), f"step_kernel_{tag}"))
    namespace["step_kernel"] = kernel
    return kernel, _named(types.FunctionType(step_kernel_at.__code__, namespace), f"step_kernel_at_{tag}")


if not HAVE_NUMBA:  # pragma: no cover
    step_kernel_at = None
