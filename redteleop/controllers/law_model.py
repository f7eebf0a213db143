"""The paper's controller as a model and its data, in the manner of crocoddyl.

A :class:`LawModel` is immutable: the teleoperator, dt, the declared parameters
(:class:`~redteleop.law.params.Gains`, :class:`~redteleop.law.params.Teleop`,
:class:`~redteleop.law.params.SafetyLimits`), the sub-tasks and the field, where each is
evaluated, the constants vector the kernel reads, and the step itself (numpy, or compiled
once per process and cached on disk). :meth:`LawModel.create_data` gives a
:class:`LawData`, which owns everything one running controller writes: the state (every
integral of the paper), the commands (clutch, reflection gain, motion scale, a received
environment force, a known added torque), the work buffer, its own Pinocchio ``Data`` and the addresses the
compiled step reads. The compiled step makes views only of memory a data owns, at
addresses taken when the data is made: a data never replaces those buffers (it writes into
them), so the views stay valid as long as the data lives.

Copying a controller is copying its data (:meth:`LawData.copy`); the two sites of
``redteleop.network.TwoSites`` are two datas of one model.
"""

from __future__ import annotations

import os
import warnings
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np
import pinocchio as pin

from .._checks import as_array
from ..backends.step import Hooks, Law, compiled_step, kernel_function, numpy_step
from ..errors import FastPathWarning, GainError, NonFiniteError, RedteleopError, ShapeError, SingularityError
from ..law.algebra import shift_jacobians_into
from ..law.coordinates import ROTATION_ANGLE_LIMIT
from ..law.dynamics import ancestors, joint_space_into
from ..law.jit import HAVE_NUMBA, numba_disabled
from ..law.kernel import (BAD_INPUT, FIELD_CALLER, FIELD_KERNEL, FIELD_NONE, ROTATION, SINGULAR, SUB_CALLER,
                          SUB_KERNEL, SUB_NONE)
from ..law.layouts import ARM, COMMANDS, CONSTANTS, FLAGS, INPUTS, INTERNAL_OUTPUTS, OUTPUT, STATE, WORK
from ..law.params import OBSERVERS, Gains, SafetyLimits, Teleop
from ..law.task_space import task_errors_into
from ..law.feedback import slave_reference_into
from ..law.target import target_velocity_into
from ..model import Teleoperator
from ..fields import CircleField
from ..subtasks import JointLimits, NoSubTask
from .safety import resolve_limits

#: The signals a step gives (``last``, the log): every output but the torque and the
#: kernel's bookkeeping.
SIGNALS = tuple(name for name in OUTPUT.names if name != "tau" and name not in INTERNAL_OUTPUTS)
#: Every output the log records, the torque included.
LOGGED = ("tau", *SIGNALS)
_F64 = np.dtype(np.float64)
_WARNED: set[str] = set()


def _warn_once(message: str) -> None:
    if message not in _WARNED:
        _WARNED.add(message)
        warnings.warn(message, FastPathWarning, stacklevel=4)


class KernelPlan(NamedTuple):
    """Where the sub-tasks and the field of a controller are evaluated."""

    subtasks: tuple[int, int]        # SUB_KERNEL, SUB_CALLER or SUB_NONE per arm
    field: int                       # FIELD_NONE, FIELD_KERNEL or FIELD_CALLER
    hooks: Hooks                     # the in-place kernel functions the step is compiled with
    params: tuple[np.ndarray, np.ndarray, np.ndarray]   # their parameter vectors
    reasons: tuple[str, ...]         # why a part is evaluated by Python (empty: all in the kernel)


