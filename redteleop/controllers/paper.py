"""The paper's controller: ``RedundantTeleopController`` and its ``Gains``.

The controller sees only (t, q, v) and its own state; it has no way to reach the user or
environment forces (those live in ``redteleop.plants.euler.Plant``). ``step`` computes the
torque (30) from them and advances the state (every integral of the paper) by dt.

Tuning notes:
- e_T converges at the fixed rate 1/s set by (44), (45), whatever the gains (pitfall 5):
  the gains set how fast the observers converge, not the tracking rate.
- Explicit integration of the observer integrals needs (K + 1) dt < 2 (pitfall 4);
  :func:`check_gains` refuses gains and dt that violate it, and the same for K_N and the
  target system (B_T, C_T).
- The sgn terms chatter in discrete time (pitfall 3). ``sign_epsilon = 0`` is the paper's
  exact sgn; ``sign_epsilon > 0`` replaces it with tanh(e / eps).
- The sub-task enters through a C2 ramp of length ``subtask_ramp`` (pitfall 2).
"""

from __future__ import annotations

import hashlib
import inspect
import marshal
import numbers
import warnings
from dataclasses import asdict, dataclass, fields
from typing import NamedTuple, Sequence

import numpy as np
import pinocchio as pin

from .._checks import as_array
from .._jit import HAVE_NUMBA, compile_law, numba_disabled
from ..fields import VelocityField
from ..errors import FastPathWarning, GainError, NonFiniteError, RedteleopError, ShapeError, SingularityError
from ..law import kernel as _kernel
from ..law.coordinates import ROTATION_ANGLE_LIMIT, frame_jacobians
from ..law.dynamics import ancestors, joint_space_into
from ..law.kernel import (ARM, BAD_INPUT, CONSTANTS, FIELD_CALLER, FIELD_KERNEL, FIELD_NONE, FLAGS, GAINS, INPUTS,
                          INTERNAL_OUTPUTS, OUTPUT, ROTATION, SINGULAR, STATE, SUB_CALLER, SUB_KERNEL, SUB_NONE,
                          TELEOP, WORK)
from ..model import Teleoperator
from ..subtasks import JointLimits, NoSubTask
from .safety import SafetyLimits


#: Default sgn gains (beta_3, beta_4) of the task-space observer (64) per kind of row of
#: s_T (``Gains.beta3 = beta4 = None``). The tuning rule is in :class:`Gains`.
TASK_OBSERVER_DEFAULTS = {"position": (4.5, 0.5), "orientation": (15.0, 0.5)}


def task_rows(m: int) -> tuple[str, ...]:
    """The kind of each of the 2m rows of s_T = [e_1 rows; e_2 rows] (46)-(48): "position"
    for the end-effector position coordinates, "orientation" for the pose task's log3
    coordinates (m = 6: [p; w] in each half)."""
    if m == 3:
        half = ("position",) * 3
    elif m == 6:
        half = ("position",) * 3 + ("orientation",) * 3
    else:
        raise GainError(f"task dimension m must be 3 (position) or 6 (pose), got {m}")
    return half + half


