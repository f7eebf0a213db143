"""Named scenarios (TOML shipped in ``redteleop/sim/scenarios``) and their validation.

A scenario says which arms, which task, the initial state, the hidden forces (operator on
the master, environment on the slave), the sub-task, the optional assist field, the law's
parameters and the network. :func:`build` turns it into live objects through the
registries below (:data:`OPERATORS`, :data:`ENVIRONMENTS`, :data:`SUBTASK_BUILDERS`,
:data:`FIELD_BUILDERS`: one builder per ``type``); :func:`run` simulates it. The tables of
the law's parameters (``[gains]``, ``[teleop]``, ``[clutch] ramp``, ``[safety]``) come from
their declarations (``redteleop.law.params``).
"""

from __future__ import annotations

import copy
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from typing import Callable

from ..controllers.paper import RedundantTeleopController
from ..errors import FrameError, ReproducibilityWarning, RobotConfigError, ScenarioError, ScenarioWarning
from ..fields import CircleField
from ..forces import FreeSpace, SoftWall, SpringOperator
from ..law.params import Gains, SafetyLimits, Teleop
from ..model import Teleoperator
from ..network import Channel, TwoSites
from ..plants.objects import OBJECT_SIZES
from ..robot import Arm, find_robot_file
from ..subtasks import JointLimits, Manipulability, NoSubTask, ObstacleDistance
# the schema and validation live apart (light to import); re-exported here
from .schema import (DEFAULT_DT, DEFAULT_DURATION, PLANT_REGISTRY, PLANTS, SCENARIO_DIR, SCHEMA, TABLE_ARRAYS, _NUM,
                     apply_settings, available_scenarios, load_scenario, parse_setting, validate)
from .session import SessionSchedule, recorded_operator
from .simulation import simulate, versions

__all__ = ["DEFAULT_DT", "DEFAULT_DURATION", "ENVIRONMENTS", "FIELD_BUILDERS", "OBJECT_SIZES", "OPERATORS", "PLANTS",
           "SCENARIO_DIR", "SCHEMA", "SUBTASK_BUILDERS", "TABLE_ARRAYS", "ClutchSchedule", "Setup", "apply_settings",
           "available_scenarios", "build", "from_log", "initial_configuration", "load_scenario", "parse_setting",
           "run", "teleop_options", "validate"]

@dataclass
class Setup:
    """A scenario turned into live objects."""

    scenario: dict
    tele: Teleoperator
    controller: RedundantTeleopController
    operator: Any
    environment: Any
    q0: np.ndarray
    duration: float
    dt: float
    velocity_factor: float = 3.0
    torque_factor: float = 5.0
    scene: dict = field(default_factory=dict)   # wall, obstacle, contour: for viewers and plots
    plant: Any = None   # plant = "mujoco": the MujocoPlant that owns operator and environment
    session: Any = None   # [operator] type = "recorded": the session (redteleop.sim.session)

    def plant_args(self) -> dict:
        """``simulate``'s keywords for this setup's plant: the force models for the
        built-in plant, or the plant (MujocoPlant) that owns them."""
        if self.plant is None:
            return {"operator": self.operator, "environment": self.environment}
        return {"plant": self.plant}
    channel: Any = None       # a redteleop.Channel: the law runs split at two sites ([channel])
    passivity: bool = False   # the time-domain passivity controller at both sites
    compensation: str = "auto"   # TwoSites' delay_compensation


def _offset(value, arm, key) -> np.ndarray:
    if isinstance(value, dict):  # per robot: this arm's entry, else the default one
        name = arm.spec.name if arm.spec.name in value else "default"
        if name not in value:
            raise ScenarioError(f"scenario key [initial] {key}: no entry for {arm.name!r} and no default; "
                                f"entries: {sorted(value)}")
        value = value[name]
        if name == "default" and not isinstance(value, _NUM) and len(value) != arm.n:
            # an arm the scenario was not written for: start it at home rather than refuse
            warnings.warn(f"scenario key [initial] {key}: the default has {len(value)} values and {arm.name} has "
                          f"n = {arm.n} joints: {arm.name} starts at its home pose (give [initial.{key}] "
                          f"{arm.name} = [...] to offset it)", ScenarioWarning, stacklevel=2)
            value = 0.0
    if isinstance(value, _NUM):
        return np.full(arm.n, float(value))
    arr = np.asarray(value, dtype=float)
    if arr.shape != (arm.n,):
        raise ScenarioError(f"scenario key [initial] {key}: {arm.name} has n = {arm.n} joints, got {len(arr)} values")
    return arr