def kernel_plan(subtasks: Sequence[Any], assist: Any, m: int) -> KernelPlan:
    """In the kernel, each sub-task and the field with a kernel function; ``NoSubTask`` as
    rho = 0; anything else by Python, with the reason."""
    kinds, fns, params, why = [], [], [], []
    for st, who in zip(subtasks, ("master", "slave")):
        fn, p = None, np.zeros(0)
        if isinstance(st, NoSubTask) and type(st).evaluate is NoSubTask.evaluate:
            kind = SUB_NONE
        else:
            fn, got = kernel_function(st, "evaluate", "subtask")
            kind = SUB_KERNEL if fn is not None else SUB_CALLER
            if fn is None:
                why.append(f"the {who}'s sub-task: {got}")
            else:
                p = got
        kinds.append(kind)
        fns.append(fn)
        params.append(p)
    field_fn, field_params, field = None, np.zeros(0), FIELD_NONE
    if assist is not None:
        field_fn, got = kernel_function(assist, "__call__", "field")
        if field_fn is not None and getattr(assist, "m", m) != m:
            field_fn, got = None, f"{type(assist).__name__} is for m = {assist.m}, the task has m = {m}"
        if field_fn is None:
            field = FIELD_CALLER
            why.append(f"the velocity field: {got}")
        else:
            field, field_params = FIELD_KERNEL, got
    # where the kernel evaluates nothing, the shipped functions stand in (the flags skip
    # them): every combination of the shipped sub-tasks and field is then one kernel per
    # sizes, compiled (and cached) once
    hooks = Hooks(fns[0] or JointLimits.jit_into, fns[1] or JointLimits.jit_into, field_fn or CircleField.jit_into)
    return KernelPlan((kinds[0], kinds[1]), field, hooks, (params[0], params[1], field_params), tuple(why))


class ControllerState:
    """A data's integrals: named views into one flat vector (``.vector``), laid out by
    ``STATE`` (a scalar entry such as t0 is a 1-value view)."""

    def __init__(self, vector: np.ndarray, n1: int, n2: int, m: int):
        self.sizes = (n1, n2, m)
        self._vector = vector
        self._slices = {name: where if isinstance(where, slice) else slice(where, where + 1)
                        for name, where in STATE.slices(n1, n2, m).items()}

    def __getattr__(self, name: str) -> np.ndarray:
        slices = self.__dict__.get("_slices", {})
        if name in slices:
            return self._vector[slices[name]]
        raise AttributeError(name)

    @property
    def vector(self) -> np.ndarray:
        """The flat state (fixed memory: assign into it, ``vector[:] = ...``)."""
        return self._vector

    def names(self) -> list[str]:
        return list(self._slices)


#: The backends a model runs on ("auto": :func:`default_backend`).
BACKENDS = ("auto", "numba", "numpy")
#: The environment variable that says what ``backend="auto"`` means.
BACKEND_VARIABLE = "REDTELEOP_BACKEND"


def default_backend() -> str:
    """What ``backend="auto"`` runs: ``REDTELEOP_BACKEND`` = "numpy" (the law as numpy code,
    while the plant's and the force models' small compiled helpers stay compiled, unlike
    ``REDTELEOP_NUMBA=0``), "numba", or unset / "auto" (numba when installed)."""
    value = os.environ.get(BACKEND_VARIABLE, "auto").strip().lower() or "auto"
    if value not in BACKENDS:
        raise RedteleopError(f"{BACKEND_VARIABLE}={value!r}: must be 'auto', 'numba' or 'numpy'")
    return value


