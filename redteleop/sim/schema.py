"""The scenario schema and its validation, without building anything: what ``redteleop
run``, ``list`` and every input error need, light to import (no Pinocchio, numba, SciPy;
:mod:`redteleop.sim.scenario` builds a validated scenario into live objects).
"""

from __future__ import annotations

import copy
import difflib
import math
import tomllib
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from ..law.params import Gains, SafetyLimits, Teleop
from ..network.names import COMPENSATIONS
from ..plants.objects import OBJECT_SIZES, solimp_ok
from ..tasks import TASKS
from ..registry import Registry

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
#: The plants a scenario names (``plant = NAME``): each a builder (scenario, tele, operator,
#: environment, scene) -> the plant, or None for simulate's own (imported when first built;
#: a new plant is its own module and one line here).
PLANT_REGISTRY: Registry = Registry("plant", {"pinocchio": "redteleop.sim.scenario:pinocchio_plant",
                                              "mujoco": "redteleop.sim.scenario:mujoco_plant"})
PLANTS = PLANT_REGISTRY.names()
SCHEMA: dict[str, dict[str, Any]] = {
    "": {"name": str, "description": str, "master": str, "slave": str, "task": tuple(TASKS),
         "duration": "pos", "dt": "pos", "seed": int, "plant": PLANTS, "objects": "tables",
         "initial": dict, "operator": dict, "environment": dict, "subtask": dict,
         "assist": dict, "gains": dict, "limits": dict, "teleop": dict, "clutch": dict, "safety": dict,
         "mujoco": dict, "channel": dict},
    "initial": {"master_offset": "offset", "slave_offset": "offset", "master_offset_scale": "num",
                "master_near_limit": "pairs", "slave_near_limit": "pairs", "xi_d0": "vec_or_current"},
    "operator": {"type": ("spring", "none", "recorded"), "stiffness": "pos", "damping": "nonneg",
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
    # the network between the sites (redteleop.Channel); passivity: the TDPA controller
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


def _close(word: str, known: list[str]) -> list[str]:
    """The known name closest to a misspelt one (case-insensitive), for "did you mean"."""
    lower = {k.lower(): k for k in known}
    return [lower[k] for k in difflib.get_close_matches(word.lower(), list(lower), n=1)]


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


#: The keys of ``[operator]`` a recorded operator alone may have (redteleop.sim.session).
RECORDED_KEYS = ("file", "rotational_stiffness", "rotational_damping")


def check_operator_keys(raw: dict) -> None:
    """The scenario rules of a recorded operator across keys: its own keys only with its
    type, its file required, and no clutch schedule beside it (it brings its own presses).
    The spring's keys may stay in a scenario whose operator became "recorded" (unused)."""
    op = raw.get("operator", {})
    kind = op.get("type", "spring")
    for key in RECORDED_KEYS:
        if key in op and kind != "recorded":
            raise ScenarioError(f"scenario key [operator] {key}: only for type = \"recorded\" (the type is {kind!r})")
    if kind == "recorded":
        if "file" not in op:
            raise ScenarioError("scenario key [operator] file: required for type = \"recorded\" (a session "
                                "recorded by redteleop teleop --record)")
        if raw.get("clutch", {}).get("declutched"):
            raise ScenarioError("scenario key [clutch] declutched: a recorded operator brings its own clutch "
                                "presses; remove the schedule")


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
            close = _close(name, known)
            raise ScenarioError(f"setting {key!r}: unknown key {name!r}"
                                f"{' in [' + table + ']' if table else ''}; "
                                f"{'did you mean ' + repr(close[0]) + '? ' if close else ''}known: {known}")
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
            names = available_scenarios()
            close = _close(text, names)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ScenarioError(f"unknown scenario {text!r}: {hint}expected one of {names} or a .toml file")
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
