"""The combined 2n-DOF teleoperator model (10)-(17) on two Pinocchio arms."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, Sequence

import numpy as np
import pinocchio as pin

from ._checks import as_array
from .errors import RedteleopError, ShapeError, SingularityError
from .law.coordinates import ROTATION_ANGLE_LIMIT, task_coordinates_into
from .law.layouts import COORDINATES, PROJECTOR
from .law.projector import arm_projector_into
from .frames import frame_id
from .preflight import HomeReport, check_home, preflight as _preflight
from .robot import Arm, RobotSpec

from .tasks import TASKS

#: Default delta of Remark 2: the smallest singular value of J_f (units 1/(kg m)) below
#: which the controller refuses to run. Two Pandas with armature 0.1 sit at ~0.3-1.5 in
#: their workspace; at 1e-3 J_f^+ gains ~1e3 and the torques are no longer meaningful.
DEFAULT_DELTA = 1e-3
#: The singularity guard relative to the arms' own scale: the run stops where sigma_min(J_f)
#: falls below this fraction of its value at the home pose (of the arm whose home value is
#: smaller). sigma_min(J_f) at home is 0.40 on the Panda with armature 0.1 and 0.26-0.29 on a
#: Talos arm whose home the pre-flight refuses: an absolute delta cannot mean the same on both
#: (J_f = J M^-1 carries each arm's inertia).
DEFAULT_DELTA_RELATIVE = 0.05


@dataclass
class ArmTerms:
    """What Pinocchio gives for one arm at (q, v), for analysis (the controller's kernel
    reads the same quantities from its own data)."""

    M: np.ndarray       # inertia with armature (n x n)
    C: np.ndarray       # Coriolis matrix, M_dot = C + C^T
    gravity: np.ndarray  # generalized gravity g(q)
    x: np.ndarray       # task coordinates (m)
    J: np.ndarray       # task Jacobian (m x n)
    J_dot: np.ndarray   # its time variation
    angle: float        # relative rotation angle (pose task), 0 for position

    @property
    def g(self) -> np.ndarray:
        """The generalized gravity (the name ``gravity`` is preferred: ``g`` is the sub-task
        control (83) in the law and the log)."""
        return self.gravity


class ArmStructure(NamedTuple):
    """The J_f structure of one arm (17), (20)-(28), from ``arm_projector_into``."""

    Minv: np.ndarray
    M_dot: np.ndarray
    Jf: np.ndarray
    Jf_dot: np.ndarray
    Jf_pinv: np.ndarray
    Jf_pinv_dot: np.ndarray
    P: np.ndarray
    J_phi: np.ndarray
    sigma_min: float


def task_coordinates(pose: bool, p: np.ndarray, R: np.ndarray, J6: np.ndarray, J6_dot: np.ndarray,
                     v: np.ndarray, p_home: np.ndarray, R_home: np.ndarray) -> tuple[Any, ...]:
    """(x, J, J_dot, angle) of one arm from its frame placement and LOCAL_WORLD_ALIGNED
    Jacobians: the law's ``task_coordinates_into`` on a buffer of its own (Python views
    keep it alive)."""
    n = J6.shape[1]
    m = 6 if pose else 3
    c = COORDINATES.views(COORDINATES.zeros(n, m), n, m)
    c.p[:], c.R[:], c.J6[:], c.J6_dot[:] = p, R, J6, J6_dot
    J, J_dot, angle = task_coordinates_into(c, pose, v, p_home, R_home)
    return c.x, J, J_dot, angle


def arm_structure(M: np.ndarray, C: np.ndarray, J: np.ndarray, J_dot: np.ndarray) -> ArmStructure:
    """The J_f structure of one arm: the law's ``arm_projector_into`` on a buffer of its own."""
    n, m = M.shape[0], J.shape[0]
    d = PROJECTOR.views(PROJECTOR.zeros(n, m), n, m)
    sigma = arm_projector_into(d, M, C, J, J_dot)
    return ArmStructure(d.Minv, d.M_dot, d.Jf, d.Jf_dot, d.Jf_pinv, d.Jf_pinv_dot, d.P, d.J_phi, float(sigma))