class LawModel:
    """The immutable part of the paper's controller (module docstring). ``subtasks``: a
    pair (master, slave) of sub-tasks; ``assist``: None (gamma = 0) or a velocity field;
    ``backend``: "auto" (numba when installed), "numba" or "numpy"; ``xi_d0``: the target
    system's start at reset (None: its rest point, "current", or 2m values)."""

    def __init__(self, tele: Teleoperator, dt: float, gains: Gains, teleop: Teleop, limits: SafetyLimits | None,
                 subtasks: tuple[Any, Any], assist: Any = None, backend: str = "auto", xi_d0: Any = None):
        if not isinstance(gains, Gains):
            raise GainError(f"gains must be a redteleop.Gains, got {type(gains).__name__}")
        gains.check(dt, tele.m)
        if not isinstance(teleop, Teleop):
            raise RedteleopError(f"teleop must be a redteleop.Teleop, got {type(teleop).__name__}")
        if limits is not None and not isinstance(limits, SafetyLimits):
            raise RedteleopError(f"limits must be a redteleop.SafetyLimits or None, got {type(limits).__name__}")
        if assist is not None and not callable(assist):
            raise RedteleopError("assist must be a velocity field: a callable xi_1 -> (phi, dphi)")
        if backend not in BACKENDS:
            raise RedteleopError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        if backend == "numba" and not HAVE_NUMBA:
            raise RedteleopError("backend='numba' needs numba (pip install 'redteleop[fast]')")
        if backend == "numba" and numba_disabled():
            _warn_once("REDTELEOP_NUMBA=0 disables numba: backend='numba' runs the numpy path")
        self.tele, self.dt, self.gains, self.teleop, self.limits = tele, float(dt), gains, teleop, limits
        self.subtasks, self.assist, self.backend_arg = tuple(subtasks), assist, backend
        self.xi_d0 = xi_d0
        if backend == "auto":
            backend = default_backend()
        self.backend = "numba" if HAVE_NUMBA and backend != "numpy" and not numba_disabled() else "numpy"
        n1, n2 = tele.n
        m = tele.m
        self.sizes = (n1, n2, m)
        self.plan = plan = kernel_plan(self.subtasks, assist, m)
        if self.backend == "numba" and plan.reasons:
            _warn_once("redteleop: the compiled step calls Python for " + "; ".join(plan.reasons)
                       + " (ctrl.fast_path is False; give the class a jit_terms function to keep it compiled)")
        self.lengths = tuple(len(p) for p in plan.params)
        self.arm_blocks = tuple(_arm_block(arm, home) for arm, home in zip(tele.arms, tele.home_placements))
        tau_max, f_max = resolve_limits(limits, tele)
        values = {**{k.split(".", 1)[1]: v for k, v in teleop.kernel_values(m).items() if k.startswith("constants.")}}
        self.consts = CONSTANTS.pack(n1, n2, m, *self.lengths, dt=self.dt, delta=tele.delta,
                                     angle_limit=ROTATION_ANGLE_LIMIT, gravity=tele.model.gravity.linear,
                                     gamma=0.0 if assist is None else 1.0, tau_max=tau_max, f_max=f_max,
                                     gains=_pack_gains(gains, m), arm1=self.arm_blocks[0],
                                     arm2=self.arm_blocks[1], subtask1=plan.params[0], subtask2=plan.params[1],
                                     field=plan.params[2], **values)
        self.consts.setflags(write=False)
        commands = {k.split(".", 1)[1]: v for k, v in teleop.kernel_values(m).items() if k.startswith("commands.")}
        self.commands0 = COMMANDS.pack(n1, n2, m, clutch_target=1.0, f_e_given=0.0, f_e_in=np.zeros(m),
                                       tau_given=0.0, tau_in=np.zeros(n1 + n2), **commands)
        self.commands0.setflags(write=False)
        self.flags = FLAGS.pack(pose=int(tele.task == "pose"), n1=n1, n2=n2, p1=self.lengths[0], p2=self.lengths[1],
                                pf=self.lengths[2], subtask1=plan.subtasks[0], subtask2=plan.subtasks[1],
                                field=plan.field)
        # (writable: the compiled step's signature takes writable vectors; nothing writes it)
        where = OUTPUT.slices(n1, n2, m)
        self.output_size = OUTPUT.size(n1, n2, m)
        self.outputs = {name: where[name] for name in LOGGED}
        self.signal_slices = tuple((name, where[name]) for name in SIGNALS)
        self.i_sigma, self.i_angle = where["sigma_min"], where["angle"]
        # the sub-tasks evaluated in Python: (object, its slices of q and of v; they differ
        # for an arm with continuous joints)
        self.python_subtasks = tuple((st, sq, s) for kind, st, sq, s
                                     in zip(plan.subtasks, self.subtasks, tele.q_slices, tele.slices)
                                     if kind == SUB_CALLER)
        # arms with continuous joints: Pinocchio takes q (nq values), the law the joint
        # angles (nv values; the one q it reads itself is the in-kernel sub-task's)
        self.angles_into = None if tele.euclidean else _angles_into(tele)
        self.python_inputs = bool(self.python_subtasks) or plan.field == FIELD_CALLER
        # The compiled step forms M(q), g(q) itself from computeCoriolisMatrix's data
        # (redteleop.law.dynamics); the numpy backend keeps Pinocchio's crba and gravity,
        # so that its torques stay the released law's bit for bit.
        self.one_call = self.backend == "numba"
        arms = "/".join(a.name for a in tele.arms)
        what = (f"the control step for {arms}, {tele.task} task (n = {n1}, {n2}; m = {m}), "
                f"{gains.observer} observer")
        # a class of the user's inside the kernel makes a step of its own: say so, it is
        # the whole law compiling again, not a small function
        inside = [obj for obj in (*self.subtasks, assist) if getattr(type(obj), "jit_terms", None) is not None]
        yours = sorted({type(obj).__name__ for obj in inside if not type(obj).__module__.startswith("redteleop.")})
        if yours:
            what += f" with your {', '.join(yours)} inside it (the whole law compiles again for it)"
        # the observers' discretisation is compiled in (Gains.observer: a kernel per choice)
        self.observer = OBSERVERS.index(gains.observer)
        self.law: Law = compiled_step(plan.hooks, self.sizes, what, self.observer) if self.backend == "numba" \
            else numpy_step(plan.hooks, self.observer)
        _check_pinocchio(self)

    @property
    def fast_path_reasons(self) -> tuple[str, ...]:
        return self.plan.reasons

    def create_data(self) -> "LawData":
        return LawData(self)


