"""The real-time loop on the wall clock (redteleop.realtime), with no display and no
device: a short real-time run's timing statistics, record -> replay bit for bit, the safe
stop of an input that fails or stalls, quit and stop, and the Jupyter widgets set from
Python while the loop runs. The loop's logic on a fake clock is in
tests/realtime/test_runner.py, the inputs' decoders binding by binding in
tests/realtime/test_inputs.py, the terminal keyboard through a pseudo-terminal in
tests/realtime/test_teleop_terminal.py. No timing claim is made here
(benchmarks/realtime.py): the checks are on what the loop did, not how fast; the loop may
run slower than real time (a loaded machine, or the numpy law: REDTELEOP_NUMBA=0), so the
overrun stop and the stall limit are off where a test is not about them, and the tests
wait for the loop's steps, not for the wall clock."""

from __future__ import annotations

import time

import numpy as np
import pytest

import redteleop as rt
from redteleop.realtime import RealtimeRunner, Session, live_setup, recorded_scenario
from redteleop.realtime.inputs import Command, InputBase, RecordedInput
from redteleop.realtime.inputs.base import TARGET
from redteleop.sim import scenario as scn


# -- the loop --------------------------------------------------------------------------------
def _targets(K, pose=False, down=-0.06, sway=0.03):
    t = np.arange(K) * 1e-3
    out = np.zeros((K, 6 if pose else 3))
    out[:, 2] = down * np.minimum(t, 1.0)
    out[:, 1] = sway * np.sin(2 * np.pi * 0.5 * t)
    if pose:
        out[:, 5] = 0.2 * np.sin(2 * np.pi * 0.5 * t)
    return out


def _commands(K, k_f=1.0):
    cmd = np.ones((K, 3))
    cmd[:, 1] = k_f
    cmd[int(0.3 * K):int(0.55 * K), 0] = 0.0   # clutch released, then engaged again
    cmd[int(0.65 * K):, 1] = 0.0                # reflection off
    cmd[int(0.75 * K):, 2] = 1.25               # motion scale one step up
    return cmd


#: A loop slower than real time neither stops (overruns) nor sees its device stall: off
#: where a test is not about them.
RELAXED = {"max_overruns": 10**9, "stall": 60.0}


def _live(name="stiff-contact-feedback", task="position", duration=2.0, device=None, **kw):
    sc = scn.apply_settings(scn.load_scenario(name), {"task": task})
    setup, coupling, plant = live_setup(sc)
    K = int(round(duration / setup.dt))
    if device is None:
        device = RecordedInput(_targets(K, task == "pose"), _commands(K, setup.controller.reflection), setup.dt)
    runner = RealtimeRunner(setup.tele, setup.controller, plant, setup.q0, setup.dt, input=device,
                            coupling=coupling, duration=duration, **{**RELAXED, **kw})
    return setup, runner


def _wait_steps(runner, steps: int, timeout: float = 300.0) -> None:
    """Until the running loop has completed ``steps`` steps (a loaded machine may be slow)."""
    deadline = time.monotonic() + timeout
    while runner.latest + 1 < steps:
        assert time.monotonic() < deadline and runner.stopped is None, (runner.latest, runner.stopped)
        time.sleep(0.01)


def test_a_realtime_run_logs_its_timing():
    """A 2 s run at 1 kHz: one row per period, t = k dt exactly, per-step lateness, compute
    and controller times (the controller's within the step's), and meta["timing"] with
    ordered percentiles, consistent with the per-step arrays: the overruns are the steps
    whose lateness + compute passed the period."""
    setup, runner = _live(duration=2.0)
    log = runner.run()
    tm, dt = log.meta["timing"], setup.dt
    assert log.steps == tm["steps"] == 2000 and log.meta["stop"]["kind"] == "duration"
    assert np.array_equal(log["t"], np.arange(2000) * dt)
    for key in ("lateness", "compute", "control"):
        s = tm[key]
        assert 0.0 <= s["p50"] <= s["p99"] <= s["p99.9"] <= s["max"]
    late, compute, control = log["late"], log["compute"], log["control"]
    assert np.all(late >= 0.0) and np.all(control > 0.0) and np.all(control <= compute)
    assert tm["lateness"]["max"] == pytest.approx(late.max() * 1e6, rel=1e-9)
    assert tm["compute"]["p50"] == pytest.approx(np.median(compute) * 1e6, rel=1e-9)
    over = np.count_nonzero(np.round((late + compute) * 1e9) > dt * 1e9)
    assert tm["overruns"] == over
    assert 0 <= tm["max_consecutive_overruns"] <= tm["overruns"]
    assert tm["settings"]["gc_off"] and tm["settings"]["input"] == "recorded"


