"""Every bad scenario input (a file, a table, a key, a value, the build's overrides, a
robot whose URDF does not load) is a RedteleopError subclass whose one-line message names
the key or the value and what was expected."""

from __future__ import annotations

import pytest

from redteleop import FrameError, GainError, Gains, RedteleopError, RobotConfigError, ScenarioError
from redteleop.sim import scenario as scn

from tests.model._fixtures import PANDA_TOML
from tests.sim._fixtures import assert_names, load_and_build

SCENARIO_CASES = {
    "unknown top-level key": ('colour = "red"', ScenarioError, ["'colour'", "known:", "duration"]),
    "dt not a number": ('dt = "fast"', ScenarioError, ["dt", "a positive number", "'fast'"]),
    "dt negative": ("dt = -0.001", ScenarioError, ["dt", "a positive number", "-0.001"]),
    "dt zero": ("dt = 0.0", ScenarioError, ["dt", "a positive number", "0.0"]),
    "dt nan": ("dt = nan", ScenarioError, ["dt", "a positive number", "nan"]),
    "duration inf": ("duration = inf", ScenarioError, ["duration", "a positive number", "inf"]),
    "duration a bool": ("duration = true", ScenarioError, ["duration", "a positive number", "True"]),
    "duration below one step": ("dt = 0.01\nduration = 0.001", ScenarioError, ["duration", "at least one step", "0.01"]),
    "seed a float": ("seed = 1.5", ScenarioError, ["seed", "an integer", "1.5"]),
    "task unknown": ('task = "orientation"', ScenarioError, ["task", "'position'", "'pose'", "'orientation'"]),
    "master not a string": ("master = 3", ScenarioError, ["master", "a string", "3"]),
    "operator not a table": ("operator = 3", ScenarioError, ["operator", "a table"]),
    "[operator] unknown key": ("[operator]\nstiff = 1.0", ScenarioError, ["[operator]", "'stiff'", "stiffness"]),
    "[operator] type unknown": ('[operator]\ntype = "robot"', ScenarioError, ["[operator] type", "'spring'", "'robot'"]),
    "[operator] amplitude 2 values": ("[operator]\namplitude = [0.1, 0.2]", ScenarioError,
                                      ["[operator] amplitude", "a list of 3 numbers", "[0.1, 0.2]"]),
    "[operator] stiffness negative": ("[operator]\nstiffness = -5.0", ScenarioError,
                                      ["[operator] stiffness", "a positive number", "-5.0"]),
    "[operator] damping negative": ("[operator]\ndamping = -1.0", ScenarioError, ["[operator] damping", ">= 0"]),
    "[environment] zero normal": ('[environment]\ntype = "wall"\nnormal = [0, 0, 0]', ScenarioError,
                                  ["[environment] normal", "not all zero"]),
    "[environment] unknown key": ("[environment]\nfriction = 0.3", ScenarioError, ["[environment]", "'friction'"]),
    "[subtask] unknown type": ('[subtask]\ntype = "dance"', ScenarioError, ["[subtask] type", "'joint-limits'", "'dance'"]),
    "[subtask] obstacle without frame": ('[subtask]\ntype = "obstacle"', ScenarioError,
                                         ["[subtask] frame", "required", "obstacle"]),
    "[subtask] unknown frame": ('[subtask]\ntype = "obstacle"\nframe = "nosuchframe"', FrameError,
                                ["[subtask] frame", "'nosuchframe'"]),
    "[assist] radius zero": ('[assist]\ntype = "circle"\nradius = 0', ScenarioError, ["[assist] radius", "a positive number"]),
    "[assist] zero normal": ('[assist]\ntype = "circle"\nnormal = [0.0, 0.0, 0.0]', ScenarioError,
                             ["[assist] normal", "not all zero"]),
    "[limits] delta negative": ("[limits]\ndelta = -1.0", ScenarioError, ["[limits] delta", ">= 0", "-1.0"]),
    "[limits] velocity_factor zero": ("[limits]\nvelocity_factor = 0", ScenarioError,
                                      ["[limits] velocity_factor", "a positive number"]),
    "[limits] unknown key": ("[limits]\naccel_factor = 2.0", ScenarioError, ["[limits]", "'accel_factor'"]),
    "[initial] offset a string": ('[initial]\nmaster_offset = "a"', ScenarioError,
                                  ["[initial] master_offset", "a number or a list of numbers"]),
    "[initial] offset wrong length": ("[initial]\nmaster_offset = [0.1, 0.2]", ScenarioError,
                                      ["[initial] master_offset", "n = 7", "2 values"]),
    "[initial] near-limit fraction": ("[initial]\nslave_near_limit = [[1, 1.5]]", ScenarioError,
                                      ["[initial] slave_near_limit", "-1 < fraction < 1", "1.5"]),
    "[initial] near-limit joint index": ("[initial]\nslave_near_limit = [[9, 0.1]]", ScenarioError,
                                         ["[initial] slave_near_limit", "joint index 9", "-7..6"]),
    "[initial] start outside joint limits": ("[initial]\nmaster_offset = [3.0, 0, 0, 0, 0, 0, 0]", ScenarioError,
                                             ["[initial] master_offset", "joint 0", "3.0000",
                                              "outside its joint limits", "-2.8973, 2.8973"]),
    "[initial] xi_d0 wrong length": ("[initial]\nxi_d0 = [0.0]", ScenarioError, ["[initial] xi_d0", "6 values", "got 1"]),
    "[gains] unknown gain": ("[gains]\nKz = 1.0", ScenarioError, ["[gains]", "'Kz'", "Ks"]),
    "[gains] Ks a string": ('[gains]\nKs = "high"', ScenarioError, ["[gains] Ks", "a positive number", "'high'"]),
    "[gains] Ks negative": ("[gains]\nKs = -1.0", ScenarioError, ["[gains] Ks", "a positive number", "-1.0"]),
    "[gains] beta3 zero": ("[gains]\nbeta3 = 0.0", ScenarioError, ["[gains] beta3", "a positive number"]),
    "[gains] K_g negative": ("[gains]\nK_g = -0.5", ScenarioError, ["[gains] K_g", ">= 0", "-0.5"]),
    "[gains] k a scalar": ("[gains]\nk = 1.0", ScenarioError, ["[gains] k", "2 positive numbers", "1.0"]),
    "[gains] observers an int": ("[gains]\nobservers = 1", ScenarioError, ["[gains] observers", "true or false"]),
    "[gains] B_T wrong length": ("[gains]\nB_T = [1.0, 2.0]", ScenarioError, ["[gains] B_T", "6 values", "got 2"]),
    "[gains] C_T a negative entry": ("[gains]\nC_T = [1.0, 1.0, -1.0, 1.0, 1.0, 1.0]", ScenarioError,
                                     ["[gains] C_T", "positive"]),
    "Ks too high for dt": ("[gains]\nKs = 3000.0", GainError, ["Ks", "(Ks + 1) * dt", ">= 2", "1999"]),
    "K_T too high for dt": ("dt = 0.01\n[gains]\nK_T = 250.0", GainError, ["K_T", ">= 2", "199"]),
    "K_N too high for dt": ("dt = 0.01\n[gains]\nK_N = 250.0", GainError, ["K_N", ">= 2", "200"]),
    "default gains at a large dt": ("dt = 0.1", GainError, ["Ks", "dt = 0.1", ">= 2"]),
    "target system unstable": ("[gains]\nB_T = 0.01\nC_T = 1e6", GainError,
                               ["target system", "B_T = 0.01", "C_T = 1e+06", ">= 1"]),
    "master robot unknown": ('master = "nosuch"', RobotConfigError, ["scenario key master", "'nosuch'", "panda"]),
    "slave robot file missing": ('slave = "nosuch.toml"', RobotConfigError, ["scenario key slave", "nosuch.toml", "not found"]),
    "not TOML": ("this is = = not toml", ScenarioError, ["case.toml", "not valid TOML"]),
}


