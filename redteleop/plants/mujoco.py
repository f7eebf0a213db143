"""A MuJoCo plant: both arms' dynamics (1), (2) stepped by MuJoCo, with real contact
between the slave's tool and rigid objects (boxes, planes, spheres). Optional extra
``mujoco``.

The MuJoCo model is written from the teleoperator's combined Pinocchio model
(``tele.model``), which is the arms' URDFs after the robot files' reduction (locked
joints), base placements and armature. Writing it from there rather than importing the
URDF into MuJoCo gives the same kinematics and inertias by construction and avoids what
MuJoCo's URDF import changes: it keeps ``damping="0.003"`` and the joint ranges, sets no
armature, fuses fixed links its own way and needs the ``package://`` meshes. So:

- no joint damping, friction loss or joint ranges (the built-in plant has none either:
  a joint limit is the sub-task's business, not a wall);
- Euler integrator at the run's dt (MuJoCo's Euler is semi-implicit like ours, and with
  no damping it is explicit in the velocity), Pinocchio's gravity;
- the arms carry no collision geometry except one sphere at the slave's tool point (no
  meshes): contact is tool against the declared objects. The links themselves pass
  through objects.

Without contact this plant and :class:`redteleop.plants.Plant` integrate the same
equations; ``tests/plants/test_mujoco.py`` checks they agree to 1e-9 rad over 2 s.

Contact is the environment the slave meets: its joint-space force (MuJoCo's
``qfrc_constraint``, from the state at t_k) is added to the log's ``F`` row of step k, the
force the observers estimate (F_E in (2)). The plant also records, per step, the
Cartesian force the objects exert on the slave's tool (``contact_force``, N, world frame)
and the deepest penetration (``contact_depth``, m): ``simulate`` logs them under those
keys (the plant's ``log_keys``).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from .._checks import positive
from ..backends.compile import compile_law
from ..law.jit import jitable
from .euler import STATE_EXCEEDED, STEP_OK, TORQUE_EXCEEDED
from ..errors import RobotConfigError, ScenarioError
from ..model import Teleoperator
from .euler import Plant
from .objects import ContactObject

__all__ = ["ContactObject", "MujocoPlant", "build_spec", "tool_point_force"]

DEFAULT_TOOL_RADIUS = 0.01   # m, the slave's collision sphere at its tool point

_TOOL_GEOM = "slave/tool"


def _quat(R: np.ndarray) -> np.ndarray:
    """MuJoCo's (w, x, y, z) of a rotation matrix."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def _z_to(normal: np.ndarray) -> np.ndarray:
    """A quaternion turning the z axis onto ``normal`` (a plane's normal)."""
    q = np.empty(4)
    mujoco.mju_quatZ2Vec(q, np.asarray(normal, dtype=float))
    return q


def build_spec(tele: Teleoperator, objects=(), tool_radius: float = DEFAULT_TOOL_RADIUS) -> mujoco.MjSpec:
    """The MuJoCo model of both arms (from ``tele.model``) and the objects."""
    model = tele.model
    spec = mujoco.MjSpec()
    spec.modelname = "redteleop"
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.gravity = np.array(model.gravity.linear)
    bodies = {0: spec.worldbody}
    for arm in tele.arms:  # MuJoCo's hinge qpos is the angle, Pinocchio's a (cos, sin) pair
        arm.joints.require_euclidean("MujocoPlant", arm.name)
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nv != 1 or jm.nq != 1:
            raise RobotConfigError(f"MujocoPlant: joint {model.names[j]} ({jm.shortname()}) is not revolute or "
                                   "prismatic")
        M = model.jointPlacements[j]
        body = bodies[model.parents[j]].add_body(name=model.names[j], pos=np.array(M.translation),
                                                 quat=_quat(M.rotation))
        inertia = model.inertias[j]
        if inertia.mass <= 0:
            raise RobotConfigError(f"MujocoPlant: the body of joint {model.names[j]} has no mass")
        I = np.array(inertia.inertia)
        body.explicitinertial = True
        body.mass = inertia.mass
        body.ipos = np.array(inertia.lever)
        body.fullinertia = np.array([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])
        jd = jm.createData()
        jm.calc(jd, np.zeros(1))
        S = np.array(jd.S).ravel()   # motion subspace [linear; angular] in the joint frame
        hinge = np.linalg.norm(S[3:]) > 0
        body.add_joint(name=model.names[j], type=mujoco.mjtJoint.mjJNT_HINGE if hinge else mujoco.mjtJoint.mjJNT_SLIDE,
                       axis=S[3:] if hinge else S[:3], armature=float(model.armature[jm.idx_v]), damping=0.0,
                       frictionloss=0.0, limited=mujoco.mjtLimited.mjLIMITED_FALSE)
        bodies[j] = body
    tool = model.frames[tele.frame_id(1)]
    bodies[tool.parentJoint].add_geom(name=_TOOL_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE,
                                      size=[positive(tool_radius, "tool_radius", ScenarioError), 0, 0],
                                      pos=np.array(tool.placement.translation))
    for i, obj in enumerate(objects):
        common = dict(name=f"object{i}", friction=[obj.friction, 0.005, 0.0001], solref=list(obj.solref),
                      solimp=list(obj.solimp), pos=obj.position)
        if obj.kind == "box":
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=obj.size / 2, **common)
        elif obj.kind == "sphere":
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[obj.size[0], 0, 0], **common)
        else:
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], quat=_z_to(obj.normal),
                                    **common)
    return spec


