"""Classes a user writes: a sub-task and a velocity field with kernel functions of their
own (``jit_terms``) and parameters (``jit_params``), run inside the compiled step.

In a file of their own because the compiled kernel that calls them is cached under a key
that includes this file's source: editing the tests does not recompile it.
"""

from __future__ import annotations

import numpy as np

import redteleop as rt


@rt.jitable
def posture_terms(q, v, params):
    """rho = -1/2 sum w_j (q_j - q_ref_j)^2 (params: q_ref, w): stay near a posture."""
    n = q.shape[0]
    d = q - params[:n]
    w = params[n:2 * n]
    return -0.5 * np.sum(w * d * d), -w * d, -w * v


class Posture:
    """A user's sub-task with its own kernel function (jit_terms) and parameters."""

    jit_terms = staticmethod(posture_terms)

    def __init__(self, arm, weight=0.5):
        self.q_ref = arm.q_home + 0.1
        self.w = np.linspace(weight, 2 * weight, arm.n)

    def jit_params(self):
        return np.concatenate([self.q_ref, self.w])

    def evaluate(self, q, v):
        rho, grad, hess_v = posture_terms(q, v, self.jit_params())
        return float(rho), grad, hess_v


@rt.jitable
def sink_terms(xi_1, params):
    """phi = -speed tanh(A (xi - c) / l) on the position, A a fixed non-symmetric matrix
    (so dphi is not symmetric); params: c (3), speed, l."""
    m = xi_1.shape[0]
    A = np.array([[1.0, 0.4, 0.0], [-0.3, 1.0, 0.2], [0.1, 0.0, 1.0]])
    z = np.zeros(3)
    for i in range(3):
        for j in range(3):
            z[i] += A[i, j] * (xi_1[j] - params[j]) / params[4]
    th = np.tanh(z)
    phi = np.zeros(m)
    dphi = np.zeros((m, m))
    phi[:3] = -params[3] * th
    dphi[:3, :3] = (-params[3] / params[4]) * ((1.0 - th * th).reshape((3, 1)) * A)
    return phi, dphi


class Sink:
    """A user's velocity field with its own kernel function (bounded by ``speed``)."""

    jit_terms = staticmethod(sink_terms)

    def __init__(self, center, speed=0.03, length=0.05):
        self.params = np.concatenate([center, [speed, length]])

    def jit_params(self):
        return self.params

    def __call__(self, xi_1):
        return sink_terms(np.ascontiguousarray(xi_1, dtype=float), self.params)
