"""Every flat vector the kernel reads or writes, declared once by name (one line per field).

Offsets, sizes, Python views and packing come from these declarations
(:class:`~redteleop.law.layout.Layout`); the kernel's own accessors (``unpack_state``, ...)
are generated from them into ``redteleop/law/_layouts.py`` by
``python -m redteleop.backends.codegen`` (checked in; a test regenerates and compares).
Adding a state entry or an output is one line here and that command.

The gains vector is derived from the declaration of :class:`~redteleop.law.params.Gains`:
each field with a slot "gains.<name>" becomes an entry of that name (a scalar, 2m values for
a per-row gain, 2 for a pair).
"""

from __future__ import annotations

import dataclasses

from .layout import InputSpec, Layout
from .params import Gains, Teleop

_SLOT_SHAPES = {"pos": (), "nonneg": (), "bool": (), "pos_or_vec": "K", "pos_pair": "2"}


def slot_fields(cls: type, vector: str) -> list[tuple[str, object]]:
    """The (name, shape) entries of a declared class's fields read from kernel vector
    ``vector`` (slot "<vector>.<name>"), in declaration order; the shape is the field's own
    or its kind's."""
    entries = []
    for f in dataclasses.fields(cls):
        spec = f.metadata["spec"]
        if spec.slot.startswith(vector + "."):
            entries.append((spec.slot.split(".", 1)[1], _SLOT_SHAPES[spec.kind] if spec.shape is None else spec.shape))
    return entries


def gains_layout(cls: type = Gains) -> Layout:
    """The kernel's gains vector of a :class:`~redteleop.params.Declared` gains class."""
    return Layout("gains", ("m",), slot_fields(cls, "gains"))


#: Scratch the velocity field's kernel function may use (values).
FIELD_WORK_SIZE = 64

#: The controller's state: every integral of the paper, and the clutch's (the slave's
#: reference r = hold + kappa K_p (x_m - anchor), the coupling's ramp kappa0, kappa1, t_switch);
#: then the live changes of k_p and k_f (K_p ramps from kp_from to kp_to from kp_switch on,
#: k_f from reflect[0] to reflect[1] from reflect[2] on, both C3 over the engaging ramp);
#: then the implicit observers' (``redteleop.law.observers``): s_T and F_T_hat of the last
#: step, whose implied task force predicts s_T one step on (theta_f_hat then holds
#: theta_f_hat_k + dt u_k, (32) without F_hat, which enters implicitly at the next sample).
STATE = Layout("state", ("n1", "n2", "m"), [
    ("theta_f_hat", "N"), ("int_theta_f_tilde", "N"), ("int_sgn_theta_f_tilde", "N"),
    ("theta_f_tilde0", "N"), ("xi_d", "K"), ("eta_d", "K"), ("Phi", "m"), ("int_s_T", "K"),
    ("int_sgn_s_T", "K"), ("s_T0", "K"), ("t0", ()),
    ("hold", "m"), ("anchor", "m"), ("clutch", "3"),
    ("kp_from", "m"), ("kp_to", "m"), ("kp_switch", "1"), ("reflect", "3"),
    ("s_T_prev", "K"), ("F_T_hat_prev", "K")])
#: What one step writes: the torque, the paper's signals, the largest rotation angle, the
#: estimated tool-point forces (master's operator, slave's environment), the clutch
#: coupling, 1 while a limit froze the task observer, and the step's k_f and k_p (position
#: rows), which move along their ramps after a live change.
OUTPUT = Layout("output", ("n1", "n2", "m"), [
    ("tau", "N"), ("F_hat", "N"), ("F_T_hat", "K"), ("e_T", "K"), ("s_T", "K"), ("e_N_dot", "N"),
    ("g", "N"), ("y_a", ()), ("sigma_min", ()), ("x", "K"), ("xi_d", "K"), ("angle", ()),
    ("f_hat", "K"), ("kappa", ()), ("frozen", ()), ("k_f", ()), ("k_p", ())])
