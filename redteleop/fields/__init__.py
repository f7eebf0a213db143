"""User assist (gamma = 1): velocity fields phi(xi_1) for the target system (51), (53).

A field is any object with ``__call__(xi_1) -> (phi, dphi)``, phi (m,) and its Jacobian
dphi = d phi / d xi_1 (m x m); the controller forms phi_dot = dphi xi_1_dot. Remark 5
asks for a bounded field, so that bounded eta_d keeps xi_d bounded.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .._checks import as_array, positive, unit
from .._jit import jitable
from ..law.coordinates import skew
from ..law.layout import Layout
from ..errors import RedteleopError


@runtime_checkable
class VelocityField(Protocol):
    def __call__(self, xi_1: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


@jitable
def circle_field(r, n, radius, speed, gain, length, eps):
    """Field in R^3 around a circle (centre at r = 0, unit normal n, given radius):
    phi = speed t_hat - gain tanh((rho - R)/l) p/rho - gain tanh(h/l) n,
    with h = n.r, p = r - h n, rho = sqrt(|p|^2 + eps^2), t_hat = (n x p)/rho.
    Smooth and bounded by speed + 2 gain. Returns (phi, dphi/dr)."""
    h = n @ r
    p = r - h * n
    rho = np.sqrt(p @ p + eps * eps)
    Pi = np.eye(3) - np.outer(n, n)
    N = skew(n)
    t_vec = N @ p
    tr = np.tanh((rho - radius) / length)
    f = gain * tr
    df = gain / length * (1.0 - tr * tr)
    th = np.tanh(h / length)
    phi = speed * t_vec / rho - f * p / rho - gain * th * n
    dphi = (speed * (N @ Pi / rho - np.outer(t_vec, p) / rho ** 3)
            - (df / rho - f / rho ** 2) * np.outer(p, p) / rho - f * Pi / rho
            - gain / length * (1.0 - th * th) * np.outer(n, n))
    return phi, dphi


#: Parameters of the circle field in the kernel (:class:`CircleField`).
CIRCLE = Layout("circle", (), [
    ("center", "3"), ("normal", "3"), ("radius", ()), ("speed", ()), ("gain", ()), ("length", ()), ("eps", ())])
unpack_circle = CIRCLE.unpack  # compiled code reaches module globals only


@jitable
def circle_jit(xi_1, params):
    """``redteleop.fields.CircleField`` at xi_1 (params laid out by :data:`CIRCLE`): it acts
    on the position, phi = 0 on the orientation coordinate of the pose task."""
    m = xi_1.shape[0]
    c = unpack_circle(params)
    phi3, dphi3 = circle_field(xi_1[:3] - c.center, c.normal, c.radius, c.speed, c.gain, c.length, c.eps)
    phi = np.zeros(m)
    dphi = np.zeros((m, m))
    phi[:3] = phi3
    dphi[:3, :3] = dphi3
    return phi, dphi


class CircleField:
    """Draws xi_1 onto a circle (a contour to follow) in a plane and circulates along it.

    ``center`` in task coordinates (relative to the master's home end-effector position),
    ``normal`` of the plane, ``radius`` (m), tangential ``speed`` (m/s), convergence
    ``gain`` (m/s) over ``length`` (m). For the pose task (m = 6) the field acts on the
    position and leaves the orientation coordinate alone (phi = 0 there). Runs inside the
    compiled kernel (``jit_terms``), subclasses too unless they override ``__call__``.
    """

    #: the kernel's function of this field: (xi_1, jit_params()) -> (phi, dphi)
    jit_terms = staticmethod(circle_jit)

    def __init__(self, center=(0.0, 0.0, 0.0), normal=(1.0, 0.0, 0.0), radius: float = 0.08,
                 speed: float = 0.05, gain: float = 0.05, length: float = 0.02, m: int = 3):
        self.center = as_array(center, (3,), "assist center")
        self.normal = unit(normal, "assist normal", RedteleopError)
        self.radius = positive(radius, "assist radius", RedteleopError)
        self.speed = float(speed)
        self.gain = positive(gain, "assist gain", RedteleopError)
        self.length = positive(length, "assist length", RedteleopError)
        if m not in (3, 6):
            raise RedteleopError(f"assist field: m must be 3 or 6, got {m}")
        self.m = m
        self._eps = 0.1 * self.radius

    def __call__(self, xi_1):
        phi3, dphi3 = circle_field(xi_1[:3] - self.center, self.normal, self.radius, self.speed,
                                   self.gain, self.length, self._eps)
        if self.m == 3:
            return phi3, dphi3
        phi = np.zeros(6)
        dphi = np.zeros((6, 6))
        phi[:3] = phi3
        dphi[:3, :3] = dphi3
        return phi, dphi

    def jit_params(self) -> np.ndarray:
        """The parameters ``jit_terms`` reads (:data:`CIRCLE`)."""
        return CIRCLE.pack(center=self.center, normal=self.normal, radius=self.radius, speed=self.speed,
                           gain=self.gain, length=self.length, eps=self._eps)

    def contour(self, num: int = 200) -> np.ndarray:
        """Points of the circle (task coordinates), for plots and the viewer."""
        a = np.cross(self.normal, [1.0, 0.0, 0.0])
        if np.linalg.norm(a) < 1e-6:
            a = np.cross(self.normal, [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(self.normal, a)
        s = np.linspace(0.0, 2.0 * np.pi, num)
        return self.center + self.radius * (np.outer(np.cos(s), a) + np.outer(np.sin(s), b))
