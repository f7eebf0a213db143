"""Named scenarios (TOML shipped in ``redteleop/scenarios``) and their validation.

A scenario says which arms, which task, the initial state, the hidden forces (operator on
the master, environment on the slave), the sub-task, the optional assist field and gains
overrides. :func:`build` turns it into live objects; :func:`run` simulates it.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .assist import CircleField
from .controller import Gains, RedundantTeleopController
from .errors import GainError, RedteleopError, ScenarioError
from .forces import FreeSpace, SoftWall, SpringOperator
from .model import TASKS, Teleoperator
from .subtask import JointLimits, Manipulability, NoSubTask, ObstacleDistance

SCENARIO_DIR = Path(__file__).parent / "scenarios"

_NUM = (int, float)
_VEC = "vector"
# key: (type, constraint) per table; "vector" means a list of numbers
SCHEMA: dict[str, dict[str, Any]] = {
    "": {"name": str, "description": str, "master": str, "slave": str, "task": str,
         "duration": "pos", "dt": "pos", "seed": int,
         "initial": dict, "operator": dict, "environment": dict, "subtask": dict,
         "assist": dict, "gains": dict, "limits": dict},
    "initial": {"master_offset": "vec_or_num", "slave_offset": "vec_or_num",
                "master_near_limit": "pairs", "slave_near_limit": "pairs", "xi_d0": _VEC},
    "operator": {"type": ("spring", "none"), "stiffness": "pos", "damping": "nonneg",
                 "offset": "vec3", "amplitude": "vec3", "frequency": "vec3", "phase": "vec3",
                 "ramp": "nonneg"},
    "environment": {"type": ("wall", "none"), "point_offset": "vec3", "normal": "vec3",
                    "stiffness": "pos", "damping": "nonneg", "eps": "pos"},
    "subtask": {"type": ("joint-limits", "manipulability", "obstacle", "none"),
                "arm": ("master", "slave", "both"), "frame": str, "center_offset": "vec3",
                "radius": "pos"},
    "assist": {"type": ("circle", "none"), "center": "vec3", "normal": "vec3", "radius": "pos",
               "speed": "num", "gain": "pos", "length": "pos"},
    "limits": {"velocity_factor": "pos", "torque_factor": "pos", "delta": "nonneg"},
}


def available_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def _check_value(table: str, key: str, value, kind) -> None:
    where = f"[{table}] {key}" if table else key
    ok = True
    expect = ""
    if kind is str:
        ok, expect = isinstance(value, str), "a string"
    elif kind is int:
        ok, expect = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif kind is dict:
        ok, expect = isinstance(value, dict), "a table"
    elif isinstance(kind, tuple):
        ok, expect = value in kind, f"one of {list(kind)}"
    elif kind in ("pos", "nonneg", "num"):
        expect = {"pos": "a positive number", "nonneg": "a number >= 0", "num": "a number"}[kind]
        ok = isinstance(value, _NUM) and not isinstance(value, bool) and np.isfinite(value)
        if ok and kind == "pos":
            ok = value > 0
        if ok and kind == "nonneg":
            ok = value >= 0
    elif kind in ("vec3", _VEC, "vec_or_num"):
        expect = {"vec3": "a list of 3 numbers", _VEC: "a list of numbers",
                  "vec_or_num": "a number or a list of numbers"}[kind]
        if kind == "vec_or_num" and isinstance(value, _NUM) and not isinstance(value, bool):
            ok = bool(np.isfinite(value))
        else:
            ok = (isinstance(value, list) and all(isinstance(x, _NUM) and not isinstance(x, bool) and np.isfinite(x)
                                                  for x in value))
            if ok and kind == "vec3":
                ok = len(value) == 3
    elif kind == "pairs":
        expect = "a list of [joint_index, fraction] pairs"
        ok = isinstance(value, list) and all(
            isinstance(p, list) and len(p) == 2 and isinstance(p[0], int) and isinstance(p[1], _NUM)
            and -1.0 < p[1] < 1.0 for p in value)
    if not ok:
        raise ScenarioError(f"scenario key {where}: expected {expect}, got {value!r}")


def validate(raw: dict) -> dict:
    """Check every key and value of a scenario; raise ScenarioError naming the key."""
    if not isinstance(raw, dict):
        raise ScenarioError("a scenario is a TOML table")
    for key, value in raw.items():
        if key not in SCHEMA[""]:
            raise ScenarioError(f"unknown scenario key {key!r}; known: {sorted(SCHEMA[''])}")
        _check_value("", key, value, SCHEMA[""][key])
    if "task" in raw and raw["task"] not in TASKS:
        raise ScenarioError(f"scenario key task: expected one of {sorted(TASKS)}, got {raw['task']!r}")
    for table in ("initial", "operator", "environment", "subtask", "assist", "limits"):
        for key, value in raw.get(table, {}).items():
            if key not in SCHEMA[table]:
                raise ScenarioError(f"unknown scenario key [{table}] {key!r}; known: {sorted(SCHEMA[table])}")
            _check_value(table, key, value, SCHEMA[table][key])
    gain_names = {f.name: f for f in fields(Gains)}
    for key, value in raw.get("gains", {}).items():
        if key not in gain_names:
            raise ScenarioError(f"unknown scenario key [gains] {key!r}; known: {sorted(gain_names)}")
        if key in ("observers", "jphi_term"):
            if not isinstance(value, bool):
                raise ScenarioError(f"scenario key [gains] {key}: expected true or false, got {value!r}")
        elif key in ("B_T", "C_T", "k"):
            if not (isinstance(value, _NUM) or (isinstance(value, list) and all(isinstance(x, _NUM) for x in value))):
                raise ScenarioError(f"scenario key [gains] {key}: expected a number or a list of numbers, got {value!r}")
        elif not isinstance(value, _NUM) or isinstance(value, bool) or not np.isfinite(value):
            raise ScenarioError(f"scenario key [gains] {key}: expected a number, got {value!r}")
    return raw


def load_scenario(name_or_path: str | Path) -> dict:
    """A scenario by name (``available_scenarios()``) or from a TOML file, validated."""
    text = str(name_or_path)
    path = Path(text)
    if not (text.endswith(".toml") or path.is_file()):
        path = SCENARIO_DIR / f"{text}.toml"
        if not path.is_file():
            raise ScenarioError(f"unknown scenario {text!r}: expected one of {available_scenarios()} or a .toml file")
    elif not path.is_file():
        raise ScenarioError(f"scenario file not found: {path}")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{path}: not valid TOML: {err}") from err
    raw.setdefault("name", path.stem)
    return validate(raw)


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


def _offset(value, arm, key) -> np.ndarray:
    if isinstance(value, _NUM):
        return np.full(arm.n, float(value))
    arr = np.asarray(value, dtype=float)
    if arr.shape != (arm.n,):
        raise ScenarioError(f"scenario key [initial] {key}: {arm.name} has n = {arm.n} joints, got {len(arr)} values")
    return arr


def initial_configuration(tele: Teleoperator, initial: dict) -> np.ndarray:
    q0 = tele.q_home.copy()
    for i, role in enumerate(("master", "slave")):
        arm, s = tele.arms[i], tele.slices[i]
        q = q0[s]
        q += _offset(initial.get(f"{role}_offset", 0.0), arm, f"{role}_offset")
        for j, frac in initial.get(f"{role}_near_limit", []):
            if not 0 <= j < arm.n:
                raise ScenarioError(f"scenario key [initial] {role}_near_limit: joint index {j} out of range 0..{arm.n - 1}")
            span = arm.upper[j] - arm.lower[j]
            q[j] = arm.lower[j] + frac * span if frac >= 0 else arm.upper[j] + frac * span
        q0[s] = q
    return q0


def build(scenario: dict, *, master: str | None = None, slave: str | None = None,
          task: str | None = None, dt: float | None = None, duration: float | None = None,
          gains: dict | None = None, backend: str = "auto") -> Setup:
    """Live objects of a (validated) scenario, with optional overrides."""
    sc = copy.deepcopy(scenario)
    for key, value in (("master", master), ("slave", slave), ("task", task), ("dt", dt), ("duration", duration)):
        if value is not None:
            sc[key] = value
    if gains:
        sc.setdefault("gains", {}).update(gains)
    validate(sc)
    limits = sc.get("limits", {})
    tele_kwargs = {}
    if "delta" in limits:
        tele_kwargs["delta"] = limits["delta"]
    tele = Teleoperator(sc.get("master", "panda"), sc.get("slave", "panda"), task=sc.get("task", "position"),
                        **tele_kwargs)
    m = tele.m
    scene: dict = {}

    op_t = sc.get("operator", {"type": "none"})
    if op_t.get("type", "spring") == "spring":
        kw = {k: v for k, v in op_t.items() if k != "type"}
        operator = SpringOperator(tele.master, **kw)
        scene["hand"] = operator
    else:
        operator = FreeSpace(tele.master)

    env_t = sc.get("environment", {"type": "none"})
    if env_t.get("type", "none") == "wall":
        home = tele.home_placements[1].translation
        point = home + np.asarray(env_t.get("point_offset", [0.05, 0.0, 0.0]), dtype=float)
        kw = {k: v for k, v in env_t.items() if k not in ("type", "point_offset")}
        environment = SoftWall(tele.slave, point=point, normal=env_t.get("normal", [-1.0, 0.0, 0.0]),
                               **{k: v for k, v in kw.items() if k != "normal"})
        scene["wall"] = {"point": environment.point, "normal": environment.normal}
    else:
        environment = FreeSpace(tele.slave)

    st_t = sc.get("subtask", {"type": "joint-limits"})
    kind = st_t.get("type", "joint-limits")
    which = st_t.get("arm", "both")
    subtasks = []
    for role, arm in zip(("master", "slave"), tele.arms):
        use = which in (role, "both")
        if kind == "none":
            subtasks.append(NoSubTask(arm))
        elif kind == "manipulability" and use:
            subtasks.append(Manipulability(arm))
        elif kind == "obstacle" and use:
            frame = st_t.get("frame")
            if frame is None:
                raise ScenarioError("scenario key [subtask] frame: required for type = 'obstacle'")
            home_p = arm.frame_placement(arm.q_home, frame).translation
            center = home_p + np.asarray(st_t.get("center_offset", [0.0, 0.0, 0.1]), dtype=float)
            obstacle = ObstacleDistance(arm, frame, center, st_t.get("radius", 0.05))
            subtasks.append(obstacle)
            scene.setdefault("obstacles", []).append({"arm": role, "center": center, "radius": obstacle.radius})
        else:
            subtasks.append(JointLimits(arm))

    as_t = sc.get("assist", {"type": "none"})
    assist = None
    if as_t.get("type", "none") == "circle":
        kw = {k: v for k, v in as_t.items() if k != "type"}
        assist = CircleField(m=m, **kw)
        scene["contour"] = tele.home_placements[0].translation + assist.contour()

    try:
        gains_obj = Gains.from_dict(sc.get("gains", {}))
    except (GainError, TypeError) as err:
        raise ScenarioError(f"scenario [gains]: {err}") from err
    step = float(sc.get("dt", 1e-3))
    controller = RedundantTeleopController(tele, step, gains_obj, subtask=tuple(subtasks), assist=assist,
                                           backend=backend)
    init = sc.get("initial", {})
    if "xi_d0" in init and len(init["xi_d0"]) != 2 * m:
        raise ScenarioError(f"scenario key [initial] xi_d0: expected {2 * m} values, got {len(init['xi_d0'])}")
    q0 = initial_configuration(tele, init)
    return Setup(scenario=sc, tele=tele, controller=controller, operator=operator, environment=environment,
                 q0=q0, duration=float(sc.get("duration", 5.0)), dt=step,
                 velocity_factor=float(limits.get("velocity_factor", 3.0)),
                 torque_factor=float(limits.get("torque_factor", 5.0)), scene=scene)


def run(setup: Setup, progress: bool | None = None, monitor=None):
    """Simulate a built scenario; the log's meta records the scenario."""
    from .simulation import simulate

    init = setup.scenario.get("initial", {})
    xi0 = init.get("xi_d0")
    ctrl = setup.controller
    if xi0 is not None:
        # reset() is called by simulate; wrap to pass xi_d0 through
        base_reset = ctrl.reset
        ctrl.reset = lambda q0, v0=None, t0=0.0: base_reset(q0, v0, t0, xi_d0=xi0)
    scene_meta = {k: (v if k != "hand" else None) for k, v in setup.scene.items() if k != "hand"}
    return simulate(setup.tele, ctrl, setup.q0, None, setup.duration, setup.dt, setup.operator,
                    setup.environment, progress=progress, monitor=monitor,
                    velocity_factor=setup.velocity_factor, torque_factor=setup.torque_factor,
                    meta={"scenario": setup.scenario, "scene": scene_meta, "seed": setup.scenario.get("seed", 0)})


def from_log(log) -> Setup:
    """Rebuild the setup a log was made with (``redteleop run --from``, the viewer)."""
    sc = log.meta.get("scenario")
    if not sc:
        raise ScenarioError("this log records no scenario")
    return build(validate(copy.deepcopy(sc)))
