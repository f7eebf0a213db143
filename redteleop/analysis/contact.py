"""Transparency and contact figures of a run, from its log: the operator's force at the
master's tool point and the environment's force at the slave's, in N, recovered from the
logged joint-space forces F (the plant's truth, never seen by the controller) through
the dynamically consistent inverse f = (J M^-1 J^T)^-1 J M^-1 F_i (exact for a force
applied at the tool point, F_i = J^T f), their ratio in contact, the coordination error
in contact, the largest contact force and the energy the slave delivers to the
environment; and the felt ripple in contact (``redteleop.analysis.ripple``): the
high-frequency RMS of the master's torque and of the reflected force f_hat_e."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .knots import KNOT_SPACING, splined_products
from .ripple import ripple_metrics

#: A contact force below this (N) counts as no contact.
CONTACT_THRESHOLD = 0.5


class ToolForces(NamedTuple):
    """Per logged row (or every ``stride``-th): the operator's force on the master and the
    environment's force on the slave at their tool points (world frame, N), and the
    slave's tool-point velocity (m/s)."""

    t: np.ndarray
    operator: np.ndarray
    environment: np.ndarray
    slave_velocity: np.ndarray


def _tool_maps(arm):
    """configurations -> [[(J M^-1 J^T)^-1 J M^-1, 0], [0, J]] (6 x 2n) per configuration
    of ``arm``, the maps of [F; v] to its tool-point force and velocity."""
    model, data, n = arm.model, arm.create_data(), arm.n

    def maps(qs: np.ndarray) -> np.ndarray:
        M, J = np.empty((len(qs), n, n)), np.empty((len(qs), 3, n))
        for k, qk in enumerate(qs):
            M[k] = pin.crba(model, data, qk)
            J[k] = pin.computeFrameJacobian(model, data, qk, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        MiJt = np.linalg.solve(M, np.swapaxes(J, 1, 2))   # the solves batched over the configurations
        A = np.zeros((len(qs), 6, 2 * n))
        A[:, :3, :n] = np.linalg.solve(J @ MiJt, np.swapaxes(MiJt, 1, 2))
        A[:, 3:, n:] = J
        return A
    return maps


def tool_forces(log, tele, stride: int = 1, spacing: float = KNOT_SPACING) -> ToolForces:
    """The tool-point forces of a log (position rows of the tool frame's Jacobian). The
    maps (J M^-1 J^T)^-1 J M^-1 and J depend on the configuration only: evaluated at knot
    rows and splined between them (:mod:`redteleop.analysis.knots`), applied to each row's
    own F and v (``spacing`` 0: evaluated at every row)."""
    rows = np.arange(0, len(log["t"]), max(int(stride), 1))
    t, q, v, F = log["t"], log["q"], log["v"], log["F"]
    out = [splined_products(t, q[:, sq], np.hstack([F[:, s], v[:, s]]), _tool_maps(arm), spacing)[rows]
           for arm, sq, s in zip(tele.arms, tele.q_slices, tele.slices)]
    return ToolForces(t[rows], out[0][:, :3], out[1][:, :3], out[1][:, 3:])


def contact_metrics(log, tele, late: float = 0.25, stride: int | None = None) -> dict[str, float]:
    """The contact rows of the summary (empty when the slave never touches anything):
    contact force at its maximum and in the late window (the last ``late`` of the run),
    the operator's force there, their ratio |f_e| / |f_h| (the force the environment
    receives per newton of the operator's push), ||e_2|| in contact, and the energy the
    slave delivers to the environment, -integral f_e . x_s_dot dt (J), and the felt
    ripple (:func:`redteleop.analysis.ripple.ripple_metrics`: master torque, N m; reflected
    force f_hat_e, N)."""
    steps = len(log["t"]) if "t" in log else 0
    if "F" not in log or steps < 2:
        return {}
    if stride is None:  # about 4000 rows: the figures are of slow contact, not of chatter
        stride = max(steps // 4000, 1)
    tf = tool_forces(log, tele, stride)
    fe = np.linalg.norm(tf.environment, axis=1)
    if fe.max() < CONTACT_THRESHOLD:
        return {}
    fh = np.linalg.norm(tf.operator, axis=1)
    k0 = min(int((1.0 - late) * len(fe)), len(fe) - 1)
    touching = fe > CONTACT_THRESHOLD
    late_contact = touching.copy()
    late_contact[:k0] = False
    m = tele.m
    x = log["x"][::stride][:len(fe)]
    e2 = np.linalg.norm(x[:, m:m + 3] - x[:, :3], axis=1)
    dt_row = float(np.median(np.diff(tf.t))) if len(tf.t) > 1 else 0.0
    power = -np.einsum("ij,ij->i", tf.environment, tf.slave_velocity)
    out = {
        "contact_force_max": float(fe.max()),
        "contact_force_late": float(np.mean(fe[k0:])),
        "operator_force_late": float(np.mean(fh[k0:])),
        "operator_force_rms": float(np.sqrt(np.mean(fh ** 2))),
        "contact_energy": float(np.sum(power) * dt_row),
        "contact_fraction": float(np.mean(touching)),
    }
    out.update(ripple_metrics(log, tele, late))  # what force feedback carries into the hand
    if late_contact.any():
        out["force_ratio_late"] = float(np.mean(fe[late_contact]) / max(np.mean(fh[late_contact]), 1e-9))
        out["e2_contact_late"] = float(np.sqrt(np.mean(e2[late_contact] ** 2)))
    return out


def force_at(log, tele, times, which: str = "environment") -> np.ndarray:
    """|f| at the given times (the nearest logged rows): e.g. the contact force at 8 s
    and 20 s."""
    t = log["t"]
    rows = np.clip(np.searchsorted(t, np.asarray(times, dtype=float)), 0, log.steps - 1)
    sub = type(log)({key: log[key][rows] for key in ("t", "q", "v", "F")}, log.meta, tele)
    return np.linalg.norm(getattr(tool_forces(sub, tele), which), axis=1)


def endpoint_forces(tele, i: int, q: np.ndarray, F: np.ndarray, stride: int = 1) -> np.ndarray:
    """|f| of the end-effector force of arm ``i`` behind its joint force F_i = J_i^T f, per
    ``stride``-th logged row (least squares; exact for a force applied at the tool point)."""
    arm, sq, s = tele.arms[i], tele.q_slices[i], tele.slices[i]
    data = arm.create_data()
    out = []
    for k in range(0, len(q), stride):
        pin.computeJointJacobians(arm.model, data, q[k, sq])
        J = pin.getFrameJacobian(arm.model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        f, *_ = np.linalg.lstsq(J.T, F[k, s], rcond=None)
        out.append(np.linalg.norm(f))
    return np.asarray(out)
