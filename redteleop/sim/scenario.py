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
import math
import tomllib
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
from ..model import TASKS, Teleoperator
from ..network import Channel, TwoSites
from ..network.compensation import NAMES as COMPENSATIONS
from ..plants.objects import OBJECT_SIZES, solimp_ok
from ..robot import Arm, find_robot_file
from ..subtasks import JointLimits, Manipulability, NoSubTask, ObstacleDistance
from .session import SessionSchedule, check_operator_keys, recorded_operator
from .simulation import simulate, versions

SCENARIO_DIR = Path(__file__).parent / "scenarios"
DEFAULT_DT = 1e-3        # s, when a scenario gives no dt
DEFAULT_DURATION = 5.0   # s, when a scenario gives no duration

_NUM = (int, float)
_VEC = "vector"
# key: type or constraint per table. str/int/dict: that type; a tuple: one of its values;
# "pos" > 0, "nonneg" >= 0, "num": finite numbers; "vec3": 3 numbers; "dir3": 3 numbers,
# not all zero; "vector": a list of numbers; "vec_or_num": a number or a list of numbers;
# "pairs": [[joint_index, fraction], ...]; "bool": true/false; "pos_or_vec": a positive
# number or a list of positive numbers; "pos_pair": two positive numbers; "solimp": MuJoCo's
# 3 to 5 impedance numbers; "tables": an array of tables, each checked against
# TABLE_ARRAYS[key].
PLANTS = ("pinocchio", "mujoco")
SCHEMA: dict[str, dict[str, Any]] = {
    "": {"name": str, "description": str, "master": str, "slave": str, "task": tuple(TASKS),
         "duration": "pos", "dt": "pos", "seed": int, "plant": PLANTS, "objects": "tables",
         "initial": dict, "operator": dict, "environment": dict, "subtask": dict,
         "assist": dict, "gains": dict, "limits": dict, "teleop": dict, "clutch": dict, "safety": dict,
         "mujoco": dict, "channel": dict},
    "initial": {"master_offset": "offset", "slave_offset": "offset", "master_offset_scale": "num",
                "master_near_limit": "pairs", "slave_near_limit": "pairs", "xi_d0": "vec_or_current"},
    "operator": {"type": ("spring", "none"), "stiffness": "pos", "damping": "nonneg",
                 "offset": "vec3", "amplitude": "vec3", "frequency": "vec3", "phase": "vec3",
                 "ramp": "nonneg",
                 # type = "recorded": a session of redteleop teleop replayed through the
                 # person's virtual coupling (redteleop.sim.session)
                 "file": str, "rotational_stiffness": "pos", "rotational_damping": "nonneg"},
    "environment": {"type": ("wall", "none"), "point_offset": "vec3", "normal": "dir3",
                    "stiffness": "pos", "damping": "nonneg", "eps": "pos"},
    "subtask": {"type": ("joint-limits", "manipulability", "obstacle", "none"),
                "arm": ("master", "slave", "both"), "frame": str, "center_offset": "vec3",
                "radius": "pos"},
    "assist": {"type": ("circle", "none"), "center": "vec3", "normal": "dir3", "radius": "pos",
               "speed": "num", "gain": "pos", "length": "pos"},
    # the network between the sites (redteleop.Channel); passivity: the TDPA controller;
    # compensation: TwoSites' delay_compensation (redteleop.network.compensation)
    "channel": {"delay": "nonneg_or_pair", "jitter": "nonneg", "loss": "fraction", "rate": "pos", "seed": int,
                "passivity": "bool", "compensation": ("auto", *COMPENSATIONS)},
    "limits": {"velocity_factor": "pos", "torque_factor": "pos", "delta": "nonneg", "delta_relative": "fraction"},
    # the law's parameters: one key per declared field (redteleop.law.params)
    "gains": Gains.schema()["gains"],
    "teleop": Teleop.schema()["teleop"],
    # declutched time intervals [[t_start, t_end], ...] (s), and the coupling's ramp (Teleop)
    "clutch": {"declutched": "intervals", **Teleop.schema()["clutch"]},
    "safety": SafetyLimits.schema()["safety"],
    # plant = "mujoco": the slave's collision sphere at its tool point
    "mujoco": {"tool_radius": "pos"},
}

#: The entries of the arrays of tables: ``[[objects]]`` (plant = "mujoco"), rigid objects
#: placed by ``offset`` from the slave's home tool point: a box (``size`` = its 3 edge
#: lengths, axis-aligned, ``offset`` its centre), a sphere (``size`` = its radius) or a
#: plane (through the offset point, ``normal`` pointing out of the solid side).
TABLE_ARRAYS: dict[str, dict[str, Any]] = {
    "objects": {"type": tuple(OBJECT_SIZES), "offset": "vec3", "size": "pos_or_vec",
                "normal": "dir3", "friction": "nonneg", "solref": "pos_pair", "solimp": "solimp"},
}

