"""One arm: a robot TOML from ``robots/`` (or the user's own) turned into a reduced
Pinocchio model with rotor inertia, limits, an end-effector frame and a base placement."""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pinocchio as pin

from .errors import FrameError, RobotConfigError
from .frames import disambiguate, frame_id
from .joints import JointCoordinates
from .robot_files import available_robots, find_robot_file, robot_dirs

__all__ = ["Arm", "RobotSpec", "available_robots", "example_robot_data_alias", "example_robot_data_urdf",
           "find_robot_file", "load_robot_spec", "robot_dirs"]

_SPEC_KEYS = {"name", "description", "urdf", "model", "limits"}
_URDF_KEYS = {"example_robot_data", "path", "package_dirs"}
_MODEL_KEYS = {"locked_joints", "locked_values", "frame", "home", "armature"}
_LIMIT_KEYS = {"effort", "velocity", "lower", "upper"}


@dataclass(frozen=True)
class RobotSpec:
    """The parsed robot TOML."""

    name: str
    file: Path
    urdf: Path
    package_dirs: tuple[str, ...]
    locked_joints: tuple[str, ...]
    locked_values: tuple[float, ...]
    frame: str
    home: np.ndarray
    armature: np.ndarray
    limits: dict[str, np.ndarray] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict)


def _check_keys(table: dict, allowed: set[str], where: str, file: Path) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise RobotConfigError(f"{file}: unknown key(s) {unknown} in {where}; allowed: {sorted(allowed)}")


def _vector(value, key: str, file: Path) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise RobotConfigError(f"{file}: {key} must be a list of numbers, got {value!r}") from err
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise RobotConfigError(f"{file}: {key} must be a flat list of finite numbers, got {value!r}")
    return arr


def _example_robot_data_loaders() -> dict[str, Any]:
    try:
        from example_robot_data.robots_loader import ROBOTS
    except ImportError as err:  # pragma: no cover
        raise RobotConfigError("example-robot-data-loaders is not installed") from err
    return ROBOTS


def _loader_file(loader) -> str:
    return f"{loader.path}/{loader.urdf_subpath}/{loader.urdf_filename}"


def example_robot_data_urdf(name: str) -> tuple[Path, list[str]]:
    """The URDF file of an example-robot-data robot and the folders its package:// URIs
    resolve from. (The loader's table maps some names to another robot's file: "ur3"
    gives the UR5's (:func:`example_robot_data_alias`); the run header says which file
    was loaded.)"""
    loader = _example_robot_data_loaders().get(name)  # one line when the package is missing
    import example_robot_data

    if loader is None:
        raise RobotConfigError(f"example_robot_data = {name!r} is not an example-robot-data robot")
    sub = _loader_file(loader)
    root = Path(example_robot_data.getModelPath(sub))
    # package://example-robot-data/robots/... URIs resolve from its share/ folder
    return (root / sub).resolve(), [str(root), str(root.resolve().parent.parent)]


def example_robot_data_alias(name: str) -> str | None:
    """The other example-robot-data name whose robot ``name`` loads, or None when it loads
    its own: "ur3" gives "ur5" (its loader is the UR5's). Of the names that load one file,
    the robot's own is the one the file is named after (ur5_robot.urdf: "ur5"); a name
    only one entry loads is its own, whatever its file is called (talos_arm's
    talos_left_arm.urdf)."""
    loaders = _example_robot_data_loaders()
    loader = loaders.get(name)
    if loader is None or not loader.urdf_filename:
        return None
    stem = Path(loader.urdf_filename).stem
    sharing = [other for other, ld in loaders.items() if ld.urdf_filename and _loader_file(ld) == _loader_file(loader)]
    owners = sorted((other for other in sharing if stem.startswith(other)), key=len)
    if stem.startswith(name) or not owners:
        return None
    return owners[-1]