@pytest.mark.parametrize("name,task", [("stiff-contact-feedback", "position"), ("rigid-contact-feedback", "pose")])
def test_record_then_replay_bit_for_bit(tmp_path, name, task):
    """A live session (a recorded hand through the threaded input: its presses land where
    the wall clock puts them) saved, then replayed by simulate from the session's own
    scenario (redteleop run --from): the same torques and states bit for bit, through a
    clutch release and re-engagement, reflection off and a motion-scale step."""
    if name.startswith("rigid"):
        pytest.importorskip("mujoco")
    setup, runner = _live(name, task, duration=2.0)
    log = runner.run()
    cmd = log["command"]
    assert all(np.any(np.diff(cmd[:, i]) != 0) for i in range(3))   # every command changed live
    path = tmp_path / "session.npz"
    log.meta["scenario"] = recorded_scenario(setup.scenario, path, log.steps * setup.dt)
    log.save(path)
    replay = scn.run(scn.from_log(rt.Log.load(path)))
    assert replay.steps == log.steps
    for key in ("tau", "q", "v", "F", "x", "kappa", "k_f", "k_p"):
        assert np.array_equal(replay[key], log[key]), key


class _Failing(InputBase):
    """An input that moves the hand sideways, then raises (``mode="raise"``) or stops
    publishing its heartbeat (``mode="stall"``) once the loop has run ``after`` steps (its
    ``runner``; a loaded machine may be slow to get there)."""

    name = "failing"
    runner = None

    def __init__(self, mode, after=600):
        super().__init__()
        self.mode, self.after = mode, after

    def _open(self):
        self._publish(motion=(0.0, 0.15, 0.0, 0.0, 0.0, 0.0))

    def _poll_once(self):
        time.sleep(0.01)
        if self.runner.latest + 1 >= self.after:
            if self.mode == "raise":
                raise OSError("device unplugged")
            while not self._stop.is_set():   # stalled: no more heartbeats
                time.sleep(0.01)


@pytest.mark.parametrize("mode", ["raise", "stall"])
def test_a_failing_input_stops_the_run_safely(mode):
    """The loop sees the error (or the heartbeat older than STALL), releases the clutch,
    holds for HOLD s and returns the log with a one-line reason: the clutch column goes to
    0 at the stop, the slave, moving at several cm/s after 0.6 s of the hand's motion, comes to rest (its tool speed
    at the end below 1 % of its peak: the release ramp, a fifth of the clutch ramp, is
    over well within the hold)."""
    # (the raising device gets no stall limit: a loaded machine must not make it a stall)
    device = _Failing(mode)
    setup, runner = _live(device=device, duration=5.0, stall=0.3 if mode == "stall" else 60.0, hold=0.6)
    device.runner = runner
    log = runner.run()
    stop = log.meta["stop"]
    assert stop["kind"] == "input" and stop["safe"] and "\n" not in stop["message"]
    assert ("device unplugged" in stop["message"]) if mode == "raise" else ("stalled" in stop["message"])
    k = stop["step"]
    assert k >= 600
    assert log.steps == k + int(round(0.6 / setup.dt))
    assert np.all(log["command"][:k, 0] == 1.0) and np.all(log["command"][k:, 0] == 0.0)
    xdot = np.linalg.norm(log["xdot"][:, 3:6], axis=1)
    assert xdot[:k].max() > 0.03
    assert xdot[-1] < 0.01 * xdot[:k].max()


def test_quit_and_stop_end_at_once():
    """Quit from the device stops before the step it is seen at (no hold), and so does
    stop() from another thread: the log is every completed step."""
    class Quitter(InputBase):
        """Quits once the loop has run 100 steps (a loaded machine may be slow to get there)."""

        name = "quitter"
        runner = None

        def _poll_once(self):
            time.sleep(0.01)
            if self.runner.latest >= 99:
                self._publish(quit=True)
    quitter = Quitter()
    setup, runner = _live(device=quitter, duration=5.0)
    quitter.runner = runner
    log = runner.run()
    assert log.meta["stop"]["kind"] == "quit" and not log.meta["stop"]["safe"]
    assert log.steps == log.meta["stop"]["step"] and 100 <= log.steps < 5000
    assert np.all(log["command"][:, 0] == 1.0)
    setup, runner = _live(duration=5.0)
    runner.start()
    # stop once it has stepped (a loaded machine may take a while to start the loop), well
    # before its 5000 steps
    _wait_steps(runner, 101)
    runner.stop()
    log = runner.join(timeout=120)
    assert log.meta["stop"]["kind"] == "quit" and 100 <= log.steps < 5000