@dataclass
class Snapshot:
    """Every model quantity at one (q, v), stacked over both arms (2n / 2m rows)."""

    q: np.ndarray
    v: np.ndarray
    M: np.ndarray
    Minv: np.ndarray
    Mdot: np.ndarray
    C: np.ndarray
    gravity: np.ndarray
    nle: np.ndarray
    J: np.ndarray
    Jdot: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    theta_f: np.ndarray
    Jf: np.ndarray
    Jf_dot: np.ndarray
    Jf_pinv: np.ndarray
    Jf_pinv_dot: np.ndarray
    P: np.ndarray
    J_phi: np.ndarray
    sigma_min: float

    @property
    def g(self) -> np.ndarray:
        """The generalized gravity (``gravity`` is the preferred name)."""
        return self.gravity


class TaskState(NamedTuple):
    """The task-space state at one (q, v), stacked over both arms (2m rows), and the
    joint-space momentum: what a controller's reset needs (:meth:`Teleoperator.task_state`)."""

    x: np.ndarray
    xdot: np.ndarray
    theta_f: np.ndarray
    sigma_min: float


def block_diag(*blocks: np.ndarray) -> np.ndarray:
    """blkdiag of 2-D blocks (what scipy.linalg.block_diag gives, without importing scipy)."""
    out = np.zeros((sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks)))
    r = c = 0
    for b in blocks:
        out[r:r + b.shape[0], c:c + b.shape[1]] = b
        r, c = r + b.shape[0], c + b.shape[1]
    return out


def _placement(value) -> pin.SE3:
    if value is None:
        return pin.SE3.Identity()
    if isinstance(value, pin.SE3):
        return value
    arr = np.asarray(value, dtype=float)
    if arr.shape == (3,):
        return pin.SE3(np.eye(3), arr)
    if arr.shape == (4, 4):
        return pin.SE3(arr)
    raise ShapeError(f"base placement: expected a pinocchio.SE3, a translation (3,) or a 4x4 matrix, got shape {arr.shape}")


#: Name prefixes of the two arms in :attr:`Teleoperator.model`.
PREFIXES = ("master/", "slave/")


def _prefixed(model: pin.Model, prefix: str) -> pin.Model:
    out = pin.Model(model)
    for j in range(1, out.njoints):
        out.names[j] = prefix + out.names[j]
    for i in range(out.nframes):
        f = out.frames[i]
        f.name = prefix + f.name
        out.frames[i] = f
    return out


def combined_model(arms) -> tuple[pin.Model, tuple[int, int]]:
    """Both arms in one Pinocchio model (two trees on the world), joint and frame names
    prefixed ``master/`` and ``slave/``; configuration and velocity are [q_m; q_s]. Its
    M, C, g, J are block diagonal: one call of a Pinocchio algorithm does both arms (the
    control step and the plant use it; the analysis path goes arm by arm). Returns the
    model and, per arm, the combined joint id of the end-effector frame's parent joint.
    """
    a, b = (_prefixed(arm.model, p) for arm, p in zip(arms, PREFIXES))
    model = pin.appendModel(a, b, 0, pin.SE3.Identity())
    # appendModel leaves the rotor inertia out: the block structure puts it back
    model.armature[:] = np.concatenate([arm.model.armature for arm in arms])
    ids = tuple(model.getJointId(p + arm.model.names[arm.model.frames[arm.frame_id].parentJoint])
                for arm, p in zip(arms, PREFIXES))
    return model, ids


