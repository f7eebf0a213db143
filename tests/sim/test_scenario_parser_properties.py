"""Property tests (hypothesis) of the scenario parser: random valid files load to what they
say; random files with one key made bad are refused by a ScenarioError naming that key;
``validate`` on arbitrary dicts raises nothing but a ScenarioError."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from redteleop import ScenarioError
from redteleop.model import TASKS
from redteleop.sim import scenario as scn

from tests.sim._fixtures import SETTINGS


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)  # repr: inf, -inf, 1e-06 are TOML
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value + '"'  # the alphabet below needs no escapes
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):  # an inline table: [[objects]] entries, per-robot offsets
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def to_toml(scenario: dict) -> str:
    top = [f"{k} = {_toml_value(v)}" for k, v in scenario.items() if not isinstance(v, dict)]
    tables = [f"[{k}]\n" + "\n".join(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
              for k, v in scenario.items() if isinstance(v, dict)]
    return "\n".join(top) + "\n\n" + "\n\n".join(tables) + "\n"


TEXT = st.text(alphabet="abcdefghijklmnopqrstuvwxyz-_ 0123456789", max_size=12)
FINITE = st.floats(-1e3, 1e3, allow_nan=False)
POS = st.one_of(st.floats(1e-6, 1e3), st.integers(1, 1000))

SOLIMP = st.tuples(st.floats(0.01, 0.99), st.floats(0.01, 0.99), st.floats(1e-4, 0.1), st.floats(0.01, 0.99),
                   st.floats(1.0, 6.0)).flatmap(lambda v: st.integers(3, 5).map(lambda n: list(v[:n])))


@st.composite
def objects(draw, m: int):
    """One [[objects]] entry the schema accepts: the size its type needs, optional keys."""
    kind = draw(st.sampled_from(scn.TABLE_ARRAYS["objects"]["type"]))
    entry = {"type": kind}
    need = scn.OBJECT_SIZES[kind]
    if need == 3:
        entry["size"] = draw(st.lists(st.floats(1e-3, 1.0), min_size=3, max_size=3))
    elif need == 1:
        entry["size"] = draw(st.one_of(POS, st.lists(st.floats(1e-3, 1.0), min_size=1, max_size=1)))
    for key, kind_ in scn.TABLE_ARRAYS["objects"].items():
        if key not in ("type", "size") and draw(st.booleans()):
            entry[key] = draw(valid_value(kind_, m))
    return entry


def valid_value(kind, m: int):
    """Values the schema accepts, per kind (m: the task dimension for 2m-vectors)."""
    if kind is str:
        return TEXT
    if kind is int:
        return st.integers(-2 ** 40, 2 ** 40)
    if isinstance(kind, tuple):
        return st.sampled_from(kind)
    return {
        "pos": POS,
        "nonneg": st.one_of(st.just(0), st.floats(0.0, 1e3)),
        "num": FINITE,
        "vec3": st.lists(FINITE, min_size=3, max_size=3),
        "dir3": st.lists(FINITE, min_size=3, max_size=3).filter(lambda x: any(e != 0 for e in x)),
        "vector": st.lists(FINITE, min_size=2 * m, max_size=2 * m),  # xi_d0: 2m values
        "vec_or_current": st.one_of(st.just("current"), st.lists(FINITE, min_size=2 * m, max_size=2 * m)),
        "vec_or_num": st.one_of(FINITE, st.lists(FINITE, max_size=8)),
        "offset": st.one_of(FINITE, st.lists(FINITE, max_size=8),
                            st.dictionaries(st.sampled_from(["panda", "ur5", "default"]),
                                            st.one_of(FINITE, st.lists(FINITE, max_size=8)), min_size=1)),
        "pairs": st.lists(st.tuples(st.integers(0, 6), st.floats(-0.99, 0.99)).map(list), max_size=3),
        "bool": st.booleans(),
        "pos_or_vec": st.one_of(POS, st.lists(st.floats(1e-3, 1e3), min_size=2 * m, max_size=2 * m)),
        "pos_pair": st.lists(st.floats(1e-3, 1e3), min_size=2, max_size=2),
        "intervals": st.lists(st.tuples(st.floats(0.0, 10.0), st.floats(1e-3, 5.0)).map(lambda p: [p[0], p[0] + p[1]]),
                              max_size=3),
        "force_limit": st.one_of(st.sampled_from(["effort", "none"]), POS),
        "solimp": SOLIMP,
        "tables": st.lists(objects(m), max_size=3),
        "nonneg_or_pair": st.one_of(st.floats(0.0, 1.0), st.lists(st.floats(0.0, 1.0), min_size=2, max_size=2)),
        "fraction": st.one_of(st.just(0), st.floats(0.0, 0.99)),
    }[kind]


BAD = st.sampled_from  # shorthand

INVALID = {
    str: BAD([3, 1.5, True, [1.0]]),
    int: BAD([1.5, "1", True, [1]]),
    dict: BAD([3, "table", [1.0]]),
    "pos": BAD([0, -1, -1e-9, 0.0, math.nan, math.inf, "1", True, [1.0]]),
    "nonneg": BAD([-1, -1e-9, math.nan, -math.inf, "0", False, [0.0]]),
    "num": BAD([math.nan, math.inf, "1", True, [1.0]]),
    "vec3": BAD([[1.0, 2.0], [1.0, 2.0, 3.0, 4.0], [1.0, "a", 2.0], [1.0, math.nan, 0.0], 1.0, "x", [True, 0.0, 0.0]]),
    "dir3": BAD([[0.0, 0.0, 0.0], [0, 0, 0], [1.0, 2.0], "x"]),
    "vector": BAD([1.0, "x", [1.0, "a"], [math.inf], [0.0]]),  # [0.0]: the wrong length for 2m
    "vec_or_current": BAD([1.0, "x", "Current", [1.0, "a"], [math.inf], [0.0]]),
    "vec_or_num": BAD(["x", [1.0, "a"], math.nan, [math.inf], True]),
    "offset": BAD(["x", [1.0, "a"], math.nan, [math.inf], True, {}, {"panda": "x"}, {"ur5": [1.0, math.nan]}]),
    "pairs": BAD([[[1, 1.0]], [[1, -1.0]], [[1.5, 0.1]], [[True, 0.1]], [1, 2], "x", [[1]], [[1, math.nan]]]),
    "bool": BAD([1, 0, "true", 1.0]),
    "pos_or_vec": BAD([0, -1.0, math.nan, "x", [], [1.0, -1.0, 1.0, 1.0, 1.0, 1.0], [1.0, 2.0]]),
    "pos_pair": BAD([1.0, [1.0], [1.0, 0.0], [1.0, 2.0, 3.0], ["a", 1.0]]),
    "intervals": BAD([1.0, [1.0, 2.0], [[2.0, 1.0]], [[-1.0, 1.0]], [[1.0, 1.0]], [[0.0, math.nan]], "x"]),
    "force_limit": BAD([0, -1.0, math.nan, "Effort", True, [1.0]]),
    "solimp": BAD([[0.9, 0.95], [0.9, 0.95, 0.0], [1.0, 0.95, 0.001], [0.9, 0.95, 0.001, 0.5, 0.5],
                   [0.9, 0.95, 0.001, 0.5, 2.0, 1.0], 0.9, "x"]),
    "tables": BAD([1.0, "x", [1.0], [[1.0]], {"type": "box"}]),
    "nonneg_or_pair": BAD([-1e-3, math.nan, "0.1", True, [0.1], [0.1, -0.1], [0.1, 0.1, 0.1]]),
    "fraction": BAD([-0.1, 1, 1.0, 2.0, math.nan, "0.1", True]),
}


def invalid_value(kind):
    if isinstance(kind, tuple):
        return st.one_of(TEXT.filter(lambda s: s not in kind), BAD([1, 1.0, True]))
    return INVALID[kind]


@st.composite
def valid_scenarios(draw) -> dict:
    task = draw(st.sampled_from(sorted(TASKS)))
    m = TASKS[task]
    sc: dict = {"task": task}
    for key, kind in scn.SCHEMA[""].items():
        if key == "task" or kind is dict or not draw(st.booleans()):
            continue
        sc[key] = draw(valid_value(kind, m))
    dt, duration = sc.get("dt", scn.DEFAULT_DT), sc.get("duration", scn.DEFAULT_DURATION)
    if duration < dt:  # the one rule across keys: at least one step
        sc["duration"], sc["dt"] = dt, duration
    for table, schema in scn.SCHEMA.items():
        if not table or not draw(st.booleans()):
            continue
        keys = draw(st.lists(st.sampled_from(sorted(schema)), unique=True, max_size=len(schema)))
        sc[table] = {k: draw(valid_value(schema[k], m)) for k in keys}
    if "objects" in sc or "mujoco" in sc:  # the one rule across tables: they need the MuJoCo plant
        sc["plant"] = "mujoco"
    op = sc.get("operator")
    if op is not None:  # the recorded operator's keys go with its type, and it needs its file
        if op.get("type") == "recorded":
            op.setdefault("file", "session.npz")
            sc.get("clutch", {}).pop("declutched", None)   # it brings its own clutch presses
        else:
            for key in ("file", "rotational_stiffness", "rotational_damping"):
                op.pop(key, None)
    return sc


@settings(SETTINGS, max_examples=60)
@given(valid_scenarios())
def test_valid_scenario_files_load(sc):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "random.toml"
        path.write_text(to_toml(sc))
        loaded = scn.load_scenario(path)
    assert loaded == {"name": "random", **sc}


@st.composite
def invalid_scenarios(draw):
    """A valid scenario with one key made bad: (scenario, the key's text in the message)."""
    sc = draw(valid_scenarios())
    table = draw(st.sampled_from(list(scn.SCHEMA)))
    how = draw(st.sampled_from(["unknown key", "bad value", "bad object"]))
    if how == "bad object":  # one key of one [[objects]] entry made bad
        entries = list(sc.get("objects", [])) or [draw(objects(TASKS[sc["task"]]))]
        i = draw(st.integers(0, len(entries) - 1))
        key = draw(st.sampled_from(sorted(scn.TABLE_ARRAYS["objects"])))
        entries[i] = {**entries[i], key: draw(invalid_value(scn.TABLE_ARRAYS["objects"][key]))}
        sc["objects"], sc["plant"] = entries, "mujoco"
        return sc, f"scenario key objects[{i}].{key}"
    if how == "unknown key":
        # misspellings; "gain" is one only outside [assist], where it is a key
        key = draw(st.sampled_from(["colour", "Dt", "gain", "stifness", "x"]).filter(lambda k: k not in scn.SCHEMA[table]))
        value = draw(FINITE)
        where = f"'{key}'"
    else:
        key = draw(st.sampled_from(sorted(scn.SCHEMA[table])))
        value = draw(invalid_value(scn.SCHEMA[table][key]))
        where = f"[{table}] {key}" if table else f"scenario key {key}"
    if table:
        target = sc.get(table)
        target = dict(target) if isinstance(target, dict) else {}
        target[key] = value
        sc[table] = target
        if how == "unknown key":
            where = f"[{table}] {where}"
    else:
        sc[key] = value
    return sc, where


@settings(SETTINGS, max_examples=120)
@given(invalid_scenarios())
def test_invalid_scenario_files_name_the_key(case):
    sc, where = case
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "random.toml"
        path.write_text(to_toml(sc))
        with pytest.raises(ScenarioError) as err:  # never another exception type
            scn.load_scenario(path)
    assert where in str(err.value), (where, str(err.value))


@settings(SETTINGS, max_examples=60)
@given(st.dictionaries(st.one_of(TEXT, st.sampled_from(sorted(scn.SCHEMA[""]))),
                       st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), TEXT,
                                 st.lists(st.floats(), max_size=4),
                                 st.dictionaries(TEXT, st.floats(), max_size=3)),
                       max_size=6))
def test_validate_raises_only_scenario_errors(raw):
    """Arbitrary dicts (values TOML cannot even hold, such as None) are accepted or refused
    with a ScenarioError, never a crash."""
    try:
        assert scn.validate(raw) is raw
    except ScenarioError:
        pass
