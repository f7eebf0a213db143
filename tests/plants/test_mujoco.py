"""The MuJoCo plant (optional extra ``mujoco``): the same dynamics as the built-in plant
without contact, contact forces that obey statics, and scenario declarations of objects
that are refused with one clear error."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

import redteleop as rt
from redteleop import ScenarioError
from redteleop.sim import scenario as scn

pytest.importorskip("mujoco")
from redteleop.plants import Plant  # noqa: E402
from redteleop.plants.mujoco import ContactObject, MujocoPlant, tool_point_force  # noqa: E402
from tests.plants._fixtures import ToolPush

TELE = rt.Teleoperator("panda", "panda")


def test_equals_builtin_plant_without_contact():
    """Without contact MuJoCo integrates the same equations as the built-in plant (same
    inertias and armature, no damping, semi-implicit Euler at dt): the paper's controller
    under the same operator gives the same q and v to 1e-9 over 2 s, while the arms move
    by more than 0.1 rad (so the comparison is not trivially met). With the smooth sign
    (sign_epsilon = 1e-3): the exact sgn of the RISE observers starts at sgn(0) and flips
    on the two plants' round-off (1e-16) at the first steps, which grows to ~1e-6 rad,
    whether it does depends on the last bit of the controller's arithmetic (see the next
    test); that is the exact sign's sensitivity, not a difference of the plants."""
    sc = scn.load_scenario("free-motion")
    runs = []
    for plant in ("pinocchio", "mujoco"):
        setup = scn.build({**sc, "plant": plant, "gains": {**(sc.get("gains") or {}), "sign_epsilon": 1e-3,
                                                                          "observer": "paper"}},
                          duration=2.0)
        assert (setup.plant is None) == (plant == "pinocchio")
        runs.append(scn.run(setup, progress=False))
    ref, mj = runs
    assert np.abs(ref["q"] - ref["q"][0]).max() > 0.1
    assert np.abs(mj["q"] - ref["q"]).max() < 1e-9
    assert np.abs(mj["v"] - ref["v"]).max() < 1e-9
    assert not mj["contact_force"].any()   # no objects: nothing touched


@pytest.mark.parametrize("slave", ["panda", "xarm7", "ur5"])
def test_one_step_equals_builtin_plant_on_every_robot(slave):
    """The model written from each robot file's reduced Pinocchio model steps like the
    built-in plant: from 20 random states and torques, one step's q and v agree to 1e-12
    (the same equations in double precision; they differ by round-off only). In closed
    loop the paper's exact sgn turns that round-off into ~1e-6 rad over 2 s on xarm7 and
    ur5 (a sign flips where its argument is ~0); with sign_epsilon > 0 both stay at 1e-15."""
    tele = rt.Teleoperator("panda", slave)
    ref, mj = Plant(tele), MujocoPlant(tele)
    rng = np.random.default_rng(7)
    inf = np.full(tele.nv, np.inf)
    for _ in range(20):
        q = tele.q_home + 0.3 * rng.standard_normal(tele.nv)
        v, tau = rng.standard_normal(tele.nv), 5.0 * rng.standard_normal(tele.nv)
        out = [np.empty(tele.nv) for _ in range(4)]
        assert ref.advance(q, v, tau, np.zeros(tele.nv), 1e-3, inf, inf, *out[:2]) == 0
        assert mj.advance(q, v, tau, np.zeros(tele.nv), 1e-3, inf, inf, *out[2:]) == 0
        assert np.abs(out[0] - out[2]).max() < 1e-12 and np.abs(out[1] - out[3]).max() < 1e-12


R_TOOL = 0.01          # m, the tool sphere in the statics test
TILTED = np.array([0.0, 0.3, 1.0]) / np.linalg.norm([0.0, 0.3, 1.0])
# Each object's surface is 3 cm + R_TOOL below the slave's home tool point (the plane is
# tilted by 17 deg, under the friction cone of mu = 1): (type, offset, size, normal).
SURFACES = {
    "box": ("box", [0.0, 0.0, -0.03 - R_TOOL - 0.05], [0.3, 0.3, 0.1], (0.0, 0.0, 1.0)),
    "sphere": ("sphere", [0.0, 0.0, -0.03 - R_TOOL - 0.2], [0.2], (0.0, 0.0, 1.0)),
    "tilted-plane": ("plane", [0.0, 0.0, -0.03 - R_TOOL / TILTED[2]], None, tuple(TILTED)),
}