@jitable
def load_state(q, v, tau, F, tau_max, qpos, qvel, qfrc_applied):
    """MuJoCo's state and applied force from (q, v) and tau + F, after the torque check
    of the simulation: TORQUE_EXCEEDED (nothing loaded) if some |tau_j| > tau_max_j or is
    NaN, else STEP_OK. (qfrc_applied is read by mj_step2 only, so it may be written before
    mj_step1.)"""
    if not np.all(np.abs(tau) <= tau_max):
        return TORQUE_EXCEEDED
    qpos[:] = q
    qvel[:] = v
    qfrc_applied[:] = tau + F
    return STEP_OK


@jitable
def unload_state(qpos, qvel, qfrc_constraint, v_max, F, q_next, v_next):
    """After the step: the contact's joint-space force added to F, the new state into
    (q_next, v_next); STATE_EXCEEDED if it is not finite or some |v_j| > v_max_j, else
    STEP_OK."""
    F += qfrc_constraint
    q_next[:] = qpos
    v_next[:] = qvel
    if not (np.all(np.abs(v_next) <= v_max) and np.all(np.isfinite(q_next))):
        return STATE_EXCEEDED
    return STEP_OK


@jitable
def add_contact_force(f6, frame, sign, out):
    """out += sign R^T f, f = f6[:3] the force of mj_contactForce in the contact frame
    (geom1's on geom2), R = frame (9,) its rows [normal; tangent; tangent]."""
    for a in range(3):
        out[a] += sign * (frame[a] * f6[0] + frame[3 + a] * f6[1] + frame[6 + a] * f6[2])


# compiled once, cached with the built-in plant's update (same sources)
_load_state = compile_law(load_state, ("law", "plants"))
_unload_state = compile_law(unload_state, ("law", "plants"))
_add_contact_force = compile_law(add_contact_force, ("law", "plants"))


