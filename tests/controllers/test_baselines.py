"""The controller protocol (any class with reset/step runs in ``simulate``), the Cartesian
impedance baseline and the ablations of the paper's law (redteleop.controllers.baselines)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import redteleop
from redteleop.studies import compare as baselines
from redteleop.sim import scenario as scn
from redteleop.studies.compare import CONTROLLERS, CartesianImpedance, no_jphi_term, observers_off, subtask_off
from redteleop.controllers.paper import SIGNALS
from redteleop.errors import RedteleopError
from redteleop.analysis.metrics import error_norms
from redteleop.controllers.protocol import Controller, HasSignals, check_controller


class GravityComp:
    """A user's own controller: no base class, only reset and step (gravity compensation
    plus a little joint damping, from Pinocchio)."""

    def __init__(self, tele):
        self.tele = tele
        self.data = [arm.create_data() for arm in tele.arms]
        self.calls = 0

    def reset(self, q0, v0=None, t0=0.0):
        self.calls = 0

    def step(self, t, q, v):
        self.calls += 1
        g = np.concatenate([pin.computeGeneralizedGravity(arm.model, d, q[s])
                            for arm, d, s in zip(self.tele.arms, self.data, self.tele.slices)])
        return g - 0.5 * v


class NoStep:
    def reset(self, q0, v0=None, t0=0.0):
        pass


@pytest.fixture(scope="module")
def pp():
    return redteleop.Teleoperator("panda", "panda")


@pytest.fixture(scope="module")
def free_setup():
    return scn.build(scn.load_scenario("free-motion"), duration=3.0)


def test_controller_is_exported():
    assert redteleop.Controller is Controller


def test_protocol_runtime_check(pp):
    assert isinstance(GravityComp(pp), Controller)
    assert not isinstance(GravityComp(pp), HasSignals)
    assert not isinstance(NoStep(), Controller)
    with pytest.raises(RedteleopError, match="no callable step"):
        check_controller(NoStep())
    assert check_controller(GravityComp(pp)) is not None
    for ctrl in (redteleop.RedundantTeleopController(pp, 1e-3), CartesianImpedance(pp, 1e-3)):
        assert isinstance(ctrl, Controller) and isinstance(ctrl, HasSignals)


@pytest.mark.parametrize("slave", ["panda", "xarm7"])
def test_user_controller_runs_in_simulate(slave):
    tele = redteleop.Teleoperator("panda", slave)
    ctrl = GravityComp(tele)
    op = redteleop.forces.SpringOperator(tele.master, offset=(0.02, 0.0, 0.0), ramp=0.1)
    steps = 200
    log = redteleop.simulate(tele, ctrl, tele.q_home, None, steps * 1e-3, 1e-3, op, progress=False)
    assert ctrl.calls == steps == log.steps
    shapes = {"t": (steps,), "q": (steps, tele.nv), "v": (steps, tele.nv), "tau": (steps, tele.nv),
              "F": (steps, tele.nv), "x": (steps, 2 * tele.m)}
    for key, shape in shapes.items():
        assert key in log and log[key].shape == shape, key
        assert np.all(np.isfinite(log[key])), key
    for key in SIGNALS:
        if key != "x":
            assert key not in log, f"{key} logged for a controller that does not provide it"
    # the hidden operator force reached the plant (the controller never saw it) ...
    assert np.abs(log["F"][-1, tele.slices[0]]).max() > 0.0
    assert np.all(log["F"][:, tele.slices[1]] == 0.0)
    # ... and the logged x is the plant's task coordinate (x = 0 at home)
    assert np.allclose(log["x"][0], 0.0, atol=1e-12)
    assert np.linalg.norm(log["x"][-1, :tele.m]) > 1e-4


def test_impedance_at_rest_is_gravity_compensation(pp):
    """Both arms at home, at rest: no coupling error, no posture error (posture = q0), so
    the torque is exactly the gravity torque; in both tasks."""
    for task in ("position", "pose"):
        tele = redteleop.Teleoperator("panda", "xarm7", task=task)
        ctrl = CartesianImpedance(tele, 1e-3)
        ctrl.reset(tele.q_home)
        tau = ctrl.step(0.0, tele.q_home, np.zeros(tele.nv))
        g = tele.compute(tele.q_home, np.zeros(tele.nv)).g
        assert np.allclose(tau, g, atol=1e-9)
        assert np.allclose(ctrl.signals()["f_c"], 0.0, atol=1e-9)
        assert ctrl.signals()["f_c"].shape == (tele.m,)


def test_null_space_torque_makes_no_task_acceleration(pp, rng):
    """Dynamically consistent projector: J M^-1 N^T tau_0 = 0 for any tau_0 (Khatib)."""
    ctrl = CartesianImpedance(pp, 1e-3)
    arm = pp.slave
    for _ in range(5):
        q = arm.random_configuration(rng, 0.1)
        Minv, _, J, *_ = ctrl._arm(1, q, np.zeros(arm.n))
        tau0 = rng.normal(size=arm.n)
        out = ctrl._null(Minv, J, tau0)
        assert np.linalg.norm(J @ Minv @ out) < 1e-10 * np.linalg.norm(J @ Minv @ tau0)
        assert np.linalg.norm(out) > 1e-3 * np.linalg.norm(tau0)   # not trivially zero


def test_impedance_coordination_in_free_motion(free_setup):
    """The slave follows the master: the initial offset (~0.1 m) decays within ~0.5 s
    (critically damped, omega_n = sqrt(K / m_eff) ~ 10 rad/s); what remains is the lag of
    a spring chasing an accelerating master, ||e2|| ~ m_eff |x_m''| / K ~
    7 kg * 0.12 m/s^2 / 400 N/m ~ 2 mm (hand: 5 cm at 0.25 Hz). 5 mm is the bar."""
    s = free_setup
    log = redteleop.simulate(s.tele, CartesianImpedance(s.tele, s.dt), s.q0, None, s.duration, s.dt,
                             s.operator, s.environment, progress=False)
    e1, e2 = error_norms(log, s.tele.m)
    assert np.all(np.isnan(e1))          # no target xi_1: e1 is not defined for this controller
    late = e2[int(0.75 * len(e2)):]
    assert e2[0] > 0.05
    assert np.sqrt(np.mean(late ** 2)) < 5e-3
    assert np.all(np.isfinite(log["f_c"]))


def test_impedance_contact_force_is_the_coupling_spring():
    """Wall contact with no force estimate: once quasi-static, the coupling force on the
    slave balances the hidden wall force along the wall normal, so the coordination error
    is the wall force over the stiffness (the physics of a spring coupling)."""
    s = scn.build(scn.load_scenario("wall-contact"), duration=5.0)
    ctrl = CartesianImpedance(s.tele, s.dt)
    log = redteleop.simulate(s.tele, ctrl, s.q0, None, s.duration, s.dt, s.operator, s.environment,
                             progress=False)
    tele, arm = s.tele, s.tele.slave
    normal = s.environment.normal
    data = arm.create_data()
    rows = range(log.steps - 500, log.steps, 50)   # the last 0.5 s
    f_wall, f_spring = [], []
    for k in rows:
        q = log["q"][k, tele.slices[1]]
        pin.computeJointJacobians(arm.model, data, q)
        J = pin.getFrameJacobian(arm.model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        f, *_ = np.linalg.lstsq(J.T, log["F"][k, tele.slices[1]], rcond=None)
        f_wall.append(f @ normal)
        f_spring.append(log["f_c"][k] @ normal)
    f_wall, f_spring = np.array(f_wall), np.array(f_spring)
    assert np.all(f_wall > 1.0), "the slave must be in contact"
    # quasi-static: the residual is the slave's inertia and damping forces, well under 3 %
    assert np.allclose(f_spring, -f_wall, rtol=0.03)
    e2_normal = (log["x"][-1, tele.m:] - log["x"][-1, :tele.m]) @ normal
    assert e2_normal == pytest.approx(f_wall[-1] / ctrl.stiffness, rel=0.03)


def test_ablations_set_what_they_say(free_setup):
    s = free_setup
    base = s.controller.gains
    off = observers_off(s.tele, s.dt, base)
    assert off.gains.observers is False and base.observers is True    # the caller's gains are untouched
    assert subtask_off(s.tele, s.dt, base).gains.K_g == 0.0 and base.K_g > 0.0
    assert no_jphi_term(s.tele, s.dt, base).gains.jphi_term is False
    for ctrl, key in ((off, "F_hat"), (subtask_off(s.tele, s.dt, base), "g")):
        log = redteleop.simulate(s.tele, ctrl, s.q0, None, 0.2, s.dt, s.operator, s.environment, progress=False)
        assert np.all(log[key] == 0.0), key
        if key == "F_hat":
            assert np.all(log["F_T_hat"] == 0.0)
    # and the law with observers on does estimate something on the same run
    log = redteleop.simulate(s.tele, baselines.paper_controller(s.tele, s.dt, gains=base), s.q0, None, 0.2,
                             s.dt, s.operator, s.environment, progress=False)
    assert np.abs(log["F_hat"]).max() > 0.0 and np.abs(log["g"]).max() > 0.0


def test_registry_builds_controllers(free_setup):
    for name, factory in CONTROLLERS.items():
        ctrl = factory(free_setup)
        assert isinstance(ctrl, Controller), name
    assert {"paper", "impedance", "observers-off", "subtask-off", "no-jphi"} <= set(CONTROLLERS)


class Blowup(GravityComp):
    def step(self, t, q, v):
        return super().step(t, q, v) * (1.0 if t < 0.01 else 1e4)


def test_compare_records_failures_and_user_controllers():
    rows = baselines.compare(["free-motion"], [("panda", "panda")],
                             {"mine": lambda s: GravityComp(s.tele), "blowup": lambda s: Blowup(s.tele)},
                             duration=0.05)
    mine, bad = rows
    assert mine["status"] == "ok" and np.isnan(mine["e1_late_rms"]) and np.isfinite(mine["e2_late_rms"])
    assert bad["status"] == "failed" and "exceeds" in bad["error"] and bad["failed_at"] >= 0.01
    assert np.isfinite(bad["tau_over_limit_max"])     # the metrics of the run up to the failure
    table = baselines.format_table(rows)
    assert "FAILED" in table and "n/a" in table and "mine" in table
