"""Pre-flight check of an arm's home pose: will the controller be able to work there?

The law's coordinates are measured from the home pose (README: "The target system rests at
the task origin"), so the home is where the arm must be able to move in every task
direction and to hold itself against gravity.
Four numbers at q_home, per arm:

- cond(J), J the position rows of the tool frame's Jacobian (the rows both tasks share;
  in the pose task the 6 rows mix m/rad and rad/rad, and their condition number
  depends on that choice of units, so the orientation rows are reported beside, not
  mixed in): a large condition number means one task direction needs large joint
  motion (its singular value is small), and the run drifts into the singularity. The
  report names the weak direction (the left singular vector of sigma_min) and each
  joint's lever along it, |u . J_j| (m/rad).
- gravity load max_j |g_j(q_home)| / tau_max,j: the share of an effort limit spent on
  holding the arm still; what is left is all the controller has.
- the distance of each bounded joint to its nearest limit (fraction of its range).
- sigma_min(J_f) at home, J_f = J M^-1 (Remark 2): the scale of the singularity guard.

:func:`check_home` returns a :class:`HomeReport`; :func:`preflight` warns
(:class:`~redteleop.errors.ArmWarning`, one line each) or refuses
(:class:`~redteleop.errors.RobotConfigError`, naming the quantity, the direction or joint
and the number). The thresholds are module constants.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .errors import ArmWarning, RobotConfigError

#: cond(J) of the task rows at home above which the check warns, and refuses. The shipped
#: arms' homes have 2.0-2.4 (position rows); a Talos arm at cond 21 diverged within 1.1 s
#: of free motion, the same arm at cond 2.9 converged.
COND_WARN = 10.0
COND_REFUSE = 20.0
#: max_j |g_j(q_home)| / tau_max,j above which the check warns, and at which it refuses
#: (at 1.0 the arm cannot hold its own home).
GRAVITY_WARN = 0.8
GRAVITY_REFUSE = 1.0
#: A bounded joint closer to a limit than this fraction of its range warns.
LIMIT_WARN = 0.05


@dataclass
class HomeReport:
    """The pre-flight numbers of one arm at its home pose (see the module docstring)."""

    arm: str
    task: str
    joints: list[str]
    sigma: np.ndarray            # singular values of J (task rows), descending
    cond: float
    weak_direction: np.ndarray   # unit task vector of sigma_min
    levers: np.ndarray           # |u . J_j| per joint, m/rad (position rows) along the weak direction
    gravity: np.ndarray          # |g_j(q_home)|, N m
    effort: np.ndarray           # tau_max,j
    margins: np.ndarray          # distance to the nearest limit / range (inf: continuous)
    sigma_min_Jf: float
    effort_force: float          # gravity-aware force headroom at the tool (N), position rows
    sigma_orientation: np.ndarray | None = None   # pose task: singular values of the angular rows (rad/rad)
    warnings: list[str] = field(default_factory=list)
    refusals: list[str] = field(default_factory=list)

    @property
    def load(self) -> np.ndarray:
        """|g_j| / tau_max,j per joint."""
        return self.gravity / self.effort

    def direction(self) -> str:
        """The weak direction in words: its world components (task rows)."""
        u = self.weak_direction
        names = ("x", "y", "z")
        return "(" + ", ".join(f"{c:+.2f} {n}" for c, n in zip(u, names)) + ")"

    def lever_text(self, top: int = 3) -> str:
        order = np.argsort(-self.levers)[:top]
        return ", ".join(f"{self.joints[j]} {self.levers[j]:.3f}" for j in order)

    def line(self) -> str:
        """The report in one line (the run header and ``redteleop summary``)."""
        j_g = int(np.argmax(self.load))
        bounded = np.isfinite(self.margins)
        near = ""
        if bounded.any():
            j_l = int(np.argmin(np.where(bounded, self.margins, np.inf)))
            near = f", nearest limit {self.margins[j_l]:.3f} ({self.joints[j_l]})"
        verdict = "refused" if self.refusals else (f"{len(self.warnings)} warning(s)" if self.warnings else "ok")
        return (f"cond(J) {self.cond:.3g}, gravity load {self.load[j_g]:.2f} ({self.joints[j_g]}){near}, "
                f"sigma_min(J_f) {self.sigma_min_Jf:.3g}, effort headroom {self.effort_force:.3g} N: {verdict}")

    def format(self) -> str:
        """The report as ``redteleop robot check`` and ``redteleop summary`` print it."""
        j_g = int(np.argmax(self.load))
        bounded = np.isfinite(self.margins)
        lines = [f"pre-flight of {self.arm} at its home pose ({self.task} task)",
                 f"  sigma(J)        {', '.join(f'{s:.3g}' for s in self.sigma)} (m/rad, position rows)   "
                 f"cond(J) {self.cond:.3g}  [warn > {COND_WARN:g}, refuse > {COND_REFUSE:g}]",
                 f"  weak direction  {self.direction()}; levers (m/rad): {self.lever_text()}"]
        if self.sigma_orientation is not None:
            so = self.sigma_orientation
            lines.append(f"  orientation     sigma {', '.join(f'{s:.3g}' for s in so)} (rad/rad), cond {so[0] / so[-1]:.3g}")
        lines += [
                 f"  gravity load    max |g_j| / tau_max,j = {self.load[j_g]:.2f} on {self.joints[j_g]} "
                 f"({self.gravity[j_g]:.3g} of {self.effort[j_g]:.3g} N m)  "
                 f"[warn > {GRAVITY_WARN:g}, refuse >= {GRAVITY_REFUSE:g}]"]
        if bounded.any():
            j_l = int(np.argmin(np.where(bounded, self.margins, np.inf)))
            lines.append(f"  joint limits    nearest: {self.joints[j_l]} at {self.margins[j_l]:.3f} of its range  "
                         f"[warn < {LIMIT_WARN:g}]")
        if not bounded.all():
            lines.append(f"  continuous      {[j for j, b in zip(self.joints, bounded) if not b]} (no limit)")
        lines.append(f"  sigma_min(J_f)  {self.sigma_min_Jf:.3g} (1/(kg m), with armature)   "
                     f"effort force headroom {self.effort_force:.3g} N (after gravity)")
        verdict = "refused" if self.refusals else ("warnings" if self.warnings else "ok")
        lines.append(f"  verdict         {verdict}")
        lines += [f"    refused: {r}" for r in self.refusals] + [f"    warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def task_jacobian(arm, q: np.ndarray, task: str = "position") -> np.ndarray:
    """The task rows of the tool frame's Jacobian at q: the position rows (world axes),
    and for the pose task also the angular rows in the tool frame (the pose coordinate
    log3(R_home^T R) moves with the local angular velocity at home)."""
    data = arm.create_data()
    J6 = pin.computeFrameJacobian(arm.model, data, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
    if task == "position":
        return J6[:3].copy()
    R = data.oMf[arm.frame_id].rotation
    return np.vstack([J6[:3], R.T @ J6[3:]])


def effort_headroom(arm, q: np.ndarray) -> float:
    """The largest force (N) the arm can exert at its tool point in every direction at q
    with every joint within its effort limit once gravity is held:
    min_j (tau_max,j - |g_j(q)|) / |J_j|, J_j the j-th column of the tool point's
    positional Jacobian (joints with no lever arm skipped). Negative when some joint
    cannot hold gravity at q."""
    data = arm.create_data()
    J = pin.computeFrameJacobian(arm.model, data, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
    g = pin.computeGeneralizedGravity(arm.model, data, q)
    lever = np.linalg.norm(J, axis=0)
    use = lever > 1e-6
    return float(np.min((np.asarray(arm.effort_limit, dtype=float)[use] - np.abs(g[use])) / lever[use]))


def check_home(arm, task: str = "position", q: np.ndarray | None = None) -> HomeReport:
    """The pre-flight report of ``arm`` at ``q`` (default its home configuration)."""
    q = arm.q_home if q is None else q
    names = list(arm.model.names)[1:]
    J_task = task_jacobian(arm, q, task)
    J = J_task[:3]
    U, sigma, _ = np.linalg.svd(J)
    cond = float(sigma[0] / sigma[-1]) if sigma[-1] > 0 else float("inf")
    u = U[:, -1]
    u = u * (1.0 if u[np.argmax(np.abs(u))] > 0 else -1.0)  # the larger component positive: a stable sign
    levers = np.abs(u @ J)
    data = arm.create_data()
    g = np.abs(pin.computeGeneralizedGravity(arm.model, data, q))
    theta = arm.angles(q)
    bounded = arm.joints.bounded
    lo, hi = np.where(bounded, arm.lower, -1.0), np.where(bounded, arm.upper, 1.0)
    margins = np.where(bounded, np.minimum(theta - lo, hi - theta) / (hi - lo), np.inf)
    M = pin.crba(arm.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    Jf = np.linalg.solve(M, J_task.T).T
    sigma_f = float(np.linalg.svd(Jf, compute_uv=False)[-1])
    rep = HomeReport(arm=arm.name, task=task, joints=names, sigma=sigma, cond=cond, weak_direction=u,
                     levers=levers, gravity=g, effort=np.asarray(arm.effort_limit, dtype=float), margins=margins,
                     sigma_min_Jf=sigma_f, effort_force=effort_headroom(arm, q))
    if task == "pose":
        rep.sigma_orientation = np.linalg.svd(J_task[3:], compute_uv=False)
    where = f"{arm.name} home pose"
    kin = (f"cond(J) = {cond:.3g} (position rows, sigma = {', '.join(f'{s:.3g}' for s in sigma)} m/rad): "
           f"weak direction {rep.direction()}, joint levers along it (m/rad) {rep.lever_text()}")
    if cond > COND_REFUSE:
        rep.refusals.append(f"{where}: nearly singular, {kin}; choose a home with the elbow bent and the wrist "
                            "off its axis (redteleop robot new picks one)")
    elif cond > COND_WARN:
        rep.warnings.append(f"{where}: poorly conditioned, {kin}")
    load = rep.load
    j = int(np.argmax(load))
    grav = (f"gravity takes {load[j]:.0%} of {names[j]}'s effort limit ({g[j]:.3g} of {rep.effort[j]:.3g} N m, "
            f"|g_j| / tau_max,j = {load[j]:.3f})")
    if load[j] >= GRAVITY_REFUSE:
        rep.refusals.append(f"{where}: {grav}: the arm cannot hold its home")
    elif load[j] > GRAVITY_WARN:
        rep.warnings.append(f"{where}: {grav}; {rep.effort_force:.3g} N of force headroom left at the tool")
    near = np.flatnonzero(margins < LIMIT_WARN)
    if near.size:
        k = int(near[np.argmin(margins[near])])
        rep.warnings.append(f"{where}: {names[k]} is {margins[k]:.3f} of its range from a limit "
                            f"(angle {theta[k]:.4g}, limits [{arm.lower[k]:.4g}, {arm.upper[k]:.4g}])")
    return rep


def preflight(arm, task: str = "position", q: np.ndarray | None = None) -> HomeReport:
    """:func:`check_home`, then a :class:`RobotConfigError` with the first refusal, or one
    :class:`ArmWarning` per warning."""
    rep = check_home(arm, task, q)
    if rep.refusals:
        raise RobotConfigError(f"{arm.spec.file}: {rep.refusals[0]}")
    for w in rep.warnings:
        warnings.warn(w, ArmWarning, stacklevel=3)
    return rep