class MujocoPlant(Plant):
    """Master and slave stepped by MuJoCo under T + F, F = [F_H; F_E] from the force
    models plus the contact of the slave's tool with ``objects`` (:class:`ContactObject`,
    world frame).

    ``force_into`` is the built-in plant's (the force models, through Pinocchio).
    :meth:`advance` loads (q, v) and tau + F (``qfrc_applied``, which only ``mj_step2``
    reads) into MuJoCo, then runs ``mj_step1`` (positions, contacts and Jacobians at the
    loaded state; after a plain ``mj_step`` they would be those of the state before the
    integration) and ``mj_step2`` (contact solve, Euler step); the contact's joint-space
    force of that step is added to ``F`` (the log's row). After each :meth:`advance`,
    ``contact_force`` (3,) is the force the objects exert on the slave's tool (world
    frame, N) and ``contact_depth`` the deepest penetration (m, >= 0); ``log_keys`` tells
    ``simulate`` to log both. ``reset()`` (``simulate`` calls it) gives each run a fresh
    MjData (no warm start, warnings or contacts of the previous run).
    """

    log_keys = ("contact_force", "contact_depth")

    def __init__(self, tele: Teleoperator, operator=None, environment=None, objects=(),
                 tool_radius: float = DEFAULT_TOOL_RADIUS):
        super().__init__(tele, operator, environment)
        self.objects = tuple(objects)
        for obj in self.objects:
            if not isinstance(obj, ContactObject):
                raise ScenarioError(f"MujocoPlant objects: expected ContactObject (ContactObject.make(...)), got {obj!r}")
        self.tool_radius = positive(tool_radius, "tool_radius", ScenarioError)
        self.spec = build_spec(tele, self.objects, self.tool_radius)
        self.mj_model = self.spec.compile()
        self.mj_data = mujoco.MjData(self.mj_model)
        m = self.mj_model
        # MuJoCo numbers the dofs depth first; serial arms keep Pinocchio's order
        names = [m.joint(m.dof_jntid[i]).name for i in range(m.nv)]
        if m.nv != tele.nv or names != list(tele.model.names)[1:]:
            raise RobotConfigError("MujocoPlant: MuJoCo orders the joints differently from Pinocchio "
                                   f"({names} vs {list(tele.model.names)[1:]}); branching arms are not supported")
        self._tool = m.geom(_TOOL_GEOM).id
        self._f6 = np.zeros(6)
        self.contact_force = np.zeros(3)
        self.contact_depth = np.zeros(())
        # views of MuJoCo's arrays and its warning counter, taken once (each attribute
        # access through the bindings costs a microsecond)
        d = self.mj_data
        self._io = (d.qpos, d.qvel, d.qfrc_applied, d.qfrc_constraint)
        self._badqacc = d.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)]
        self._dt: float | None = None
        self._touching = False
        self.reset()

    def reset(self) -> None:
        """A fresh MuJoCo state (no warm start, no warnings)."""
        mujoco.mj_resetData(self.mj_model, self.mj_data)
        self._dt = None
        self.contact_force[:] = 0.0
        self.contact_depth[()] = 0.0
        self._touching = False

    def _record_contacts(self) -> None:
        """contact_force and contact_depth from the step's active contacts."""
        m, d = self.mj_model, self.mj_data
        con = d.contact   # the active contacts, field by field (ncon rows)
        frame, f6, out, tool = con.frame, self._f6, self.contact_force, self._tool
        out[:] = 0.0
        depth = 0.0
        # plain Python over the (few) contacts: numpy's per-call cost would dominate
        for i, ((g1, g2), dist) in enumerate(zip(con.geom.tolist(), con.dist.tolist())):
            if tool == g1 or tool == g2:
                mujoco.mj_contactForce(m, d, i, f6)
                _add_contact_force(f6, frame[i], 1.0 if g2 == tool else -1.0, out)
                depth = max(depth, -dist)
        self.contact_depth[()] = depth

    def advance(self, q, v, tau, F, dt: float, v_max, tau_max, q_next, v_next) -> int:
        """One MuJoCo step under tau + F, the contact's joint-space force added to F;
        the status codes of :meth:`Plant.advance`."""
        m, d = self.mj_model, self.mj_data
        qpos, qvel, qfrc_applied, qfrc_constraint = self._io
        if _load_state(q, v, tau, F, tau_max, qpos, qvel, qfrc_applied):
            return TORQUE_EXCEEDED
        if dt != self._dt:
            m.opt.timestep = self._dt = dt
        bad = self._badqacc.number
        mujoco.mj_step1(m, d)
        mujoco.mj_step2(m, d)
        if self._badqacc.number != bad:
            # MuJoCo resets the state on a non-finite acceleration: report it as one
            v_next[:] = np.nan
            q_next[:] = qpos
            return STATE_EXCEEDED
        status = _unload_state(qpos, qvel, qfrc_constraint, v_max, F, q_next, v_next)
        if d.ncon:
            self._record_contacts()
            self._touching = True
        elif self._touching:
            self.contact_force[:] = 0.0
            self.contact_depth[()] = 0.0
            self._touching = False
        return status


def tool_point_force(tele: Teleoperator, q_arm: np.ndarray, F_arm: np.ndarray, arm: int = 1) -> np.ndarray:
    """The Cartesian force at an arm's tool point (``arm`` 0 master, 1 slave) whose
    joint-space image J^T f best matches ``F_arm`` (least squares; exact when F_arm is a
    force at that point): how a joint-space force of the log reads in N."""
    a = tele.arms[arm]
    J = pin.computeFrameJacobian(a.model, a.create_data(), q_arm, a.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
    return np.linalg.lstsq(J.T, F_arm, rcond=None)[0]
