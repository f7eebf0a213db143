"""What :func:`redteleop.simulate` needs from a controller: ``reset`` and ``step``.

Any object with these two methods runs in the simulation; no base class is needed
(``typing.Protocol`` is structural). The paper's controller
(:class:`~redteleop.controllers.paper.RedundantTeleopController`), the baselines of
:mod:`redteleop.controllers.baselines` and a user's own class all satisfy it::

    class GravityOnly:
        def __init__(self, tele):
            self.tele = tele
            self.data = [arm.create_data() for arm in tele.arms]
        def reset(self, q0, v0=None, t0=0.0):
            pass
        def step(self, t, q, v):
            return np.concatenate([pin.computeGeneralizedGravity(a.model, d, q[s])
                                   for a, d, s in zip(self.tele.arms, self.data, self.tele.q_slices)])

    isinstance(GravityOnly(tele), redteleop.Controller)   # True
    log = redteleop.simulate(tele, GravityOnly(tele), tele.q_home, dt=1e-3, duration=1.0)

Optional extras:

- ``signals() -> dict[str, array]``: extra per-step arrays to log, read right after each
  ``step`` (fixed keys and shapes over a run). A ``Protocol`` cannot mark a method
  optional, so it is not part of :class:`Controller`; :class:`HasSignals` checks it.
  If the dict holds ``"x"`` it replaces the plant's task coordinates in the log, so it
  must follow the same convention (relative to each arm's home end-effector).
- ``dt``: the controller's own step; ``simulate`` refuses a different ``dt``.

``simulate`` itself runs one kind of object, a :class:`Ported` controller: one that writes
its torque and every signal into a row of the log (``step_into``), declares where each lies
(``output_spec``) and what the log records of it (``log_meta``). The paper's controller and
``TwoSites`` are ported; anything else is wrapped by ``redteleop.sim.ports.ported``.

The controller only ever receives (t, q, v): the operator and environment forces stay
inside the plant (the paper's forces are unmeasurable, (14)).
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..errors import RedteleopError


@runtime_checkable
class Controller(Protocol):
    """A torque controller of the 2n-DOF teleoperator (master then slave)."""

    def reset(self, q0: np.ndarray, v0: np.ndarray | None = None, t0: float = 0.0) -> None:
        """Initial state at t0 (called once by ``simulate`` before the first step)."""
        ...

    def step(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The joint torques (2n,) at (t, q, v); advances any internal state by one step."""
        ...


class OutputSpec(NamedTuple):
    """What one step of a ported controller writes into a log row: the row's length and,
    per logged key, where it lies (a slice, or an int index for a scalar); "tau" holds the
    torque (both arms)."""

    size: int
    fields: dict[str, slice | int]


@runtime_checkable
class Ported(Protocol):
    """A controller as ``simulate`` runs it (module docstring)."""

    dt: float

    @property
    def output_spec(self) -> OutputSpec: ...

    def reset(self, q0: np.ndarray, v0: np.ndarray | None = None, t0: float = 0.0) -> None: ...

    def step_into(self, t: float, q: np.ndarray, v: np.ndarray, out: np.ndarray) -> np.ndarray: ...

    def log_meta(self) -> dict[str, Any]: ...


@runtime_checkable
class HasSignals(Protocol):
    """The optional part: a controller that logs extra per-step arrays."""

    def signals(self) -> dict:
        """The arrays of the last step, by name."""
        ...


@runtime_checkable
class Clutched(Protocol):
    """A controller with a clutch: what the real-time loop's clutch press and safe stop, and
    a split teleoperator's master site, use."""

    @property
    def engaged(self) -> bool:
        """Whether the clutch is (or is being) engaged."""
        ...

    def clutch(self, engaged: bool) -> None:
        """Engage or release the clutch from the next step on."""
        ...


@runtime_checkable
class Reflecting(Protocol):
    """A controller that reflects a force to the master with a k_f (``reflection``) set live:
    what the real-time loop's reflection press uses."""

    @property
    def reflection(self) -> float:
        """The commanded k_f."""
        ...

    def set_reflection(self, k_f: float) -> None:
        """Change k_f live, from the next step on."""
        ...


@runtime_checkable
class ForceReflecting(Reflecting, Protocol):
    """A reflecting controller whose reflected force can be given from outside: a master
    site reflects the slave site's estimate."""

    def reflect_force(self, f_e: Any = None) -> None:
        """The environment force to reflect from the next step on (None: the own estimate)."""
        ...


@runtime_checkable
class MotionScaled(Protocol):
    """A controller whose motion scale k_p is set live."""

    @property
    def motion_scale(self) -> float:
        """The commanded k_p."""
        ...

    def set_motion_scale(self, k_p: float) -> None:
        """Change k_p live, from the next step on."""
        ...


@runtime_checkable
class TorqueAdding(Protocol):
    """A controller that adds a known torque to its own and tells its observer (the
    network's passivity controller damps through it)."""

    def add_torque(self, tau: Any = None) -> None:
        """The torque (2n values) added from the next step on; None: none."""
        ...


def reflects(controller: Any) -> bool:
    """Whether ``controller`` reflects a force given from outside now: it is
    :class:`ForceReflecting` and its k_f is above 0 (the one place this is decided)."""
    return isinstance(controller, ForceReflecting) and float(controller.reflection) > 0.0


def check_controller(obj: Any) -> Controller:
    """``obj`` if it has callable ``reset`` and ``step``, else a RedteleopError naming what
    is missing (``isinstance`` only checks that the attributes exist)."""
    missing = [name for name in ("reset", "step") if not callable(getattr(obj, name, None))]
    if missing:
        raise RedteleopError(f"{type(obj).__name__} is not a controller: it has no callable "
                             f"{' or '.join(missing)} (see redteleop.Controller)")
    signals = getattr(obj, "signals", None)
    if signals is not None and not callable(signals):
        raise RedteleopError(f"{type(obj).__name__}.signals must be a method returning a dict")
    return obj
