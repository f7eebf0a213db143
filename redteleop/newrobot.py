"""``redteleop robot new``: a robot TOML for a URDF, with a home pose chosen for the user.

The home is where the law's task coordinates start (README: "The target system rests at
the task origin"), so it is chosen for the pre-flight check (``redteleop.preflight``): a
small bounded optimisation over the joint angles of

    log cond(J) - 0.3 log sigma_min(J)                       (well conditioned, not folded)
    + 20 max(0, max_j |g_j| / tau_max,j - 0.5)^2              (gravity headroom)
    + sum_j max(0, 0.15 - margin_j)^2 / 0.15^2                (away from the joint limits)

(J the tool frame's position rows; in the pose task, plus log cond of the orientation
rows) from the middle of the joint ranges and a few random starts (scipy's L-BFGS-B,
seeded: the same URDF gives the same file). What the URDF lacks is filled in with a
note in the file: effort and velocity limits it does not give, and the rotor inertia
(armature), which no URDF gives (0.1 kg m^2, the shipped arms' value).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from .errors import RobotConfigError
from .frames import disambiguate
from .joints import JointCoordinates
from .preflight import HomeReport, check_home, task_jacobian
from .robot import Arm, RobotSpec, _reduce, example_robot_data_alias, example_robot_data_urdf

#: Distance from the joint limits the optimiser keeps (fraction of the range), and where
#: the gravity penalty starts.
LIMIT_MARGIN = 0.15
LOAD_TARGET = 0.5


@dataclass
class NewRobot:
    """What :func:`write_robot` wrote: the file, the home (joint angles), its pre-flight
    report and the notes written into the file; the URDF loaded, and ``alias_of``, the
    example-robot-data name whose robot it is when the name given loads another robot's
    (``ur3``: ``ur5``)."""

    path: Path
    home: np.ndarray
    report: HomeReport
    notes: list[str] = field(default_factory=list)
    urdf: Path | None = None
    source: str = ""
    alias_of: str | None = None

    def home_text(self) -> str:
        return "[" + ", ".join(f"{x:.4f}" for x in self.home) + "]"

    def alias_line(self) -> str | None:
        """One line naming the file loaded when the name given loads another robot's
        URDF (the file's first comment says it too), else None."""
        if self.alias_of is None:
            return None
        return (f"example-robot-data's {self.source!r} loads the {self.alias_of!r} robot's URDF, {self.urdf}: "
                f"{self.path} describes that robot")


def _locked_values(full: pin.Model, locked: tuple[str, ...], renamed: dict[str, str]) -> list[float]:
    """Where each locked joint is held: 0, or its nearest limit when 0 is outside it. A
    joint not in the URDF, or named twice (perhaps once by its URDF name and once by its
    renamed one, :func:`disambiguate`), is refused in terms of ``--lock``."""
    resolved = [renamed.get(j, j) for j in locked]
    for j, jn in zip(locked, resolved):
        if not full.existJointName(jn):
            raise RobotConfigError(f"--lock: unknown joint {j!r}; joints are {list(full.names)[1:]}")
    for jn in dict.fromkeys(resolved):
        given = [j for j, r in zip(locked, resolved) if r == jn]
        if len(given) > 1:
            raise RobotConfigError(f"--lock names one joint {len(given)} times ({', '.join(map(repr, given))}): "
                                   "lock each joint once")
    values = []
    for jn in resolved:
        jm = full.joints[full.getJointId(jn)]
        if jm.nq == 1:
            values.append(float(np.clip(0.0, full.lowerPositionLimit[jm.idx_q], full.upperPositionLimit[jm.idx_q])))
        else:
            values.append(0.0)
    return values


def _urdf(source: str) -> tuple[Path, list[str], dict]:
    path = Path(source)
    if path.suffix.lower() == ".urdf" or path.is_file():
        if not path.is_file():
            raise RobotConfigError(f"URDF not found: {path}")
        return path.resolve(), [str(path.resolve().parent)], {"path": str(path.resolve())}
    urdf, dirs = example_robot_data_urdf(source)
    return urdf, dirs, {"example_robot_data": source}


def _armature(mass: float) -> tuple[float, str]:
    """Rotor inertia per joint, kg m^2: the shipped arms' 0.1 (MuJoCo Menagerie's Panda).
    A value scaled down with a light arm's mass (0.005 for a 0.6 kg SO-100) lets J_f^+, an
    M^2-weighted inverse, throw the motion onto the lightest joint: the SO-100's wrist passed
    3x its 1 rad/s limit 85 ms into free-motion."""
    return 0.1, (f"Reflected rotor inertia per joint, kg m^2: no URDF gives it. 0.1 is the shipped arms' value "
                 f"(MuJoCo Menagerie's Panda; this arm's links weigh {mass:.2f} kg): set the maker's values. "
                 "J_f^+ is an M^2-weighted inverse: the lighter a joint, the more of the motion it takes.")


def _cost(arm: Arm, task: str):
    bounded = arm.joints.bounded
    lo, hi = np.where(bounded, arm.lower, -1.0), np.where(bounded, arm.upper, 1.0)
    effort = np.asarray(arm.effort_limit, dtype=float)
    data = arm.create_data()

    def cost(theta: np.ndarray) -> float:
        q = arm.configuration(theta)
        J = task_jacobian(arm, q, task)
        s = np.linalg.svd(J[:3], compute_uv=False)
        if s[-1] <= 1e-9:
            return 1e3
        c = np.log(s[0] / s[-1]) - 0.3 * np.log(s[-1])
        if task == "pose":
            so = np.linalg.svd(J[3:], compute_uv=False)
            c += np.log(so[0] / max(so[-1], 1e-9))
        load = np.max(np.abs(pin.computeGeneralizedGravity(arm.model, data, q)) / effort)
        c += 20.0 * max(0.0, load - LOAD_TARGET) ** 2
        margin = np.minimum(theta - lo, hi - theta) / (hi - lo)
        c += float(np.sum(np.maximum(0.0, LIMIT_MARGIN - margin[bounded]) ** 2)) / LIMIT_MARGIN ** 2
        return float(c)
    return cost


def choose_home(arm: Arm, task: str = "position", starts: int = 8, seed: int = 0) -> np.ndarray:
    """Joint angles of a home pose for ``arm`` (the module docstring's optimisation)."""
    bounded = arm.joints.bounded
    lo = np.where(bounded, arm.lower, -np.pi)
    hi = np.where(bounded, arm.upper, np.pi)
    span = hi - lo
    bounds = list(zip(lo + 0.02 * span, hi - 0.02 * span))
    cost = _cost(arm, task)
    rng = np.random.default_rng(seed)
    mid = np.where(bounded, 0.5 * (lo + hi), 0.0)
    x0s = [mid] + [rng.uniform(lo + LIMIT_MARGIN * span, hi - LIMIT_MARGIN * span) for _ in range(starts)]
    results = [minimize(cost, x0, method="L-BFGS-B", bounds=bounds, options={"maxiter": 200}) for x0 in x0s]
    return np.asarray(min(results, key=lambda res: res.fun).x)  # the first of the lowest


def _toml_list(values, fmt: str = "{:.4f}") -> str:
    return "[" + ", ".join(fmt.format(v) if isinstance(v, float) else f'"{v}"' for v in values) + "]"


def write_robot(source: str, frame: str, out: str | Path, locked=(), name: str | None = None,
                task: str = "position", seed: int = 0) -> NewRobot:
    """Write a robot TOML for the URDF ``source`` (a file, or an example-robot-data name)
    with tool frame ``frame`` and the joints ``locked`` locked (at 0, or at the nearest
    limit when 0 is outside it); returns what was written (:class:`NewRobot`)."""
    out = Path(out)
    locked = tuple(locked)
    urdf, dirs, table = _urdf(source)
    alias = example_robot_data_alias(source) if "example_robot_data" in table else None
    try:
        full = pin.buildModelFromUrdf(str(urdf))
    except Exception as err:  # Pinocchio raises plain RuntimeError/ValueError
        raise RobotConfigError(f"URDF {urdf} does not load: {err}") from err
    renamed = disambiguate(full)
    values = _locked_values(full, locked, renamed)
    name = name or out.stem
    notes: list[str] = []
    draft = RobotSpec(name=name, file=out.resolve(), urdf=urdf, package_dirs=tuple(dirs),
                      locked_joints=locked, locked_values=tuple(values), frame=frame,
                      home=np.zeros(0), armature=np.zeros(0))
    reduced = _reduce(full, draft, renamed=renamed)
    n = reduced.nv
    joint_names = list(reduced.names)[1:]
    limits: dict[str, np.ndarray] = {}
    for key, attr, fill in (("effort", "effortLimit", np.max), ("velocity", "velocityLimit", np.min)):
        have = np.asarray(getattr(reduced, attr), dtype=float)
        ok = np.isfinite(have) & (have > 0)
        if not ok.all():
            value = float(fill(have[ok])) if ok.any() else (10.0 if key == "effort" else 1.0)
            filled = np.where(ok, have, value)
            limits[key] = filled
            notes.append(f"The URDF gives no {key} limit for {[joint_names[j] for j in np.flatnonzero(~ok)]}: "
                         f"{value:g} assumed (the {'largest' if fill is np.max else 'smallest'} of the other "
                         "joints'); set the maker's values.")
    mass = float(sum(reduced.inertias[j].mass for j in range(1, reduced.njoints)))
    armature, note = _armature(mass)
    notes.append(note)
    spec = replace(draft, home=np.zeros(n), armature=np.full(n, armature), limits=limits)
    arm = Arm(_with_home(spec, arm_mid_home(reduced, spec)))
    home = choose_home(arm, task, seed=seed)
    arm = Arm(_with_home(spec, home))
    report = check_home(arm, task)
    if report.refusals:
        raise RobotConfigError(f"robot new: no usable home found for {name}: {report.refusals[0]}")
    notes.append(f"home chosen by redteleop robot new ({task} task): {report.line()}")
    origin = f"example-robot-data's {urdf.name}" if "example_robot_data" in table else str(urdf)
    if alias is not None:
        origin += f" (its name {source!r} loads the {alias!r} robot's URDF)"
    lines = [f"# {name}: written by redteleop robot new from {origin}", f'name = "{name}"',
             f'description = "{name} (n = {n}), from {urdf.name}"', "", "[urdf]"]
    key, value = next(iter(table.items()))
    lines.append(f'{key} = "{value}"')
    lines += ["", "[model]", f"locked_joints = {_toml_list(list(locked))}",
              f"locked_values = {_toml_list([float(v) for v in values])}", f'frame = "{frame}"',
              f"# joints: {', '.join(joint_names)}" + (f" (continuous: {arm.joints.continuous})"
                                                      if arm.joints.continuous else ""),
              f"home = {_toml_list([float(x) for x in home])}"]
    lines += [f"# {notes[-2]}", f"armature = {_toml_list([armature] * n, '{:g}')}"]
    if limits:
        lines += ["", "[limits]"]
        for k, v in limits.items():
            lines.append(f"{k} = {_toml_list([float(x) for x in v], '{:g}')}")
    lines += ["", "# Notes"] + [f"# - {note}" for note in notes if note != notes[-2]]
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return NewRobot(out, home, report, notes, urdf=urdf, source=source, alias_of=alias)


def arm_mid_home(model: pin.Model, spec: RobotSpec) -> np.ndarray:
    """A provisional home inside the limits: mid-range, 0 for continuous joints."""
    jc = JointCoordinates(model)
    home = np.zeros(model.nv)
    home[jc.bounded] = 0.5 * (model.lowerPositionLimit[jc.plain_q] + model.upperPositionLimit[jc.plain_q])
    return home


def _with_home(spec: RobotSpec, home: np.ndarray) -> RobotSpec:
    return replace(spec, home=np.asarray(home, dtype=float))