#: Outputs that are the kernel's bookkeeping, not signals of the paper (not logged).
INTERNAL_OUTPUTS = ("angle",)
#: The gains of the paper's law (:class:`~redteleop.law.params.Gains`).
GAINS = gains_layout(Gains)
#: What may change between steps of one controller (its data's, not its model's): the
#: teleoperation parameters read here (:class:`~redteleop.law.params.Teleop`: the reflection
#: gain k_f, K_p's diagonal), the clutch's target (1 engaged, 0 released), an environment
#: force to reflect that comes from elsewhere (``f_e_given`` = 1: the slave site's estimate
#: received over the network), and a torque added to the law's (``tau_given`` = 1), known to
#: the observer (32) (the network's observed passivity controller,
#: ``redteleop.network.compensation``).
COMMANDS = Layout("commands", ("n1", "n2", "m"), [
    *slot_fields(Teleop, "commands"), ("clutch_target", ()), ("f_e_given", ()), ("f_e_in", "m"),
    ("tau_given", ()), ("tau_in", "N")])
#: Per arm: the end-effector frame's placement on its joint, the home placement, the
#: support mask (the Jacobian columns getFrameJacobian keeps), and for M(q) in the kernel
#: (``redteleop.law.dynamics``) the kinematic tree (``ancestor``) and the rotor armature.
ARM = Layout("arm", ("n",), [
    ("R_frame", ("3", "3")), ("p_frame", "3"), ("p_home", "3"), ("R_home", ("3", "3")), ("support", "n"),
    ("ancestor", ("n", "n")), ("armature", "n")])
#: Everything constant of one controller, packed once by its model: p1, p2, pf are the
#: lengths of the parameter vectors of the master's and slave's sub-task and of the field;
#: ``gravity`` is the model's (linear, m/s^2); ``gamma`` 1 with a velocity field (51);
#: the clutch's ramp (s) and the safety limits (``redteleop.law.feedback``: per joint, N m,
#: and on the estimated contact force, N; inf for none).
CONSTANTS = Layout("constants", ("n1", "n2", "m", "p1", "p2", "pf"), [
    ("dt", ()), ("delta", ()), ("angle_limit", ()), ("gravity", "3"), ("gamma", ()), ("clutch_ramp", ()),
    ("tau_max", "N"), ("f_max", ()), ("gains", "gains_size(m)"),
    ("arm1", "arm_size(n1)"), ("arm2", "arm_size(n2)"),
    ("subtask1", "p1"), ("subtask2", "p2"), ("field", "pf")], parts=(GAINS, ARM))
#: Integer flags and sizes: the task, the arms' sizes, the parameter lengths and where
#: each sub-task and the field are evaluated (``redteleop.law.kernel``'s SUB_* and FIELD_*).
FLAGS = Layout("flags", (), [
    ("pose", ()), ("n1", ()), ("n2", ()), ("p1", ()), ("p2", ()), ("pf", ()),
    ("subtask1", ()), ("subtask2", ()), ("field", ())], dtype="int64")
#: One arm's task coordinates and the kernel's scratch for them (the data
#: ``frame_jacobians_into`` and ``task_coordinates_into`` write): the frame placement (p, R),
#: its LOCAL_WORLD_ALIGNED Jacobian J6 and rate (column-major, as Pinocchio's), the task
#: coordinates x, J, J_dot, and the pose task's intermediate 3 x 3 and 3 x n terms.
COORDINATES = Layout("coordinates", ("n", "m"), [
    ("p", "3"), ("R", ("3", "3")), ("J6", ("6", "n"), "F"), ("J6_dot", ("6", "n"), "F"),
    ("x", "m"), ("J", ("m", "n")), ("J_dot", ("m", "n")),
    ("R_rel", ("3", "3")), ("w", "3"), ("omega", "3"), ("w_dot", "3"), ("S", ("3", "3")),
    ("W", ("3", "3")), ("WW", ("3", "3")), ("Wd", ("3", "3")), ("WdW", ("3", "3")), ("WWd", ("3", "3")),
    ("L", ("3", "3")), ("L_dot", ("3", "3")), ("J_loc", ("3", "n")), ("J_loc_dot", ("3", "n")),
    ("T", ("3", "n"))])
#: What ``arm_projector_into`` computes for one arm (n joints, m task rows), (17), (20)-(28),
#: and its scratch: the Gram matrix J_f J_f^T, its inverse, J_f_dot J_f^T and temporaries.
PROJECTOR = Layout("projector", ("n", "m"), [
    ("Minv", ("n", "n")), ("M_dot", ("n", "n")), ("Jf", ("m", "n")), ("Jf_dot", ("m", "n")),
    ("Jf_pinv", ("n", "m")), ("Jf_pinv_dot", ("n", "m")), ("P", ("n", "n")), ("J_phi", ("n", "n")),
    ("gram", ("m", "m")), ("gram_inv", ("m", "m")), ("gram_rate", ("m", "m")), ("T_mm", ("m", "m")),
    ("T_mn", ("m", "n")), ("T_nm", ("n", "m")), ("eig", ("m + 4", "m"))])
