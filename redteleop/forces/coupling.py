"""A person's hand on the master: a virtual coupling, a force model of the plant.

The input device moves a *hand target*; the force on the master is a spring-damper from
that target to the master's tool point (and, in the pose task, a rotational one to its
orientation). It is a force model like :class:`redteleop.forces.SpringOperator`
(``f(t, q, v) -> F_H``, called by the plant only), so the controller still never sees it:
the person is as hidden from the law as the scripted operator was.

The target is 3 numbers (position task: the offset of the hand from the master's home
tool point, world frame, m) or 6 (pose task: that offset, then the rotation vector w of
the hand's orientation R_h = exp(w) R_home, world frame, rad). Live, the real-time loop
writes it into :attr:`VirtualCoupling.target` before each plant step; replayed, it is
read from the recorded targets, row k at t = t0 + k dt, so the force of step k is a
function of the step index alone and a replay reproduces a session bit for bit.
"""

from __future__ import annotations

import numpy as np

from .._checks import positive
from ..backends.compile import compile_law
from ..errors import ScenarioError
from ..law.algebra import matvec_into
from ..law.jit import jitable
from ..robot import Arm
from . import _PointForce


@jitable
def exp3_into(R, w):
    """R = exp([w]) (Rodrigues), in place."""
    theta = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if theta < 1e-12:
        a, b = 1.0, 0.5
    else:
        a, b = np.sin(theta) / theta, (1.0 - np.cos(theta)) / (theta * theta)
    x, y, z = w[0], w[1], w[2]
    R[0, 0] = 1.0 - b * (y * y + z * z)
    R[1, 1] = 1.0 - b * (x * x + z * z)
    R[2, 2] = 1.0 - b * (x * x + y * y)
    R[0, 1] = -a * z + b * x * y
    R[1, 0] = a * z + b * x * y
    R[0, 2] = a * y + b * x * z
    R[2, 0] = -a * y + b * x * z
    R[1, 2] = -a * x + b * y * z
    R[2, 1] = a * x + b * y * z


@jitable
def log3_into(w, E):
    """w = log(E) as a rotation vector (|w| < pi), in place."""
    c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    theta = np.arccos(c)
    s = np.sin(theta)
    k = 0.5 if s < 1e-9 else 0.5 * theta / s
    w[0] = k * (E[2, 1] - E[1, 2])
    w[1] = k * (E[0, 2] - E[2, 0])
    w[2] = k * (E[1, 0] - E[0, 1])


@jitable
def coupling_force(p, R, J6, v, target, home_p, home_R, c, pose, out, wrench, work):
    """The coupling's joint-space force F_H = J^T w into ``out`` and the wrench w (6: force
    at the tool point, N, then torque, N m; world frame) into ``wrench``:
    force = K (p_home + target[:3] - p) - D p_dot and, when ``pose``, torque =
    K_r log(R_h R^T) - D_r omega with R_h = exp(target[3:]) R_home, else 0.
    c = [K, D, K_r, D_r]; work: 27 values of scratch (nothing is allocated)."""
    pd = work[0:3]
    matvec_into(pd, J6[:3], v)
    for i in range(3):
        wrench[i] = c[0] * (home_p[i] + target[i] - p[i]) - c[1] * pd[i]
        wrench[3 + i] = 0.0
    if pose:
        Rh = work[3:12].reshape((3, 3))
        E = work[12:21].reshape((3, 3))
        e = work[21:24]
        om = work[24:27]
        exp3_into(Rh, target[3:6])
        for i in range(3):   # R_h = exp(w) R_home
            for j in range(3):
                E[i, j] = Rh[i, 0] * home_R[0, j] + Rh[i, 1] * home_R[1, j] + Rh[i, 2] * home_R[2, j]
        for i in range(3):   # Rh <- R_h, E <- R_h R^T
            for j in range(3):
                Rh[i, j] = E[i, j]
        for i in range(3):
            for j in range(3):
                E[i, j] = Rh[i, 0] * R[j, 0] + Rh[i, 1] * R[j, 1] + Rh[i, 2] * R[j, 2]
        log3_into(e, E)
        matvec_into(om, J6[3:], v)
        for i in range(3):
            wrench[3 + i] = c[2] * e[i] - c[3] * om[i]
    matvec_into(out, J6.T, wrench)