@pytest.mark.parametrize("case", list(SCENARIO_CASES))
def test_bad_scenario_file(tmp_path, case):
    text, error, parts = SCENARIO_CASES[case]
    with pytest.raises(error) as err:
        load_and_build(tmp_path, text)
    assert isinstance(err.value, RedteleopError)
    assert_names(err.value, *parts)


def test_schema_covers_every_gain():
    """A gain added to Gains must be added to the scenario schema (else files cannot set it)."""
    from dataclasses import fields

    assert set(scn.SCHEMA["gains"]) == {f.name for f in fields(Gains)}


@pytest.mark.parametrize("table", [t for t in scn.SCHEMA if t])
def test_unknown_key_in_every_table(table):
    with pytest.raises(ScenarioError) as err:
        scn.validate({table: {"nosuchkey": 1.0}})
    assert_names(err.value, f"[{table}]", "'nosuchkey'", "known:")


def test_unknown_scenario_name():
    with pytest.raises(ScenarioError) as err:
        scn.load_scenario("nosuch")
    assert_names(err.value, "'nosuch'", "free-motion", ".toml")


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ScenarioError) as err:
        scn.load_scenario(tmp_path / "gone.toml")
    assert_names(err.value, "gone.toml", "not found")


def test_scenario_file_not_utf8(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"\xff\xfe\x00 dt = 1")
    with pytest.raises(ScenarioError) as err:
        scn.load_scenario(path)
    assert_names(err.value, "binary.toml", "cannot read")


