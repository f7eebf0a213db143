"""numba's allocations per compiled control step, beyond those of the call itself:
``python -m benchmarks.allocations TASK GAMMA SUBTASK [TASK GAMMA SUBTASK ...]`` (GAMMA 1:
the circle field, 2: a user's field whose kernel function returns arrays; SUBTASK:
"limits", the default joint-limit sub-task, or "none") prints that count, averaged over 100
steps of panda/ur5, one line per configuration (several in one process share numba's
compilation of the law's functions: each kernel is specialised per size and per kernel
function, and compiles in a fraction of the first one's time).

:func:`count` switches numba's allocation statistics on for its measurement (as
``NUMBA_NRT_STATS=1`` does for a whole process), so it also runs inside a process that has
compiled the law's functions already (the tests, the benchmark), where each kernel
compiles in a fraction of a fresh process's time. The baseline is a no-op compiled
function of the step's arguments: numba counts the adaptation of each array argument from
Python as an allocation.
"""

from __future__ import annotations

import contextlib
import sys

import numba
import numpy as np
from numba.core.runtime import _nrt_python, rtsys

import redteleop as rt
from redteleop.fields import CircleField
from redteleop.fields.circle import circle_jit
from redteleop.law.jit import jitable
from redteleop.subtasks import NoSubTask


@jitable
def _circle_arrays(xi_1, params):
    return circle_jit(xi_1, params)


class _ArraysField(CircleField):
    """A user's field in the kernel through a function that returns arrays (wrapped)."""

    jit_terms = staticmethod(_circle_arrays)


@contextlib.contextmanager
def _statistics():
    """numba's allocation statistics on (the runtime's own switch), as they were after."""
    was_on = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    try:
        yield
    finally:
        if not was_on:
            _nrt_python.memsys_disable_stats()


def count(task: str, gamma: int, subtask: str, steps: int = 100, slave: str = "ur5") -> float:
    """Allocations per step of panda/``slave`` in ``task`` (module docstring)."""
    tele = rt.Teleoperator("panda", slave, task=task)
    c = rt.RedundantTeleopController(tele, 1e-3, subtask=(lambda arm: NoSubTask(arm)) if subtask == "none" else None,
                                     assist=((None, CircleField, _ArraysField)[gamma])(m=tele.m) if gamma else None,
                                     reflection=0.5,
                                     motion_scale=0.7)
    c.reset(tele.q_home)
    q, v, out = tele.q_home.copy(), np.linspace(0.01, 0.03, tele.nv), np.empty(c.output_size)
    c.step_into(0.0, q, v, out)
    noop = numba.njit(lambda t, q, v, flags, out, addresses: 0)
    model, data = c.model, c.data
    noop(0.0, q, v, model.flags, out, data.args)
    counts = []
    with _statistics():
        for law in (noop, model.law):
            before = rtsys.get_allocation_stats()
            for k in range(1, steps + 1):
                law(1e-3 * k, q, v, model.flags, out, data.args)
            after = rtsys.get_allocation_stats()
            counts.append((after.alloc - before.alloc, after.free - before.free))
    if counts[0][0] <= 0:
        raise RuntimeError("numba's allocation statistics did not count the baseline's allocations")
    return (counts[1][0] - counts[0][0]) / steps


if __name__ == "__main__":
    args = sys.argv[1:]
    if not args or len(args) % 3:
        sys.exit("usage: python -m benchmarks.allocations TASK GAMMA SUBTASK [TASK GAMMA SUBTASK ...]")
    for i in range(0, len(args), 3):
        print(count(args[i], int(args[i + 1]), args[i + 2]), flush=True)