def _pack_gains(gains: Gains, m: int) -> np.ndarray:
    from ..law.layouts import GAINS

    return GAINS.pack(m, **{k.split(".", 1)[1]: v for k, v in gains.kernel_values(m).items()})


def _arm_block(arm: Any, home: pin.SE3) -> np.ndarray:
    """The ``ARM`` constants of one arm: its frame on its joint, its home placement, the
    support mask (the columns getFrameJacobian keeps), its kinematic tree and armature."""
    model = arm.model
    frame = model.frames[arm.frame_id]
    support = np.zeros(arm.n)
    for j in model.supports[frame.parentJoint]:
        if j > 0:
            support[model.joints[j].idx_v:model.joints[j].idx_v + model.joints[j].nv] = 1.0
    return ARM.pack(arm.n, R_frame=frame.placement.rotation, p_frame=frame.placement.translation,
                    p_home=home.translation, R_home=home.rotation, support=support,
                    ancestor=ancestors(model), armature=model.armature)


class LawData:
    """What one running controller of a :class:`LawModel` writes (module docstring)."""

    def __init__(self, model: LawModel):
        self.model = model
        tele = model.tele
        n1, n2, m = model.sizes
        self.pin_data = data = tele.model.createData()
        self.state_vector = STATE.zeros(n1, n2, m)
        self.state = ControllerState(self.state_vector, n1, n2, m)
        self.commands = model.commands0.copy()
        self.work = WORK.zeros(n1, n2, m)  # every intermediate of a step (the kernel allocates nothing)
        self.subs = tuple(np.zeros(2 * arm.n + 1) for arm in tele.arms)
        self.phi = (np.zeros(m), np.zeros((m, m)))
        self.theta = np.zeros(n1 + n2)  # the joint angles the law gets (arms with continuous joints)
        self.ready = False
        self.out: np.ndarray | None = None  # the last step's output vector
        rots = [(data.oMi[jid].rotation, data.oMi[jid].translation) for jid in tele.joint_ids]
        # Everything the kernel reads in place, by name (INPUTS), checked once: eigenpy
        # maps the Data's own memory, so the compute calls refresh these views in place.
        self.inputs = INPUTS.check({"C": data.C, "J": data.J, "dJ": data.dJ, "Ag": data.Ag,
                                    "R_joint1": rots[0][0], "p_joint1": rots[0][1], "sub1": self.subs[0],
                                    "R_joint2": rots[1][0], "p_joint2": rots[1][1], "sub2": self.subs[1],
                                    "phi": self.phi[0], "dphi": self.phi[1], "work": self.work,
                                    "state": self.state_vector, "commands": self.commands,
                                    "consts": model.consts}, n1, n2, m, *model.lengths, error=ShapeError)
        if model.backend == "numba":
            self.args: Any = INPUTS.addresses(self.inputs)
        else:
            M, g = data.M, data.g
            C, J, dJ = data.C, data.J, data.dJ
            per_arm = [(M[s, s], C[s, s], g[s], J[:, s], dJ[:, s], *rots[i], self.subs[i])
                       for i, s in enumerate(tele.slices)]
            self.args = (model.consts, self.commands, self.state_vector, self.work, *per_arm[0], *per_arm[1],
                         *self.phi)

    def copy(self) -> "LawData":
        """A second data of the same model with this one's state, commands and readiness."""
        new = LawData(self.model)
        new.state_vector[:] = self.state_vector
        new.commands[:] = self.commands
        new.ready = self.ready
        return new

    # -- live commands ---------------------------------------------------------------------
    def set_command(self, what: str, **change: Any) -> None:
        """Write Teleop fields the kernel reads per data (slot "commands.<name>": the
        reflection k_f, the motion scale k_p), validated as the declaration validates them
        (one error, prefixed by ``what``); the step moves from the present value to the
        new one along the clutch's C3 ramp (``redteleop.law.feedback``)."""
        specs, m = Teleop.specs(), self.model.tele.m
        live = [name for name in change if name in specs and specs[name].slot.startswith("commands.")]
        if len(live) != len(change):
            raise RedteleopError(f"{what}: only {sorted(n for n, s in specs.items() if s.slot.startswith('commands.'))} "
                                 f"change live, got {sorted(set(change) - set(live))}")
        try:
            values = self.model.teleop.replace(**change).kernel_values(m)
        except RedteleopError as err:
            raise RedteleopError(f"{what}: {err}") from None
        where = COMMANDS.slices(*self.model.sizes)
        for name in change:
            slot = specs[name].slot
            self.commands[where[slot.split(".", 1)[1]]] = values[slot]

    def give(self, flag: str, vector: str, value: Any, what: str) -> None:
        """Write a value the kernel takes from outside (``vector``, e.g. ``f_e_in``) and set its
        ``flag`` (e.g. ``f_e_given``); None clears the flag (the kernel's own value again)."""
        where = COMMANDS.slices(*self.model.sizes)
        if value is not None:
            self.commands[where[vector]] = as_array(value, self.commands[where[vector]].shape, what)
        self.commands[where[flag]] = 0.0 if value is None else 1.0

    def command(self, name: str) -> float:
        """The commanded value of a live Teleop field (``motion_scale``: k_p, K_p's first
        diagonal entry)."""
        value = self.commands[COMMANDS.slices(*self.model.sizes)[Teleop.specs()[name].slot.split(".", 1)[1]]]
        return float(np.ravel(value)[0])

    # -- initial conditions ------------------------------------------------------------
    def reset(self, q0: Any, v0: Any = None, t0: float = 0.0, xi_d0: Any = None) -> None:
        """Initial conditions: theta_f_hat(t0) = theta_f(t0) (so theta_f_tilde(t0) = 0),
        xi_d(t0) = xi_d0 (default the model's, else 0: the target system's rest point, the
        home poses; "current" starts xi_1 at the master's task coordinates and xi_2 at 0, so
        that e_1(t0) = 0), eta_d = 0, every integral 0, and s_T(t0) so that F_T_hat(t0) = 0
        (64). The clutch keeps its commanded state."""
        model = self.model
        tele = model.tele
        m = tele.m
        q0, v0 = tele.check_state(q0, np.zeros(tele.nv) if v0 is None else v0, "reset: ")
        theta0 = tele.angles(q0)  # limits are per joint angle
        outside = np.flatnonzero((theta0 < tele.lower) | (theta0 > tele.upper))
        if outside.size:
            j = int(outside[0])
            what = f"q0[{j}]" if tele.euclidean else f"joint angle {j}"
            raise RedteleopError(f"reset: {what} = {theta0[j]:.4f} is outside the joint limits "
                                 f"[{tele.lower[j]:.4f}, {tele.upper[j]:.4f}]")
        xi_d0 = model.xi_d0 if xi_d0 is None else xi_d0
        snap = tele.task_state(q0, v0)
        st = self.state
        st.vector[:] = 0.0
        st.theta_f_hat[:] = snap.theta_f
        if isinstance(xi_d0, str):
            if xi_d0 != "current":
                raise RedteleopError(f"reset: xi_d0 must be an array of {2 * m} values or 'current', got {xi_d0!r}")
            st.xi_d[:m] = snap.x[:m]
        elif xi_d0 is not None:
            st.xi_d[:] = as_array(xi_d0, (2 * m,), "xi_d0")
        phi = np.zeros(m)
        if model.assist is not None:
            phi, _ = model.assist(st.xi_d[:m])  # phi enters xi_dot through (51)
        gamma = 0.0 if model.assist is None else 1.0
        # the slave's coordination target r through the law's own function: K_p x_m while
        # engaged; released, the slave holds where it starts (hold = x_s, anchor = x_m)
        engaged = float(self.commands[COMMANDS.slices(*model.sizes)["clutch_target"]])
        st.clutch[:] = (engaged, engaged, float(t0))
        if not engaged:
            st.hold[:] = snap.x[m:]
            st.anchor[:] = snap.x[:m]
        where = COMMANDS.slices(*model.sizes)
        kp = self.commands[where["motion_scale"]]
        # k_p and k_f start at their present values, not ramping
        st.kp_from[:] = kp
        st.kp_to[:] = kp
        st.kp_switch[:] = float(t0)
        k_f = float(self.commands[where["reflection"]])
        st.reflect[:] = (k_f, k_f, float(t0))
        r, r_dot, a_ff, xi_dot = np.empty(m), np.empty(m), np.empty(m), np.empty(2 * m)
        slave_reference_into(r, r_dot, a_ff, np.empty(m), snap.x[:m], snap.xdot[:m], st.hold, st.anchor, kp, kp,
                             0.0, 0.0, 0.0, engaged, 0.0, 0.0)
        target_velocity_into(xi_dot, st.eta_d, gamma, phi)
        e, e_dot = np.empty(2 * m), np.empty(2 * m)
        task_errors_into(e, e_dot, st.s_T0, snap.x, snap.xdot, st.xi_d, xi_dot, r, r_dot)
        st.s_T_prev[:] = st.s_T0  # the implicit task observer's last step: no force implied yet
        st.t0[0] = float(t0)
        self.ready = True

    # -- one step ------------------------------------------------------------------------
    def _python_inputs(self, q: np.ndarray, v: np.ndarray) -> None:
        """The sub-tasks and the field the kernel does not evaluate itself."""
        model = self.model
        for (st, sq, s), buf in zip(model.python_subtasks, (b for k, b in zip(model.plan.subtasks, self.subs)
                                                             if k == SUB_CALLER)):
            n = (len(buf) - 1) // 2
            rho, grad, hess_v = st.evaluate(q[sq], v[s])
            buf[0] = rho
            buf[1:n + 1] = grad
            buf[n + 1:] = hess_v
        if model.plan.field == FIELD_CALLER:
            phi, dphi = model.assist(self.state.xi_d[:model.tele.m].copy())
            self.phi[0][:] = phi
            self.phi[1][:] = dphi

    def step_into(self, t: float, q: Any, v: Any, out: np.ndarray) -> np.ndarray:
        """The torque and every signal of one step into ``out`` (``OUTPUT``); returns the
        torque, ``out[:nv]``."""
        if not self.ready:
            raise RedteleopError("call reset(q0, v0, t0) before step()")
        model = self.model
        nv, nq = model.tele.nv, model.tele.nq
        # `is` on the dtype: float64 arrays share numpy's one dtype instance; `carray`:
        # C-contiguous, aligned and writable, the one argument type the compiled step has
        if not (type(q) is np.ndarray and q.dtype is _F64 and q.shape == (nq,) and q.flags.carray
                and type(v) is np.ndarray and v.dtype is _F64 and v.shape == (nv,) and v.flags.carray):
            q, v = model.tele.check_state(q, v, "step: ")
            q, v = np.array(q, dtype=np.float64, order="C"), np.array(v, dtype=np.float64, order="C")
        if not (type(out) is np.ndarray and out.dtype is _F64 and out.shape == (model.output_size,)
                and out.flags.carray):
            raise ShapeError(f"step_into: out must be a writable contiguous float64 vector of "
                             f"{model.output_size} values")
        t = float(t)
        pd, pm = self.pin_data, model.tele.model
        pin.computeCoriolisMatrix(pm, pd, q, v)
        if not model.one_call:
            pin.crba(pm, pd, q)
            pin.computeGeneralizedGravity(pm, pd, q)
        if model.python_inputs:
            self._python_inputs(q, v)
        # Pinocchio took q (nq values) above; the law takes the joint angles, q itself for
        # arms without continuous joints
        theta = q if model.angles_into is None else model.angles_into(q, self.theta)
        status = model.law(t, theta, v, model.flags, out, self.args)
        if status == BAD_INPUT:
            model.tele.check_state(q, v, "step: ")  # raises NonFiniteError naming the index
            raise NonFiniteError(f"t = {t:.4f} s: non-finite state")
        self.out = out
        if status:
            if status == SINGULAR:
                sigma, delta = float(out[model.i_sigma]), model.tele.delta
                raise SingularityError(f"t = {t:.4f} s: sigma_min(J_f) = {sigma:.3g} is below delta = "
                                       f"{delta:.3g} (Remark 2{model.tele.guard_text()})", sigma, delta)
            if status == ROTATION:
                raise SingularityError(f"t = {t:.4f} s: end-effector rotated {out[model.i_angle]:.3f} rad from "
                                       "home, the pose coordinate is singular at pi")
            raise NonFiniteError(f"t = {t:.4f} s: the control law produced a non-finite torque")
        return out[:nv]


