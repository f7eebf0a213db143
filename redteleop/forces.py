"""Simulated user and environment forces: only the plant calls them.

A force model is any callable ``(t, q_i, v_i) -> (n_i,)`` joint-space force of one arm.
Assumption 2 asks for F, F_dot, F_ddot bounded, so the shipped models are smooth (C^2 or
better): spring-dampers toward smooth targets, a soft wall whose penetration law is a
softplus, no steps and no hard penalties. Each model has its own ``pinocchio.Data``.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import pinocchio as pin

from ._checks import as_array, positive
from .errors import ScenarioError
from .robot import Arm

ForceModel = Callable[[float, np.ndarray, np.ndarray], np.ndarray]


class FreeSpace:
    """No force."""

    def __init__(self, arm: Arm):
        self.n = arm.n

    def __call__(self, t, q, v):
        return np.zeros(self.n)


def _ramp(t: float, duration: float) -> float:
    """C2 quintic ramp 0 -> 1 over [0, duration]."""
    if duration <= 0.0 or t >= duration:
        return 1.0
    s = max(t, 0.0) / duration
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


class _PointForce:
    def __init__(self, arm: Arm, frame: str | None = None):
        self.arm = arm
        self.frame_id = arm.frame_id if frame is None else arm.frame_index(frame)
        self.data = arm.create_data()

    def _point(self, q, v):
        model, data = self.arm.model, self.data
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacement(model, data, self.frame_id)
        J = pin.computeFrameJacobian(model, data, q, self.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        return data.oMf[self.frame_id].translation.copy(), J, J @ v


class SpringOperator(_PointForce):
    """An operator's hand that pulls the master's end-effector toward a moving target
    through a spring-damper: F_H = J^T (K (p_hand(t) - p) - D p_dot).

    The hand target (world frame) is ``start + ramp(t) * offset`` plus a sinusoidal motion
    ``amplitude * sin(2 pi f t)`` (per axis), all faded in by a C2 ramp of ``ramp`` s, so
    the force is smooth from t = 0. ``start`` defaults to the home end-effector position.
    """

    def __init__(self, arm: Arm, stiffness: float = 150.0, damping: float = 20.0,
                 offset=(0.0, 0.0, 0.0), amplitude=(0.0, 0.05, 0.05), frequency=(0.0, 0.25, 0.25),
                 phase=(0.0, 0.0, 1.5707963), ramp: float = 1.0, start=None):
        super().__init__(arm)
        self.stiffness = positive(stiffness, "operator stiffness", ScenarioError)
        self.damping = float(damping)
        self.offset = as_array(offset, (3,), "operator offset")
        self.amplitude = as_array(amplitude, (3,), "operator amplitude")
        self.frequency = as_array(frequency, (3,), "operator frequency")
        self.phase = as_array(phase, (3,), "operator phase")
        self.ramp = float(ramp)
        self.start = (arm.frame_placement(arm.q_home).translation.copy() if start is None
                      else as_array(start, (3,), "operator start"))

    def hand(self, t: float) -> np.ndarray:
        r = _ramp(t, self.ramp)
        wave = self.amplitude * (np.sin(2 * np.pi * self.frequency * t + self.phase) - np.sin(self.phase))
        return self.start + r * (self.offset + wave)

    def __call__(self, t, q, v):
        p, J, pd = self._point(q, v)
        f = self.stiffness * (self.hand(t) - p) - self.damping * pd
        return J.T @ f


class SoftWall(_PointForce):
    """A smooth soft contact wall for the slave's end-effector: the half-space
    normal . (p - point) < 0 is inside. Normal force
    f = stiffness * eps * softplus(depth / eps) - damping * sigmoid(depth / eps) * (normal . p_dot),
    depth = -normal . (p - point): C-infinity, a stiff spring once in contact, a vanishing
    force (eps-small) away from it.
    """

    def __init__(self, arm: Arm, point, normal, stiffness: float = 2000.0, damping: float = 50.0,
                 eps: float = 0.002, frame: str | None = None):
        super().__init__(arm, frame)
        self.point = as_array(point, (3,), "wall point")
        normal = as_array(normal, (3,), "wall normal")
        if np.linalg.norm(normal) < 1e-9:
            raise ScenarioError("wall normal must be non-zero")
        self.normal = normal / np.linalg.norm(normal)
        self.stiffness = positive(stiffness, "wall stiffness", ScenarioError)
        self.damping = float(damping)
        self.eps = positive(eps, "wall eps", ScenarioError)

    def normal_force(self, p, pd) -> float:
        z = -(self.normal @ (p - self.point)) / self.eps
        softplus = np.logaddexp(0.0, z)
        sigmoid = 0.5 * (1.0 + np.tanh(0.5 * z))
        return self.stiffness * self.eps * softplus - self.damping * sigmoid * (self.normal @ pd)

    def __call__(self, t, q, v):
        p, J, pd = self._point(q, v)
        return J.T @ (self.normal_force(p, pd) * self.normal)


class Sum:
    """The sum of several force models on one arm."""

    def __init__(self, *models: ForceModel):
        self.models = models

    def __call__(self, t, q, v):
        return sum(mdl(t, q, v) for mdl in self.models)
