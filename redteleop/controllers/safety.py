"""Safety limits of the commanded torque and of the estimated contact force, with
anti-windup (``redteleop.law.feedback``): on by default at the robot files' effort limits,
so the law never commands more than an arm can take; while no limit is reached the torque
is the paper's law bit for bit."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..errors import RedteleopError


def effort_force(arm) -> float:
    """The largest force (N) the arm can exert at its tool point in any direction at its
    home pose with every joint within its effort limit: min_j tau_max_j / |J_j|, J_j the
    j-th column of the tool point's positional Jacobian (joints with no lever arm skipped)."""
    J = pin.computeFrameJacobian(arm.model, arm.create_data(), arm.q_home, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
    lever = np.linalg.norm(J, axis=0)
    use = lever > 1e-6
    return float(np.min(np.asarray(arm.effort_limit, dtype=float)[use] / lever[use]))


class ResolvedLimits(NamedTuple):
    """What the kernel reads: torque limit on or off, the limit per joint (N m), and the
    task-force limit (N at the slave's tool point, inf for none)."""

    torque_on: bool
    tau_max: np.ndarray
    task_force: float


class SafetyLimits:
    """``torque``: "effort" (the robot files' effort limits), an array of one limit per
    joint of both arms (N m), or None (no torque limit: the paper's law as written).
    ``torque_scale`` multiplies it (e.g. 0.8 for a margin). ``task_force``: a limit (N) on
    the slave's estimated environment force at its tool point, "effort" (the largest force
    the slave can exert in every direction at its home pose without any joint passing its
    effort limit, min_j tau_max_j / |J_j|: 53 N for the Panda), or None. While a limit is
    reached, the integrals of the task observer (64) that would grow its estimate are
    frozen (anti-windup), and the joint observer (37) integrates the torque actually
    applied."""

    def __init__(self, torque="effort", torque_scale: float = 1.0, task_force: float | str | None = "effort"):
        if not (torque is None or (isinstance(torque, str) and torque == "effort")):
            torque = np.asarray(torque, dtype=float)
            if torque.ndim != 1 or not np.all(torque > 0):
                raise RedteleopError(f"SafetyLimits: torque must be 'effort', None or positive limits per joint, got {torque!r}")
        if isinstance(torque_scale, bool) or not isinstance(torque_scale, (int, float)) or not (
                math.isfinite(torque_scale) and torque_scale > 0):
            raise RedteleopError(f"SafetyLimits: torque_scale must be a positive number, got {torque_scale!r}")
        if not (task_force is None or task_force == "effort") and (
                isinstance(task_force, bool) or not isinstance(task_force, (int, float)) or not task_force > 0):
            raise RedteleopError(f"SafetyLimits: task_force must be a positive number of N, 'effort' or None, "
                                 f"got {task_force!r}")
        self.torque = torque
        self.torque_scale = float(torque_scale)
        self.task_force = task_force if task_force is None or task_force == "effort" else float(task_force)

    def resolve(self, tele) -> ResolvedLimits:
        if self.torque is None:
            tau = np.full(tele.nv, np.inf)
        elif isinstance(self.torque, str):
            tau = self.torque_scale * np.asarray(tele.effort_limit, dtype=float)
        else:
            if self.torque.shape != (tele.nv,):
                raise RedteleopError(f"SafetyLimits: torque needs {tele.nv} limits (both arms), got {self.torque.shape[0]}")
            tau = self.torque_scale * self.torque
        if self.task_force == "effort":
            f_max = self.torque_scale * effort_force(tele.slave)
        else:
            f_max = math.inf if self.task_force is None else self.task_force
        return ResolvedLimits(self.torque is not None, tau, f_max)

    def to_dict(self) -> dict:
        torque = self.torque if self.torque is None or isinstance(self.torque, str) else self.torque.tolist()
        return {"torque": torque, "torque_scale": self.torque_scale, "task_force": self.task_force}

    def __repr__(self) -> str:
        return f"SafetyLimits(torque={self.torque!r}, torque_scale={self.torque_scale}, task_force={self.task_force})"