_EXPECT = {"pos": "a positive number", "nonneg": "a number >= 0", "num": "a number",
           "vec3": "a list of 3 numbers", "dir3": "a list of 3 numbers, not all zero",
           _VEC: "a list of numbers", "vec_or_num": "a number or a list of numbers",
           "pairs": "a list of [joint_index, fraction] pairs with -1 < fraction < 1",
           "bool": "true or false", "pos_or_vec": "a positive number or a list of positive numbers",
           "pos_pair": "a list of 2 positive numbers",
           "vec_or_current": "a list of 2m numbers or \"current\"",
           "intervals": "a list of [t_start, t_end] pairs with 0 <= t_start < t_end",
           "force_limit": "a positive number of N, \"effort\" or \"none\"",
           "solimp": "3 to 5 numbers (d0, d_width, width, midpoint, power) with 0 < d0, d_width, midpoint < 1, "
                     "width > 0, power >= 1",
           "tables": "an array of tables ([[key]] or [{...}, ...])",
           "nonneg_or_pair": "a number >= 0 or a list of 2 numbers >= 0", "fraction": "a number in [0, 1)",
           "offset": "a number or a list of numbers (one per joint), or a table of them by robot name "
                     "(e.g. {panda = [...], ur5 = [...], default = 0.0})"}


def available_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def _number(x) -> bool:
    """A finite int or float, not a bool (TOML allows nan, inf and huge integers)."""
    if isinstance(x, bool) or not isinstance(x, _NUM):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:  # an int beyond float range
        return False


def _numbers(x, length: int | None = None) -> bool:
    return isinstance(x, list) and all(_number(e) for e in x) and (length is None or len(x) == length)


def _ok(value, kind) -> bool:
    if kind is str:
        return isinstance(value, str)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is dict:
        return isinstance(value, dict)
    if isinstance(kind, tuple):
        return isinstance(value, str) and value in kind
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "num":
        return _number(value)
    if kind == "pos":
        return _number(value) and value > 0
    if kind == "nonneg":
        return _number(value) and value >= 0
    if kind == "vec3":
        return _numbers(value, 3)
    if kind == "dir3":
        return _numbers(value, 3) and any(e != 0 for e in value)
    if kind == _VEC:
        return _numbers(value)
    if kind == "vec_or_num":
        return _number(value) or _numbers(value)
    if kind == "offset":  # per-robot tables: a scenario that runs on arms of any n
        values = value.values() if isinstance(value, dict) else [value]
        return bool(values) and all(_number(v) or _numbers(v) for v in values)
    if kind == "vec_or_current":
        return value == "current" or _numbers(value)
    if kind == "pos_or_vec":
        return (_number(value) and value > 0) or (_numbers(value) and len(value) > 0 and min(value) > 0)
    if kind == "pos_pair":
        return _numbers(value, 2) and min(value) > 0
    if kind == "intervals":
        return isinstance(value, list) and all(
            _numbers(p, 2) and 0 <= p[0] < p[1] for p in value)
    if kind == "force_limit":
        return value in ("effort", "none") or (_number(value) and value > 0)
    if kind == "solimp":
        return _numbers(value) and solimp_ok(value)
    if kind == "tables":
        return isinstance(value, list) and all(isinstance(e, dict) for e in value)
    if kind == "nonneg_or_pair":
        return (_number(value) and value >= 0) or (_numbers(value, 2) and min(value) >= 0)
    if kind == "fraction":
        return _number(value) and 0 <= value < 1
    if kind == "pairs":
        return isinstance(value, list) and all(
            isinstance(p, list) and len(p) == 2 and isinstance(p[0], int) and not isinstance(p[0], bool)
            and _number(p[1]) and -1.0 < p[1] < 1.0 for p in value)
    raise AssertionError(f"unknown schema kind {kind!r}")  # pragma: no cover - a bug in SCHEMA


def _check_value(table: str, key: str, value, kind) -> None:
    if not _ok(value, kind):
        where = f"[{table}] {key}" if table else key
        if kind in (str, int, dict):
            expect = {str: "a string", int: "an integer", dict: "a table"}[kind]
        elif isinstance(kind, tuple):
            expect = f"one of {list(kind)}"
        else:
            expect = _EXPECT[kind]
        shown = repr(value)
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        raise ScenarioError(f"scenario key {where}: expected {expect}, got {shown}")


def _check_entry(key: str, i: int, entry: dict, schema: dict) -> None:
    """One table of an array of tables, e.g. ``[[objects]]`` number i (from 0)."""
    where = f"{key}[{i}]"
    for name, value in entry.items():
        if name not in schema:
            raise ScenarioError(f"unknown scenario key {where}.{name!r}; known: {sorted(schema)}")
        _check_value("", f"{where}.{name}", value, schema[name])
    if "type" not in entry:
        raise ScenarioError(f"scenario key {where}.type: required, one of {list(schema['type'])}")
    if key == "objects":
        need, size = OBJECT_SIZES[entry["type"]], entry.get("size")
        count = None if size is None else 1 if _number(size) else len(size)
        if need and count != need:
            raise ScenarioError(f"scenario key {where}.size: a {entry['type']} needs "
                                f"{'its 3 edge lengths' if need == 3 else 'its radius'} (m), got {size!r}")
        if not need and size is not None:
            raise ScenarioError(f"scenario key {where}.size: a plane has no size, got {size!r}")