@dataclass
class Gains:
    """Gains of (37), (52), (64), (75), (77), (83). Defaults work on two Pandas at
    dt = 1e-3 (and smaller), in both tasks.

    ``B_T``, ``C_T``, ``beta3`` and ``beta4`` take a scalar (every row) or 2m values, one
    per row of s_T = [e_1; e_2]. ``beta3 = beta4 = None`` (default) is the task default,
    per kind of row (:data:`TASK_OBSERVER_DEFAULTS`, :func:`task_rows`).

    Tuning rule for the sgn gains (Theorems 1 and 2, a RISE condition per component):
    beta1 > sup|F_dot_j| + sup|F_ddot_j| for every joint j of F (37), (41), and
    beta3_i > sup|d/dt F_bar_T,i| + sup|d2/dt2 F_bar_T,i| for every row i of
    F_bar_T = S J M^-1 F (64), (70). F_bar_T's rows are the task accelerations the hidden
    forces cause: m/s^2 on the position rows, rad/s^2 on the orientation rows, where a few
    N m on the light wrist give tens of rad/s^2. The defaults are 1.5x the largest bounds
    measured on the shipped scenarios in both tasks (joints 5.7, position rows 2.9,
    orientation rows 9.7: ``python benchmarks/gains_study.py --shipped``); beta3 = 2 on
    the orientation rows stalled their coordination at ~1e-2 rad. Larger sgn gains are
    not free: the chatter of the sgn terms grows with (beta_1 + beta_2) dt.
    ``redteleop.sim.conditions.condition_report`` checks a run against these bounds and
    ``redteleop.tune`` proposes gains from them; beta_2, beta_4 add to the sgn gain the
    law applies (beta_1 + beta_2, beta_3 + beta_4)."""

    Ks: float = 50.0        # (37) proportional-integral gain
    beta1: float = 9.0      # (37) sgn gain, Theorem 1: beta1 > bound on |F_dot| + |F_ddot| (per joint)
    beta2: float = 0.5      # (37)
    K_T: float = 50.0       # (64)
    beta3: float | Sequence[float] | None = None   # (64), Theorem 2: beta3 > bound on the task-force rates
    beta4: float | Sequence[float] | None = None   # (64)
    B_T: float | Sequence[float] = 8.0    # (52) target damping, 1/s (scalar or 2m diagonal)
    C_T: float | Sequence[float] = 16.0   # (52) target stiffness, 1/s^2
    K_N: float = 10.0       # (75) null-space gain, 1/s
    K_g: float = 1.0        # (83) sub-task gain; 0 switches the sub-task off
    k: tuple[float, float] = (1.0, 1.0)   # (77) k_1, k_2
    sign_epsilon: float = 0.0     # 0: exact sgn (the paper); > 0: tanh(e / eps)
    subtask_ramp: float = 1.0     # s, C2 ramp-in of g (pitfall 2); 0 = none
    observers: bool = True        # False: ablation with F_hat = F_T_hat = 0
    jphi_term: bool = True        # False: ablation without -J_phi (g - theta_f) in (75)

    def __post_init__(self) -> None:
        # types here (a gain given as "8" or True is a mistake, numpy scalars are numbers);
        # ranges, which depend on dt and m, in check_gains
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("bool",):
                if not isinstance(value, (bool, np.bool_)):
                    raise GainError(f"gain {f.name} must be True or False, got {value!r}")
                setattr(self, f.name, bool(value))
            elif f.name in ("beta3", "beta4") and value is None:
                continue  # the task default per kind of row (TASK_OBSERVER_DEFAULTS)
            elif f.name in ("B_T", "C_T", "k", "beta3", "beta4"):
                items = [value] if _real(value) and f.name != "k" else value
                if isinstance(value, (str, bytes)) or not (isinstance(items, (list, tuple, np.ndarray))
                                                           and all(_real(x) for x in np.ravel(items))):
                    what = "two numbers (k_1, k_2)" if f.name == "k" else "a number or a list of numbers"
                    raise GainError(f"gain {f.name} must be {what}, got {value!r}")
            elif not _real(value):
                raise GainError(f"gain {f.name} must be a number, got {value!r}")
            elif not isinstance(value, (int, float)):  # a numpy scalar: the plain float
                setattr(self, f.name, float(value))

    def to_dict(self) -> dict:
        d = asdict(self)
        for key in ("B_T", "C_T", "k", "beta3", "beta4"):
            if d[key] is not None:
                d[key] = np.asarray(d[key], dtype=float).tolist()
        return d

    @classmethod
    def from_dict(cls, data: dict) -> "Gains":
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise GainError(f"unknown gain(s) {unknown}; known: {sorted(names)}")
        kwargs = dict(data)
        if "k" in kwargs:
            kwargs["k"] = tuple(kwargs["k"])
        return cls(**kwargs)

    def diagonal(self, key: str, m: int) -> np.ndarray:
        """The 2m per-row values of ``key`` (B_T, C_T, beta3, beta4) in a task of dimension m."""
        value = getattr(self, key)
        if value is None and key in ("beta3", "beta4"):
            i = ("beta3", "beta4").index(key)
            return np.array([TASK_OBSERVER_DEFAULTS[kind][i] for kind in task_rows(m)])
        try:
            value = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as err:
            raise GainError(f"gain {key} must be a positive number or {2 * m} positive numbers, "
                            f"got {value!r}") from err
        if value.ndim == 0:
            return np.full(2 * m, float(value))
        if value.shape != (2 * m,):
            raise GainError(f"{key}: expected a scalar or {2 * m} diagonal entries, got shape {value.shape}")
        return value.copy()

    def vector(self, m: int, gamma: float) -> np.ndarray:
        """The flat gains vector of ``redteleop.law.kernel.control_step``, laid out by
        ``redteleop.law.kernel.GAINS`` (each entry given by name)."""
        on = 1.0 if self.observers else 0.0
        k = np.asarray(self.k, dtype=float)
        if k.shape != (2,):
            raise GainError(f"k: expected (k_1, k_2), got {self.k!r}")
        beta_T = self.diagonal("beta3", m) + self.diagonal("beta4", m)
        return GAINS.pack(m, Kf1=on * (self.Ks + 1.0), beta_f=on * (self.beta1 + self.beta2),
                          KT1=on * (self.K_T + 1.0), beta_T=on * beta_T,
                          K_N=self.K_N, K_g=self.K_g, k1=k[0], k2=k[1], sign_epsilon=self.sign_epsilon,
                          gamma=float(gamma), subtask_ramp=self.subtask_ramp,
                          jphi_on=1.0 if self.jphi_term else 0.0,
                          B_T=self.diagonal("B_T", m), C_T=self.diagonal("C_T", m))


