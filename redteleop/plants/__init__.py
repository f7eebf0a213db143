"""Plants: what the controller drives. A plant owns the hidden operator and environment
forces; the controller gets (t, q, v) and nothing else.

A plant is any object with the two methods of :class:`PlantLike`; ``simulate(...,
plant=...)`` drives it. The shipped one, :class:`Plant`, is semi-implicit Euler on
``pinocchio.aba`` for both arms at once.
"""

import importlib
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from .objects import ContactObject

if TYPE_CHECKING:
    from .euler import STATE_EXCEEDED, STEP_OK, TORQUE_EXCEEDED, Plant, semi_implicit_euler


@runtime_checkable
class PlantLike(Protocol):
    """What ``simulate`` needs of a plant."""

    def force_into(self, t: float, q: np.ndarray, v: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The hidden forces F = [F_H; F_E] (joint space, both arms) at (t, q, v), written
        into ``out`` (the log's row) and returned. A plant whose environment force comes
        out of its own step (contact) may add it to ``out`` in :meth:`advance`."""

    def advance(self, q, v, tau, F, dt: float, v_max, tau_max, q_next, v_next) -> int:
        """Advance (q, v) by dt under the torque tau and F into (q_next, v_next): STEP_OK;
        TORQUE_EXCEEDED, a torque is non-finite or above ``tau_max`` (nothing integrated);
        STATE_EXCEEDED, the new state is non-finite or a joint speed is above ``v_max``."""


#: Loaded when first asked for: Pinocchio (the Euler plant) and MuJoCo (optional) are slow
#: to import, and ``objects`` is what the scenario validation needs.
_LAZY = {"MujocoPlant": "mujoco", "Plant": "euler", "semi_implicit_euler": "euler", "STEP_OK": "euler",
         "STATE_EXCEEDED": "euler", "TORQUE_EXCEEDED": "euler"}


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["STATE_EXCEEDED", "STEP_OK", "TORQUE_EXCEEDED", "ContactObject", "Plant", "PlantLike",
           "semi_implicit_euler"]  # and, lazily, MujocoPlant