def load_robot_spec(name_or_path: str | os.PathLike) -> RobotSpec:
    file = find_robot_file(name_or_path)
    try:
        raw = tomllib.loads(file.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise RobotConfigError(f"{file}: not valid TOML: {err}") from err
    _check_keys(raw, _SPEC_KEYS, "the top level", file)
    urdf_t = raw.get("urdf")
    model_t = raw.get("model")
    if not isinstance(urdf_t, dict) or not isinstance(model_t, dict):
        raise RobotConfigError(f"{file}: needs an [urdf] and a [model] table")
    _check_keys(urdf_t, _URDF_KEYS, "[urdf]", file)
    _check_keys(model_t, _MODEL_KEYS, "[model]", file)
    limits_t = raw.get("limits", {})
    if not isinstance(limits_t, dict):
        raise RobotConfigError(f"{file}: limits must be a table ([limits]), got {limits_t!r}")
    _check_keys(limits_t, _LIMIT_KEYS, "[limits]", file)

    pkg = urdf_t.get("package_dirs", [])
    if not isinstance(pkg, list) or not all(isinstance(p, str) for p in pkg):
        raise RobotConfigError(f"{file}: [urdf] package_dirs must be a list of folder names, got {pkg!r}")
    package_dirs: list[str] = [str(file.parent / p) for p in pkg]
    if "example_robot_data" in urdf_t:
        erd_name = urdf_t["example_robot_data"]
        try:
            urdf, dirs = example_robot_data_urdf(erd_name)
        except RobotConfigError as err:
            raise RobotConfigError(f"{file}: {err}") from None
        package_dirs += dirs
    elif "path" in urdf_t:
        if not isinstance(urdf_t["path"], str):
            raise RobotConfigError(f"{file}: [urdf] path must be a string, got {urdf_t['path']!r}")
        urdf = Path(urdf_t["path"])
        if not urdf.is_absolute():
            urdf = file.parent / urdf
        package_dirs.append(str(urdf.parent))
    else:
        raise RobotConfigError(f"{file}: [urdf] needs example_robot_data = NAME or path = FILE")
    if not urdf.is_file():
        raise RobotConfigError(f"{file}: URDF not found: {urdf}")

    for key in ("frame",):
        if not isinstance(model_t.get(key), str):
            raise RobotConfigError(f"{file}: [model] {key} must be a string")
    locked = model_t.get("locked_joints", [])
    if not isinstance(locked, list) or not all(isinstance(j, str) for j in locked):
        raise RobotConfigError(f"{file}: [model] locked_joints must be a list of joint names")
    locked_values = _vector(model_t.get("locked_values", [0.0] * len(locked)), "locked_values", file)
    if len(locked_values) != len(locked):
        raise RobotConfigError(f"{file}: locked_values must have one value per locked joint")
    if "home" not in model_t:
        raise RobotConfigError(f"{file}: [model] home is required")
    return RobotSpec(
        name=str(raw.get("name", file.stem)),
        file=file.resolve(),
        urdf=urdf.resolve(),
        package_dirs=tuple(package_dirs),
        locked_joints=tuple(locked),
        locked_values=tuple(float(x) for x in locked_values),
        frame=model_t["frame"],
        home=_vector(model_t["home"], "home", file),
        armature=_vector(model_t.get("armature", []), "armature", file),
        limits={k: _vector(v, f"limits.{k}", file) for k, v in limits_t.items()},
        raw=raw,
    )


def _reduce(full: pin.Model, spec: RobotSpec, geoms: list | None = None, renamed: dict | None = None):
    ids = []
    qref = pin.neutral(full)
    for name, value in zip(spec.locked_joints, spec.locked_values):
        name = (renamed or {}).get(name, name)
        if not full.existJointName(name):
            raise FrameError(f"{spec.file}: unknown joint {name!r} in locked_joints; "
                             f"joints are {list(full.names)[1:]}")
        jid = full.getJointId(name)
        if jid in ids:  # buildReducedModel's own refusal is a bare ValueError
            raise RobotConfigError(f"{spec.file}: locked_joints names joint {name!r} twice")
        ids.append(jid)
        jm = full.joints[jid]
        if jm.nq == 2:  # a continuous joint locked at an angle: its (cos, sin)
            qref[jm.idx_q:jm.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            qref[full.idx_qs[jid]] = value
    if geoms is None:
        return pin.buildReducedModel(full, ids, qref) if ids else full.copy()
    if not ids:
        return full.copy(), geoms
    return pin.buildReducedModel(full, geoms, ids, qref)


def _place_base(model: pin.Model, base: pin.SE3, geoms: Sequence[Any] = ()) -> None:
    """Move everything attached to the world by ``base`` (fixed-base arms)."""
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = base * model.jointPlacements[j]
    for f in model.frames:
        if f.parentJoint == 0 and f.name != "universe":
            f.placement = base * f.placement
    for gm in geoms:
        for go in gm.geometryObjects:
            if go.parentJoint == 0:
                go.placement = base * go.placement


class Arm:
    """One arm of the teleoperator: reduced model, end-effector frame, home, limits.

    ``model`` already includes the rotor inertia (``model.armature``) and the base
    placement, so every world quantity from it is in the shared world frame.
    """

    def __init__(self, robot: str | os.PathLike | RobotSpec, base: pin.SE3 | None = None,
                 frame: str | None = None) -> None:
        self.spec = robot if isinstance(robot, RobotSpec) else load_robot_spec(robot)
        self.base = pin.SE3.Identity() if base is None else base
        spec = self.spec
        try:
            full = pin.buildModelFromUrdf(str(spec.urdf))
        except Exception as err:  # Pinocchio raises plain RuntimeError/ValueError
            raise RobotConfigError(f"{spec.file}: URDF {spec.urdf} does not load: {err}") from err
        # names first: a link and a joint of one name break the reduction and the combination
        self._renamed = disambiguate(full)
        self._full = full
        model = _reduce(full, spec, renamed=self._renamed)
        _place_base(model, self.base)
        self.model: pin.Model = model
        self.name = spec.name
        self.n = model.nv
        #: q (Pinocchio, nq values) <-> joint angles (n values): continuous joints have nq = 2
        self.joints = JointCoordinates(model, f"{spec.file}: ")
        self.nq = model.nq
        self.frame = frame or spec.frame
        self.frame_id = frame_id(model, self.frame, owner=spec.name)  # its message lists the closest names
        if model.frames[self.frame_id].parentJoint == 0:
            moving = [f.name for f in model.frames if f.parentJoint == model.njoints - 1][-3:]
            raise RobotConfigError(f"{spec.file}: frame {self.frame!r} is attached to the base (universe): no joint "
                                   f"moves it, so it cannot be the end effector; e.g. {moving}")
        if len(spec.armature):
            if len(spec.armature) != self.n:
                raise RobotConfigError(f"{spec.file}: armature has {len(spec.armature)} values, the arm has n = {self.n}")
            if np.any(spec.armature < 0):
                raise RobotConfigError(f"{spec.file}: [model] armature must be >= 0 (rotor inertia), "
                                       f"got {spec.armature.tolist()}")
            model.armature[:] = spec.armature
        for key in spec.limits:
            if len(spec.limits[key]) != self.n:
                raise RobotConfigError(f"{spec.file}: limits.{key} needs {self.n} values")
        for key, attr in (("effort", "effortLimit"), ("velocity", "velocityLimit")):
            if key in spec.limits:
                getattr(model, attr)[:] = spec.limits[key]
        if hasattr(model, "lowerVelocityLimit"):
            # Pinocchio 4 keeps lower bounds beside these, which the setters above leave as the
            # URDF had them: an unlimited joint (inf) given a limit would fail appendModel's
            # check min <= max
            model.lowerVelocityLimit[:] = np.minimum(model.lowerVelocityLimit, model.upperVelocityLimit)
            model.lowerEffortLimit[:] = np.maximum(model.lowerEffortLimit, -model.upperEffortLimit)
        # position limits are per joint angle: continuous joints have none
        plain = self.joints.bounded
        names = list(model.names)[1:]
        limits = {}
        for key, attr, unbounded in (("lower", "lowerPositionLimit", -np.inf), ("upper", "upperPositionLimit", np.inf)):
            values = np.full(self.n, unbounded)
            values[plain] = getattr(model, attr)[self.joints.plain_q]
            if key in spec.limits:
                given = spec.limits[key]
                wrong = [names[j] for j in np.flatnonzero(~plain & (given != unbounded))]
                if wrong:
                    raise RobotConfigError(f"{spec.file}: limits.{key}: joint(s) {wrong} are continuous (no position "
                                           f"limit): give {unbounded} for them")
                values[plain] = given[plain]
                getattr(model, attr)[self.joints.plain_q] = given[plain]
            limits[key] = values
        if len(spec.home) != self.n:
            raise RobotConfigError(f"{spec.file}: home has {len(spec.home)} values, the arm has n = {self.n}")
        #: the home pose's joint angles (the robot file's ``home``) and its configuration q
        self.home = spec.home.copy()
        self.q_home = self.joints.configuration(self.home)
        #: position limits per joint angle (n values; -inf / inf for continuous joints)
        self.lower = limits["lower"]
        self.upper = limits["upper"]
        self.effort_limit = model.effortLimit.copy()
        self.velocity_limit = model.velocityLimit.copy()
        self._check_limits()
        self._check_inertia()

    def _check_inertia(self) -> None:
        """The inertia matrix M(q) (1) must be positive definite: every link mass >= 0,
        every joint moving some mass or rotor inertia. Checked at the home pose, where
        the controller starts (M^-1 enters every equation)."""
        file, model = self.spec.file, self.model
        names = list(model.names)
        for j in range(1, model.njoints):
            mass = model.inertias[j].mass
            if not (np.isfinite(mass) and mass >= 0):
                raise RobotConfigError(f"{file}: the link moved by joint {names[j]} has mass {mass:g}: link masses "
                                       "must be >= 0 (check the URDF's <inertial>)")
        M = pin.crba(model, model.createData(), self.q_home)
        M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
        diag = np.diag(M)
        scale = max(float(np.max(np.abs(diag))), 1e-300)
        dead = [names[1 + int(i)] for i in np.flatnonzero(np.abs(diag) <= 1e-12 * scale)]
        if dead:
            raise RobotConfigError(f"{file}: joint(s) {dead} move no mass (zero-mass links or no <inertial> in the "
                                   "URDF) and have no rotor inertia: M is singular; set [model] armature > 0")
        eig = np.linalg.eigvalsh(M) if np.isfinite(M).all() else np.array([np.nan])
        if not eig[0] > 1e-12 * scale:
            raise RobotConfigError(f"{file}: the inertia matrix M is not positive definite at the home pose "
                                   f"(smallest eigenvalue {eig[0]:.3g}): check the URDF's <inertial> tensors")

    def _check_limits(self) -> None:
        """Limits the run checks against (joint range, divergence envelope) must make sense."""
        file = self.spec.file
        names = list(self.model.names)[1:]
        for key, values in (("effort", self.effort_limit), ("velocity", self.velocity_limit)):
            bad = np.flatnonzero(~(np.isfinite(values) & (values > 0)))
            if bad.size:
                j = int(bad[0])
                raise RobotConfigError(f"{file}: {key} limit of joint {j} ({names[j]}) must be a positive number, "
                                       f"got {values[j]:g}; set [limits] {key}")
        bad = np.flatnonzero(~(self.lower < self.upper))
        if bad.size:
            j = int(bad[0])
            raise RobotConfigError(f"{file}: joint {j} ({names[j]}) has lower limit {self.lower[j]:g} >= upper "
                                   f"limit {self.upper[j]:g}; set [limits] lower / upper")
        bad = np.flatnonzero((self.home < self.lower) | (self.home > self.upper))
        if bad.size:
            j = int(bad[0])
            raise RobotConfigError(f"{file}: [model] home of joint {j} ({names[j]}) is {self.home[j]:g}, "
                                   f"outside its limits [{self.lower[j]:g}, {self.upper[j]:g}]")

    def create_data(self) -> pin.Data:
        return self.model.createData()

    def _geometry(self, kind: pin.GeometryType) -> pin.GeometryModel:
        try:
            geom = pin.buildGeomFromUrdf(self._full, str(self.spec.urdf), kind,
                                         package_dirs=list(self.spec.package_dirs))
        except ValueError as err:  # Pinocchio: "Mesh package://... could not be found"
            raise RobotConfigError(f"{self.spec.file}: {kind.name.lower()} meshes of {self.spec.urdf} "
                                   f"do not load: {err}") from err
        _, (geom,) = _reduce(self._full, self.spec, [geom], self._renamed)
        _place_base(pin.Model(), self.base, [geom])
        return geom

    @cached_property
    def visual_model(self) -> pin.GeometryModel:
        """Visual geometry, reduced and placed like ``model`` (loaded on first use)."""
        return self._geometry(pin.GeometryType.VISUAL)

    @cached_property
    def collision_model(self) -> pin.GeometryModel:
        """Collision geometry (lighter meshes), reduced and placed like ``model``."""
        return self._geometry(pin.GeometryType.COLLISION)

    def frame_placement(self, q: np.ndarray, frame: str | None = None) -> pin.SE3:
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, q)
        fid = self.frame_id if frame is None else self.frame_index(frame)
        return data.oMf[fid].copy()

    def frame_index(self, frame: str) -> int:
        """The id of a frame of this arm by name (``redteleop.frames.frame_id``)."""
        return frame_id(self.model, frame, owner=self.name)

    def angles(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (..., n) of configurations q (..., nq)."""
        return self.joints.angles(q)

    def configuration(self, theta: np.ndarray) -> np.ndarray:
        """The configuration q (..., nq) of joint angles (..., n)."""
        return self.joints.configuration(theta)

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        """A configuration q with every bounded joint angle uniform in its range less
        ``margin`` (a fraction of it) at each end, every continuous one in [-pi, pi)."""
        lo = np.where(self.joints.bounded, self.lower, -np.pi)
        hi = np.where(self.joints.bounded, self.upper, np.pi)
        span = hi - lo
        return self.configuration(rng.uniform(lo + margin * span, hi - margin * span))

    def __repr__(self) -> str:
        return f"Arm({self.name!r}, n={self.n}, frame={self.frame!r})"