def initial_configuration(tele: Teleoperator, initial: dict) -> np.ndarray:
    """q0: home plus ``[initial]`` offsets and near-limit placements; refuses a q0 outside
    the joint limits, naming the arm, the joint and the key to change. Offsets and limits
    are per joint angle; q0 is Pinocchio's configuration of those angles."""
    q0 = tele.q_home.copy()
    for i, role in enumerate(("master", "slave")):
        arm, s = tele.arms[i], tele.q_slices[i]
        q = arm.home.copy()
        scale = initial.get("master_offset_scale", 1.0) if role == "master" else 1.0
        q += scale * _offset(initial.get(f"{role}_offset", 0.0), arm, f"{role}_offset")
        for j, frac in initial.get(f"{role}_near_limit", []):
            if not -arm.n <= j < arm.n:
                raise ScenarioError(f"scenario key [initial] {role}_near_limit: joint index {j} out of range "
                                    f"{-arm.n}..{arm.n - 1} (negative: from the last joint)")
            j %= arm.n  # -1: the last joint, whatever the arm's n
            if not arm.joints.bounded[j]:
                raise ScenarioError(f"scenario key [initial] {role}_near_limit: joint {j} of {arm.name} "
                                    f"({list(arm.model.names)[1 + j]}) is continuous: it has no limit")
            span = arm.upper[j] - arm.lower[j]
            q[j] = arm.lower[j] + frac * span if frac >= 0 else arm.upper[j] + frac * span
        outside = np.flatnonzero((q < arm.lower) | (q > arm.upper))
        if outside.size:
            j = int(outside[0])
            raise ScenarioError(
                f"scenario key [initial] {role}_offset: {role} ({arm.name}) joint {j} starts at q = {q[j]:.4f}, "
                f"outside its joint limits [{arm.lower[j]:.4f}, {arm.upper[j]:.4f}] (home {arm.home[j]:.4f})")
        q0[s] = arm.configuration(q)
    return q0


def _overridden(scenario: dict, master, slave, task, dt, duration, gains) -> dict:
    sc = copy.deepcopy(scenario)
    for key, value in (("master", master), ("slave", slave), ("task", task), ("dt", dt), ("duration", duration)):
        if value is not None:
            sc[key] = value
    if gains:
        sc.setdefault("gains", {}).update(gains)
    return validate(sc)


# -- the registries: one builder per ``type`` of a table ------------------------------------
def _spring_operator(tele: Teleoperator, table: dict, scene: dict) -> Any:
    operator = SpringOperator(tele.master, **{k: v for k, v in table.items() if k != "type"})
    scene["hand"] = operator
    return operator


def _no_force(i: int) -> Callable[[Teleoperator, dict, dict], Any]:
    """The builder of no force on arm i (0 master, 1 slave)."""
    return lambda tele, table, scene: FreeSpace(tele.arms[i])


def _wall(tele: Teleoperator, table: dict, scene: dict) -> Any:
    home = tele.home_placements[1].translation
    point = home + np.asarray(table.get("point_offset", [0.05, 0.0, 0.0]), dtype=float)
    kw = {k: v for k, v in table.items() if k not in ("type", "point_offset", "normal")}
    environment = SoftWall(tele.slave, point=point, normal=table.get("normal", [-1.0, 0.0, 0.0]), **kw)
    scene["wall"] = {"point": environment.point, "normal": environment.normal}
    return environment


