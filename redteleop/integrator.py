"""The plant: both arms' rigid-body dynamics (1), (2) under the hidden forces, driven by
semi-implicit (symplectic) Euler on ``pinocchio.aba``.

The plant alone owns the operator and environment models; a controller gets (t, q, v)
and nothing else.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .forces import FreeSpace
from .model import Teleoperator


def semi_implicit_euler(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                        tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step: a = aba(q, v, tau); v <- v + dt a; q <- q (+) dt v. Returns (q, v, a)."""
    a = pin.aba(model, data, q, v, tau)
    v_next = v + dt * a
    return pin.integrate(model, q, dt * v_next), v_next, a


class Plant:
    """Master and slave under T + F, with F = [F_H; F_E] from the force models."""

    def __init__(self, tele: Teleoperator, operator=None, environment=None):
        self.tele = tele
        self.forces = (operator or FreeSpace(tele.master), environment or FreeSpace(tele.slave))
        self._data = tuple(a.create_data() for a in tele.arms)

    def force(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """F = [F_H; F_E] at (t, q, v) (14)."""
        parts = []
        for f, s, arm in zip(self.forces, self.tele.slices, self.tele.arms):
            Fi = np.asarray(f(t, q[s], v[s]), dtype=float)
            if Fi.shape != (arm.n,):
                from .errors import ShapeError
                raise ShapeError(f"force model {f!r} on {arm.name} returned shape {Fi.shape}, expected ({arm.n},)")
            parts.append(Fi)
        return np.concatenate(parts)

    def step(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, F: np.ndarray, dt: float):
        """Advance (q, v) by dt under T = tau and the force F (already evaluated)."""
        q_next = np.empty_like(q)
        v_next = np.empty_like(v)
        for arm, data, s in zip(self.tele.arms, self._data, self.tele.slices):
            q_next[s], v_next[s], _ = semi_implicit_euler(arm.model, data, q[s], v[s], tau[s] + F[s], dt)
        return q_next, v_next