_PINOCCHIO_CHECKED: set[int] = set()


def _check_pinocchio(model: LawModel) -> None:
    """Once per process and backend: the Data views the kernel reads are live (refreshed in
    place by the compute calls), and M(q), g(q) as the compiled step forms them equal crba
    and computeGeneralizedGravity, checked against Pinocchio's own on a fresh Data of each
    arm. A Pinocchio build that fills its Data otherwise is one clear error."""
    key = int(model.one_call)
    if key in _PINOCCHIO_CHECKED:
        return
    tele = model.tele
    data = model.create_data()
    q, v = tele.q_home, np.linspace(0.1, 0.3, tele.nv)
    pin.computeCoriolisMatrix(tele.model, data.pin_data, q, v)
    C, J, dJ, Ag = data.inputs[:4]
    for i, (arm, blk, sq, s) in enumerate(zip(tele.arms, model.arm_blocks, tele.q_slices, tele.slices)):
        ref = arm.create_data()
        pin.computeCoriolisMatrix(arm.model, ref, q[sq], v[s])
        J6 = pin.getFrameJacobian(arm.model, ref, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        b = ARM.views(blk, arm.n)
        R_joint, p_joint = data.inputs[4 + 3 * i], data.inputs[5 + 3 * i]
        p = R_joint @ b.p_frame + p_joint
        mine, mine_dot = np.empty((6, arm.n), order="F"), np.empty((6, arm.n), order="F")
        shift_jacobians_into(mine, mine_dot, J[:, s], dJ[:, s], b.support, p, v[s])
        if not np.allclose(mine, J6, atol=1e-12):
            raise RedteleopError("this Pinocchio build does not expose its Data as live numpy views; "
                                 "the controller needs them (pinocchio >= 3 with eigenpy >= 3)")
        M_ref = pin.crba(arm.model, ref, q[sq])
        g_ref = pin.computeGeneralizedGravity(arm.model, ref, q[sq])
        if not model.one_call:  # the numpy step reads data.M and data.g after crba and gravity
            pin.crba(tele.model, data.pin_data, q)
            pin.computeGeneralizedGravity(tele.model, data.pin_data, q)
            if not (np.allclose(data.pin_data.M[s, s], M_ref, atol=1e-12)
                    and np.allclose(data.pin_data.g[s], g_ref, atol=1e-12)):
                raise RedteleopError("this Pinocchio build does not expose its Data as live numpy views; "
                                     "the controller needs them (pinocchio >= 3 with eigenpy >= 3)")
            continue
        M_mine, g_mine = np.empty((arm.n, arm.n)), np.empty(arm.n)
        joint_space_into(M_mine, g_mine, J[:, s], Ag[:, s], b.ancestor, b.armature, tele.model.gravity.linear)
        scale = 1.0 + np.abs(M_ref).max() + np.abs(g_ref).max()
        if not (np.abs(M_mine - M_ref).max() <= 1e-9 * scale and np.abs(g_mine - g_ref).max() <= 1e-9 * scale):
            raise RedteleopError(f"arm {arm.name!r}: M(q), g(q) from computeCoriolisMatrix's data (data.Ag) "
                                 "differ from crba and computeGeneralizedGravity; this Pinocchio build "
                                 "fills its Data otherwise (redteleop.law.dynamics)")
    _PINOCCHIO_CHECKED.add(key)


def _angles_into(tele: Teleoperator) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """(q, out) -> out: both arms' joint angles (nv) from their configuration q (nq)."""
    parts = tuple((a.joints, sq, s) for a, sq, s in zip(tele.arms, tele.q_slices, tele.slices))

    def angles_into(q: np.ndarray, out: np.ndarray) -> np.ndarray:
        for joints, sq, s in parts:
            joints.angles_into(q[sq], out[s])
        return out
    return angles_into


def default_subtasks(tele: Teleoperator, subtask: Any) -> tuple[Any, Any]:
    """The pair (master, slave) of sub-tasks of a ``subtask`` argument: None (joint-limit
    avoidance on both arms), a pair, or a callable ``arm -> SubTask``."""
    if subtask is None:
        subtask = JointLimits
    if callable(subtask) and not isinstance(subtask, (tuple, list)):
        subtask = tuple(subtask(arm) for arm in tele.arms)
    if len(subtask) != 2:
        raise RedteleopError("subtask: expected one sub-task per arm (master, slave)")
    for st, arm in zip(subtask, tele.arms):
        if not hasattr(st, "evaluate"):
            raise RedteleopError(f"subtask for {arm.name}: {st!r} has no evaluate(q, v)")
    return tuple(subtask)  # type: ignore[return-value]