def _obstacle(arm: Arm, role: str, table: dict, scene: dict) -> Any:
    frame = table.get("frame")
    if frame is None:
        raise ScenarioError("scenario key [subtask] frame: required for type = 'obstacle'")
    try:
        home_p = arm.frame_placement(arm.q_home, frame).translation
    except FrameError as err:
        raise FrameError(f"scenario key [subtask] frame: {err}") from None
    center = home_p + np.asarray(table.get("center_offset", [0.0, 0.0, 0.1]), dtype=float)
    obstacle = ObstacleDistance(arm, frame, center, table.get("radius", 0.05))
    scene.setdefault("obstacles", []).append({"arm": role, "center": center, "radius": obstacle.radius})
    return obstacle


def _circle(tele: Teleoperator, table: dict, scene: dict) -> Any:
    assist = CircleField(m=tele.m, **{k: v for k, v in table.items() if k != "type"})
    scene["contour"] = tele.home_placements[0].translation + assist.contour()
    return assist


#: ``[operator] type`` -> builder (tele, table, scene) -> the master's force model.
OPERATORS: dict[str, Callable[[Teleoperator, dict, dict], Any]] = {"spring": _spring_operator, "none": _no_force(0),
                                                                   "recorded": recorded_operator}
#: ``[environment] type`` -> builder (tele, table, scene) -> the slave's force model.
ENVIRONMENTS: dict[str, Callable[[Teleoperator, dict, dict], Any]] = {"wall": _wall, "none": _no_force(1)}
#: ``[subtask] type`` -> builder (arm, role, table, scene) -> that arm's sub-task; the arms
#: ``[subtask] arm`` does not name get the joint-limit sub-task (``none``: none at all).
SUBTASK_BUILDERS: dict[str, Callable[[Arm, str, dict, dict], Any]] = {
    "joint-limits": lambda arm, role, table, scene: JointLimits(arm),
    "manipulability": lambda arm, role, table, scene: Manipulability(arm),
    "obstacle": _obstacle,
    "none": lambda arm, role, table, scene: NoSubTask(arm),
}
#: ``[assist] type`` -> builder (tele, table, scene) -> the velocity field (``none``: no assist).
FIELD_BUILDERS: dict[str, Callable[[Teleoperator, dict, dict], Any] | None] = {"circle": _circle, "none": None}

SCHEMA["operator"]["type"] = tuple(OPERATORS)
SCHEMA["environment"]["type"] = tuple(ENVIRONMENTS)
SCHEMA["subtask"]["type"] = tuple(SUBTASK_BUILDERS)
SCHEMA["assist"]["type"] = tuple(FIELD_BUILDERS)


def _subtasks(tele: Teleoperator, table: dict, scene: dict) -> tuple[Any, Any]:
    kind = table.get("type", "joint-limits")
    which = table.get("arm", "both")
    out = []
    for role, arm in zip(("master", "slave"), tele.arms):
        use = which in (role, "both") or kind == "none"
        out.append(SUBTASK_BUILDERS[kind if use else "joint-limits"](arm, role, table, scene))
    return out[0], out[1]


