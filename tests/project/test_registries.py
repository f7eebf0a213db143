"""The extension points as registries (``redteleop.registry``): the delay compensations,
the input devices and the plants a scenario names are each one registry; an unknown name is
one error listing the known ones (one line and exit 2 on the command line), and a new entry
is its registration alone."""

from __future__ import annotations

import sys
import types

import pytest

from redteleop import cli
from redteleop.errors import RedteleopError
from redteleop.network import compensation as comp
from redteleop.network.names import COMPENSATIONS, REGISTRY as COMPENSATION_REGISTRY
from redteleop.realtime import devices
from redteleop.registry import Registry
from redteleop.sim import schema


def test_an_unknown_name_lists_the_known_ones():
    reg = Registry("thing", {"a": int, "b": float})
    with pytest.raises(RedteleopError, match=r"^where: unknown thing 'c'; known: a, b$"):
        reg.get("c", "where: ")


def test_a_name_is_registered_once():
    reg = Registry("thing", {"a": int})
    with pytest.raises(RedteleopError, match="thing 'a' is already registered"):
        reg.register("a", float)
    assert reg.get("a") is int


@pytest.mark.parametrize("name", ["", " a", 3])
def test_a_name_must_be_a_plain_string(name):
    with pytest.raises(RedteleopError, match="a name must be a non-empty string"):
        Registry("thing").register(name, int)


def test_a_lazy_entry_is_imported_when_first_asked_for(monkeypatch):
    module = types.ModuleType("redteleop_test_lazy_entry")
    module.Made = type("Made", (), {})
    reg = Registry("thing", {"lazy": "redteleop_test_lazy_entry:Made"})
    monkeypatch.setitem(sys.modules, module.__name__, module)
    assert isinstance(reg.make("lazy"), module.Made)
    with pytest.raises(RedteleopError, match="a lazy entry is 'module:attribute'"):
        reg.register("bad", "no_colon")


def test_the_decorator_registers_what_it_decorates():
    reg = Registry("thing")

    @reg.register("mine")
    class Mine:
        pass

    assert reg.get("mine") is Mine and reg.names() == ("mine",)


@pytest.mark.parametrize("name", COMPENSATIONS)
def test_every_registered_compensation_is_made_under_its_name(name):
    made = comp.make(name)
    assert isinstance(made, comp.DelayCompensation) and made.name == name


def test_an_unknown_compensation_names_the_known_ones():
    with pytest.raises(RedteleopError, match="delay_compensation must be 'auto', one of .*'predictor'.* got 'smith'"):
        comp.make("smith")


def test_a_new_compensation_is_its_registration_alone(monkeypatch):
    """A compensation registered at run time is made by name like the shipped ones."""
    monkeypatch.setattr(COMPENSATION_REGISTRY, "_entries", dict(COMPENSATION_REGISTRY._entries))

    class Damped(comp.DelayCompensation):
        name = "damped"

    COMPENSATION_REGISTRY.register("damped", Damped)
    assert isinstance(comp.make("damped"), Damped)


def test_the_scenario_schema_accepts_the_registered_plants_and_compensations():
    assert schema.PLANTS == schema.PLANT_REGISTRY.names() == ("pinocchio", "mujoco")
    assert schema.SCHEMA["channel"]["compensation"] == ("auto", *COMPENSATION_REGISTRY.names())


def test_an_unknown_input_device_is_one_line_and_exit_2(capsys):
    status = cli.main(["teleop", "free-motion", "--input", "joystick"])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    assert "unknown input device 'joystick'; known: keyboard, widgets, spacemouse, gamepad" in err


def test_the_input_devices_are_made_by_name():
    """Each registered name makes its own class (the gamepad no longer stands in for any name)."""
    from redteleop.realtime import inputs

    classes = {"keyboard": inputs.KeyboardInput, "widgets": inputs.WidgetsInput,
               "spacemouse": inputs.SpaceMouseInput, "gamepad": inputs.GamepadInput}
    assert devices.REGISTRY.names() == tuple(classes)
    for name, cls in classes.items():
        assert devices.REGISTRY.get(name) is cls
    with pytest.raises(RedteleopError, match="unknown input device 'joystick'"):
        devices.make_input("joystick", speed=0.05, angular_speed=0.5)