def validate(raw: dict) -> dict:
    """Check every key and value of a scenario; raise ScenarioError naming the key and
    what was expected. Returns ``raw`` unchanged."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"a scenario is a TOML table (a dict), got {type(raw).__name__}")
    for key, value in raw.items():
        if key not in SCHEMA[""]:
            raise ScenarioError(f"unknown scenario key {key!r}; known: {sorted(SCHEMA[''])}")
        _check_value("", key, value, SCHEMA[""][key])
    for table in SCHEMA:
        if not table:
            continue
        for key, value in raw.get(table, {}).items():
            if key not in SCHEMA[table]:
                raise ScenarioError(f"unknown scenario key [{table}] {key!r}; known: {sorted(SCHEMA[table])}")
            _check_value(table, key, value, SCHEMA[table][key])
    for key, schema in TABLE_ARRAYS.items():
        for i, entry in enumerate(raw.get(key, [])):
            _check_entry(key, i, entry, schema)
    if raw.get("plant", "pinocchio") != "mujoco":
        for key in ("objects", "mujoco"):
            if key in raw:
                raise ScenarioError(f"scenario key {key}: needs plant = \"mujoco\" (the plant is "
                                    f"{raw.get('plant', 'pinocchio')!r})")
    check_operator_keys(raw)
    # lengths fixed by the task dimension m
    m = TASKS[raw.get("task", "position")]
    for table, key in (("gains", "B_T"), ("gains", "C_T"), ("gains", "beta3"), ("gains", "beta4"),
                       ("initial", "xi_d0")):
        value = raw.get(table, {}).get(key)
        if isinstance(value, list) and len(value) != 2 * m:
            raise ScenarioError(f"scenario key [{table}] {key}: expected {2 * m} values (2 m, "
                                f"task {raw.get('task', 'position')!r}), got {len(value)}")
    dt, duration = raw.get("dt", DEFAULT_DT), raw.get("duration", DEFAULT_DURATION)
    if duration < dt:
        raise ScenarioError(f"scenario key duration: expected at least one step dt = {dt:g} s, got {duration:g} s")
    return raw


def parse_setting(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``redteleop run --set`` (and of sweeps): KEY a dotted scenario path
    (``gains.Ks``, ``operator.stiffness``, ``dt``), VALUE a TOML value (``80``, ``[1, 2]``,
    ``true``, ``"pose"``); a bare word is taken as a string (``task=pose``)."""
    key, sep, value = str(text).partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"--set {text!r}: expected KEY=VALUE, e.g. gains.Ks=80")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return key, parsed


def apply_settings(scenario: dict, settings) -> dict:
    """A copy of ``scenario`` with ``settings`` (a mapping or pairs of dotted key -> value)
    applied and the result validated: an unknown key or a wrong value is a ScenarioError
    naming the dotted key."""
    sc = copy.deepcopy(scenario)
    items = settings.items() if isinstance(settings, dict) else settings
    for key, value in items:
        parts = str(key).split(".")
        if len(parts) > 2 or not all(parts):
            raise ScenarioError(f"setting {key!r}: expected KEY or TABLE.KEY (e.g. dt, gains.Ks)")
        table, name = ("", parts[0]) if len(parts) == 1 else tuple(parts)
        if table in TABLE_ARRAYS:
            raise ScenarioError(f"setting {key!r}: {table} is an array of tables; set it whole, e.g. "
                                f"{table}=[{{type = \"box\", offset = [0, 0, -0.1], size = [0.3, 0.3, 0.1]}}]")
        if table not in SCHEMA or table == "" and name in SCHEMA and SCHEMA[""].get(name) is dict:
            raise ScenarioError(f"setting {key!r}: unknown scenario table {parts[0]!r}; "
                                f"known: {sorted(t for t in SCHEMA if t)}")
        if name not in SCHEMA[table]:
            known = sorted(SCHEMA[table]) if table else sorted(k for k, v in SCHEMA[""].items() if v is not dict)
            raise ScenarioError(f"setting {key!r}: unknown key {name!r}"
                                f"{' in [' + table + ']' if table else ''}; known: {known}")
        if table:
            sub = sc.setdefault(table, {})
            if not isinstance(sub, dict):
                raise ScenarioError(f"setting {key!r}: [{table}] is not a table in this scenario")
            sub[name] = value
        else:
            sc[name] = value
    try:
        return validate(sc)
    except ScenarioError as err:
        raise ScenarioError(f"setting: {err}") from None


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
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{path}: not valid TOML: {err}") from err
    except (UnicodeDecodeError, OSError) as err:
        raise ScenarioError(f"{path}: cannot read the scenario file: {err}") from err
    raw.setdefault("name", path.stem)
    try:
        return validate(raw)
    except ScenarioError as err:
        raise ScenarioError(f"{path}: {err}") from None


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
    plant = _mujoco_plant(sc, tele, operator, environment, scene) if sc.get("plant") == "mujoco" else None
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


def _mujoco_plant(sc: dict, tele: Teleoperator, operator, environment, scene: dict):
    """The scenario's MujocoPlant, its ``[[objects]]`` placed from the slave's home tool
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
