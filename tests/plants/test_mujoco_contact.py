"""The MuJoCo plant's contact in the log (``redteleop.plants.mujoco``): the joint-space
contact force MuJoCo applied is in the logged F of every row, so the log's (q, v, tau, F)
replays the dynamics row by row on the built-in plant, whose equations are MuJoCo's without
contact, and F is J_c^T of the logged contact force at the contact point; and the statics
of a tool pressed onto a box, a sphere and a tilted plane with a slanted push: the contact
force balances the push, inside the friction cone and out of the solid, and the joints
balance gravity, the torque and the logged F."""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

import redteleop as rt

pytest.importorskip("mujoco")
from redteleop.plants import Plant  # noqa: E402
from redteleop.plants.mujoco import ContactObject, MujocoPlant  # noqa: E402
from tests.plants._fixtures import ToolPush

TELE = rt.Teleoperator("panda", "panda")
DT = 1e-3
R_TOOL = 0.012     # m, the tool sphere
GAP = 0.02         # m, between the tool sphere and each surface at the slave's home
#: The push on the slave's tool (N): down, with a sideways part of |(-2, -1.5)| = 2.5 N,
#: inside the friction cone of mu = 1 on every surface below (the plane is tilted 11 deg).
PUSH = np.array([-2.0, -1.5, -12.0])
TILT = np.array([0.2, 0.0, 1.0]) / np.linalg.norm([0.2, 0.0, 1.0])
#: (type, offset of the object from the slave's home tool point, size, normal).
SURFACES = {
    "box": ("box", [0.0, 0.0, -GAP - R_TOOL - 0.04], [0.4, 0.4, 0.08], (0.0, 0.0, 1.0)),
    "sphere": ("sphere", [0.0, 0.0, -GAP - R_TOOL - 0.25], [0.25], (0.0, 0.0, 1.0)),
    "tilted-plane": ("plane", [0.0, 0.0, -GAP - R_TOOL / TILT[2]], None, tuple(TILT)),
}


@functools.cache
def _pressed(name: str):
    kind, offset, size, normal = SURFACES[name]
    obj = ContactObject.make(kind, TELE.home_placements[1].translation + offset, size=size, normal=normal)
    plant = MujocoPlant(TELE, objects=[obj], tool_radius=R_TOOL)
    log = rt.simulate(TELE, ToolPush(TELE, PUSH, damping=4.0, fade=0.4), TELE.q_home, duration=1.5, dt=DT, plant=plant)
    return obj, log


@pytest.fixture(scope="module", params=list(SURFACES))
def pressed(request):
    return (request.param, *_pressed(request.param))


def test_the_logged_F_replays_the_dynamics_at_every_row(pressed):
    """Row by row, the built-in plant (the same equations as MuJoCo's Euler step without
    contact: 1e-12 per step, tests/plants/test_mujoco.py) stepped from the logged (q_k,
    v_k) under the logged tau_k + F_k gives the logged (q_k+1, v_k+1) to 1e-8 rad/s: the F
    of every row holds the joint-space force of that row's contact. (Without it v would be
    off by dt M^-1 J^T f_c, about 5e-3 rad/s at 12 N; 1e-8 is MuJoCo's solver tolerance,
    to which the acceleration it integrates and the constraint force it reports agree.)
    More than half the rows are in contact."""
    _, _, log = pressed
    builtin = Plant(TELE)
    q, v, tau, F = log["q"], log["v"], log["tau"], log["F"]
    worst = 0.0
    for k in range(log.steps - 1):
        q1, v1 = builtin.step(q[k], v[k], tau[k], F[k], DT)
        worst = max(worst, float(np.max(np.abs(v1 - v[k + 1]))), float(np.max(np.abs(q1 - q[k + 1]))))
    touching = np.linalg.norm(log["contact_force"], axis=1) > 0.0
    assert worst < 1e-8, worst
    assert touching.sum() > log.steps // 2
    assert np.all(np.abs(F[touching][:, TELE.slices[1]]).max(axis=1) > 0.0)   # the slave's rows carry it
    assert not F[:, TELE.slices[0]].any()                                       # nothing touches the master