def _real(value) -> bool:
    """A real number (numpy scalars included), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_gains(gains: Gains, dt: float, m: int) -> None:
    """Refuse gains that are not positive, and gains that explicit Euler at dt cannot hold."""
    try:
        dt = float(dt)
    except (TypeError, ValueError) as err:
        raise GainError(f"dt must be a positive number of seconds, got {dt!r}") from err
    if not np.isfinite(dt) or dt <= 0.0:
        raise GainError(f"dt must be a positive number of seconds, got {dt!r}")
    for name in ("Ks", "beta1", "beta2", "K_T", "K_N"):
        value = getattr(gains, name)
        if not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
            raise GainError(f"gain {name} must be a positive number, got {value!r}")
    for name in ("K_g", "sign_epsilon", "subtask_ramp"):
        value = getattr(gains, name)
        if not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
            raise GainError(f"gain {name} must be a number >= 0, got {value!r}")
    for name in ("B_T", "C_T", "beta3", "beta4"):
        diag = gains.diagonal(name, m)
        if not np.all(np.isfinite(diag)) or np.any(diag <= 0):
            what = "diagonal of a positive definite matrix" if name[0] in "BC" else "one per row of s_T"
            raise GainError(f"gain {name} must be positive ({what}), got {diag.tolist()}")
    k = np.asarray(gains.k, dtype=float)
    if k.shape != (2,) or np.any(~np.isfinite(k)) or np.any(k <= 0):
        raise GainError(f"gain k must be two positive numbers (k_1, k_2), got {gains.k!r}")
    # Discrete-time stability of the explicitly integrated parts (pitfall 4).
    for name, rate in (("Ks", gains.Ks + 1.0), ("K_T", gains.K_T + 1.0), ("K_N", gains.K_N)):
        if rate * dt >= 2.0:
            plus = " + 1" if name != "K_N" else ""
            bound = 2.0 / dt - (1.0 if plus else 0.0)
            raise GainError(f"explicit integration is unstable: ({name}{plus}) * dt = "
                            f"{rate * dt:.3g} >= 2 (dt = {dt:g}); lower {name} below {bound:.4g} or dt")
    B = gains.diagonal("B_T", m)
    C = gains.diagonal("C_T", m)
    for b, c in zip(B, C):
        lam = np.roots([1.0, b, c])
        worst = float(np.max(np.abs(1.0 + dt * lam)))
        if worst >= 1.0:
            raise GainError(f"explicit integration of the target system is unstable at dt = {dt:g} "
                            f"with B_T = {b:g}, C_T = {c:g} (|1 + dt lambda| = {worst:.4f} >= 1)")


class ControllerState:
    """The controller's integrals, named views into one flat vector (``.vector``), laid
    out by ``redteleop.law.kernel.STATE`` (a scalar entry such as t0 is a 1-value view)."""

    def __init__(self, n1: int, n2: int, m: int):
        self.sizes = (n1, n2, m)
        self._vector = STATE.zeros(n1, n2, m)
        self._slices = {name: where if isinstance(where, slice) else slice(where, where + 1)
                        for name, where in STATE.slices(n1, n2, m).items()}

    def __getattr__(self, name):
        slices = self.__dict__.get("_slices", {})
        if name in slices:
            return self.vector[slices[name]]
        raise AttributeError(name)

    @property
    def vector(self) -> np.ndarray:
        """The flat state (fixed memory: assign into it, ``vector[:] = ...``)."""
        return self._vector

    def names(self) -> list[str]:
        return list(self._slices)

    def copy(self) -> "ControllerState":
        new = ControllerState(*self.sizes)
        new.vector[:] = self.vector
        return new


#: The signals a step gives (``last``, the log): every output but the torque and the
#: kernel's bookkeeping.
SIGNALS = tuple(name for name in OUTPUT.names if name != "tau" and name not in INTERNAL_OUTPUTS)
#: Every output the log records, the torque included.
LOGGED = ("tau", *SIGNALS)

_WARNED: set[str] = set()


def _warn_once(message: str) -> None:
    if message not in _WARNED:
        _WARNED.add(message)
        warnings.warn(message, FastPathWarning, stacklevel=3)


def kernel_function(obj, evaluation: str):
    """(jit_terms, params) when ``obj`` runs inside the compiled kernel, else (None, why).

    A class supplies ``jit_terms`` (a jitable function: sub-task ``(q, v, params) -> (rho,
    grad, hess_v)``, field ``(xi_1, params) -> (phi, dphi)``) and ``jit_params()`` (a 1-D
    float vector). A subclass keeps the fast path unless it overrides ``evaluation``
    (``evaluate`` / ``__call__``) below the class that defines ``jit_terms``: then the
    kernel function no longer says what the class computes, and the step falls back."""
    cls = type(obj)
    if getattr(cls, "jit_terms", None) is None:
        return None, f"{cls.__name__} has no jit_terms"
    jit_owner = next(k for k in cls.__mro__ if "jit_terms" in vars(k))
    eval_owner = next((k for k in cls.__mro__ if evaluation in vars(k)), None)
    if eval_owner is not None and not issubclass(jit_owner, eval_owner):
        return None, (f"{cls.__name__} overrides {evaluation} (in {eval_owner.__name__}) but not jit_terms "
                      f"(defined in {jit_owner.__name__})")
    params = np.ascontiguousarray(obj.jit_params(), dtype=np.float64)
    if params.ndim != 1 or not np.all(np.isfinite(params)):
        raise RedteleopError(f"{cls.__name__}.jit_params() must give a finite 1-D vector, got shape {params.shape}")
    return cls.jit_terms, params


class KernelPlan(NamedTuple):
    """Where the sub-tasks and the field of a controller are evaluated."""

    subtasks: tuple[int, int]        # SUB_KERNEL, SUB_CALLER or SUB_NONE per arm
    field: int                       # FIELD_NONE, FIELD_KERNEL or FIELD_CALLER
    functions: tuple                 # the kernel functions (sub-task 1, 2, field; None: not in the kernel)
    params: tuple                    # their parameter vectors (empty when not in the kernel)
    reasons: tuple[str, ...]         # why a part is evaluated by Python (empty: all in the kernel)


def kernel_plan(subtasks, assist, m: int) -> KernelPlan:
    """In the kernel, each sub-task and the field with a kernel function (:func:`kernel_function`);
    ``NoSubTask`` as rho = 0; anything else by Python, with the reason."""
    kinds, fns, params, why = [], [], [], []
    for st, who in zip(subtasks, ("master", "slave")):
        if isinstance(st, NoSubTask) and type(st).evaluate is NoSubTask.evaluate:
            fn, p, kind = None, np.zeros(0), SUB_NONE
        else:
            fn, p = kernel_function(st, "evaluate")
            kind = SUB_CALLER if fn is None else SUB_KERNEL
            if fn is None:
                why.append(f"the {who}'s sub-task: {p}")
                p = np.zeros(0)
        kinds.append(kind)
        fns.append(fn)
        params.append(p)
    field_fn, field_params, field = None, np.zeros(0), FIELD_NONE
    if assist is not None:
        field_fn, fp = kernel_function(assist, "__call__")
        if field_fn is not None and getattr(assist, "m", m) != m:
            field_fn, fp = None, f"{type(assist).__name__} is for m = {assist.m}, the task has m = {m}"
        if field_fn is None:
            field = FIELD_CALLER
            why.append(f"the velocity field: {fp}")
        else:
            field, field_params = FIELD_KERNEL, fp
    return KernelPlan(tuple(kinds), field, (*fns, field_fn), (*params, field_params), tuple(why))


#: The default of ``RedundantTeleopController(limits=...)``: the robot files' effort limits.
DEFAULT_LIMITS = SafetyLimits()


class RedundantTeleopController:
    """The controller of the paper on a :class:`~redteleop.model.Teleoperator`.

    ``subtask``: None (joint-limit avoidance on both arms), a pair of
    :class:`~redteleop.subtasks.SubTask` (master, slave), or a callable ``arm -> SubTask``.
    ``assist``: None (gamma = 0) or a velocity field (gamma = 1), e.g.
    :class:`~redteleop.fields.CircleField`.
    ``backend``: "auto" (numba when installed), "numba" or "numpy": the same law either way.

    Teleoperation beyond the paper (``redteleop.law.feedback``; all of them leave the
    paper's torques bit for bit at their defaults while no limit is reached):
    ``reflection`` k_f >= 0 feeds the slave's estimated environment force back to the
    operator through the master's target system (52'); ``motion_scale`` k_p > 0 makes the
    slave's displacement k_p times the master's (position rows); ``limits`` a
    :class:`SafetyLimits` (default: the effort limits) or None (no limit);
    ``clutch_ramp`` (s) the C3 ramp of the coupling when :meth:`clutch` engages it.
    """

    def __init__(self, tele: Teleoperator, dt: float, gains: Gains | None = None,
                 subtask=None, assist: VelocityField | None = None, backend: str = "auto", *,
                 reflection: float = 0.0, motion_scale: float = 1.0,
                 limits: SafetyLimits | None = DEFAULT_LIMITS, clutch_ramp: float = 1.0):
        self.tele = tele
        self.dt = float(dt) if isinstance(dt, (int, float)) else dt
        self.gains = Gains() if gains is None else gains
        if not isinstance(self.gains, Gains):
            raise GainError(f"gains must be a redteleop.Gains, got {type(self.gains).__name__}")
        check_gains(self.gains, self.dt, tele.m)
        self.dt = float(self.dt)
        if subtask is None:
            subtask = JointLimits
        if callable(subtask) and not isinstance(subtask, (tuple, list)):
            subtask = tuple(subtask(arm) for arm in tele.arms)
        if len(subtask) != 2:
            raise RedteleopError("subtask: expected one sub-task per arm (master, slave)")
        for st, arm in zip(subtask, tele.arms):
            if not hasattr(st, "evaluate"):
                raise RedteleopError(f"subtask for {arm.name}: {st!r} has no evaluate(q, v)")
        self.subtasks = tuple(subtask)
        if assist is not None and not callable(assist):
            raise RedteleopError("assist must be a velocity field: a callable xi_1 -> (phi, dphi)")
        self.assist = assist
        self.gamma = 0.0 if assist is None else 1.0
        for name, value, low in (("reflection", reflection, 0.0), ("motion_scale", motion_scale, None),
                                 ("clutch_ramp", clutch_ramp, 0.0)):
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not np.isfinite(value) \
                    or (value < low if low is not None else value <= 0):
                need = f">= {low:g}" if low is not None else "> 0"
                raise RedteleopError(f"{name} must be a finite number {need}, got {value!r}")
        if limits is not None and not isinstance(limits, SafetyLimits):
            raise RedteleopError(f"limits must be a redteleop.SafetyLimits or None, got {type(limits).__name__}")
        self.reflection = float(reflection)
        self.motion_scale = float(motion_scale)
        self.limits = limits
        self.clutch_ramp = float(clutch_ramp)
        self._gains_vec = self.gains.vector(tele.m, self.gamma)
        if backend not in ("auto", "numba", "numpy"):
            raise RedteleopError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        if backend == "numba" and not HAVE_NUMBA:
            raise RedteleopError("backend='numba' needs numba (pip install 'redteleop[fast]')")
        if backend == "numba" and numba_disabled():
            _warn_once("REDTELEOP_NUMBA=0 disables numba: backend='numba' runs the numpy path")
        self._backend_arg = backend
        use_numba = HAVE_NUMBA and backend != "numpy" and not numba_disabled()
        self.backend = "numba" if use_numba else "numpy"
        self._state = ControllerState(tele.n[0], tele.n[1], tele.m)
        self._flat = None  # the last step's output vector (tau, then the signals)
        self._last: dict | None = {}
        self._ready = False
        m = tele.m
        n1, n2 = tele.n
        self._N = n1 + n2

        plan = kernel_plan(self.subtasks, self.assist, m)
        self._assist_mode = plan.field
        self._hooks = plan.functions
        self.fast_path_reasons = plan.reasons
        if use_numba and plan.reasons:
            _warn_once("redteleop: the compiled step calls Python for " + "; ".join(plan.reasons)
                       + " (ctrl.fast_path is False; give the class a jit_terms function to keep it compiled)")

        # One Data of the combined model: one call of each Pinocchio algorithm does both arms.
        self._data = data = tele.model.createData()
        blocks, rots, subs = [], [], []
        for arm, jid, home in zip(tele.arms, tele.joint_ids, tele.home_placements):
            model = arm.model
            frame = model.frames[arm.frame_id]
            support = np.zeros(arm.n)  # the columns getFrameJacobian keeps
            for j in model.supports[frame.parentJoint]:
                if j > 0:
                    support[model.joints[j].idx_v:model.joints[j].idx_v + model.joints[j].nv] = 1.0
            blocks.append(ARM.pack(arm.n, R_frame=frame.placement.rotation, p_frame=frame.placement.translation,
                                   p_home=home.translation, R_home=home.rotation, support=support,
                                   ancestor=ancestors(model), armature=model.armature))
            oMi = data.oMi[jid]
            subs.append(np.zeros(2 * arm.n + 1))
            rots.append((oMi.rotation, oMi.translation))
        lengths = tuple(len(p) for p in plan.params)
        resolved = limits.resolve(tele) if limits is not None else SafetyLimits(None, task_force=None).resolve(tele)
        kp = np.ones(m)
        kp[:3] = self.motion_scale  # position rows; orientation rows are not scaled
        teleop = TELEOP.pack(n1, n2, m, k_f=self.reflection, tau_max=resolved.tau_max, f_max=resolved.task_force,
                             clutch_target=1.0, clutch_ramp=self.clutch_ramp, kp=kp, f_e_given=0.0,
                             f_e_in=np.zeros(m))
        self._consts = CONSTANTS.pack(n1, n2, m, *lengths, dt=self.dt, delta=tele.delta,
                                      angle_limit=ROTATION_ANGLE_LIMIT, gravity=tele.model.gravity.linear,
                                      gains=self._gains_vec, teleop=teleop,
                                      arm1=blocks[0], arm2=blocks[1], subtask1=plan.params[0],
                                      subtask2=plan.params[1], field=plan.params[2])
        # the teleoperation block of the constants, as views (clutch() writes its target)
        self._teleop = TELEOP.views(self._consts[CONSTANTS.slices(n1, n2, m, *lengths)["teleop"]], n1, n2, m)
        at = CONSTANTS.slices(n1, n2, m, *lengths)["teleop"].start
        where = TELEOP.slices(n1, n2, m)
        self._clutch_at = at + where["clutch_target"]
        self._f_e_given_at = at + where["f_e_given"]
        self._f_e_in = self._consts[at + where["f_e_in"].start:at + where["f_e_in"].stop]
        self._flags = FLAGS.pack(pose=int(tele.task == "pose"), n1=n1, n2=n2, p1=lengths[0], p2=lengths[1],
                                 pf=lengths[2], subtask1=plan.subtasks[0], subtask2=plan.subtasks[1],
                                 field=plan.field)
        # the sub-tasks evaluated in Python, their slice and buffer
        self._subs = tuple((st, s, buf) for kind, st, s, buf in zip(plan.subtasks, self.subtasks, tele.slices, subs)
                           if kind == SUB_CALLER)
        self._phi = (np.zeros(m), np.zeros((m, m)))
        self._work = WORK.zeros(n1, n2, m)  # every intermediate of a step (the kernel allocates nothing)
        self._out_size = OUTPUT.size(n1, n2, m)
        where = OUTPUT.slices(n1, n2, m)
        self._layout = tuple((name, where[name]) for name in SIGNALS)
        self._outputs = {name: where[name] for name in LOGGED}
        self._i_sigma = where["sigma_min"]
        self._i_angle = where["angle"]
        self._pin = (pin.computeCoriolisMatrix, pin.crba, pin.computeGeneralizedGravity, tele.model, data)
        # The compiled step forms M(q) and g(q) itself from computeCoriolisMatrix's data
        # (redteleop.law.dynamics); the numpy backend keeps Pinocchio's crba and gravity,
        # so that its torques stay the released law's bit for bit.
        self._one_call = use_numba
        # whether a step evaluates a sub-task or the field in Python (set below)
        self._python_inputs = True
        # Everything the kernel reads in place, by name (INPUTS), checked once: eigenpy
        # maps the Data's own memory, so the compute calls refresh these views in place.
        inputs = INPUTS.check({"C": data.C, "J": data.J, "dJ": data.dJ, "Ag": data.Ag,
                               "R_joint1": rots[0][0], "p_joint1": rots[0][1], "sub1": subs[0],
                               "R_joint2": rots[1][0], "p_joint2": rots[1][1], "sub2": subs[1],
                               "phi": self._phi[0], "dphi": self._phi[1], "work": self._work,
                               "state": self.state.vector, "consts": self._consts}, n1, n2, m, *lengths)
        M, g = data.M, data.g
        C, J, dJ, Ag = inputs[:4]
        per_arm = tuple((M[s, s], C[s, s], g[s], J[:, s], dJ[:, s], *rots[i], subs[i])
                        for i, s in enumerate(tele.slices))
        # The views must be live (refreshed by the compute calls): check them once against
        # Pinocchio's own frame Jacobians on a fresh Data of each arm.
        q, v = tele.q_home, np.linspace(0.1, 0.3, tele.nv)
        self._inputs(q, v)
        for arm, vw, blk, s in zip(tele.arms, per_arm, blocks, tele.slices):
            ref = arm.create_data()
            pin.computeCoriolisMatrix(arm.model, ref, q[s], v[s])
            J6 = pin.getFrameJacobian(arm.model, ref, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
            b = ARM.views(blk, arm.n)
            mine = frame_jacobians(vw[5], vw[6], b.R_frame, b.p_frame, vw[3], vw[4], b.support, v[s])[2]
            M_ref = pin.crba(arm.model, ref, q[s])
            if not (np.allclose(mine, J6, atol=1e-12) and (self._one_call or np.allclose(vw[0], M_ref, atol=1e-12))):
                raise RedteleopError("this Pinocchio build does not expose its Data as live numpy views; "
                                     "the controller needs them (pinocchio >= 3 with eigenpy >= 3)")
            if self._one_call:  # M(q), g(q) as the compiled step forms them
                M_mine, g_mine = np.empty((arm.n, arm.n)), np.empty(arm.n)
                joint_space_into(M_mine, g_mine, J[:, s], Ag[:, s], b.ancestor, b.armature,
                                 tele.model.gravity.linear)
                g_ref = pin.computeGeneralizedGravity(arm.model, ref, q[s])
                scale = 1.0 + np.abs(M_ref).max() + np.abs(g_ref).max()
                if not (np.abs(M_mine - M_ref).max() <= 1e-9 * scale and np.abs(g_mine - g_ref).max() <= 1e-9 * scale):
                    raise RedteleopError(f"arm {arm.name!r}: M(q), g(q) from computeCoriolisMatrix's data (data.Ag) "
                                         "differ from crba and computeGeneralizedGravity; this Pinocchio build "
                                         "fills its Data otherwise (redteleop.law.dynamics)")
        self._python_inputs = bool(self._subs) or self._assist_mode == FIELD_CALLER
        kernel, kernel_at = _kernel.specialise(*self._hooks, sizes=(n1, n2, m) if use_numba else None)
        if use_numba:  # the compiled kernel reads the inputs in place, at these addresses
            self._law = _compiled_law(self._hooks, (n1, n2, m), kernel_at)
            self._kargs = INPUTS.addresses(inputs)
            self._keep = inputs  # the memory those addresses point to
        else:
            self._law = _numpy_law(kernel)
            self._kargs = (self._consts, self.state.vector, self._work, *per_arm[0], *per_arm[1], *self._phi)

    @property
    def state(self) -> ControllerState:
        """The controller's integrals (write them in place, ``state.vector[:] = ...``: the
        compiled step reads this memory)."""
        return self._state

    @property
    def fast_path(self) -> bool:
        """Whether the whole step runs compiled: the numba backend, and every sub-task and
        the field evaluated in the kernel (``fast_path_reasons`` says what is not)."""
        return self.backend == "numba" and not self.fast_path_reasons

    @property
    def outputs(self) -> dict:
        """Where each logged output lies in the vector :meth:`step_into` fills: name ->
        slice (an int index for a scalar), from ``redteleop.law.kernel.OUTPUT``; the torque
        ("tau") and every signal of :data:`SIGNALS`."""
        return dict(self._outputs)

    # -- copies: a controller's kernel reads its own buffers at fixed addresses, so a
    # copy is rebuilt (new Data, new buffers, new addresses) and given the state.
    def _options(self) -> dict:
        return {"reflection": self.reflection, "motion_scale": self.motion_scale, "limits": self.limits,
                "clutch_ramp": self.clutch_ramp, "engaged": self.engaged}

    def __deepcopy__(self, memo):
        import copy

        args = copy.deepcopy((self.gains, self.subtasks, self.assist), memo)
        return _rebuild(self.tele, self.dt, *args, self._backend_arg, self.state.vector.copy(), self._ready,
                        copy.deepcopy(self._options(), memo))

    def __reduce__(self):
        return (_rebuild, (self.tele, self.dt, self.gains, self.subtasks, self.assist, self._backend_arg,
                           self.state.vector.copy(), self._ready, self._options()))

    def __copy__(self):
        raise RedteleopError("a shallow copy of a RedundantTeleopController would share its buffers and state; "
                             "use copy.deepcopy(ctrl)")

    # ------------------------------------------------------------------------------
    def reset(self, q0, v0=None, t0: float = 0.0, xi_d0=None) -> None:
        """Initial conditions: theta_f_hat(t0) = theta_f(t0) (so theta_f_tilde(t0) = 0),
        xi_d(t0) = xi_d0 (default 0, the target system's rest point: the home poses;
        "current" starts xi_1 at the master's task coordinates and xi_2 at 0, so that
        e_1(t0) = 0 and the target system then relaxes toward its rest point),
        eta_d = 0, every integral 0, and s_T(t0) so that F_T_hat(t0) = 0 (64)."""
        tele = self.tele
        if v0 is None:
            v0 = np.zeros(tele.nv)
        q0, v0 = tele.check_state(q0, v0, "reset: ")
        outside = np.flatnonzero((q0 < tele.lower) | (q0 > tele.upper))
        if outside.size:
            j = int(outside[0])
            raise RedteleopError(f"reset: q0[{j}] = {q0[j]:.4f} is outside the joint limits "
                                 f"[{tele.lower[j]:.4f}, {tele.upper[j]:.4f}]")
        snap = tele.task_state(q0, v0)
        st = self.state
        st.vector[:] = 0.0
        st.theta_f_hat[:] = snap.theta_f
        if isinstance(xi_d0, str):
            if xi_d0 != "current":
                raise RedteleopError(f"reset: xi_d0 must be an array of {2 * tele.m} values or 'current', got {xi_d0!r}")
            st.xi_d[:] = 0.0
            st.xi_d[:tele.m] = snap.x[:tele.m]
        else:
            st.xi_d[:] = 0.0 if xi_d0 is None else as_array(xi_d0, (2 * tele.m,), "xi_d0")
        m = tele.m
        xi_dot = st.eta_d.copy()
        if self.assist is not None:
            phi, _ = self.assist(st.xi_d[:m])  # phi enters xi_dot through (51)
            xi_dot[:m] += phi
        # the slave's coordination target (redteleop.law.feedback.slave_reference_into): K_p x_m
        # engaged; released, the slave holds where it starts
        engaged = float(self._consts[self._clutch_at])
        st.clutch[:] = (engaged, engaged, float(t0))
        kp = self._teleop.kp
        if engaged:
            r, r_dot = kp * snap.x[:m], kp * snap.xdot[:m]
        else:
            st.hold[:] = snap.x[m:]
            st.anchor[:] = snap.x[:m]
            r, r_dot = st.hold.copy(), np.zeros(m)
        e = np.concatenate([st.xi_d[:m] - snap.x[:m], snap.x[m:] - r])
        e_dot = np.concatenate([xi_dot[:m] - snap.xdot[:m], snap.xdot[m:] - r_dot])
        st.s_T0[:] = e_dot + e
        st.t0[0] = float(t0)
        self._ready = True

    def _inputs(self, q: np.ndarray, v: np.ndarray) -> None:
        """Refresh the kernel's inputs at (q, v): the Pinocchio calls the law needs, on the
        combined model, so each does both arms (computeCoriolisMatrix also fills the
        placements, the joint Jacobians and their time variation, and the composite
        inertias the compiled step forms M and g from; the numpy backend calls crba and
        computeGeneralizedGravity as well); the sub-tasks the kernel does not evaluate
        itself, and a velocity field it does not evaluate itself."""
        coriolis, crba, gravity, model, data = self._pin
        coriolis(model, data, q, v)
        if not self._one_call:
            crba(model, data, q)
            gravity(model, data, q)
        for st, s, buf in self._subs:
            n = (len(buf) - 1) // 2
            rho, grad, hess_v = st.evaluate(q[s], v[s])
            buf[0] = rho
            buf[1:n + 1] = grad
            buf[n + 1:] = hess_v
        if self._assist_mode == 2:
            phi, dphi = self.assist(self.state.xi_d[:self.tele.m].copy())
            self._phi[0][:] = phi
            self._phi[1][:] = dphi

    def step(self, t: float, q, v) -> np.ndarray:
        """Torque (30) at (t, q, v); advances the controller's state by dt."""
        # a fresh output vector every step: a kept signals() dict stays valid
        return self.step_into(t, q, v, np.empty(self._out_size))

    def step_into(self, t: float, q, v, out: np.ndarray) -> np.ndarray:
        """:meth:`step` writing the torque and every signal of the step into ``out`` (a
        float64 vector of :attr:`output_size` values, e.g. the log's row in ``simulate``),
        which :meth:`signals` then reads; returns the torque, ``out[:nv]``."""
        if not self._ready:
            raise RedteleopError("call reset(q0, v0, t0) before step()")
        nv = self._N
        # `is` on the dtype: float64 arrays share numpy's one dtype instance; `carray`:
        # C-contiguous, aligned and writable, the one argument type the compiled step has
        # (anything else takes the slow, general path below)
        if not (type(q) is np.ndarray and q.dtype is _F64 and q.shape == (nv,) and q.flags.carray
                and type(v) is np.ndarray and v.dtype is _F64 and v.shape == (nv,) and v.flags.carray):
            q, v = self.tele.check_state(q, v, "step: ")
            q, v = np.array(q, dtype=np.float64, order="C"), np.array(v, dtype=np.float64, order="C")
        if not (type(out) is np.ndarray and out.dtype is _F64 and out.shape == (self._out_size,)
                and out.flags.carray):
            if not (isinstance(out, np.ndarray) and out.dtype == np.float64 and out.shape == (self._out_size,)
                    and out.flags.carray):
                raise ShapeError(f"step_into: out must be a writable contiguous float64 vector of "
                                 f"{self._out_size} values")
        t = float(t)
        if self._python_inputs:
            self._inputs(q, v)
        else:  # the Pinocchio calls alone (_inputs without its Python parts), inline
            coriolis, crba, gravity, model, data = self._pin
            coriolis(model, data, q, v)
            if not self._one_call:
                crba(model, data, q)
                gravity(model, data, q)
        status = self._law(t, q, v, self._flags, out, self._kargs)
        if status == BAD_INPUT:
            self.tele.check_state(q, v, "step: ")  # raises NonFiniteError naming the index
            raise NonFiniteError(f"t = {t:.4f} s: non-finite state")
        self._flat = out
        self._last = None  # `last` is built from out when first read
        if status:
            if status == SINGULAR:
                sigma, delta = float(out[self._i_sigma]), self.tele.delta
                raise SingularityError(f"t = {t:.4f} s: sigma_min(J_f) = {sigma:.3g} is below delta = "
                                       f"{delta:.3g} (Remark 2)", sigma, delta)
            if status == ROTATION:
                raise SingularityError(f"t = {t:.4f} s: end-effector rotated {out[self._i_angle]:.3f} rad from "
                                       "home, the pose coordinate is singular at pi")
            raise NonFiniteError(f"t = {t:.4f} s: the control law produced a non-finite torque")
        return out[:nv]

    @property
    def output_size(self) -> int:
        """Length of the vector :meth:`step_into` fills: the torque, then the signals
        (``redteleop.law.kernel.output_size``)."""
        return self._out_size

    def clutch(self, engaged: bool) -> None:
        """Engage or release the clutch from the next step on. Released, the slave holds
        its pose while the master follows the operator alone; engaged again, the coupling
        resumes from the current offset (absorbed, no torque step): the slave then follows
        the master's displacement since re-engagement times k_p. The coupling moves along
        a C3 ramp of ``clutch_ramp`` s when engaging, of a fifth of it when releasing (the
        slave comes to rest and holds where it stops)."""
        if not isinstance(engaged, (bool, np.bool_)):
            raise RedteleopError(f"clutch(engaged): expected True or False, got {engaged!r}")
        self._consts[self._clutch_at] = 1.0 if engaged else 0.0

    def reflect_force(self, f_e=None) -> None:
        """The environment force (m values, N at the slave's tool point) that reflection
        feeds back from the next step on, instead of this controller's own estimate; None:
        the own estimate again. A master site across a network reflects the slave site's
        estimate, received over the channel (``redteleop.network.TwoSites``)."""
        if f_e is None:
            self._consts[self._f_e_given_at] = 0.0
            return
        self._f_e_in[:] = as_array(f_e, self._f_e_in.shape, "reflect_force: f_e")
        self._consts[self._f_e_given_at] = 1.0

    @property
    def engaged(self) -> bool:
        """Whether the clutch is (or is being) engaged."""
        return bool(self._consts[self._clutch_at])

    @property
    def last(self) -> dict:
        """The signals of the last step (SIGNALS), as arrays of their own."""
        if self._last is None:
            self._last = {name: self._flat[where] for name, where in self._layout}
        return self._last

    @last.setter
    def last(self, value: dict) -> None:
        self._last = value

    def signals(self) -> dict:
        """The paper's signals of the last step (for the log)."""
        return self.last