def test_widgets_move_the_target():
    """Slider values set from Python while the loop runs reach the hand target (the smoothed
    target converges on them within 1 s of the loop's time); the clutch toggle releases the
    clutch; the stop button quits."""
    pytest.importorskip("ipywidgets")
    from redteleop.realtime.inputs.widgets import WidgetsInput

    inp = WidgetsInput(task="position")
    setup, runner = _live(device=inp, duration=120.0)
    runner.start()
    _wait_steps(runner, 1)
    inp.sliders["x"].value = 0.05
    inp.sliders["z"].value = -0.04
    _wait_steps(runner, runner.latest + 1 + 1000)
    inp.clutch.value = False
    deadline = time.monotonic() + 300
    while runner.COMMAND[max(runner.latest, 0), 0] != 0.0:   # until the loop has acted on it
        assert time.monotonic() < deadline and runner.stopped is None
        time.sleep(0.01)
    inp.quit_button.click()
    log = runner.join(timeout=120)
    assert log.meta["stop"]["kind"] == "quit"
    hand = log["hand"]
    assert hand[0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-3)
    # the 3 Hz filter settles within 1 s to 1e-4 of the step (critically damped: (1 + w t)
    # e^(-w t) = 1.4e-7 at w t = 6 pi)
    assert hand[-1] == pytest.approx([0.05, 0.0, -0.04], abs=1e-3)
    assert log["command"][0, 0] == 1.0 and log["command"][-1, 0] == 0.0


def _with_operator(base, op, **top):
    sc = {**base, **top, "operator": op}
    return scn.validate(sc)


def test_recorded_scenarios_are_checked(tmp_path):
    """[operator] type = "recorded" needs a file that is a session of the scenario's task
    and dt; spring-only keys and a clutch schedule are refused with it."""
    base = scn.load_scenario("free-motion")
    with pytest.raises(rt.ScenarioError, match="file: required"):
        scn.apply_settings(base, {"operator.type": "recorded"})
    with pytest.raises(rt.ScenarioError, match="only for type"):
        scn.apply_settings(base, {"operator.file": "x.npz"})
    with pytest.raises(rt.ScenarioError, match="declutched"):
        _with_operator(base, {"type": "recorded", "file": "x.npz"}, clutch={"declutched": [[1.0, 2.0]]})
    with pytest.raises(rt.ScenarioError, match="no session file"):
        scn.build(_with_operator(base, {"type": "recorded", "file": str(tmp_path / "no.npz")}))
    setup, runner = _live(duration=0.3)
    log = runner.run()
    path = tmp_path / "s.npz"
    log.save(path)
    assert Session.load(path).steps == 300
    for top, word in (({"task": "pose"}, "task"), ({"dt": 5e-4}, "dt")):
        with pytest.raises(rt.ScenarioError, match=word):
            scn.build(_with_operator(base, {"type": "recorded", "file": str(path)}, **top))
    plain = tmp_path / "plain.npz"
    rt.Log({k: log[k] for k in ("t", "q", "v", "tau", "F")}, log.meta).save(plain)
    with pytest.raises(rt.ScenarioError, match="no recorded session"):
        scn.build(_with_operator(base, {"type": "recorded", "file": str(plain)}))


def test_commands_are_single_slot_tuples():
    """The handoff: a device's latest command is one immutable tuple, replaced whole."""
    dev = InputBase()
    first = dev.read()
    dev._publish(clutch=1, motion=(1.0,) * 6)
    second = dev.read()
    assert first is not second and first.clutch == 0 and second.clutch == 1
    assert isinstance(second, Command) and second.mode != TARGET


def test_hooks_see_and_set_the_controller_inputs():
    """The runner does not care where the other arm's state comes from: ``before_step``
    writes the slave's rows of (q, v) in place (as a site of a split teleoperator puts
    the state it last received there), and the controller steps on them; the log's q, v
    are what the controller saw, and ``after_step`` gets that step's torque. Here the
    "received" slave is held at its start, so the logged slave rows never move, while the
    plant's next state of the slave (what the hook overwrites) does."""
    setup, runner = _live(duration=0.3)
    tele = setup.tele
    s = tele.slices[1]
    held_q, held_v = setup.q0[s].copy(), np.zeros(tele.n[1])
    calls, torques, plant_moved = [], [], []

    def before(k, t, q, v):
        calls.append(("before", k))
        if k:
            plant_moved.append(float(np.abs(q[s] - held_q).max()))
        q[s] = held_q
        v[s] = held_v

    def after(k, t, q, v, tau):
        calls.append(("after", k))
        torques.append(tau.copy())
    runner.before_step, runner.after_step = before, after
    log = runner.run()
    K = log.steps
    assert calls == [(when, k) for k in range(K) for when in ("before", "after")]
    assert np.all(log["q"][:, s] == held_q) and np.all(log["v"][:, s] == 0.0)
    assert np.array_equal(np.array(torques), log["tau"])
    assert max(plant_moved) > 0.0   # the plant's slave moved: the hook's state is what the law saw
