"""The hand target between the input device and the coupling: integrated from a velocity
command, or set from an absolute one, then smoothed, at each step of the loop.

A person's hand is not a step function: the target the coupling pulls toward is the
device's raw target through a critically damped second-order filter of ``filter_hz``
(default 3 Hz, rise time about 0.1 s), so a key press, a slider jump or the home key
gives a smooth force (Assumption 2 of the paper asks for bounded force rates, and the
sgn gains are sized for them). The filter moves the target at the first step after the
raw target changes: the latency from the device to the master is the loop's, not the
filter's. The smoothed target is what a session records.
"""

from __future__ import annotations

import numpy as np

from ..errors import RedteleopError
from ..backends.compile import compile_law
from ..forces.coupling import exp3_into, log3_into
from ..law.jit import jitable


@jitable
def hand_step(raw, y, y_dot, motion, velocity, pose, omega, dt, work):
    """One step of the hand target: ``raw`` advanced by ``motion`` (6: linear and angular
    velocity, world frame) when ``velocity``, else set to it; then the filter state (y,
    y_dot) advanced toward ``raw`` (semi-implicit Euler of y'' = omega^2 (raw - y) -
    2 omega y'). Rotations compose on SO(3): w <- log(exp(dt omega) exp(w)). ``work``: 27
    values of scratch. Position task (``pose`` False): the first 3 values only."""
    n = 6 if pose else 3
    if velocity:
        for i in range(3):
            raw[i] += dt * motion[i]
        if pose:
            A = work[0:9].reshape((3, 3))
            B = work[9:18].reshape((3, 3))
            E = work[18:27].reshape((3, 3))
            d = work[0:3]   # dt omega (A is written after E is formed from it)
            for i in range(3):
                d[i] = dt * motion[3 + i]
            exp3_into(E, d)
            exp3_into(B, raw[3:6])
            for i in range(3):
                for j in range(3):
                    A[i, j] = E[i, 0] * B[0, j] + E[i, 1] * B[1, j] + E[i, 2] * B[2, j]
            log3_into(raw[3:6], A)
    else:
        for i in range(n):
            raw[i] = motion[i]
    w2 = omega * omega
    for i in range(n):
        y_dot[i] += dt * (w2 * (raw[i] - y[i]) - 2.0 * omega * y_dot[i])
        y[i] += dt * y_dot[i]


_hand_step = compile_law(hand_step, ("law", "forces", "realtime/hand.py"))


class HandTarget:
    """The raw and smoothed hand target of one session (position task: 3 values, pose: 6)."""

    def __init__(self, pose: bool, filter_hz: float = 3.0) -> None:
        if not (isinstance(filter_hz, (int, float)) and np.isfinite(filter_hz) and filter_hz > 0):
            raise RedteleopError(f"filter_hz must be a number of Hz > 0, got {filter_hz!r}")
        self.pose = bool(pose)
        self.size = 6 if pose else 3
        self.omega = 2.0 * np.pi * float(filter_hz)
        self.raw = np.zeros(6)
        self.value = np.zeros(6)
        self.rate = np.zeros(6)
        self.motion = np.zeros(6)
        self._work = np.zeros(27)

    def step(self, velocity: bool, dt: float) -> np.ndarray:
        """Advance one step with :attr:`motion` (a velocity, or the target itself); returns
        the smoothed target (a view of :attr:`value`)."""
        _hand_step(self.raw, self.value, self.rate, self.motion, velocity, self.pose, self.omega, dt, self._work)
        return self.value

    def home(self) -> None:
        """The raw target back at the master's home tool pose (the filter takes it there)."""
        self.raw[:] = 0.0
