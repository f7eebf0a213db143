"""The paper's controller: :class:`RedundantTeleopController`, a thin facade over a
:class:`~redteleop.controllers.law_model.LawModel` and its
:class:`~redteleop.controllers.law_model.LawData`.

The controller sees only (t, q, v) and its own state; it has no way to reach the user or
environment forces (those live in the plant). ``step`` computes the torque (30) from them
and advances the state (every integral of the paper) by dt. Its parameters are declared
once in ``redteleop.law.params`` (re-exported here: :class:`Gains`, :class:`Teleop`,
:class:`SafetyLimits`); tuning notes are there.
"""

from __future__ import annotations

import copy as _copy
from typing import Any

import numpy as np

from ..errors import RedteleopError
from ..law.layouts import COMMANDS
from ..law.params import TASK_OBSERVER_DEFAULTS, Gains, SafetyLimits, Teleop, check_gains, task_rows
from ..model import Teleoperator
from .law_model import LOGGED, SIGNALS, ControllerState, KernelPlan, LawData, LawModel, default_subtasks, kernel_plan
from .protocol import OutputSpec

__all__ = ["DEFAULT_LIMITS", "LOGGED", "SIGNALS", "TASK_OBSERVER_DEFAULTS", "ControllerState", "Gains", "KernelPlan",
           "RedundantTeleopController", "SafetyLimits", "Teleop", "check_gains", "kernel_plan", "task_rows"]

#: The default of ``RedundantTeleopController(limits=...)``: the robot files' effort limits.
DEFAULT_LIMITS = SafetyLimits()