@pytest.mark.parametrize("name", list(SURFACES))
def test_contact_force_obeys_statics(name):
    """An object 3 cm below the slave's tool; the slave pushes down with f = 10 N on
    gravity compensation, so it sinks onto it. Settled (gravity compensated exactly, the
    same model in both; on the sphere and the slope MuJoCo's soft friction lets the tool
    creep, at joint speeds below 1e-2 rad/s, so the damping torque 5 N m s * v stays under
    1 % of the push's 10 N x ~0.5 m), statics says the object pushes back with exactly -f:
    the logged contact force is 10 N up within 1 %. MuJoCo's contact normal is the
    surface's (box top, sphere radius through the tool, the plane's declared normal) and
    the force pushes out of the solid along it. The logged joint-space F of the slave is
    that force at the contact point (J_c^T f_contact, to 1e-9 relative), which read back
    at the tool point (``tool_point_force``) is f_contact within 0.02 N (the friction's
    small moment). Nothing touches before the tool has moved 3 cm, nothing penetrates more
    than 2 mm, and the master (no objects near it) feels no force."""
    kind, offset, size, normal = SURFACES[name]
    home = TELE.home_placements[1].translation
    obj = ContactObject.make(kind, home + offset, size=size, normal=normal)
    plant = MujocoPlant(TELE, objects=[obj], tool_radius=R_TOOL)
    f_push = np.array([0.0, 0.0, -10.0])
    log = rt.simulate(TELE, ToolPush(TELE, f_push, damping=5.0, fade=0.3), TELE.q_home, duration=2.0, dt=1e-3, plant=plant)
    fc, depth = log["contact_force"], log["contact_depth"]
    s = TELE.slices[1]
    assert np.abs(log["v"][-1]).max() < 1e-2                  # settled, or creeping
    np.testing.assert_allclose(fc[-1], -f_push, atol=0.1)    # 1 % of 10 N
    tool = TELE.slave.frame_placement(log["q"][-1, s]).translation
    n = (tool - obj.position) / np.linalg.norm(tool - obj.position) if kind == "sphere" else np.asarray(normal)
    assert abs(abs(plant.mj_data.contact.frame[0, :3] @ n) - 1.0) < 1e-6
    assert fc[-1] @ n > 0.9 * np.linalg.norm(fc[-1])
    # F of the last row is J_c^T f_contact, J_c the Jacobian of the contact point (the tool
    # point shifted by c - p: friction there has a moment about the tool point)
    arm = TELE.slave
    J6 = pin.computeFrameJacobian(arm.model, arm.create_data(), log["q"][-1, s], arm.frame_id,
                                  pin.LOCAL_WORLD_ALIGNED)
    J_c = J6[:3] - pin.skew(plant.mj_data.contact.pos[0] - tool) @ J6[3:]
    np.testing.assert_allclose(log["F"][-1, s], J_c.T @ fc[-1], atol=1e-9 * np.abs(log["F"][-1, s]).max() + 1e-12)
    np.testing.assert_allclose(tool_point_force(TELE, log["q"][-1, s], log["F"][-1, s]), fc[-1], atol=0.02)
    touching = np.flatnonzero(np.linalg.norm(fc, axis=1) > 0)
    assert touching.size
    drop = home[2] - TELE.slave.frame_placement(log["q"][touching[0], s]).translation[2]
    assert 0.028 < drop < 0.032, drop
    assert depth.max() < 2e-3
    assert not log["F"][:, TELE.slices[0]].any()


def test_scenario_rerun_is_identical():
    """rigid-contact through build/run: the tool reaches the table within the run, and a
    second run of the same setup (the same MujocoPlant, whose MjData outlives the first
    run; simulate resets it) gives the same log bit for bit."""
    sc = scn.apply_settings(scn.load_scenario("rigid-contact"), {"operator.ramp": 0.5, "duration": 1.5})
    setup = scn.build(sc)
    a, b = scn.run(setup, progress=False), scn.run(setup, progress=False)
    assert np.linalg.norm(a["contact_force"][-1]) > 1.0
    for key in ("q", "v", "F", "contact_force"):
        assert np.array_equal(a[key], b[key]), key


