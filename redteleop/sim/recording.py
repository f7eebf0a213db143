"""What every run records, defined once: the log's keys, the size of its buffers, the run's
metadata, the plant's own signals, the divergence of a step and the partial log of a run
that fails.

:func:`~redteleop.sim.simulation.simulate` and the real-time loop
(:class:`~redteleop.realtime.runner.RealtimeRunner`, and through it each site of a split
teleoperator) are two loops around the same step; they differ in what drives them (a
clock, a person's input, hooks), not in what a log of theirs holds or says. Both build
their metadata with :func:`run_meta`, record the plant's ``log_keys`` with
:class:`PlantRecorder`, stop with :func:`divergence_error` and hand the rows they kept to
:func:`keep_partial`.
"""

from __future__ import annotations

import functools
import platform
from importlib import metadata
from typing import Any

import numpy as np

from .._version import __version__
from ..errors import DivergenceError, RedteleopError
from ..model import Teleoperator
from ..plants.protocol import PlantPort
from ..plants.euler import TORQUE_EXCEEDED

#: Keys every log holds.
BASE_KEYS = ("t", "q", "v", "tau", "F", "x")
#: Keys computed from the logged state on first access.
DERIVED_KEYS = ("F_T", "F_T_bar", "xdot")


def versions() -> dict[str, str]:
    """The versions a log records (its rerun warns when they differ); read from the
    installed distributions, so no package is imported for it (once per process: reading
    the distributions' metadata takes milliseconds, a run's whole set-up otherwise)."""
    return dict(_versions())