def build(scenario: dict, *, master: str | None = None, slave: str | None = None,
          task: str | None = None, dt: float | None = None, duration: float | None = None,
          gains: dict | None = None, backend: str = "auto") -> Setup:
    """Live objects of a scenario, with optional overrides (validated after they apply).

    ``Setup.scenario`` is the scenario with the overrides in it, so a log of the run
    records what actually ran."""
    sc = _overridden(scenario, master, slave, task, dt, duration, gains)
    limits = sc.get("limits", {})
    tele_kwargs = {key: limits[key] for key in ("delta", "delta_relative") if key in limits}
    robots = []
    for role in ("master", "slave"):
        try:
            robots.append(find_robot_file(sc.get(role, "panda")))
        except RobotConfigError as err:
            raise RobotConfigError(f"scenario key {role}: {err}") from None
    tele = Teleoperator(robots[0], robots[1], task=sc.get("task", "position"), **tele_kwargs)
    scene: dict = {}
    op_t = sc.get("operator", {"type": "none"})
    operator = OPERATORS[op_t.get("type", "spring")](tele, op_t, scene)
    env_t = sc.get("environment", {"type": "none"})
    environment = ENVIRONMENTS[env_t.get("type", "none")](tele, env_t, scene)
    subtasks = _subtasks(tele, sc.get("subtask", {"type": "joint-limits"}), scene)
    as_t = sc.get("assist", {"type": "none"})
    make_field = FIELD_BUILDERS[as_t.get("type", "none")]
    assist = None if make_field is None else make_field(tele, as_t, scene)
    # validate() checked every parameter's type and range; what is left for GainError is
    # the stability of explicit integration at this dt (Gains.check)
    step = float(sc.get("dt", DEFAULT_DT))
    controller = RedundantTeleopController(tele, step, Gains.from_toml(sc), subtask=subtasks, assist=assist,
                                           backend=backend, teleop=Teleop.from_toml(sc),
                                           limits=SafetyLimits.from_toml(sc),
                                           xi_d0=sc.get("initial", {}).get("xi_d0"))
    q0 = initial_configuration(tele, sc.get("initial", {}))
    plant = scenario_plant(sc, tele, operator, environment, scene)
    ch_t = dict(sc.get("channel", {}))
    passivity = bool(ch_t.pop("passivity", False))
    compensation = ch_t.pop("compensation", "auto")
    channel = Channel(**ch_t) if ch_t or passivity or compensation != "auto" else None
    duration = float(sc.get("duration", DEFAULT_DURATION))
    session = getattr(operator, "session", None)
    if session is not None:   # the person's hand is known for the session's length only
        session.check_dt(step)
        duration = min(duration, session.steps * step)
    return Setup(scenario=sc, tele=tele, controller=controller, operator=operator, environment=environment,
                 q0=q0, duration=duration, dt=step, session=session,
                 velocity_factor=float(limits.get("velocity_factor", 3.0)),
                 torque_factor=float(limits.get("torque_factor", 5.0)), scene=scene, plant=plant,
                 channel=channel, passivity=passivity, compensation=compensation)


def scenario_plant(sc: dict, tele: Teleoperator, operator, environment, scene: dict) -> Any:
    """The plant the scenario names (``plant``, default "pinocchio": None, simulate's own
    Euler plant on ``operator`` and ``environment``), built by its entry of
    ``schema.PLANT_REGISTRY``."""
    return PLANT_REGISTRY.make(sc.get("plant", "pinocchio"), sc, tele, operator, environment, scene,
                               where="scenario key plant: ")


def pinocchio_plant(sc: dict, tele: Teleoperator, operator, environment, scene: dict) -> None:
    """"pinocchio": simulate's own plant (semi-implicit Euler on Pinocchio's aba), which it
    builds from the force models itself."""
    return None


def mujoco_plant(sc: dict, tele: Teleoperator, operator, environment, scene: dict):
    """"mujoco": the scenario's MujocoPlant, its ``[[objects]]`` placed from the slave's home tool
    point (also recorded in ``scene["objects"]``, world frame)."""
    try:
        from ..plants.mujoco import ContactObject, MujocoPlant
    except ImportError as err:
        raise ScenarioError(f"scenario key plant = \"mujoco\": MuJoCo is not installed ({err}); "
                            "pip install 'redteleop[mujoco]'") from None
    home = tele.home_placements[1].translation
    objects = []
    for i, entry in enumerate(sc.get("objects", [])):
        kw = {k: v for k, v in entry.items() if k not in ("type", "offset")}
        try:
            obj = ContactObject.make(entry["type"], home + np.asarray(entry.get("offset", [0.0, 0.0, 0.0])), **kw)
        except ScenarioError as err:
            raise ScenarioError(f"scenario key objects[{i}]: {err}") from None
        objects.append(obj)
    scene["objects"] = [{"type": o.kind, "position": o.position, "size": o.size, "normal": o.normal}
                        for o in objects]
    return MujocoPlant(tele, operator, environment, objects, **sc.get("mujoco", {}))


def teleop_options(sc: dict) -> dict:
    """The controller keywords of the [teleop], [clutch] and [safety] tables."""
    return {"teleop": Teleop.from_toml(sc), "limits": SafetyLimits.from_toml(sc)}