@pytest.mark.parametrize("value", [10 ** 400, -(10 ** 400)], ids=["huge", "huge negative"])
def test_integer_beyond_float_range(value):
    with pytest.raises(ScenarioError) as err:
        scn.validate({"dt": value})
    assert_names(err.value, "dt", "a positive number")
    assert len(str(err.value)) < 200  # the value is shortened, not printed in full


def test_scenario_not_a_table():
    with pytest.raises(ScenarioError) as err:
        scn.validate([("dt", 0.001)])
    assert_names(err.value, "TOML table", "list")


@pytest.mark.parametrize("key, value, parts", [
    ("dt", 0.0, ["dt", "a positive number", "0.0"]),
    ("dt", -1e-3, ["dt", "-0.001"]),
    ("duration", -1.0, ["duration", "-1.0"]),
    ("master", "nosuch", ["scenario key master", "'nosuch'"]),
    ("task", "orientation", ["task", "'orientation'"]),
])
def test_bad_build_override(key, value, parts):
    """Overrides (the command line's --dt, --duration, --master, --task) are validated too."""
    with pytest.raises(RedteleopError) as err:
        scn.build(scn.load_scenario("free-motion"), **{key: value})
    assert_names(err.value, *parts)


def test_bad_gains_override():
    with pytest.raises(ScenarioError) as err:
        scn.build(scn.load_scenario("free-motion"), gains={"sign_epsilon": -1.0})
    assert_names(err.value, "[gains] sign_epsilon", ">= 0", "-1.0")


def test_scenario_robot_with_broken_urdf(tmp_path):
    """A scenario whose master is a robot TOML pointing at a URDF that does not parse."""
    (tmp_path / "broken.urdf").write_text('<?xml version="1.0"?>\n<robot name="r"><link name="a"><oops/>\n')
    robot = tmp_path / "broken.toml"
    robot.write_text(PANDA_TOML.replace('example_robot_data = "panda"', 'path = "broken.urdf"'))
    with pytest.raises(RobotConfigError) as err:
        load_and_build(tmp_path, f'master = "{robot}"')
    assert_names(err.value, "broken.urdf", "does not load")
