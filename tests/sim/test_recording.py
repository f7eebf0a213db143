"""One recording core for the two run loops (``redteleop.sim.recording``): a real-time
session and ``simulate`` of the same set-up give logs with the same keys and the same
metadata, the session adding only its own (hand, commands, timing, why it stopped); a step
that diverges stops either loop with the same error and the same rows kept. The real-time
loop runs on a fake clock here: only what it records is under test."""

from __future__ import annotations

import json

import numpy as np
import pytest

import redteleop as rt
from redteleop.controllers.protocol import OutputSpec
from redteleop.plants import Plant
from redteleop.realtime import RealtimeRunner

DT = 1e-3
DURATION = 0.05
#: What only a real-time session records: the person's side and the loop's timing.
SESSION_KEYS = {"hand", "command", "late", "compute", "control"}
SESSION_META = {"realtime", "timing", "stop", "session"}


class FakeClock:
    """A clock that moves only when the loop sleeps, and by 1 us at each reading (so the
    loop's spin before a deadline ends)."""

    def __init__(self) -> None:
        self.now = 1_000_000_000

    def __call__(self) -> int:
        self.now += 1_000
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += round(seconds * 1e9)


def _realtime(tele, controller, plant, q0, duration=DURATION):
    clock = FakeClock()
    runner = RealtimeRunner(tele, controller, plant, q0, DT, duration=duration, clock=clock, sleep=clock.sleep,
                            gc_off=False, switch_interval=None, timer_slack=False)
    return runner.run()


@pytest.fixture(scope="module")
def both():
    tele = rt.Teleoperator("panda", "panda")
    runs = []
    for loop in ("simulate", "realtime"):
        ctrl = rt.RedundantTeleopController(tele, DT, backend="numpy")
        plant = Plant(tele)
        if loop == "simulate":
            runs.append(rt.simulate(tele, ctrl, tele.q_home, duration=DURATION, plant=plant))
        else:
            runs.append(_realtime(tele, ctrl, plant, tele.q_home))
    return runs


def test_a_session_logs_every_key_of_simulate_and_only_its_own_besides(both):
    sim, live = both
    assert set(sim) <= set(live)
    assert set(live) - set(sim) == SESSION_KEYS


def test_a_session_records_the_metadata_of_simulate(both):
    """Every metadata key of ``simulate`` is in the session's with the same value (the
    teleoperator with its singularity guard delta, the URDF each robot file resolved to, the
    versions, the time axis); the session adds only its own."""
    sim, live = both
    assert set(live.meta) - set(sim.meta) == SESSION_META
    missing = set(sim.meta) - set(live.meta)
    assert not missing, missing
    for key in sim.meta:
        assert json.dumps(live.meta[key], sort_keys=True, default=str) == \
            json.dumps(sim.meta[key], sort_keys=True, default=str), key
    assert sim.meta["teleoperator"]["delta"] == live.meta["teleoperator"]["delta"] > 0
    assert set(live.meta["urdf"]) == {"master", "slave"}


def test_the_two_loops_drive_the_step_alike(both):
    """Same controller, plant and start, no input: the session's steps are simulate's,
    bit for bit (the loops differ in what drives them, not in the step)."""
    sim, live = both
    assert sim.steps == live.steps == round(DURATION / DT)
    for key in ("t", "q", "v", "tau", "F"):
        assert np.array_equal(sim[key], live[key]), key


class Blows:
    """A ported controller whose torque becomes ``value`` at step ``at``."""

    def __init__(self, tele, value: float, at: int = 3) -> None:
        self.dt, self.n, self.value, self.at = DT, tele.nv, value, at
        self.output_spec = OutputSpec(tele.nv, {"tau": slice(0, tele.nv)})
        self.k = 0

    def reset(self, q0, v0=None, t0=0.0, xi_d0=None) -> None:
        self.k = 0

    def step_into(self, t, q, v, out):
        out[:] = self.value if self.k == self.at else 0.0
        self.k += 1
        return out[:self.n]

    def log_meta(self) -> dict:
        return {}


@pytest.mark.parametrize("value, says", [(1e9, "exceeds 5 x the effort limit"), (np.nan, "non-finite torque")])
def test_a_diverging_step_stops_both_loops_alike(value, says):
    """The torque of step 3 is refused by the plant: both loops raise the same
    DivergenceError at step 3 and keep rows 0-3 (row 3 is complete: its state and the
    torque that was refused)."""
    tele = rt.Teleoperator("panda", "panda")
    errors = []
    for loop in ("simulate", "realtime"):
        ctrl = Blows(tele, value)
        with pytest.raises(rt.DivergenceError) as info:
            if loop == "simulate":
                rt.simulate(tele, ctrl, tele.q_home, duration=DURATION, plant=Plant(tele))
            else:
                _realtime(tele, ctrl, Plant(tele), tele.q_home)
        errors.append(info.value)
    a, b = errors
    assert str(a) == str(b) and says in str(a)
    assert a.step == b.step == 3 and a.log.steps == b.log.steps == 4
    assert np.array_equal(a.log["q"], b.log["q"])


class KeyedPlant(Plant):
    """An Euler plant that logs one signal of its own, and counts its resets."""

    log_keys = ("advances",)

    def __init__(self, tele) -> None:
        super().__init__(tele)
        self.advances = 0.0
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1
        self.advances = 0.0

    def advance(self, *args) -> int:
        self.advances += 1.0
        return super().advance(*args)


def test_a_plants_own_keys_and_reset_are_recorded_by_both_loops():
    tele = rt.Teleoperator("panda", "panda")
    for loop in ("simulate", "realtime"):
        plant = KeyedPlant(tele)
        ctrl = rt.RedundantTeleopController(tele, DT, backend="numpy")
        log = rt.simulate(tele, ctrl, tele.q_home, duration=DURATION, plant=plant) if loop == "simulate" \
            else _realtime(tele, ctrl, plant, tele.q_home)
        assert plant.resets == 1, loop   # each run starts the plant afresh, once
        # the value after each step's advance: 1, 2, ... (the real-time warm-up's advance
        # comes before the reset)
        np.testing.assert_array_equal(log["advances"], np.arange(1, log.steps + 1), err_msg=loop)


@pytest.mark.parametrize("bad, says", [
    (type("NoAdvance", (), {"force_into": lambda self, t, q, v, out: out}), "has no force_into"),
    (type("KeysNotNames", (), {"force_into": lambda self, t, q, v, out: out, "advance": lambda self, *a: 0,
                               "log_keys": "contact_force"}), "log_keys must be a tuple of attribute names"),
    (type("MissingKey", (), {"force_into": lambda self, t, q, v, out: out, "advance": lambda self, *a: 0,
                             "log_keys": ("contact_force",)}), "log key 'contact_force' is not an attribute"),
], ids=["no-advance", "keys-a-string", "key-missing"])
def test_a_malformed_plant_is_one_error_naming_it_in_both_loops(bad, says):
    tele = rt.Teleoperator("panda", "panda")
    ctrl = rt.RedundantTeleopController(tele, DT, backend="numpy")
    with pytest.raises(rt.RedteleopError, match=f"^simulate: .*{says}"):
        rt.simulate(tele, ctrl, tele.q_home, duration=DURATION, plant=bad())
    with pytest.raises(rt.RedteleopError, match=f"^RealtimeRunner: .*{says}"):
        RealtimeRunner(tele, ctrl, bad(), tele.q_home, DT, duration=DURATION)
