"""Sub-task functions rho_i(theta_i) >= 0 for (77): larger is better, g drives
y_ai = exp(-k_i rho_i) down and so rho_i up.

A sub-task gives, for one arm, ``evaluate(q, v) -> (rho, grad, hess_v)`` with
grad = d rho / d q and hess_v = (d^2 rho / d q^2) v, the two quantities g (83) and g_dot
need; ``value``, ``gradient`` and ``hessian`` are there for analysis and for the tests,
which check them against finite differences.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from .._checks import as_array
from ..errors import FrameError, RedteleopError
from ..robot import Arm
from ..law.kernel import JOINT_LIMITS, joint_limit_jit
from ..law.subtask_control import joint_limit_terms


@runtime_checkable
class SubTask(Protocol):
    """One arm's sub-task function rho(q)."""

    def evaluate(self, q: np.ndarray, v: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """(rho, d rho/dq, (d^2 rho/dq^2) v)."""

    def value(self, q: np.ndarray) -> float: ...

    def gradient(self, q: np.ndarray) -> np.ndarray: ...

    def hessian(self, q: np.ndarray) -> np.ndarray: ...


class _Base:
    def __init__(self, arm: Arm):
        self.arm = arm
        self.n = arm.n

    def value(self, q):
        return self.evaluate(q, np.zeros(self.n))[0]

    def gradient(self, q):
        return self.evaluate(q, np.zeros(self.n))[1]

    def hessian(self, q):
        """Columns (d^2 rho/dq^2) e_k, from evaluate's exact Hessian-vector product."""
        return np.column_stack([self.evaluate(q, e)[2] for e in np.eye(self.n)])


class NoSubTask(_Base):
    """rho = 0: y_a is constant and g = 0."""

    def evaluate(self, q, v):
        return 0.0, np.zeros(self.n), np.zeros(self.n)


class JointLimits(_Base):
    """Joint-limit avoidance: rho = (1/n) sum_j 4 d_j (1 - d_j), d_j = (q_j - lo_j)/(hi_j - lo_j).

    rho is 1 with every joint mid-range and falls to 0 at a limit; its Hessian is constant.
    ``lower``/``upper`` default to the arm's limits. Runs inside the compiled kernel
    (``jit_terms``), subclasses too unless they override ``evaluate``.
    """

    #: the kernel's function of this sub-task: (q, v, jit_params()) -> (rho, grad, hess_v)
    jit_terms = staticmethod(joint_limit_jit)

    def __init__(self, arm: Arm, lower=None, upper=None):
        super().__init__(arm)
        self.lower = np.array(arm.lower if lower is None else lower, dtype=float)
        self.upper = np.array(arm.upper if upper is None else upper, dtype=float)
        span = self.upper - self.lower
        if np.any(span <= 0):
            raise RedteleopError(f"{arm.name}: joint-limit sub-task needs lower < upper")
        self._scale = 4.0 / (self.n * span * span)
        self._diag = -2.0 * self._scale

    def evaluate(self, q, v):
        # The same function the compiled controller evaluates in its kernel.
        rho, grad, hess_v = joint_limit_terms(q, v, self.lower, self.upper, self._scale, self._diag)
        return float(rho), grad, hess_v

    def jit_params(self) -> np.ndarray:
        """The parameters ``jit_terms`` reads (``redteleop.law.kernel.JOINT_LIMITS``)."""
        return JOINT_LIMITS.pack(self.n, lower=self.lower, upper=self.upper, scale=self._scale,
                                 hess_diag=self._diag)

    def margin(self, q) -> np.ndarray:
        """Distance of each joint to its nearest limit, as a fraction of its range."""
        return np.minimum(q - self.lower, self.upper - q) / (self.upper - self.lower)


def _jacobian_derivatives(model, data, frame_id, q, rows=slice(0, 3)):
    """dJ/dq_k for k = 0..n-1 (LOCAL_WORLD_ALIGNED, ``rows``): J_dot is linear in v,
    so Pinocchio's Jacobian time variation along e_k is exactly dJ/dq_k."""
    n = model.nv
    out = np.empty((n, rows.stop - rows.start, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = 1.0
        pin.computeJointJacobiansTimeVariation(model, data, q, e)
        out[k] = pin.getFrameJacobianTimeVariation(model, data, frame_id, pin.LOCAL_WORLD_ALIGNED)[rows]
    return out


class Manipulability(_Base):
    """Yoshikawa manipulability of the end-effector position: rho = sqrt(det(J J^T)),
    J the 3 x n linear Jacobian of ``frame`` (default the arm's end-effector).

    The gradient is exact (dJ/dq_k from Pinocchio). Pinocchio has no third-order
    kinematics, so the Hessian-vector product is a central difference of the exact gradient
    along v (step ``h``, error O(h^2), ~1e-9 relative): say so if you rely on it.
    """

    def __init__(self, arm: Arm, frame: str | None = None, h: float = 1e-6):
        super().__init__(arm)
        self.frame_id = arm.frame_id if frame is None else arm.frame_index(frame)
        self.data = arm.create_data()
        self.h = h

    def _value_grad(self, q):
        model, data = self.arm.model, self.data
        pin.computeJointJacobians(model, data, q)
        J = pin.getFrameJacobian(model, data, self.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        A = J @ J.T
        rho = float(np.sqrt(max(np.linalg.det(A), 0.0)))
        dJ = _jacobian_derivatives(model, data, self.frame_id, q)
        W = np.linalg.solve(A, J)                 # A^-1 J
        grad = rho * np.einsum("ij,kij->k", W, dJ)   # rho tr(A^-1 J dJ_k^T)
        return rho, grad

    def evaluate(self, q, v):
        rho, grad = self._value_grad(q)
        speed = float(np.linalg.norm(v))
        if speed == 0.0:
            return rho, grad, np.zeros(self.n)
        h = self.h / speed
        gp = self._value_grad(q + h * v)[1]
        gm = self._value_grad(q - h * v)[1]
        return rho, grad, (gp - gm) / (2.0 * h)


class ObstacleDistance(_Base):
    """Distance of a link frame's origin from a spherical obstacle:
    rho = ||p(q) - center|| - radius (world frame), exact gradient and Hessian."""

    def __init__(self, arm: Arm, frame: str, center, radius: float):
        super().__init__(arm)
        if not arm.model.existFrame(frame):
            raise FrameError(f"{arm.name}: unknown frame {frame!r} for the obstacle sub-task")
        self.frame = frame
        self.frame_id = arm.model.getFrameId(frame)
        self.center = as_array(center, (3,), "obstacle center")
        self.radius = float(radius)
        self.data = arm.create_data()

    def evaluate(self, q, v):
        model, data = self.arm.model, self.data
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.updateFramePlacement(model, data, self.frame_id)
        p = data.oMf[self.frame_id].translation
        J = pin.getFrameJacobian(model, data, self.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        J_dot = pin.getFrameJacobianTimeVariation(model, data, self.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        r = p - self.center
        d = float(np.linalg.norm(r))
        nrm = r / d
        grad = J.T @ nrm
        pv = J @ v
        hess_v = J_dot.T @ nrm + J.T @ ((pv - nrm * (nrm @ pv)) / d)
        return d - self.radius, grad, hess_v


SUBTASKS = {"none": NoSubTask, "joint-limits": JointLimits, "manipulability": Manipulability,
            "obstacle": ObstacleDistance}