def _normal(obj, tool):
    """The contact normal out of the solid at the tool: the sphere's radius through the
    tool point, the box's top face, the plane's declared normal."""
    n = tool - obj.position if obj.kind == "sphere" else np.asarray(obj.normal, dtype=float)
    return n / np.linalg.norm(n)


def test_the_logged_F_is_the_contact_force_at_the_contact_point(pressed):
    """At every row in contact, the slave's logged F is J_c^T f_c with f_c the logged
    contact force and J_c the Jacobian of the contact point, which for the tool sphere
    (radius R) is c = p - (R - depth / 2) n (MuJoCo's contact point, halfway through the
    penetration; p the tool point, n the surface normal): 1e-9 of the largest |F| (the
    same product computed twice). Friction's moment about the tool point is in it: read
    at the tool point instead (c = p) it differs."""
    _, obj, log = pressed
    arm, s = TELE.slave, TELE.slices[1]
    data = arm.create_data()
    F, fc, depth = log["F"][:, s], log["contact_force"], log["contact_depth"]
    worst, moment = 0.0, 0.0
    for k in np.flatnonzero(np.linalg.norm(fc, axis=1) > 0.0):
        q = log["q"][k, s]
        p = arm.frame_placement(q).translation
        c = p - (R_TOOL - depth[k] / 2) * _normal(obj, p)
        J6 = pin.computeFrameJacobian(arm.model, data, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        J_c = J6[:3] - pin.skew(c - p) @ J6[3:]
        worst = max(worst, float(np.abs(F[k] - J_c.T @ fc[k]).max()))
        moment = max(moment, float(np.abs(F[k] - J6[:3].T @ fc[k]).max()))
    scale = float(np.abs(F).max())
    assert scale > 1.0 and worst < 1e-9 * scale, (worst, scale)
    assert moment > 1e-4 * scale, moment


def test_contact_statics_balance_a_slanted_push(pressed):
    """Settled (the last 0.4 s, joint speeds below 1e-2 rad/s: MuJoCo's soft friction lets
    the tool creep), statics holds on every row: the contact force is -PUSH within 1 % of
    |PUSH| (the objects take the whole push, sideways part included; what is left is the
    friction's moment R |f_t| = 0.03 N m about the tool point, which only the damping
    holds, over the arm's lever of more than 0.3 m: 0.1 N), it pushes out of the solid
    along the surface's normal with its tangential part inside the friction cone
    (|f_t| <= mu f_n, mu = 1), and the slave's joints balance: F_s = g_s(q) - tau_s (the
    logged joint-space contact force is what holds the arm; the rest, M a + C v, is under
    1 % of |J^T PUSH| at these speeds)."""
    name, obj, log = pressed
    s = TELE.slices[1]
    arm = TELE.slave
    data = arm.create_data()
    settled = log["t"] >= log["t"][-1] - 0.4
    assert np.abs(log["v"][settled]).max() < 1e-2
    scale = np.abs(pin.computeFrameJacobian(arm.model, data, log["q"][-1, s], arm.frame_id,
                                            pin.LOCAL_WORLD_ALIGNED)[:3].T @ PUSH).max()
    for k in np.flatnonzero(settled):
        f = log["contact_force"][k]
        np.testing.assert_allclose(f, -PUSH, atol=0.01 * np.linalg.norm(PUSH))
        n = _normal(obj, arm.frame_placement(log["q"][k, s]).translation)
        f_n = float(f @ n)
        assert f_n > 0.0 and np.linalg.norm(f - f_n * n) <= obj.friction * f_n
        g = pin.computeGeneralizedGravity(arm.model, data, log["q"][k, s])
        assert np.abs(log["F"][k, s] - (g - log["tau"][k, s])).max() < 0.01 * scale