class RedundantTeleopController:
    """The controller of the paper on a :class:`~redteleop.model.Teleoperator`.

    ``subtask``: None (joint-limit avoidance on both arms), a pair of sub-tasks (master,
    slave), or a callable ``arm -> SubTask``. ``assist``: None (gamma = 0) or a velocity
    field (gamma = 1), e.g. :class:`~redteleop.fields.CircleField`. ``backend``: "auto"
    (numba when installed), "numba" or "numpy": the same law either way.

    Beyond the paper (``redteleop.law.feedback``; the paper's torques bit for bit at the
    defaults while no limit is reached): ``reflection`` k_f, ``motion_scale`` k_p and
    ``clutch_ramp`` (or all three as ``teleop=Teleop(...)``), ``limits`` a
    :class:`SafetyLimits` (default: the effort limits) or None. ``xi_d0``: the target
    system's start at reset (None: its rest point; "current"; or 2m values).
    """

    def __init__(self, tele: Teleoperator, dt: float, gains: Gains | None = None, subtask: Any = None,
                 assist: Any = None, backend: str = "auto", *, reflection: float | None = None,
                 motion_scale: float | None = None, limits: SafetyLimits | None = DEFAULT_LIMITS,
                 clutch_ramp: float | None = None, teleop: Teleop | None = None, xi_d0: Any = None) -> None:
        options = {k: v for k, v in (("reflection", reflection), ("motion_scale", motion_scale),
                                     ("clutch_ramp", clutch_ramp)) if v is not None}
        if teleop is not None and options:
            raise RedteleopError(f"give either teleop= or {sorted(options)}, not both")
        teleop = Teleop(**options) if teleop is None else teleop
        model = LawModel(tele, dt, Gains() if gains is None else gains, teleop, limits,
                         default_subtasks(tele, subtask), assist, backend, xi_d0)
        self._bind(model, model.create_data())

    def _bind(self, model: LawModel, data: LawData) -> None:
        self.model, self.data = model, data
        self._last: dict[str, np.ndarray] | None = None
        self._clutch_at = COMMANDS.slices(*model.sizes)["clutch_target"]

    @classmethod
    def from_model(cls, model: LawModel, data: LawData | None = None) -> "RedundantTeleopController":
        """The controller of a model, on a new data (or on ``data``)."""
        self = cls.__new__(cls)
        self._bind(model, model.create_data() if data is None else data)
        return self

    # -- what it is (the model's) --------------------------------------------------------
    tele = property(lambda self: self.model.tele)
    dt = property(lambda self: self.model.dt)
    gains = property(lambda self: self.model.gains)
    teleop = property(lambda self: self.model.teleop)
    limits = property(lambda self: self.model.limits)
    subtasks = property(lambda self: self.model.subtasks)
    assist = property(lambda self: self.model.assist)
    backend = property(lambda self: self.model.backend)
    reflection = property(lambda self: self.data.command("reflection"))      # live: the commanded k_f
    motion_scale = property(lambda self: self.data.command("motion_scale"))  # live: the commanded k_p
    clutch_ramp = property(lambda self: self.model.teleop.clutch_ramp)
    gamma = property(lambda self: 0.0 if self.model.assist is None else 1.0)
    fast_path_reasons = property(lambda self: self.model.fast_path_reasons)
    output_size = property(lambda self: self.model.output_size)

    @property
    def fast_path(self) -> bool:
        """Whether the whole step runs compiled: the numba backend, and every sub-task and
        the field evaluated in the kernel (``fast_path_reasons`` says what is not)."""
        return self.model.backend == "numba" and not self.model.fast_path_reasons

    @property
    def outputs(self) -> dict[str, slice | int]:
        """Where each logged output lies in the vector :meth:`step_into` fills: name ->
        slice (an int index for a scalar); the torque ("tau") and every signal of SIGNALS."""
        return dict(self.model.outputs)

    @property
    def output_spec(self) -> OutputSpec:
        """What a step writes into a log row (``redteleop.controllers.protocol``)."""
        return OutputSpec(self.model.output_size, dict(self.model.outputs))

    def log_meta(self) -> dict[str, Any]:
        """What a log records of this controller: its class, backend and every parameter."""
        m = self.model
        safety = m.limits.to_dict() if m.limits is not None else None
        return {"controller": type(self).__name__, "backend": m.backend, "gains": m.gains.to_dict(),
                **m.teleop.to_dict(), "safety": safety,
                "params": {"gains": m.gains.to_dict(), "teleop": m.teleop.to_dict(), "safety": safety}}

    # -- what it does (the data's) -------------------------------------------------------
    @property
    def state(self) -> ControllerState:
        """The integrals (write them in place, ``state.vector[:] = ...``: the compiled step
        reads this memory)."""
        return self.data.state

    def reset(self, q0: Any, v0: Any = None, t0: float = 0.0, xi_d0: Any = None) -> None:
        """Initial conditions (``LawData.reset``)."""
        self.data.reset(q0, v0, t0, xi_d0)

    def step(self, t: float, q: Any, v: Any) -> np.ndarray:
        """Torque (30) at (t, q, v); advances the controller's state by dt."""
        # a fresh output vector every step: a kept signals() dict stays valid
        return self.step_into(t, q, v, np.empty(self.model.output_size))

    def step_into(self, t: float, q: Any, v: Any, out: np.ndarray) -> np.ndarray:
        """:meth:`step` writing the torque and every signal into ``out`` (a float64 vector of
        :attr:`output_size` values, e.g. a log row), which :meth:`signals` then reads;
        returns the torque, ``out[:nv]``."""
        self._last = None  # `last` is built from out when first read
        return self.data.step_into(t, q, v, out)

    def clutch(self, engaged: bool) -> None:
        """Engage or release the clutch from the next step on. Released, the slave holds where
        it stood at the release (its reference ends at its position there, and in contact it
        keeps the force it had) while the master follows the operator alone; engaged again,
        the coupling resumes from the current offset (no torque step): the slave follows the
        master's displacement since re-engagement times k_p. The coupling moves along a C3
        ramp of ``clutch_ramp`` s when engaging, a fifth of it when releasing
        (``redteleop.law.feedback``, "The clutch's release")."""
        if not isinstance(engaged, (bool, np.bool_)):
            raise RedteleopError(f"clutch(engaged): expected True or False, got {engaged!r}")
        self.data.commands[self._clutch_at] = 1.0 if engaged else 0.0

    @property
    def engaged(self) -> bool:
        """Whether the clutch is (or is being) engaged."""
        return bool(self.data.commands[self._clutch_at])

    def set_reflection(self, k_f: float) -> None:
        """Change the force reflection k_f (>= 0) live, from the next step on: k_f moves
        from its present value to the new one along the clutch's C3 ramp of ``clutch_ramp``
        s (0: at once), so the reflected force fades in or out without a torque step."""
        self.data.set_command("set_reflection(k_f)", reflection=k_f)

    def set_motion_scale(self, k_p: float) -> None:
        """Change the motion scale k_p (> 0) live, from the next step on: the slave's
        reference is re-anchored where the slave stands, as the clutch does, and K_p moves
        to the new value along the same ramp (no torque step); from then on the slave moves
        k_p times the master's displacement since the change."""
        self.data.set_command("set_motion_scale(k_p)", motion_scale=k_p)

    def reflect_force(self, f_e: Any = None) -> None:
        """The environment force (m values, N at the slave's tool point) that reflection feeds
        back from the next step on, instead of this controller's own estimate; None: the own
        estimate again (a master site reflects the slave site's, ``redteleop.network``)."""
        self.data.give("f_e_given", "f_e_in", f_e, "reflect_force: f_e")

    def add_torque(self, tau: Any = None) -> None:
        """A torque (2n values, N m) added to the law's torque (30) from the next step on,
        and known to the observer (32), which integrates u + tau: F_hat keeps estimating
        the external forces only, instead of taking this torque for one of them (and
        cancelling it). None: no torque added. The network's passivity controller applies
        its damping this way (``redteleop.network.compensation``)."""
        self.data.give("tau_given", "tau_in", tau, "add_torque: tau")

    @property
    def last(self) -> dict[str, np.ndarray]:
        """The signals of the last step (SIGNALS), as arrays of their own."""
        if self._last is None:
            out = self.data.out
            self._last = {} if out is None else {name: out[where] for name, where in self.model.signal_slices}
        return self._last

    def signals(self) -> dict[str, np.ndarray]:
        """The paper's signals of the last step (for the log)."""
        return self.last

    def variant(self, **changes: Any) -> "RedundantTeleopController":
        """A new controller like this one with ``changes``: any field of :class:`Gains` or
        :class:`Teleop` by name (e.g. ``reflection=1.0``, ``observers=False``), or ``limits``,
        ``subtask``, ``assist``, ``backend``, ``xi_d0``. The routing comes from the
        declarations, so a new parameter is a valid change as soon as it is declared."""
        m = self.model
        gains = {k: changes.pop(k) for k in list(changes) if k in Gains.specs()}
        teleop = {k: changes.pop(k) for k in list(changes) if k in Teleop.specs()}
        config = {"subtask": m.subtasks, "assist": m.assist, "backend": m.backend_arg, "limits": m.limits,
                  "xi_d0": m.xi_d0}
        unknown = sorted(set(changes) - set(config))
        if unknown:
            raise RedteleopError(f"variant: unknown parameter(s) {unknown}; known: the fields of Gains and Teleop "
                                 f"and {sorted(config)}")
        config.update(changes)
        return type(self)(m.tele, m.dt, m.gains.replace(**gains), teleop=m.teleop.replace(**teleop), **config)

    # -- copies: a second data of the same model -----------------------------------------
    def copy(self) -> "RedundantTeleopController":
        """An independent controller on the same model, with this one's state and commands."""
        return type(self).from_model(self.model, self.data.copy())

    def __deepcopy__(self, memo: dict[int, Any]) -> "RedundantTeleopController":
        m = self.model
        model = LawModel(m.tele, m.dt, m.gains, m.teleop, m.limits, _copy.deepcopy(m.subtasks, memo),
                         _copy.deepcopy(m.assist, memo), m.backend_arg, m.xi_d0)
        return type(self).from_model(model, _with_state(model.create_data(), self.data))

    def __reduce__(self) -> tuple[Any, ...]:
        m = self.model
        config = (m.tele, m.dt, m.gains, m.teleop, m.limits, m.subtasks, m.assist, m.backend_arg, m.xi_d0)
        return (_rebuild, (type(self), config, self.data.state_vector.copy(), self.data.commands.copy(),
                           self.data.ready))

    def __copy__(self) -> "RedundantTeleopController":
        raise RedteleopError("a shallow copy of a RedundantTeleopController would share its buffers and state; "
                             "use ctrl.copy() or copy.deepcopy(ctrl)")


def _with_state(new: LawData, old: LawData) -> LawData:
    new.state_vector[:] = old.state_vector
    new.commands[:] = old.commands
    new.ready = old.ready
    return new


def _rebuild(cls: type, config: tuple[Any, ...], state: np.ndarray, commands: np.ndarray,
             ready: bool) -> RedundantTeleopController:
    model = LawModel(*config)
    data = model.create_data()
    data.state_vector[:] = state
    data.commands[:] = commands
    data.ready = ready
    return cls.from_model(model, data)  # type: ignore[no-any-return, attr-defined]
