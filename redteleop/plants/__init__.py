"""Plants: what the controller drives. A plant owns the hidden operator and environment
forces; the controller gets (t, q, v) and nothing else.

A plant is any object with the two methods of :class:`PlantLike` (and, optionally, its
``reset`` and ``log_keys``); ``simulate(..., plant=...)`` and the real-time loop drive it
through :func:`port_plant`. The shipped one, :class:`Plant`, is semi-implicit Euler on
``pinocchio.aba`` for both arms at once.
"""

import importlib
from typing import TYPE_CHECKING

from .objects import ContactObject
from .protocol import PlantLike, PlantPort, port_plant

if TYPE_CHECKING:
    from .euler import STATE_EXCEEDED, STEP_OK, TORQUE_EXCEEDED, Plant, semi_implicit_euler


#: Loaded when first asked for: Pinocchio (the Euler plant) and MuJoCo (optional) are slow
#: to import, and ``objects`` is what the scenario validation needs.
_LAZY = {"MujocoPlant": "mujoco", "Plant": "euler", "semi_implicit_euler": "euler", "STEP_OK": "euler",
         "STATE_EXCEEDED": "euler", "TORQUE_EXCEEDED": "euler"}


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["STATE_EXCEEDED", "STEP_OK", "TORQUE_EXCEEDED", "ContactObject", "Plant", "PlantLike", "PlantPort",
           "port_plant", "semi_implicit_euler"]  # and, lazily, MujocoPlant