@pytest.mark.parametrize("objects, plant, message", [
    ([{"type": "cube", "size": [0.1, 0.1, 0.1]}], "mujoco", "objects[0].type: expected one of"),
    ([{"size": [0.1, 0.1, 0.1]}], "mujoco", "objects[0].type: required"),
    ([{"type": "box", "size": [0.1, 0.1]}], "mujoco", "objects[0].size: a box needs its 3 edge lengths"),
    ([{"type": "box"}], "mujoco", "objects[0].size: a box needs"),
    ([{"type": "sphere", "size": [0.1, 0.2]}], "mujoco", "objects[0].size: a sphere needs its radius"),
    ([{"type": "plane", "size": 1.0}], "mujoco", "objects[0].size: a plane has no size"),
    ([{"type": "box", "size": [0.1, -0.1, 0.1]}], "mujoco", "objects[0].size: expected"),
    ([{"type": "plane"}, {"type": "plane", "colour": "red"}], "mujoco", "objects[1].'colour'"),
    ([{"type": "plane", "friction": -1.0}], "mujoco", "objects[0].friction"),
    ([{"type": "plane", "solimp": [0.9, 1.5, 0.001]}], "mujoco", "objects[0].solimp"),
    ([{"type": "plane", "normal": [0, 0, 0]}], "mujoco", "objects[0].normal"),
    ([{"type": "plane"}], "pinocchio", "scenario key objects: needs plant = \"mujoco\""),
    ({"type": "plane"}, "mujoco", "scenario key objects: expected an array of tables"),
])
def test_bad_object_declarations(objects, plant, message):
    """Each bad declaration is one ScenarioError, one line, naming the entry and key."""
    with pytest.raises(ScenarioError) as err:
        scn.validate({**scn.load_scenario("rigid-contact"), "objects": objects, "plant": plant})
    assert message in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_without_mujoco(monkeypatch):
    """Without MuJoCo a scenario asking for it is one ScenarioError naming the extra, and
    importing redteleop (and its plants) does not need MuJoCo."""
    monkeypatch.setitem(sys.modules, "mujoco", None)   # import mujoco -> ImportError
    monkeypatch.delitem(sys.modules, "redteleop.plants.mujoco")
    with pytest.raises(ScenarioError, match=r"plant = \"mujoco\": MuJoCo is not installed.*redteleop\[mujoco\]"):
        scn.build(scn.load_scenario("rigid-contact"))
    code = ("import sys; sys.modules['mujoco'] = None; import redteleop, redteleop.plants, redteleop.sim.scenario; "
            "print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ok"


def test_settings_and_comparison_use_the_plant():
    """``--set`` replaces [[objects]] whole (a dotted key into it is one clear error), and
    the comparison's runs (baselines.measure) go through the scenario's MuJoCo plant: with
    the table moved 1.5 cm further down the bilateral impedance baseline still meets it
    within 2.5 s (its contact force is read from the log, so a run on the built-in plant,
    which has no table, would report none)."""
    from redteleop.studies import compare as baselines

    sc = scn.load_scenario("rigid-contact")
    with pytest.raises(ScenarioError, match="objects is an array of tables; set it whole"):
        scn.apply_settings(sc, [scn.parse_setting("objects.size=1")])
    lower = scn.apply_settings(sc, [scn.parse_setting('objects=[{type = "box", offset = [0, 0, -0.1], '
                                                      'size = [0.4, 0.4, 0.1]}]'),
                                    ("operator.ramp", 0.5), ("duration", 2.5)])
    assert lower["objects"][0]["offset"] == [0, 0, -0.1]
    setup = scn.build(lower)
    row = baselines.measure(setup, "impedance-bilateral", baselines.CONTROLLERS["impedance-bilateral"](setup))
    assert row["status"] == "ok" and row["contact_force_max"] > 1.0, row


def test_plant_log_keys_cannot_shadow_the_log():
    """A plant's ``log_keys`` extend the log; one that names an existing key (here F) is
    refused before the run, not written over the force row."""
    class Shadowing(MujocoPlant):
        log_keys = ("contact_force", "F")

    ctrl = rt.RedundantTeleopController(TELE, 1e-3)
    with pytest.raises(rt.RedteleopError, match=r"log_keys \['F'\] are already log keys"):
        rt.simulate(TELE, ctrl, TELE.q_home, duration=0.01, dt=1e-3, plant=Shadowing(TELE))


def test_non_finite_acceleration_is_a_divergence(tmp_path, monkeypatch):
    """MuJoCo answers a non-finite acceleration by resetting its state to q = 0 (finite):
    the plant reports it as the non-finite state it is, and simulate stops with a
    DivergenceError keeping the rows before it, never a silent jump to the zero pose."""
    monkeypatch.chdir(tmp_path)          # MuJoCo writes its warnings to ./MUJOCO_LOG.TXT

    def blast(t, q, v):
        return np.full(TELE.slave.n, 1e300 if t > 0.0045 else 0.0)

    ctrl = rt.RedundantTeleopController(TELE, 1e-3)
    with pytest.raises(rt.DivergenceError, match="non-finite state") as err:
        rt.simulate(TELE, ctrl, TELE.q_home, duration=0.05, dt=1e-3, plant=MujocoPlant(TELE, environment=blast))
    assert err.value.step == 6 and err.value.log.steps == 6
    assert np.isfinite(err.value.log["q"]).all()
