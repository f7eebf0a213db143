"""A person at the master, in real time: the real-time loop (:class:`RealtimeRunner`), the
person's hand as a force model (:class:`VirtualCoupling`, ``redteleop.forces.coupling``),
input devices (:mod:`redteleop.realtime.inputs`), the status line, the live view, and
sessions that replay as scenarios (``redteleop.sim.session``). ``redteleop teleop`` is the
command line (:mod:`redteleop.realtime.cli`).

The names below are imported when first used, so the command line's parser, which reads
``redteleop.realtime.cli``, does not load the loop, the plants or the law.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: Public name -> (module, attribute).
_LAZY: dict[str, tuple[str, str]] = {
    "VirtualCoupling": ("redteleop.forces.coupling", "VirtualCoupling"),
    "HOLD": ("redteleop.realtime.runner", "HOLD"),
    "MAX_OVERRUNS": ("redteleop.realtime.runner", "MAX_OVERRUNS"),
    "STALL": ("redteleop.realtime.runner", "STALL"),
    "RealtimeRunner": ("redteleop.realtime.runner", "RealtimeRunner"),
    "Stop": ("redteleop.realtime.runner", "Stop"),
    "Session": ("redteleop.sim.session", "Session"),
    "SessionSchedule": ("redteleop.sim.session", "SessionSchedule"),
    "recorded_scenario": ("redteleop.sim.session", "recorded_scenario"),
    "live_setup": ("redteleop.realtime.session", "live_setup"),
    "StatusLine": ("redteleop.realtime.status", "StatusLine"),
}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'redteleop.realtime' has no attribute {name!r}")
    module, attr = _LAZY[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


if TYPE_CHECKING:  # what a type checker and an IDE see
    from ..forces.coupling import VirtualCoupling as VirtualCoupling
    from ..sim.session import Session as Session, SessionSchedule as SessionSchedule
    from ..sim.session import recorded_scenario as recorded_scenario
    from .runner import HOLD as HOLD, MAX_OVERRUNS as MAX_OVERRUNS, STALL as STALL
    from .runner import RealtimeRunner as RealtimeRunner, Stop as Stop
    from .session import live_setup as live_setup
    from .status import StatusLine as StatusLine

__all__ = ["HOLD", "MAX_OVERRUNS", "STALL", "RealtimeRunner", "Session", "SessionSchedule", "StatusLine", "Stop",
           "VirtualCoupling", "live_setup", "recorded_scenario"]