class ClutchSchedule:
    """Releases and engages a controller's clutch at the [clutch] table's declutched
    intervals, as a ``simulate`` monitor (called after each step with the time reached)."""

    def __init__(self, controller, intervals, then=None):
        self.controller = controller
        self.intervals = [tuple(map(float, p)) for p in intervals]
        self.then = then

    def engaged_at(self, t: float) -> bool:
        return not any(a <= t < b for a, b in self.intervals)

    def __call__(self, k, t, q):
        want = self.engaged_at(t)
        if want != self.controller.engaged:
            self.controller.clutch(want)
        if self.then is not None:
            self.then(k, t, q)

    def close(self):
        if self.then is not None and hasattr(self.then, "close"):
            self.then.close()


def run(setup: Setup, progress: bool | None = None, monitor: Any = None, log_every: int = 1) -> Any:
    """Simulate a built scenario; the log's meta records the scenario (overrides applied)
    and its seed. Running the same setup again gives the same log. ``log_every``: log
    every K-th step (``simulate``)."""
    ctrl: Any = setup.controller
    if setup.channel is not None:   # the law split at two sites joined by the channel
        ctrl = TwoSites.around(setup.tele, ctrl, setup.channel, setup.passivity,
                               delay_compensation=setup.compensation)
    scene_meta = {k: v for k, v in setup.scene.items() if k != "hand"}
    intervals = setup.scenario.get("clutch", {}).get("declutched", [])
    if setup.session is not None:   # the recorded clutch, k_f and k_p of each step
        monitor = SessionSchedule(ctrl, setup.session.command, monitor)
    elif intervals:
        monitor = ClutchSchedule(ctrl, intervals, monitor)
        ctrl.clutch(monitor.engaged_at(0.0))
    return simulate(setup.tele, ctrl, setup.q0, None, setup.duration, setup.dt, **setup.plant_args(),
                    progress=progress, monitor=monitor,
                    velocity_factor=setup.velocity_factor, torque_factor=setup.torque_factor,
                    log_every=log_every, meta={"scenario": setup.scenario, "scene": scene_meta,
                                               "seed": setup.scenario.get("seed", 0)})


def _check_recorded(log) -> None:
    """Warn when the robot files or package versions differ from the ones ``log``
    records: the rerun may then not reproduce it bit for bit."""
    recorded = set(log.meta.get("robot_files", {}).values())
    for role, file in log.meta.get("teleoperator", {}).items():
        if role not in ("master", "slave") or not recorded:
            continue
        path = Path(file)
        if path.is_file() and path.read_text() not in recorded:
            warnings.warn(f"{role} robot file {path} differs from the one the log records; the rerun may differ",
                          ReproducibilityWarning, stacklevel=3)
    now = versions()
    for pkg, ver in log.meta.get("versions", {}).items():
        if now.get(pkg) != ver:
            have = f"{pkg} {now[pkg]}" if pkg in now else f"{pkg} is not installed"
            warnings.warn(f"{have}, the log was made with {pkg} {ver}; the rerun may differ",
                          ReproducibilityWarning, stacklevel=3)


def from_log(log, *, backend: str | None = None, settings=(), **overrides) -> Setup:
    """Rebuild the setup a log was made with (``redteleop run --from``): its scenario with
    the overrides it ran with, on the backend it ran on (``backend`` or ``overrides`` of
    :func:`build` change that, and the new log records the change)."""
    sc = log.meta.get("scenario")
    if not sc or not isinstance(sc, dict):
        raise ScenarioError("this log records no scenario to rerun")
    try:
        validate(sc)
    except ScenarioError as err:
        raise ScenarioError(f"the scenario this log records is not valid: {err}") from None
    _check_recorded(log)
    if isinstance(log.meta.get("gains"), dict) and "observer" not in log.meta["gains"]:
        # made before Gains.observer existed, by the explicit law: rerun that one
        sc = {**sc, "gains": {**sc.get("gains", {}), "observer": "paper"}}
    backend = backend or log.meta.get("backend", "auto")
    return build(apply_settings(sc, settings), backend=backend, **overrides)
