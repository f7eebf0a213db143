"""Task coordinates of one arm (SPEC "Task coordinates").

``position`` (m = 3): x = p - p_home, the end-effector position relative to its home
position, in the world frame. The shift matters: the target system (52) rests at
lambda_d = 0, so the task origin must be a pose the arm can hold (the home pose), not the
robot base.

``pose`` (m = 6): x = [p - p_home; log3(R_home^T R)]. The orientation coordinate is the
rotation vector of the end-effector relative to its home orientation. Its Jacobian is
exact, x_dot = J theta_dot literally: d/dt log3(R_rel) = Jlog3(R_rel) omega_local, with
Jlog3 the inverse right Jacobian of SO(3). It is singular where the relative rotation
angle reaches pi (log3 jumps there); :data:`ROTATION_ANGLE_LIMIT` keeps well clear of it.
"""

from __future__ import annotations

import numpy as np

from .._jit import dot, jitable, matmul, matvec, shift_jacobians

#: Largest relative rotation angle (rad) the pose coordinate accepts; beyond it the
#: coordinate is too close to its singularity at pi.
ROTATION_ANGLE_LIMIT = np.pi - 0.2


@jitable
def skew(w):
    out = np.zeros((3, 3))
    out[0, 1] = -w[2]
    out[0, 2] = w[1]
    out[1, 0] = w[2]
    out[1, 2] = -w[0]
    out[2, 0] = -w[1]
    out[2, 1] = w[0]
    return out


@jitable
def log3(R):
    """Rotation vector of R (valid away from angle pi)."""
    c = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) * 0.5
    c = min(1.0, max(-1.0, c))
    angle = np.arccos(c)
    w = np.empty(3)
    w[0] = R[2, 1] - R[1, 2]
    w[1] = R[0, 2] - R[2, 0]
    w[2] = R[1, 0] - R[0, 1]
    if angle < 1e-4:
        factor = 0.5 * (1.0 + angle * angle / 6.0)
    else:
        factor = angle / (2.0 * np.sin(angle))
    return factor * w


@jitable
def _jlog3_coefficient(t):
    """c(t) = 1/t^2 - cot(t/2)/(2t) and its derivative, for Jlog3 = I + [w]/2 + c [w]^2."""
    if t < 1e-3:
        t2 = t * t
        return 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0, t / 360.0 + t2 * t / 7560.0
    cot = 1.0 / np.tan(0.5 * t)
    csc2 = 1.0 / np.sin(0.5 * t) ** 2
    c = 1.0 / (t * t) - cot / (2.0 * t)
    dc = -2.0 / (t * t * t) + cot / (2.0 * t * t) + csc2 / (4.0 * t)
    return c, dc


@jitable
def jlog3(w):
    """Inverse right Jacobian of SO(3) at the rotation vector w (Pinocchio's Jlog3)."""
    t = np.sqrt(dot(w, w))
    c, _ = _jlog3_coefficient(t)
    W = skew(w)
    return np.eye(3) + 0.5 * W + c * matmul(W, W)


@jitable
def jlog3_dot(w, w_dot):
    """Time derivative of jlog3(w) along w_dot."""
    t = np.sqrt(dot(w, w))
    c, dc = _jlog3_coefficient(t)
    W = skew(w)
    Wd = skew(w_dot)
    t_dot = dot(w, w_dot) / t if t > 1e-12 else 0.0
    return 0.5 * Wd + dc * t_dot * matmul(W, W) + c * (matmul(Wd, W) + matmul(W, Wd))


@jitable
def task_coordinates(pose, p, R, J6, J6_dot, v, p_home, R_home):
    """x, J, J_dot of one arm from the frame placement (p, R) and its 6 x n Jacobian
    J6 and time variation J6_dot in LOCAL_WORLD_ALIGNED (linear rows first).

    Returns (x, J, J_dot, angle) with angle the relative rotation angle (0 for position).
    """
    n = J6.shape[1]
    if not pose:
        return p - p_home, J6[:3], J6_dot[:3], 0.0
    R_rel = matmul(R_home.T, R)
    w = log3(R_rel)
    angle = np.sqrt(dot(w, w))
    # omega_local = R^T omega_world; d/dt(R^T Jw) = R^T (Jw_dot - [omega]x Jw).
    Jw = J6[3:]
    omega = matvec(Jw, v)
    J_loc = matmul(R.T, Jw)
    J_loc_dot = matmul(R.T, J6_dot[3:] - matmul(skew(omega), Jw))
    L = jlog3(w)
    J_rot = matmul(L, J_loc)
    w_dot = matvec(J_rot, v)
    J_rot_dot = matmul(jlog3_dot(w, w_dot), J_loc) + matmul(L, J_loc_dot)
    x = np.empty(6)
    x[:3] = p - p_home
    x[3:] = w
    J = np.empty((6, n))
    J[:3] = J6[:3]
    J[3:] = J_rot
    J_dot = np.empty((6, n))
    J_dot[:3] = J6_dot[:3]
    J_dot[3:] = J_rot_dot
    return x, J, J_dot, angle


@jitable
def frame_jacobians(R_joint, p_joint, R_frame, p_frame, J_world, J_world_dot, support, v):
    """Placement and LOCAL_WORLD_ALIGNED Jacobian (and its time variation) of a frame fixed
    on a joint, from what ``pinocchio.computeCoriolisMatrix`` leaves in its data: the
    joint's world placement (oMi) and the world-frame joint Jacobians data.J, data.dJ.

    (R_frame, p_frame) is the frame's constant placement on the joint; ``support`` is 1 on
    the columns of the joints that move the frame, 0 elsewhere. A world-frame column is the
    spatial velocity at the world origin, so at the frame origin p the linear part is
    J_lin - [p]x J_ang, and its rate adds -[p_dot]x J_ang with p_dot the frame's linear
    velocity: the same numbers as ``getFrameJacobian`` / ``getFrameJacobianTimeVariation``
    without two more Pinocchio calls. Returns (p, R, J6, J6_dot), linear rows first.
    """
    R = matmul(R_joint, R_frame)
    p = p_joint + matvec(R_joint, p_frame)
    J6, J6_dot = shift_jacobians(J_world, J_world_dot, support, p, v)
    return p, R, J6, J6_dot
