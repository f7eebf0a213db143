"""A controller of the plants' tests (no part of the paper's law): gravity compensation and
joint damping on both arms, plus a constant Cartesian push J^T f on the slave's tool point,
faded in linearly, so that the slave presses on what it touches with a known force."""

from __future__ import annotations

import numpy as np
import pinocchio as pin


class ToolPush:
    """tau = g(q) - damping v on both arms, + J_s^T f min(t / fade, 1) on the slave."""

    def __init__(self, tele, f, damping: float = 5.0, fade: float = 0.3):
        self.tele, self.f = tele, np.asarray(f, dtype=float)
        self.damping, self.fade = float(damping), float(fade)
        self.data = [a.create_data() for a in tele.arms]

    def reset(self, q, v, t0):
        pass

    def step(self, t, q, v):
        tau = np.empty(self.tele.nv)
        for i, (arm, s) in enumerate(zip(self.tele.arms, self.tele.slices)):
            tau[s] = pin.computeGeneralizedGravity(arm.model, self.data[i], q[s]) - self.damping * v[s]
        arm, s = self.tele.slave, self.tele.slices[1]
        J = pin.computeFrameJacobian(arm.model, self.data[1], q[s], arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        tau[s] += J.T @ (self.f * min(t / self.fade, 1.0))
        return tau
