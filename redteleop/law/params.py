"""The law's parameters, each declared once (``redteleop.params``): the gains of the
paper's law (:class:`Gains`), the teleoperation block beyond the paper (:class:`Teleop`:
force reflection, motion scaling, the clutch's ramp) and the safety limits
(:class:`SafetyLimits`). The kernel's gains vector (``redteleop.law.layouts.GAINS``), the
scenario schema, ``--set``, the log's metadata and the copies of a controller are all
derived from these fields.

Tuning notes (the paper's law in discrete time):
- e_T converges at the fixed rate 1/s set by (44), (45), whatever the gains: the gains set
  how fast the observers converge, not the tracking rate.
- Explicit integration of the observer integrals needs (K + 1) dt < 2; :meth:`Gains.check`
  refuses gains and dt that violate it, and the same for K_N and the target system.
- The sgn terms chatter in discrete time when (37), (64) are integrated explicitly
  (``observer = "paper"``, the law as written; ``sign_epsilon > 0`` replaces its sgn with
  tanh(e / eps)). The default ``observer = "implicit"`` integrates the same law by
  backward Euler, the sgn solved at the sample: no chatter, same theorems
  (``redteleop.law.observers``).
- The sub-task enters through a C2 ramp of length ``subtask_ramp``: at t0 theta_f = 0 but
  g != 0, and K_N P g would kick the wrist.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import GainError, RedteleopError
from ..params import Declared, param

#: The discretisations of the observers (37), (64) ``Gains.observer`` chooses from
#: (``redteleop.law.observers``); light here: the scenario schema reads them.
OBSERVERS = ("paper", "implicit")

#: Default sgn gains (beta_3, beta_4) of the task-space observer (64) per kind of row of
#: s_T (``Gains.beta3 = beta4 = None``). The tuning rule is in :class:`Gains`.
TASK_OBSERVER_DEFAULTS = {"position": (4.5, 0.5), "orientation": (15.0, 0.5)}


def task_rows(m: int) -> tuple[str, ...]:
    """The kind of each of the 2m rows of s_T = [e_1 rows; e_2 rows] (46)-(48): "position"
    for the end-effector position coordinates, "orientation" for the pose task's log3
    coordinates (m = 6: [p; w] in each half)."""
    half: tuple[str, ...]
    if m == 3:
        half = ("position",) * 3
    elif m == 6:
        half = ("position",) * 3 + ("orientation",) * 3
    else:
        raise GainError(f"task dimension m must be 3 (position) or 6 (pose), got {m}")
    return half + half


#: The gains a row of s_T takes per value: a scalar for every row, or 2m values.
PER_ROW = ("beta3", "beta4", "B_T", "C_T")


@dataclass(frozen=True)
class Gains(Declared):
    """Gains of (37), (52), (64), (75), (77), (83). Defaults work on two Pandas at
    dt = 1e-3 (and smaller), in both tasks.

    ``B_T``, ``C_T``, ``beta3`` and ``beta4`` take a scalar (every row) or 2m values, one
    per row of s_T = [e_1; e_2]. ``beta3 = beta4 = None`` (default) is the task default,
    per kind of row (:data:`TASK_OBSERVER_DEFAULTS`, :func:`task_rows`).

    Tuning rule for the sgn gains (Theorems 1 and 2, a RISE condition per component):
    beta1 > sup|F_dot_j| + sup|F_ddot_j| for every joint j of F (37), (41), and
    beta3_i > sup|d/dt F_T_bar,i| + sup|d2/dt2 F_T_bar,i| for every row i of
    F_T_bar = S J M^-1 F (64), (70). F_T_bar's rows are the task accelerations the hidden
    forces cause: m/s^2 on the position rows, rad/s^2 on the orientation rows, where a few
    N m on the light wrist give tens of rad/s^2. The defaults are 1.5x the largest bounds
    measured on the shipped scenarios in both tasks (joints 5.7, position rows 2.9,
    orientation rows 9.7: ``python benchmarks/gains_study.py --shipped``); beta3 = 2 on
    the orientation rows stalled their coordination at ~1e-2 rad. Larger sgn gains are
    not free with the explicit sgn (``observer = "paper"``): its chatter grows with
    (beta_1 + beta_2) dt. ``redteleop.analysis.conditions.condition_report`` checks a run
    against these bounds and ``redteleop.tune`` proposes gains from them; beta_2, beta_4
    add to the sgn gain the law applies (beta_1 + beta_2, beta_3 + beta_4).

    ``observer``: how (37) and (64) are integrated in discrete time
    (``redteleop.law.observers``). "implicit" (default): backward Euler with the sgn
    solved at the sample (Acary and Brogliato's implicit sliding mode); the estimates do
    not chatter, a constant force is estimated exactly after finitely many steps. "paper":
    explicit Euler, the law as written, bit for bit (with ``sign_epsilon``'s tanh
    option). Both are the same continuous-time law: Theorems 1 and 2 and their conditions
    are the same. It is a compile-time choice: the model compiles one kernel per observer
    (a run-time branch on it, even never taken, slowed the compiled step)."""

    error: ClassVar[type[RedteleopError]] = GainError
    label: ClassVar[str] = "gain {name}"

    Ks: float = param(50.0, kind="pos", toml="gains.Ks", slot="gains.Ks",
                      doc="(37) proportional-integral gain of the joint-space observer")
    beta1: float = param(9.0, kind="pos", toml="gains.beta1", slot="gains.beta1",
                         doc="(37) sgn gain; Theorem 1: beta1 > sup|F_dot| + sup|F_ddot| per joint")
    beta2: float = param(0.5, kind="pos", toml="gains.beta2", slot="gains.beta2", doc="(37) second sgn gain")
    K_T: float = param(50.0, kind="pos", toml="gains.K_T", slot="gains.K_T",
                       doc="(64) proportional-integral gain of the task-space observer")
    beta3: float | tuple[float, ...] | None = param(
        None, kind="pos_or_vec", optional=True, toml="gains.beta3", slot="gains.beta3",
        doc="(64) sgn gain per row of s_T; Theorem 2: beta3 > the task-force rates' bound (None: task default)")
    beta4: float | tuple[float, ...] | None = param(
        None, kind="pos_or_vec", optional=True, toml="gains.beta4", slot="gains.beta4",
        doc="(64) second sgn gain per row of s_T (None: task default)")
    B_T: float | tuple[float, ...] = param(8.0, kind="pos_or_vec", unit="1/s", toml="gains.B_T",
                                           slot="gains.B_T", doc="(52) target damping (scalar or 2m diagonal)")
    C_T: float | tuple[float, ...] = param(16.0, kind="pos_or_vec", unit="1/s^2", toml="gains.C_T",
                                           slot="gains.C_T", doc="(52) target stiffness (scalar or 2m diagonal)")
    K_N: float = param(10.0, kind="pos", unit="1/s", toml="gains.K_N", slot="gains.K_N", doc="(75) null-space gain")
    K_g: float = param(1.0, kind="nonneg", toml="gains.K_g", slot="gains.K_g",
                       doc="(83) sub-task gain; 0 switches the sub-task off")
    k: tuple[float, float] = param((1.0, 1.0), kind="pos_pair", toml="gains.k", slot="gains.k",
                                   doc="(77) activation gains k_1, k_2")
    sign_epsilon: float = param(0.0, kind="nonneg", toml="gains.sign_epsilon", slot="gains.sign_epsilon",
                                doc="observer 'paper': 0 the exact sgn, > 0 tanh(e / eps) in (37), (64)")
    subtask_ramp: float = param(1.0, kind="nonneg", unit="s", toml="gains.subtask_ramp", slot="gains.subtask_ramp",
                                doc="C2 ramp-in of the sub-task control g; 0 = none")
    observers: bool = param(True, kind="bool", toml="gains.observers", slot="gains.observers",
                            doc="False: ablation with F_hat = F_T_hat = 0")
    jphi_term: bool = param(True, kind="bool", toml="gains.jphi_term", slot="gains.jphi_term",
                            doc="False: ablation without -J_phi (g - theta_f) in (75)")
    observer: str = param("implicit", kind="choice", choices=OBSERVERS, compiled=True, toml="gains.observer",
                          doc="(37), (64) in discrete time: 'implicit' (backward Euler) or 'paper' (explicit, "
                              "the law as written); picks the compiled kernel")

    def diagonal(self, key: str, m: int) -> np.ndarray:
        """The 2m per-row values of ``key`` (B_T, C_T, beta3, beta4) in a task of dimension m."""
        value = getattr(self, key)
        if value is None and key in ("beta3", "beta4"):
            i = ("beta3", "beta4").index(key)
            return np.array([TASK_OBSERVER_DEFAULTS[kind][i] for kind in task_rows(m)])
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            return np.full(2 * m, float(arr))
        if arr.shape != (2 * m,):
            raise GainError(f"{key}: expected a scalar or {2 * m} diagonal entries, got shape {arr.shape}")
        return arr.copy()

    def check(self, dt: float, m: int) -> None:
        """Refuse per-row gains of the wrong length for task dimension m, and gains that
        explicit Euler at dt cannot hold."""
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0.0:
            raise GainError(f"dt must be a positive number of seconds, got {dt!r}")
        for key in PER_ROW:
            self.diagonal(key, m)
        if self.observer != "paper" and self.sign_epsilon > 0.0:
            raise GainError(f"gain sign_epsilon = {self.sign_epsilon:g} smooths the explicit sgn of "
                            f"observer='paper'; observer={self.observer!r} solves the sgn at each sample and has "
                            "none to smooth (set observer='paper' or sign_epsilon=0)")
        # discrete-time stability of the explicitly integrated parts: |1 + dt lambda| < 1
        for name, rate in (("Ks", self.Ks + 1.0), ("K_T", self.K_T + 1.0), ("K_N", self.K_N)):
            if rate * dt >= 2.0:
                plus = " + 1" if name != "K_N" else ""
                bound = 2.0 / dt - (1.0 if plus else 0.0)
                raise GainError(f"explicit integration is unstable: ({name}{plus}) * dt = "
                                f"{rate * dt:.3g} >= 2 (dt = {dt:g}); lower {name} below {bound:.4g} or dt")
        for b, c in zip(self.diagonal("B_T", m), self.diagonal("C_T", m)):
            lam = np.roots([1.0, b, c])
            worst = float(np.max(np.abs(1.0 + dt * lam)))
            if worst >= 1.0:
                raise GainError(f"explicit integration of the target system is unstable at dt = {dt:g} "
                                f"with B_T = {b:g}, C_T = {c:g} (|1 + dt lambda| = {worst:.4f} >= 1)")

    def kernel_value(self, name: str, m: int) -> object:
        """Per-row gains as their 2m diagonal (the task default resolved), bools as 1.0 / 0.0."""
        return self.diagonal(name, m) if name in PER_ROW else super().kernel_value(name, m)


def check_gains(gains: Gains, dt: float, m: int) -> None:
    """:meth:`Gains.check`: refuse gains that explicit Euler at dt cannot hold."""
    if not isinstance(gains, Gains):
        raise GainError(f"gains must be a redteleop.Gains, got {type(gains).__name__}")
    gains.check(dt, m)


@dataclass(frozen=True)
class Teleop(Declared):
    """Teleoperation beyond the paper (``redteleop.law.feedback``); each is the identity at
    its default, so the paper's torques are reproduced bit for bit: ``reflection`` k_f >= 0
    feeds the slave's estimated environment force back to the operator through the master's
    target system (52'); ``motion_scale`` k_p > 0 makes the slave's displacement k_p times
    the master's (position rows); ``clutch_ramp`` the C3 ramp of the coupling when the
    clutch engages (a fifth of it when it releases)."""

    reflection: float = param(0.0, kind="nonneg", toml="teleop.reflection", slot="commands.reflection",
                              doc="k_f: the operator feels k_f x the estimated contact force (52')")
    motion_scale: float = param(1.0, kind="pos", toml="teleop.motion_scale", slot="commands.motion_scale",
                                shape="m", doc="k_p: slave displacement = k_p x the master's (position rows)")
    clutch_ramp: float = param(1.0, kind="nonneg", unit="s", toml="clutch.ramp", slot="constants.clutch_ramp",
                               doc="length of the coupling's C3 ramp when the clutch engages")

    def kernel_value(self, name: str, m: int) -> object:
        """``motion_scale`` as K_p's diagonal: k_p on the position rows, 1 on the
        orientation rows (which are not scaled)."""
        if name != "motion_scale":
            return super().kernel_value(name, m)
        kp = np.ones(m)
        kp[:3] = self.motion_scale
        return kp


@dataclass(frozen=True)
class SafetyLimits(Declared):
    """``torque``: "effort" (the robot files' effort limits), positive limits per joint of
    both arms (N m), or None (no torque limit: the paper's law as written).
    ``torque_scale`` multiplies it (e.g. 0.8 for a margin). ``task_force``: a limit (N) on
    the slave's estimated environment force at its tool point, "effort" (the largest force
    the slave can exert in every direction at its home pose without any joint passing its
    effort limit once gravity is held, min_j (tau_max_j - |g_j|) / |J_j|: 42.6 N for the
    Panda), or None. While a limit is reached, the integrals of the task observer (64)
    that would grow its estimate are frozen (anti-windup), and the joint observer (37)
    integrates the torque actually applied. ``redteleop.controllers.safety.resolve_limits``
    turns them into the kernel's numbers for a teleoperator."""

    label: ClassVar[str] = "SafetyLimits: {name}"

    torque: str | tuple[float, ...] | None = param(
        "effort", kind="torque_limit", optional=True, unit="N m", toml="safety.torque", slot="constants.tau_max",
        toml_kind=("effort", "none"), doc="'effort', per-joint limits or None")
    torque_scale: float = param(1.0, kind="pos", toml="safety.torque_scale", slot="constants.tau_max",
                                doc="multiplies the torque limit")
    task_force: float | str | None = param("effort", kind="force_limit", optional=True, unit="N",
                                           toml="safety.task_force", slot="constants.f_max",
                                           doc="limit on the estimated contact force at the slave's tool")

    @classmethod
    def none(cls) -> "SafetyLimits":
        """No limit at all (the paper's law as written)."""
        return cls(torque=None, task_force=None)

    def __repr__(self) -> str:
        return f"SafetyLimits(torque={self.torque!r}, torque_scale={self.torque_scale}, task_force={self.task_force})"