@functools.cache
def _versions() -> dict[str, str]:
    import pinocchio as pin

    out = {"redteleop": __version__, "pinocchio": pin.__version__, "numpy": np.__version__,
           "python": platform.python_version()}
    for name in ("scipy", "numba"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def log_bytes(rows: int, tele: Teleoperator, width: int) -> int:
    """Bytes a log of ``rows`` rows preallocates: t, q, v, F and the controller's row of
    ``width`` values."""
    return 8 * rows * (1 + tele.nq + 2 * tele.nv + width)


def teleoperator_meta(tele: Teleoperator) -> dict[str, Any]:
    """What a log records of the teleoperator it ran on: enough to build it again
    (``Log.teleoperator``) and to see which files it was."""
    return {"teleoperator": {"master": str(tele.master.spec.file), "slave": str(tele.slave.spec.file),
                             "task": tele.task, "delta": tele.delta,  # the guard the run used
                             "bases": [b.homogeneous.tolist() for b in (tele.master.base, tele.slave.base)]},
            "robot_files": {a.spec.name: a.spec.file.read_text() for a in tele.arms},
            # which URDF each robot file resolved to (an example-robot-data name may map to
            # another robot's file)
            "urdf": {role: str(a.spec.urdf) for role, a in zip(("master", "slave"), tele.arms)}}


def run_meta(tele: Teleoperator, controller_meta: dict[str, Any], *, dt: float, duration: float, t0: float,
             steps: int, log_every: int = 1, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The metadata of a run: its time axis, the versions, the teleoperator, what the
    controller says of itself (``log_meta()``), then ``extra`` (the caller's: a scenario,
    a session, the timing), which wins on a clash."""
    out: dict[str, Any] = {"dt": dt, "duration": duration, "t0": t0, "steps": steps, "log_every": log_every,
                           "versions": versions(), **teleoperator_meta(tele)}
    out.update(controller_meta)
    out.update(extra or {})
    return out


class PlantRecorder:
    """A plant's own per-step signals: its ``log_keys`` name attributes holding the values
    of its last ``advance`` (a MuJoCo plant's contact force at the slave's tool), recorded
    into arrays of ``rows`` rows (and one scratch row at the end, for steps not logged).

    ``taken``: the keys the log already has (a plant key may not shadow one)."""

    def __init__(self, plant: PlantPort, rows: int, taken) -> None:
        keys = tuple(plant.log_keys)
        clash = sorted(set(keys) & (set(taken) | set(BASE_KEYS) | set(DERIVED_KEYS)))
        if clash:
            raise RedteleopError(f"the plant's log_keys {clash} are already log keys")
        missing = [key for key in keys if not hasattr(plant.plant, key)]
        if missing:
            raise RedteleopError(f"the plant's log key {missing[0]!r} is not an attribute of it")
        self.plant = plant.plant
        self.arrays = {key: np.zeros((rows + 1,) + np.shape(plant.value(key))) for key in keys}
        self._rows = tuple(self.arrays.items())

    def record(self, j: int) -> None:
        """Row ``j`` from the plant's values now."""
        plant = self.plant
        for key, row in self._rows:
            row[j] = getattr(plant, key)   # a key the plant declared (PlantLike.log_keys)

    def upto(self, n: int) -> dict[str, np.ndarray]:
        """The first ``n`` rows of each key (views)."""
        return {key: arr[:n] for key, arr in self.arrays.items()}


def divergence_error(status: int, k: int, t: float, dt: float, tau: np.ndarray, q_next: np.ndarray,
                     v_next: np.ndarray, v_max: np.ndarray, tau_max: np.ndarray, tele: Teleoperator,
                     velocity_factor: float, torque_factor: float) -> DivergenceError:
    """The error of step ``k`` (at time ``t``) whose plant status is not STEP_OK: the torque
    was non-finite or above ``tau_max`` (TORQUE_EXCEEDED: nothing integrated), or the new
    state (at t + dt) is non-finite or a joint is faster than ``v_max``. Its ``rows`` is the
    rows a log keeps: row k is complete (the state it started from and its torque)."""
    if status == TORQUE_EXCEEDED:
        if not np.isfinite(tau).all():
            err = DivergenceError(f"t = {t:.4f} s (step {k}): non-finite torque", step=k, time=t, quantity="tau")
        else:
            i = int(np.flatnonzero(~(np.abs(tau) <= tau_max))[0])
            err = DivergenceError(
                f"t = {t:.4f} s (step {k}): |tau[{i}]| = {abs(tau[i]):.3g} N m exceeds {torque_factor:g} x "
                f"the effort limit {tele.effort_limit[i]:.3g}", step=k, time=t, quantity=f"tau[{i}]")
    elif not (np.isfinite(q_next).all() and np.isfinite(v_next).all()):
        err = DivergenceError(f"t = {t + dt:.4f} s (step {k + 1}): non-finite state", step=k + 1, time=t + dt,
                              quantity="q/v")
    else:
        i = int(np.flatnonzero(~(np.abs(v_next) <= v_max))[0])
        err = DivergenceError(
            f"t = {t + dt:.4f} s (step {k + 1}): |v[{i}]| = {abs(v_next[i]):.3g} rad/s exceeds "
            f"{velocity_factor:g} x the velocity limit {tele.velocity_limit[i]:.3g}",
            step=k + 1, time=t + dt, quantity=f"v[{i}]")
    err.rows = k + 1
    return err


def rows_kept(err: BaseException, k: int) -> int:
    """The rows a run that failed at step ``k`` keeps: with a divergence, the rows it says
    are complete (:func:`divergence_error`); with any other error or an interrupt, which
    can land anywhere in a step, the rows before step k."""
    if isinstance(err, DivergenceError) and err.rows is not None:
        return int(err.rows)
    return k


def keep_partial(err: BaseException, log: Any, step: int, time: float) -> None:
    """Attach the log of the rows kept to ``err`` (``err.log``) and, unless the error says
    where it happened, the step and time where the run stopped."""
    err.log = log  # type: ignore[attr-defined]
    if getattr(err, "step", -1) < 0:
        err.step = step  # type: ignore[attr-defined]
        err.time = time  # type: ignore[attr-defined]