def _rebuild(tele, dt, gains, subtasks, assist, backend, state, ready, options=None):
    options = dict(options or {})
    engaged = options.pop("engaged", True)
    ctrl = RedundantTeleopController(tele, dt, gains=gains, subtask=subtasks, assist=assist, backend=backend,
                                     **options)
    ctrl.clutch(engaged)
    ctrl.state.vector[:] = state
    ctrl._ready = ready
    return ctrl


_F64 = np.dtype(np.float64)


def _numpy_law(kernel):
    """The numpy step with the compiled step's call signature (t, q, v, flags, out, args)."""
    def law(t, q, v, flags, out, args):
        return kernel(t, q, v, args[0], flags, args[1], out, *args[2:])
    return law


_COMPILED: dict = {}


def _source_digest(fn) -> bytes:
    """What identifies a user's kernel function in the cache key: its name and the whole
    source file it is defined in (so helpers it calls from the same file are covered),
    or its bytecode when there is no file."""
    fn = getattr(fn, "py_func", fn)  # a numba dispatcher: its Python function
    digest = hashlib.sha256(f"{fn.__module__}.{fn.__qualname__}".encode())
    try:
        with open(inspect.getsourcefile(fn), "rb") as fh:
            digest.update(fh.read())
    except (OSError, TypeError):
        digest.update(marshal.dumps(fn.__code__))
    return digest.digest()


