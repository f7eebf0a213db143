"""Parameters declared once (``redteleop.params``, ``redteleop.law.params``): every place a
parameter goes is derived from its field, so a new field reaches validation, the scenario
schema and ``--set``, the log's metadata, pickling, the two-site copies and the kernel's
packing without being listed anywhere else."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np
import pytest

import redteleop as rt
from redteleop.errors import GainError, RedteleopError, ScenarioError
from redteleop.law.layouts import GAINS, gains_layout
from redteleop.law.params import PER_ROW, Gains, SafetyLimits, Teleop
from redteleop.params import KINDS, param
from redteleop.sim import scenario as scn


@dataclasses.dataclass(frozen=True)
class MoreGains(Gains):
    """A copy of the declarations with one scalar gain more (what adding a gain is)."""

    K_extra: float = param(2.5, kind="pos", toml="gains.K_extra", slot="gains.K_extra", doc="a new gain")


@pytest.mark.parametrize("cls", [Gains, Teleop, SafetyLimits])
def test_every_parameter_is_declared_with_a_kind_a_doc_and_a_toml_key(cls):
    for name, spec in cls.specs().items():
        assert spec.kind in KINDS and spec.doc and spec.toml.count(".") == 1, name


def test_a_new_field_reaches_validation_schema_dicts_copies_and_the_kernel():
    g = MoreGains(K_extra=4.0)
    # validation: the field's kind, with the class's error and label
    with pytest.raises(GainError, match="gain K_extra must be a positive number, got -1"):
        MoreGains(K_extra=-1.0)
    # the scenario schema, --set and from_toml
    assert MoreGains.schema()["gains"]["K_extra"] == "pos"
    assert MoreGains.from_toml({"gains": {"K_extra": 7.0}}).K_extra == 7.0
    # dicts (the log's metadata) and back
    assert g.to_dict()["K_extra"] == 4.0 and MoreGains.from_dict(g.to_dict()) == g
    # pickling and copies (frozen: equal, independent)
    assert pickle.loads(pickle.dumps(g)) == g and copy.deepcopy(g) == g
    # the kernel's packing: the gains layout derived from the declarations has the slot,
    # and the packed value lands there
    layout = gains_layout(MoreGains)
    assert "K_extra" in layout.names and layout.size(3) == GAINS.size(3) + 1
    vec = layout.pack(3, **{k.split(".", 1)[1]: v for k, v in g.kernel_values(3).items()})
    assert vec[layout.slices(3)["K_extra"]] == 4.0


def test_the_scenario_schema_is_the_declarations():
    for cls in (Gains, Teleop, SafetyLimits):
        for table, keys in cls.schema().items():
            for key, kind in keys.items():
                assert scn.SCHEMA[table][key] == kind, (table, key)
    with pytest.raises(ScenarioError, match=r"\[teleop\] motion_scale"):
        scn.apply_settings(scn.load_scenario("free-motion"), {"teleop.motion_scale": 0.0})


@pytest.mark.parametrize("cls,kwargs,word", [
    (Gains, {"Ks": True}, "gain Ks must be a positive number, got True"),
    (Gains, {"B_T": "8"}, "gain B_T must be a positive number or a list of positive numbers, got '8'"),
    (Gains, {"C_T": [16.0, "x"]}, "gain C_T"),
    (Gains, {"observers": "no"}, "gain observers must be True or False, got 'no'"),
    (Gains, {"k": "ab"}, "gain k must be two positive numbers"),
    (Gains, {"beta3": [1.0, -1.0]}, "gain beta3 must be a positive number or a list"),
    (Teleop, {"reflection": -1.0}, "reflection must be a number >= 0"),
    (Teleop, {"motion_scale": float("nan")}, "motion_scale must be a positive number"),
    (SafetyLimits, {"task_force": -3.0}, "SafetyLimits: task_force"),
    (SafetyLimits, {"torque": [1.0, 0.0]}, "SafetyLimits: torque"),
])
def test_a_bad_value_is_one_error_naming_the_parameter(cls, kwargs, word):
    with pytest.raises(cls.error, match=word.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        cls(**kwargs)


def test_values_are_normalised_and_frozen():
    g = Gains(Ks=np.float32(50), K_N=np.int64(10), observers=np.bool_(False), B_T=[8.0] * 6, k=np.array([1.0, 2.0]))
    assert type(g.Ks) is float and g.observers is False and g.B_T == (8.0,) * 6 and g.k == (1.0, 2.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.Ks = 3.0  # type: ignore[misc]
    assert g.replace(Ks=60.0).Ks == 60.0 and g.Ks == 50.0


def test_per_row_gains_expand_to_their_diagonal_in_the_kernel():
    g = Gains(beta3=7.0, B_T=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    values = g.kernel_values(3)
    assert np.all(values["gains.beta3"] == 7.0) and values["gains.B_T"].tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert set(PER_ROW) <= {k.split(".")[1] for k in values}
    with pytest.raises(GainError, match="C_T: expected a scalar or 12 diagonal entries"):
        Gains(C_T=[1.0] * 6).check(1e-3, 6)


def test_teleop_block_reaches_the_controller_and_its_copies():
    tele = rt.Teleoperator("panda", "panda")
    c = rt.RedundantTeleopController(tele, 1e-3, teleop=Teleop(reflection=0.4, motion_scale=0.5, clutch_ramp=0.3),
                                     limits=None, backend="numpy")
    for other in (c.copy(), copy.deepcopy(c), pickle.loads(pickle.dumps(c))):
        assert other.teleop == c.teleop and other.limits is None and other.gains == c.gains
    with pytest.raises(RedteleopError, match="not both"):
        rt.RedundantTeleopController(tele, 1e-3, teleop=Teleop(), reflection=1.0, backend="numpy")


def test_param_refuses_an_unknown_kind():
    with pytest.raises(ValueError, match="unknown kind"):
        param(1.0, kind="positive", doc="x")


def test_variant_routes_each_change_to_the_declaration_that_owns_it():
    tele = rt.Teleoperator("panda", "panda")
    base = rt.RedundantTeleopController(tele, 1e-3, Gains(Ks=40.0), motion_scale=0.5, backend="numpy")
    v = base.variant(reflection=1.0, observers=False, limits=None)
    assert v.gains == base.gains.replace(observers=False) and v.gains.Ks == 40.0
    assert v.teleop == base.teleop.replace(reflection=1.0) and v.motion_scale == 0.5 and v.limits is None
    assert base.reflection == 0.0 and base.gains.observers is True  # the original is unchanged
    with pytest.raises(RedteleopError, match=r"variant: unknown parameter\(s\) \['Kss'\]"):
        base.variant(Kss=1.0)


def test_a_compiled_choice_picks_the_kernel_and_has_no_slot():
    """``Gains.observer`` is a choice the model compiles in, not a number the kernel reads:
    declared so (kind "choice", ``compiled``, no slot), absent from the gains vector, in
    the schema as its names; two models that differ only in it pack the same constants and
    step differently."""
    spec = Gains.specs()["observer"]
    assert spec.kind == "choice" and spec.compiled and not spec.slot
    assert "observer" not in GAINS.names and Gains.schema()["gains"]["observer"] == ("paper", "implicit")
    with pytest.raises(ValueError, match="choice"):
        param("a", kind="choice", doc="no names")
    with pytest.raises(ValueError, match="no kernel slot"):
        param("a", kind="choice", choices=("a", "b"), compiled=True, slot="gains.a", doc="x")
    tele = rt.Teleoperator("panda", "panda")
    ctrls = [rt.RedundantTeleopController(tele, 1e-3, Gains(observer=o), backend="numpy") for o in ("paper", "implicit")]
    assert np.array_equal(ctrls[0].model.consts, ctrls[1].model.consts)
    assert ctrls[0].model.observer != ctrls[1].model.observer
    q, v = tele.q_home + 0.03, np.full(tele.nv, 0.1)
    taus = []
    for c in ctrls:
        c.reset(q, np.zeros(tele.nv))
        c.step(0.0, q, np.zeros(tele.nv))
        taus.append(c.step(1e-3, q, v).copy())  # the second step: the observers' states differ
    assert np.max(np.abs(taus[0] - taus[1])) > 1e-9