class Teleoperator:
    """Master and slave arms as one 2n-DOF system.

    >>> tele = Teleoperator("panda", "panda")          # names from robots/, or TOML paths
    >>> snap = tele.compute(tele.q_home, np.zeros(tele.nv))

    ``task``: ``"position"`` (m = 3) or ``"pose"`` (m = 6), see ``redteleop.law.coordinates``.
    ``bases``: world placements of the two bases (SE3, translation or 4x4); by default the
    arms stand side by side, 1.2 m apart along y, master at y = -0.6.
    ``delta``: the bound of Remark 2 on sigma_min(J_f); ``delta_relative``: the same bound as a
    fraction of the smaller of the arms' sigma_min(J_f) at home; the larger of the two is
    the guard (``self.delta``).
    ``preflight``: check both home poses at construction (``redteleop.preflight``: warn
    with an ArmWarning, refuse with a RobotConfigError); the reports are ``self.preflight``.
    ``model``: both arms as one Pinocchio model (:func:`combined_model`), what the control
    step and the plant call Pinocchio on.
    """

    def __init__(self, master: str | os.PathLike | RobotSpec = "panda",
                 slave: str | os.PathLike | RobotSpec = "panda",
                 task: Literal["position", "pose"] = "position",
                 bases: Sequence | None = None, delta: float = DEFAULT_DELTA,
                 frames: Sequence[str | None] = (None, None), delta_relative: float = DEFAULT_DELTA_RELATIVE,
                 preflight: bool = True) -> None:
        if task not in TASKS:
            raise RedteleopError(f"unknown task {task!r}: expected one of {sorted(TASKS)}")
        if bases is None:
            bases = ((0.0, -0.6, 0.0), (0.0, 0.6, 0.0))
        if len(bases) != 2:
            raise ShapeError(f"bases: expected two placements (master, slave), got {len(bases)}")
        self.task = task
        self.m = TASKS[task]
        try:
            self.delta = float(delta)
        except (TypeError, ValueError) as err:
            raise RedteleopError(f"delta (Remark 2) must be a number >= 0, got {delta!r}") from err
        if not np.isfinite(self.delta) or self.delta < 0:
            raise RedteleopError(f"delta (Remark 2) must be a finite number >= 0, got {delta!r}")
        if isinstance(delta_relative, bool) or not isinstance(delta_relative, (int, float)) or not \
                0 <= delta_relative < 1:
            raise RedteleopError(f"delta_relative must be a number in [0, 1), got {delta_relative!r}")
        self.arms = (Arm(master, _placement(bases[0]), frames[0]),
                     Arm(slave, _placement(bases[1]), frames[1]))
        self.master, self.slave = self.arms
        self.n = tuple(a.n for a in self.arms)
        self.nv = sum(self.n)
        #: velocity rows of each arm (v, tau, F, joint angles); q rows are ``q_slices``
        self.slices = (slice(0, self.n[0]), slice(self.n[0], self.nv))
        #: configurations are Pinocchio's: nq = nv unless an arm has continuous joints
        self.nq = sum(a.nq for a in self.arms)
        self.q_slices = (slice(0, self.arms[0].nq), slice(self.arms[0].nq, self.nq))
        self.euclidean = all(a.joints.euclidean for a in self.arms)
        self.task_slices = (slice(0, self.m), slice(self.m, 2 * self.m))
        for arm in self.arms:
            if arm.n < self.m:
                raise RedteleopError(f"{arm.name} has n = {arm.n} < m = {self.m}: it cannot do the {task} task")
        self.q_home = np.concatenate([a.q_home for a in self.arms])
        #: the home joint angles (nv values)
        self.home = np.concatenate([a.home for a in self.arms])
        self._data = tuple(a.create_data() for a in self.arms)
        self.home_placements = tuple(a.frame_placement(a.q_home) for a in self.arms)
        #: each arm's home tool point and orientation (world frame), as arrays
        self.home_p = tuple(np.array(h.translation) for h in self.home_placements)
        self.home_R = tuple(np.array(h.rotation) for h in self.home_placements)
        self.lower = np.concatenate([a.lower for a in self.arms])
        self.upper = np.concatenate([a.upper for a in self.arms])
        self.effort_limit = np.concatenate([a.effort_limit for a in self.arms])
        self.velocity_limit = np.concatenate([a.velocity_limit for a in self.arms])
        self.model, self.joint_ids = combined_model(self.arms)
        #: the end-effector frame of each arm in :attr:`model` (its names are prefixed)
        self.frame_ids = tuple(frame_id(self.model, arm.frame, p, arm.name) for p, arm in zip(PREFIXES, self.arms))
        # both homes before anything runs: a pose that cannot work is refused here
        self.preflight: tuple[HomeReport, ...] = tuple((_preflight if preflight else check_home)(arm, task)
                                                       for arm in self.arms)
        self.delta_absolute = self.delta
        self.delta_relative = float(delta_relative)
        self.sigma_home = tuple(r.sigma_min_Jf for r in self.preflight)
        self.delta = max(self.delta_absolute, self.delta_relative * min(self.sigma_home))

    def frame_id(self, i: int) -> int:
        """The id in the combined :attr:`model` of arm ``i``'s end-effector frame."""
        return self.frame_ids[i]

    # -- per arm ---------------------------------------------------------------------
    def arm_terms(self, i: int, data: pin.Data, q: np.ndarray, v: np.ndarray) -> ArmTerms:
        """Pinocchio quantities of arm ``i`` at (q_i, v_i).

        computeCoriolisMatrix also fills the joint placements, Jacobians and their time
        variation, so the frame Jacobian and its time variation are read straight after it.
        """
        arm = self.arms[i]
        model = arm.model
        C = pin.computeCoriolisMatrix(model, data, q, v)
        M = pin.crba(model, data, q)
        g = pin.computeGeneralizedGravity(model, data, q)
        J6 = pin.getFrameJacobian(model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        J6_dot = pin.getFrameJacobianTimeVariation(model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        frame = model.frames[arm.frame_id]
        oMf = data.oMi[frame.parentJoint] * frame.placement
        x, J, J_dot, angle = task_coordinates(self.task == "pose", np.array(oMf.translation),
                                              np.array(oMf.rotation), J6, J6_dot, v,
                                              self.home_p[i], self.home_R[i])
        return ArmTerms(M=M, C=C, gravity=g, x=x, J=J, J_dot=J_dot, angle=float(angle))

    def split(self, vec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return vec[self.slices[0]], vec[self.slices[1]]

    def angles(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (..., nv) of configurations q (..., nq) of both arms: q itself
        unless an arm has continuous joints (``redteleop.joints``)."""
        q = np.asarray(q, dtype=float)
        if self.euclidean:
            return q
        return np.concatenate([a.angles(q[..., s]) for a, s in zip(self.arms, self.q_slices)], axis=-1)

    def configuration(self, theta: np.ndarray) -> np.ndarray:
        """The configuration q (..., nq) of both arms' joint angles (..., nv)."""
        theta = np.asarray(theta, dtype=float)
        return np.concatenate([a.configuration(theta[..., s]) for a, s in zip(self.arms, self.slices)], axis=-1)

    def integrate(self, q: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """q moved by the joint displacement dv (nv): q + dv for Euclidean arms,
        ``pinocchio.integrate`` with continuous joints."""
        return pin.integrate(self.model, np.asarray(q, dtype=float), np.asarray(dv, dtype=float))

    def check_state(self, q: Any, v: Any, name: str = "") -> tuple[np.ndarray, np.ndarray]:
        q = as_array(q, (self.nq,), f"{name}q")
        v = as_array(v, (self.nv,), f"{name}v")
        if not self.euclidean:
            for a, s in zip(self.arms, self.q_slices):
                a.joints.check(q[s], f"{name}q ({a.name})")
        return q, v

    def check_angle(self, terms: Sequence[ArmTerms]) -> None:
        for arm, t in zip(self.arms, terms):
            if t.angle > ROTATION_ANGLE_LIMIT:
                raise SingularityError(
                    f"{arm.name}: end-effector rotated {t.angle:.3f} rad from home, beyond "
                    f"{ROTATION_ANGLE_LIMIT:.3f}: the pose coordinate log3 is singular at pi")

    # -- the snapshot ----------------------------------------------------------------
    def _checked_terms(self, q, v, check: bool):
        """(q, v, per-arm terms, per-arm J_f structure, sigma_min(J_f)) at (q, v), with the
        checks of :meth:`compute`."""
        q, v = self.check_state(q, v)
        terms = [self.arm_terms(i, d, q[sq], v[s])
                 for i, (d, sq, s) in enumerate(zip(self._data, self.q_slices, self.slices))]
        if check:
            self.check_angle(terms)
        parts = [arm_structure(t.M, t.C, t.J, t.J_dot) for t in terms]
        sigma_min = min(p.sigma_min for p in parts)
        if check and sigma_min < self.delta:
            raise SingularityError(
                f"sigma_min(J_f) = {sigma_min:.3g} is below delta = {self.delta:.3g} (Remark 2{self.guard_text()}): "
                "configuration too close to a singularity", sigma_min, self.delta)
        return q, v, terms, parts, float(sigma_min)

    def task_state(self, q: Any, v: Any, check: bool = True) -> TaskState:
        """x, x_dot = J v, theta_f = M v and sigma_min(J_f) at (q, v), with the checks of
        :meth:`compute` and without its block-diagonal matrices (a controller's reset)."""
        q, v, terms, _, sigma_min = self._checked_terms(q, v, check)
        per_arm = [(t, v[s]) for t, s in zip(terms, self.slices)]
        return TaskState(x=np.concatenate([t.x for t in terms]), xdot=np.concatenate([t.J @ vi for t, vi in per_arm]),
                         theta_f=np.concatenate([t.M @ vi for t, vi in per_arm]), sigma_min=sigma_min)

    def compute(self, q: Any, v: Any, check: bool = True) -> Snapshot:
        """All model quantities at (q, v) (stacked, block diagonal).

        Raises SingularityError when sigma_min(J_f) < delta (Remark 2), unless check=False.
        """
        q, v, terms, parts, sigma_min = self._checked_terms(q, v, check)
        Minv, Mdot, Jf, Jf_dot, Jf_pinv, Jf_pinv_dot, P, J_phi = (
            block_diag(*[p[k] for p in parts]) for k in range(8))
        M = block_diag(*[t.M for t in terms])
        C = block_diag(*[t.C for t in terms])
        g = np.concatenate([t.gravity for t in terms])
        J = block_diag(*[t.J for t in terms])
        return Snapshot(
            q=q, v=v, M=M, Minv=Minv, Mdot=Mdot, C=C, gravity=g, nle=C @ v + g,
            J=J, Jdot=block_diag(*[t.J_dot for t in terms]),
            x=np.concatenate([t.x for t in terms]), xdot=J @ v, theta_f=M @ v,
            Jf=Jf, Jf_dot=Jf_dot, Jf_pinv=Jf_pinv, Jf_pinv_dot=Jf_pinv_dot, P=P, J_phi=J_phi,
            sigma_min=float(sigma_min))

    def guard_text(self) -> str:
        """What sets delta, for a SingularityError's message."""
        if self.delta > self.delta_absolute:
            return f"; {self.delta_relative:g} x sigma_min(J_f) at home, {min(self.sigma_home):.3g}"
        return ""

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.05) -> np.ndarray:
        return np.concatenate([a.random_configuration(rng, margin) for a in self.arms])

    def summary(self) -> str:
        lines = [f"Teleoperator: task={self.task} (m={self.m}), 2n={self.nv}, delta={self.delta:g}"]
        for role, arm, h in zip(("master", "slave"), self.arms, self.home_placements):
            lines.append(f"  {role:6s} {arm.name:6s} n={arm.n} frame={arm.frame} "
                         f"home EE at {np.round(h.translation, 3).tolist()} "
                         f"armature={np.round(arm.model.armature, 3).tolist()}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"Teleoperator({self.master.name!r}, {self.slave.name!r}, task={self.task!r})"