#: The kernel's scratch for one arm: its task coordinates, its J_f structure, the tool-point
#: force's A = J M^-1 J^T and A^-1 (``redteleop.law.feedback``), the sub-task's terms, and
#: the compiled step's M(q), g(q) (``redteleop.law.dynamics``).
ARM_WORK = Layout("arm_work", ("n", "m"), [
    ("M", ("n", "n")), ("g_grav", "n"), ("coordinates", "coordinates_size(n, m)"),
    ("projector", "projector_size(n, m)"),
    ("A", ("m", "m")), ("Ainv", ("m", "m")), ("f_tmp", "m"), ("grad", "n"), ("hess_v", "n"),
    ("dy", "n"), ("dy_rate", "n"), ("JsbT", "n"), ("JsbT_dot", "n"), ("tmp_n", "n")],
    parts=(COORDINATES, PROJECTOR))
#: Every intermediate of one step, preallocated once per controller data: the kernel
#: allocates nothing. Each entry is named for the quantity of the paper it holds; then the
#: compiled step's own copies of q, v and of the outputs (``step_kernel_at``), the velocity
#: field's values and its kernel function's scratch.
WORK = Layout("work", ("n1", "n2", "m"), [
    ("arm1", "arm_work_size(n1, m)"), ("arm2", "arm_work_size(n2, m)"),
    ("theta_f", "N"), ("tf_tilde", "N"), ("sgn_N", "N"), ("x_dot", "K"), ("r", "m"), ("r_dot", "m"),
    ("a_ff", "m"), ("xi_dot", "K"), ("e_T_dot", "K"), ("F_T_in", "K"), ("eta_dot", "K"), ("lam", "K"),
    ("phi_dot", "m"), ("y_T", "K"), ("Jfd_tf", "K"), ("u_T", "K"), ("kpk", "m"), ("g_dot", "N"),
    ("w_N", "N"), ("u_N", "N"), ("tmp_N", "N"), ("u", "N"), ("tau_cmd", "N"), ("sgn_K", "K"), ("zeros", "N"),
    ("q", "N"), ("v", "N"), ("out", "output_size(n1, n2, m)"),
    ("phi", "m"), ("dphi", ("m", "m")), ("field_work", str(FIELD_WORK_SIZE))],
    parts=(ARM_WORK, OUTPUT))
#: The arrays ``step_kernel_at`` reads in place (addresses in this order): what
#: computeCoriolisMatrix leaves in the combined model's data, C, data.J, data.dJ and data.Ag
#: (both arms; M and g follow from them, ``redteleop.law.dynamics``), per arm the
#: end-effector's parent joint rotation and translation and the caller-evaluated sub-task
#: [rho, grad, hess_v]; then the caller-evaluated phi, dphi, and the controller data's own
#: vectors: work (:data:`WORK`), state (:data:`STATE`), commands (:data:`COMMANDS`) and the
#: model's constants (:data:`CONSTANTS`). True: column-major (Pinocchio's Eigen).
INPUTS = InputSpec(("n1", "n2", "m", "p1", "p2", "pf"), [
    ("C", ("N", "N"), True), ("J", ("6", "N"), True), ("dJ", ("6", "N"), True), ("Ag", ("6", "N"), True),
    ("R_joint1", ("3", "3"), True), ("p_joint1", "3", False), ("sub1", "2 * n1 + 1", False),
    ("R_joint2", ("3", "3"), True), ("p_joint2", "3", False), ("sub2", "2 * n2 + 1", False),
    ("phi", "m", False), ("dphi", ("m", "m"), False), ("work", "work_size(n1, n2, m)", False),
    ("state", "state_size(n1, n2, m)", False), ("commands", "commands_size(n1, n2, m)", False),
    ("consts", "constants_size(n1, n2, m, p1, p2, pf)", False)],
    parts=(WORK, STATE, COMMANDS, CONSTANTS))

#: The layouts ``redteleop/law/_layouts.py`` is generated from, in dependency order.
LAYOUTS = (GAINS, ARM, COORDINATES, PROJECTOR, ARM_WORK, STATE, OUTPUT, COMMANDS, CONSTANTS, FLAGS, WORK)