def _compiled_law(hooks, sizes, kernel_at):
    """The step kernel for these kernel functions (sub-task, sub-task, field; None: the
    shipped ones) and sizes (n1, n2, m), compiled by numba with the law inlined, once per
    process and cached on disk in a folder keyed by the law's sources, the user functions'
    sources and the sizes. Compiled now, for the one signature step_into calls it with."""
    # keyed by the functions the kernel runs: None is the shipped function (specialise)
    key = (_kernel.subtask_into(hooks[0]), _kernel.subtask_into(hooks[1]), _kernel.field_into(hooks[2]),
           tuple(sizes))
    if key not in _COMPILED:
        extra = b"".join(_source_digest(f) for f in hooks if f is not None
                         and f not in (_kernel.joint_limit_jit, _kernel.circle_jit))
        extra += repr(tuple(sizes)).encode()
        _COMPILED[key] = compile_law(kernel_at, extra=extra, signature=_kernel_signature(), inline=True)
    return _COMPILED[key]


def _kernel_signature():
    """step_kernel_at's argument types as step_into passes them: t, then q, v, flags, out,
    addresses as writable contiguous vectors."""
    from numba import types

    f64, i64 = types.float64[::1], types.int64[::1]
    return (types.float64, f64, f64, i64, f64, i64)