_coupling_force = compile_law(coupling_force, ("law", "forces"))


class VirtualCoupling(_PointForce):
    """A spring-damper from the hand target to the master's tool point: the person's hand
    as a force model (``VirtualCoupling(arm)(t, q, v) -> F_H``).

    ``stiffness`` (N/m), ``damping`` (N s/m) on the position; in the pose task (``pose=True``)
    ``rotational_stiffness`` (N m/rad), ``rotational_damping`` (N m s/rad) on the
    orientation. Live (``targets=None``) the force follows :attr:`target`, written by the
    real-time loop; recorded, ``targets`` (K x 3, or K x 6 in the pose task) holds one target
    per step from ``t0`` at ``dt`` (the last one is held after the end). After each call
    :attr:`wrench` holds the coupling's force and torque (world frame), what the hand
    feels.
    """

    def __init__(self, arm: Arm, stiffness: float = 300.0, damping: float = 20.0,
                 rotational_stiffness: float = 2.0, rotational_damping: float = 0.2, pose: bool = False,
                 targets=None, dt: float | None = None, t0: float = 0.0):
        super().__init__(arm)
        self.stiffness = positive(stiffness, "coupling stiffness", ScenarioError)
        self.damping = float(damping)
        self.rotational_stiffness = positive(rotational_stiffness, "coupling rotational_stiffness", ScenarioError)
        self.rotational_damping = float(rotational_damping)
        self.pose = bool(pose)
        self.size = 6 if self.pose else 3
        home = arm.frame_placement(arm.q_home)
        self._home_p = np.array(home.translation)
        self._home_R = np.array(home.rotation)
        self._R = self.data.oMf[self.frame_id].rotation   # a view: placed by each Jacobian call
        self._target = np.zeros(6)
        self._wrench = np.zeros(6)
        self._coupling_work = np.zeros(27)
        if targets is not None:
            targets = np.asarray(targets, dtype=float)
            if targets.ndim != 2 or targets.shape[1] != self.size or not len(targets):
                raise ScenarioError(f"recorded hand targets: expected K x {self.size} values "
                                    f"({'pose' if self.pose else 'position'} task), got shape {targets.shape}")
            if not np.all(np.isfinite(targets)):
                raise ScenarioError("recorded hand targets: not all finite")
            if dt is None or not dt > 0:
                raise ScenarioError(f"recorded hand targets need the step dt > 0, got {dt!r}")
        self.targets = targets
        self.dt = None if dt is None else float(dt)
        self.t0 = float(t0)
        self._targets = targets   # no copy: read per step

    @property
    def target(self) -> np.ndarray:
        """The live hand target (write it in place: ``coupling.target[:] = ...``); the
        position task reads its first 3 values."""
        return self._target[:self.size]

    @property
    def wrench(self) -> np.ndarray:
        """The force (N) and torque (N m) of the last evaluation, world frame."""
        return self._wrench

    def target_at(self, t: float) -> np.ndarray:
        """The hand target used at time t (recorded: row round((t - t0) / dt))."""
        if self._targets is None:
            return self._target[:self.size]
        dt = self.dt
        assert dt is not None   # checked with the targets
        k = int(round((float(t) - self.t0) / dt))
        return self._targets[min(max(k, 0), len(self._targets) - 1)]

    def hand(self, t: float) -> np.ndarray:
        """The hand's position (world frame) at time t: the live view's hand marker."""
        return self._home_p + self.target_at(t)[:3]

    def _pack(self) -> np.ndarray:
        return np.array([self.stiffness, self.damping, self.rotational_stiffness, self.rotational_damping])

    def _into(self, t, q, v, out):
        target = self._target if self._targets is None else self.target_at(t)
        J6 = self._jacobian(q)
        _coupling_force(self._p, self._R, J6, v, target, self._home_p, self._home_R, self._constants(), self.pose,
                        out, self._wrench, self._coupling_work)

