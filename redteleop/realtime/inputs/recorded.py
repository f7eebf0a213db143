"""A recorded (or scripted) hand, played back as an input device in real time.

:class:`RecordedInput` plays a sequence of hand targets and commands sampled at ``dt``
through the same threaded handoff as a person's device: its thread publishes, ``rate``
times a second, the target of the sample the wall clock has reached (``TARGET`` mode)
and a press of the clutch, reflection or motion-scale button wherever the recorded
commands change. It is what ``benchmarks/realtime.py`` drives the loop with; the timing
of its presses follows the wall clock, so a live run driven by it is a new session
(an exact replay of a session is ``simulate`` on its recorded scenario,
``redteleop.sim.session``).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np

from ...errors import RedteleopError
from ...sim.session import Session
from .base import K_P_STEP, TARGET, InputBase


class RecordedInput(InputBase):
    """``targets``: K x 3 or K x 6 hand targets (offsets from the master's home tool
    pose), ``commands``: K x 3 (clutch engaged, k_f, k_p) or None, one row per ``dt`` s;
    ``rate``: publications per second; ``loop``: start over at the end (else hold the
    last target); ``clock``, ``sleep``: the wall clock (s, default ``time.perf_counter``) and
    the sleep of its thread (default ``time.sleep``), for a test on a fake clock."""

    name = "recorded"

    def __init__(self, targets: Any, commands: Any = None, dt: float = 1e-3, rate: float = 200.0,
                 loop: bool = False, clock: Callable[[], float] | None = None,
                 sleep: Callable[[float], None] | None = None) -> None:
        super().__init__()
        targets = np.asarray(targets, dtype=float)
        if targets.ndim != 2 or targets.shape[1] not in (3, 6) or not len(targets):
            raise RedteleopError(f"RecordedInput: targets must be K x 3 or K x 6, got shape {targets.shape}")
        self.targets = np.zeros((len(targets), 6))
        self.targets[:, :targets.shape[1]] = targets
        self.commands = None if commands is None else np.asarray(commands, dtype=float)
        if self.commands is not None and self.commands.shape != (len(targets), 3):
            raise RedteleopError(f"RecordedInput: commands must be {len(targets)} x 3, got {self.commands.shape}")
        self.dt, self.loop = float(dt), bool(loop)
        self.period = 1.0 / float(rate)
        self._clock = time.perf_counter if clock is None else clock
        self._sleep = time.sleep if sleep is None else sleep
        self._t_start = 0.0
        self._i = 0
        self._counts = {"clutch": 0, "reflection": 0, "faster": 0, "slower": 0}

    @classmethod
    def from_session(cls, path: Any, **kw: Any) -> "RecordedInput":
        """The hand targets and commands of a saved session."""
        s = Session.load(path)
        return cls(s.hand, s.command, s.dt, **kw)

    def _open(self) -> None:
        self._t_start = self._clock()
        self._publish(mode=TARGET, motion=tuple(self.targets[0]))

    def _poll_once(self) -> None:
        self._sleep(self.period)
        i = int((self._clock() - self._t_start) / self.dt)
        if self.loop:
            i %= len(self.targets)
        i = min(i, len(self.targets) - 1)
        changed: dict[str, Any] = {}
        if self.commands is not None and i != self._i:
            a, b = self.commands[self._i], self.commands[i]
            if a[0] != b[0]:
                self._counts["clutch"] += 1
                changed["clutch"] = self._counts["clutch"]
            if (a[1] > 0) != (b[1] > 0):
                self._counts["reflection"] += 1
                changed["reflection"] = self._counts["reflection"]
            if a[2] != b[2] and a[2] > 0 and b[2] > 0:
                steps = int(round(math.log(b[2] / a[2]) / math.log(K_P_STEP)))
                key = "faster" if steps > 0 else "slower"
                self._counts[key] += abs(steps)
                changed[key] = self._counts[key]
            if changed:
                changed["pressed"] = time.perf_counter_ns()
        self._i = i
        self._publish(motion=tuple(self.targets[i]), **changed)
