"""The real-time runner's logic on a fake clock (redteleop.realtime.runner): the absolute
schedule, the lateness and compute statistics, what counts as an overrun, the stop after
exactly ``max_overruns`` consecutive overruns and the safe stop it takes (the clutch
released, the hand held, the log kept), the input's stops (error, stalled heartbeat, quit),
a stop a hook requests, and presses, the prefault helper. The clock moves only when the loop sleeps or a step
spends time the test gives it, so every count and every time here is exact; nothing
depends on the machine's speed. The real-time runs on the wall clock are in
tests/realtime/test_realtime.py."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from redteleop.controllers.protocol import OutputSpec
from redteleop.errors import RedteleopError
from redteleop.realtime import RealtimeRunner, live_setup
from redteleop.realtime import runner as rn
from redteleop.realtime.hand import HandTarget
from redteleop.realtime.inputs import Command
from redteleop.realtime.inputs.base import K_P_RANGE, K_P_STEP, TARGET
from redteleop.realtime.status import status_text
from redteleop.sim import scenario as scn

DT = 1e-3
DT_NS = 1_000_000


class FakeClock:
    """``perf_counter_ns`` of a machine where time passes only when the loop sleeps, a step
    spends it (:meth:`spend`), or, with ``tick`` > 0, by ``tick`` ns at each reading (so a
    spin on the clock ends)."""

    def __init__(self, start: int = 5_000_000_000, tick: int = 0):
        self.now, self.tick = int(start), int(tick)
        self.sleeps: list[tuple[int, int]] = []   # (when, how long), ns

    def __call__(self) -> int:
        self.now += self.tick
        return self.now

    def sleep(self, seconds: float) -> None:
        ns = round(seconds * 1e9)
        assert ns > 0, seconds
        self.sleeps.append((self.now, ns))
        self.now += ns

    def spend(self, ns: int) -> None:
        self.now += int(ns)


class StubController:
    """A ported controller that does nothing but spend ``control_ns[k]`` of the fake clock
    in step k and remember what the loop asked of it (at which step)."""

    def __init__(self, tele, clock: FakeClock, control_ns=lambda k: 0, k_f: float = 0.8):
        self.dt, self.tele, self.clock, self.control_ns = DT, tele, clock, control_ns
        n, m = tele.nv, tele.m
        # the fields the status line reads (f_hat, k_f, kappa) besides the torque
        self.output_spec = OutputSpec(n + 2 * m + 2, {"tau": slice(0, n), "f_hat": slice(n, n + 2 * m),
                                                      "k_f": n + 2 * m, "kappa": n + 2 * m + 1})
        self.engaged, self.reflection, self.motion_scale = True, k_f, 1.0
        self.begins: list[int] = []
        self.times: list[float] = []
        self.calls: list[tuple[int, str, object]] = []

    def reset(self, q0, v0=None, t0=0.0, xi_d0=None):
        self.begins.clear()
        self.times.clear()

    def step_into(self, t, q, v, out):
        self.begins.append(self.clock.now)
        self.times.append(t)
        self.clock.spend(self.control_ns(len(self.times) - 1))
        out[:] = 0.0
        return out[:self.tele.nv]

    def log_meta(self):
        return {}

    def clutch(self, engaged):
        self.calls.append((len(self.times), "clutch", bool(engaged)))

    def set_reflection(self, k_f):
        self.calls.append((len(self.times), "reflection", float(k_f)))

    def set_motion_scale(self, k_p):
        self.calls.append((len(self.times), "motion_scale", float(k_p)))


class StubPlant:
    """A plant whose state stays where it is (no forces, no motion)."""

    def force_into(self, t, q, v, out):
        out[:] = 0.0
        return out

    def advance(self, q, v, tau, F, dt, v_max, tau_max, q_next, v_next):
        q_next[:], v_next[:] = q, v
        return 0


class Script:
    """An input device driven by the step: ``at(k)`` gives the fields of the command read at
    step k (``k = -1``: the loop's read before the run), stamped on the fake clock; from step
    ``stall_from`` on it returns the same command (its heartbeat stopped)."""

    name = "script"

    def __init__(self, clock: FakeClock, at=lambda k: {}, stall_from: int | None = None):
        self.clock, self.at, self.stall_from = clock, at, stall_from
        self.reads = 0
        self.closed = False
        self._last: Command | None = None

    def start(self):
        pass

    def close(self):
        self.closed = True

    def read(self) -> Command:
        k = self.reads - 1
        self.reads += 1
        if self.stall_from is not None and k >= self.stall_from and self._last is not None:
            return self._last
        self._last = Command(stamp=self.clock.now * 1e-9, **self.at(k))
        return self._last


@pytest.fixture(scope="module")
def tele():
    return rt.Teleoperator("panda", "panda", task="position")


def _runner(tele, clock, *, control_ns=lambda k: 0, other_ns=lambda k: 0, duration=0.2, input=None, **kw):
    """A runner of the stub controller and plant on ``clock`` (no spin: the loop sleeps to
    each deadline exactly); ``other_ns(k)``: what step k spends besides the controller."""
    ctrl = StubController(tele, clock, control_ns)
    kw.setdefault("spin", 0.0)
    runner = RealtimeRunner(tele, ctrl, StubPlant(), tele.q_home, DT, duration=duration, input=input,
                            clock=clock, sleep=clock.sleep, after_step=lambda k, t, q, v, tau: clock.spend(other_ns(k)),
                            **kw)
    return runner, ctrl


def _schedule(compute_ns, start_ns):
    """The documented schedule, independently: step k's deadline is start + k dt; a step
    starts at its deadline or, when the previous one ended later, at once; it is an overrun
    when it ends past the next deadline. Returns (begin, late, overrun) per step."""
    begin, late, over = [], [], []
    end = start_ns
    for k, c in enumerate(compute_ns):
        deadline = start_ns + k * DT_NS
        b = max(deadline, end)
        end = b + c
        begin.append(b)
        late.append(b - deadline)
        over.append(end > deadline + DT_NS)
    return np.array(begin), np.array(late), np.array(over)


def _longest_run(flags) -> int:
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


#: Per step (of 200): on time, a step that ends exactly at the next deadline (on time: the
#: next step still starts at its deadline), one that ends 1 ns after it, a stall of 5.5 dt
#: and the steps that catch up after it, a run of overruns.
def _compute(k: int) -> int:
    return {10: DT_NS, 11: DT_NS, 20: DT_NS + 1, 40: 5 * DT_NS + DT_NS // 2, 60: DT_NS + 1, 61: DT_NS + 1,
            62: DT_NS + 1}.get(k, 300_000)


def test_the_schedule_is_absolute_and_the_lateness_is_measured_against_it(tele):
    """Step k's deadline is t_0 + k dt of the clock (not the previous step's start plus
    dt): after a stall the loop runs the steps it missed at once and is back on its
    deadlines, and the simulated time of step k stays k dt. The logged lateness is
    start - deadline and the compute time the step's, exactly."""
    clock = FakeClock()
    runner, ctrl = _runner(tele, clock, control_ns=lambda k: _compute(k) - 100_000, other_ns=lambda k: 100_000)
    log = runner.run()
    K = 200
    assert log.steps == K and log.meta["stop"]["kind"] == "duration"
    start = runner.start_ns
    begin, late, _ = _schedule([_compute(k) for k in range(K)], start)
    assert np.array_equal(ctrl.begins, begin)
    assert np.array_equal(runner.LATE[:K], late)
    assert np.array_equal(runner.COMPUTE[:K], [_compute(k) for k in range(K)])
    assert np.array_equal(runner.CONTROL[:K], [_compute(k) - 100_000 for k in range(K)])
    assert late[40] == 0 and late[41] == 4 * DT_NS + DT_NS // 2 and np.all(late[50:60] == 0)   # caught up
    assert np.array_equal(ctrl.times, np.arange(K) * DT) and np.array_equal(log["t"], np.arange(K) * DT)
    assert np.array_equal(log["late"], late * 1e-9)
    # the loop slept to each deadline it was ahead of, and never past one
    for when, ns in clock.sleeps:
        assert (when + ns - start) % DT_NS == 0


def test_the_loop_sleeps_until_spin_before_the_deadline_then_spins(tele):
    """With the default spin the loop sleeps until SPIN before each deadline and reads the
    clock until the deadline: every sleep ends SPIN before a deadline, and every step
    starts at its deadline within two readings of the clock."""
    clock = FakeClock(tick=1_000)
    runner, _ = _runner(tele, clock, duration=0.05, spin=rn.SPIN)
    runner.run()
    start, spin_ns = runner.start_ns, int(rn.SPIN * 1e9)
    assert len(clock.sleeps) == 50
    for when, ns in clock.sleeps:
        assert (when + ns + spin_ns - start) % DT_NS == 0
    assert np.all(runner.LATE[:50] >= 0) and np.all(runner.LATE[:50] < 2 * clock.tick)


def test_an_overrun_is_a_step_that_ends_past_the_next_deadline(tele):
    """The counts of meta["timing"] against the schedule computed independently: a step
    that ends exactly at the next deadline is on time, 1 ns later an overrun; the longest
    run of consecutive overruns, the missed deadlines (a step that starts a period or more
    late) and the percentiles (us) of the per-step arrays (ns)."""
    clock = FakeClock()
    runner, _ = _runner(tele, clock, control_ns=_compute, max_overruns=10**6)
    log = runner.run()
    K = 200
    compute = [_compute(k) for k in range(K)]
    _, late, over = _schedule(compute, runner.start_ns)
    assert not over[10] and not over[11] and over[20]
    tm = log.meta["timing"]
    # 20; 40 and the six after it that start 4.5, 3.8, ..., 1.0 periods late; 60-62
    assert tm["overruns"] == int(over.sum()) == 1 + 7 + 3
    assert tm["max_consecutive_overruns"] == _longest_run(over) == 7
    assert tm["missed_deadlines"] == tm["late_over_period"] == int(np.count_nonzero(late >= DT_NS)) == 6
    assert tm["lateness"]["max"] == late.max() * 1e-3 == 4500.0 and tm["lateness"]["p50"] == 0.0
    assert tm["compute"]["max"] == max(compute) * 1e-3 and tm["compute"]["p50"] == tm["control"]["p50"] == 300.0
    assert tm["compute"]["mean"] == pytest.approx(np.mean(compute) * 1e-3, rel=1e-12)
    assert tm["steps"] == K and tm["max_overruns"] == 10**6
    # the status line counts the same overruns (its window, 1 s, holds the whole run)
    assert f" {int(over.sum())} overruns/s" in status_text(runner)


def _overruns_at(first: int, n: int, gap: bool = False):
    """Compute per step: ``n`` consecutive overruns from step ``first`` (each takes the
    period and 1 ns, so it ends past the next deadline by the lateness it started with plus
    1 ns) and, with ``gap``, ``n - 1`` more that end one on-time step before ``first``;
    every other step takes 1 ns (the loop catches up within one step)."""
    over = set(range(first, first + n))
    if gap:
        over |= set(range(first - n, first - 1))

    def compute(k):
        return DT_NS + 1 if k in over else 1
    return compute


@pytest.mark.parametrize("n", [1, 3, 7])
def test_the_run_stops_after_exactly_max_overruns_consecutive_overruns(tele, n):
    """``max_overruns`` = n: n - 1 consecutive overruns, one step on time (the count starts
    again), then n: the stop comes at the step after the n-th of those, no sooner and no
    later; it is safe (the hold follows) and says how many."""
    clock = FakeClock()
    first = 50
    runner, ctrl = _runner(tele, clock, control_ns=_overruns_at(first, n, gap=True),
                           max_overruns=n, hold=0.02, duration=0.5)
    log = runner.run()
    stop = log.meta["stop"]
    assert stop["kind"] == "overrun" and stop["safe"], stop
    assert stop["step"] == first + n and stop["time"] == pytest.approx((first + n) * DT, abs=1e-15)
    assert f"{n} consecutive overruns" in stop["message"] and "\n" not in stop["message"]
    assert log.steps == first + n + 20
    assert log.meta["timing"]["max_consecutive_overruns"] == n
    assert log.meta["timing"]["overruns"] == (2 * n - 1)


def test_an_overrun_stop_releases_the_clutch_holds_the_hand_and_keeps_the_log(tele, tmp_path):
    """The safe stop, step by step: at the step after the last overrun the controller's
    clutch is released (once) and the hand's motion set to zero, the loop runs HOLD more
    seconds (the hand held: the smoothed target is that of a hand whose motion stopped at
    that step), and the log holds every step, through a save and a load."""
    clock = FakeClock()
    motion = (0.0, 0.1, -0.05, 0.0, 0.0, 0.0)
    first, n = 120, rn.MAX_OVERRUNS
    device = Script(clock, at=lambda k: {"motion": motion})
    runner, ctrl = _runner(tele, clock, control_ns=_overruns_at(first, n), duration=2.0, input=device)
    log = runner.run()
    stop = log.meta["stop"]
    k_stop, hold = first + n, int(round(rn.HOLD / DT))
    assert stop["kind"] == "overrun" and stop["safe"] and stop["step"] == k_stop
    assert log.steps == k_stop + hold and runner.stopped.rows == log.steps
    assert ctrl.calls == [(k_stop, "clutch", False)]
    cmd = log["command"]
    assert np.all(cmd[:k_stop, 0] == 1.0) and np.all(cmd[k_stop:, 0] == 0.0)
    ref = HandTarget(False)
    want = np.empty((log.steps, 3))
    for k in range(log.steps):
        ref.motion[:] = motion if k < k_stop else 0.0
        want[k] = ref.step(True, DT)[:3]
    assert np.array_equal(log["hand"], want)
    assert np.abs(ref.raw[:3]).max() > 0.01   # the hand had moved before it was held
    assert device.closed
    assert "clutch OFF k_f 0.80 k_p 1.00" in status_text(runner)
    log.save(tmp_path / "stopped.npz")
    back = rt.Log.load(tmp_path / "stopped.npz")
    assert back.steps == log.steps and back.meta["stop"] == stop
    assert np.array_equal(back["late"], log["late"]) and np.array_equal(back["command"], cmd)


def test_an_overrun_stop_holds_the_slave(tmp_path):
    """The paper's controller (numpy law) on the shipped plant, the hand moving the master
    sideways; the loop stalls until MAX_OVERRUNS consecutive overruns stop it: the slave,
    moving at several cm/s before, comes to rest during the hold (its tool speed at the end
    below 1 % of its peak: the release ramp, a fifth of the 2 s clutch ramp, is over well
    within the 0.6 s hold)."""
    sc = scn.apply_settings(scn.load_scenario("stiff-contact-feedback"), {"task": "position"})
    setup, coupling, plant = live_setup(sc, backend="numpy")
    clock = FakeClock()
    first, n = 400, rn.MAX_OVERRUNS
    stall = _overruns_at(first, n)
    device = Script(clock, at=lambda k: {"motion": (0.0, 0.15, 0.0, 0.0, 0.0, 0.0)})
    runner = RealtimeRunner(setup.tele, setup.controller, plant, setup.q0, setup.dt, input=device, coupling=coupling,
                            duration=5.0, hold=0.6, spin=0.0, clock=clock, sleep=clock.sleep,
                            after_step=lambda k, t, q, v, tau: clock.spend(stall(k)))
    log = runner.run()
    stop = log.meta["stop"]
    k = stop["step"]
    assert stop["kind"] == "overrun" and stop["safe"] and k == first + n
    assert log.steps == k + 600 and np.all(log["command"][k:, 0] == 0.0)
    xdot = np.linalg.norm(log["xdot"][:, 3:6], axis=1)
    assert xdot[:k].max() > 0.03
    assert xdot[-1] < 0.01 * xdot[:k].max()


def test_an_input_error_stops_safely_at_the_step_it_is_seen(tele):
    """The first command carrying an error starts the safe stop at that step (kind
    "input", the device's one-line message), then the hold."""
    clock = FakeClock()
    device = Script(clock, at=lambda k: {"error": "OSError: device unplugged"} if k >= 77 else {})
    runner, ctrl = _runner(tele, clock, input=device, hold=0.01, duration=1.0)
    log = runner.run()
    stop = log.meta["stop"]
    assert stop["kind"] == "input" and stop["safe"] and stop["step"] == 77 and "device unplugged" in stop["message"]
    assert log.steps == 77 + 10 and ctrl.calls == [(77, "clutch", False)]


def test_a_stalled_heartbeat_stops_safely_at_the_first_step_past_the_stall_limit(tele):
    """The device's last heartbeat is the start of step 100; with ``stall`` = 0.2505 s the
    first step whose start is more than that after it is 100 + 251 (on time: t = k dt)."""
    clock = FakeClock()
    device = Script(clock, stall_from=101)
    runner, ctrl = _runner(tele, clock, input=device, stall=0.2505, hold=0.01, duration=1.0)
    log = runner.run()
    stop = log.meta["stop"]
    assert stop["kind"] == "input" and stop["safe"] and "stalled" in stop["message"]
    assert stop["step"] == 100 + 251 and "0.25 s" in stop["message"]
    assert log.steps == 351 + 10 and ctrl.calls == [(351, "clutch", False)]


def test_a_requested_stop_is_safe_from_the_next_step_and_tells_on_stop_once(tele):
    """A hook asks for a safe stop at step 150 (a site whose peer fell silent): it begins
    at step 151 as an overrun's does (the clutch released once, the hold), the log's stop
    has the asked kind and message, ``on_stop`` hears of it once with that Stop; a second
    request changes nothing."""
    clock = FakeClock()
    seen: list[rn.Stop] = []

    def before(k, t, q, v):
        if k >= 150:
            runner.request_stop("peer", f"the slave stopped sending (asked at step {k})")

    runner, ctrl = _runner(tele, clock, hold=0.02, duration=1.0, before_step=before, on_stop=seen.append)
    log = runner.run()
    stop = log.meta["stop"]
    assert (stop["kind"], stop["message"], stop["step"], stop["safe"]) == \
        ("peer", "the slave stopped sending (asked at step 150)", 151, True)
    assert log.steps == 151 + 20 and ctrl.calls == [(151, "clutch", False)]
    assert [(s.kind, s.step, s.safe) for s in seen] == [("peer", 151, True)]
    with pytest.raises(RedteleopError, match="request_stop: kind and message are strings"):
        runner.request_stop("", "why")


def test_quit_stops_before_the_step_it_is_seen_at_without_a_hold(tele):
    """Quit: the log is every completed step, nothing more; the clutch is not touched."""
    clock = FakeClock()
    device = Script(clock, at=lambda k: {"quit": k >= 42})
    runner, ctrl = _runner(tele, clock, input=device, duration=1.0)
    log = runner.run()
    assert log.meta["stop"]["kind"] == "quit" and not log.meta["stop"]["safe"]
    assert log.steps == 42 == log.meta["stop"]["step"] and ctrl.calls == [] and len(ctrl.times) == 42


#: The press counters of the scripted device from each step on (cumulative, as a device
#: counts them); before the run it has already counted presses, which must do nothing.
PRESSES = [(-1, {"clutch": 5, "reflection": 3, "faster": 2, "slower": 1, "home": 4}),
           (10, {"clutch": 6}),                 # a press: released
           (15, {"clutch": 8}),                 # two presses between two reads: no change
           (20, {"clutch": 9}),                 # engaged again
           (30, {"reflection": 4}),             # reflection off
           (35, {"reflection": 5}),             # back on, at the controller's k_f
           (40, {"faster": 3}),                 # k_p x 1.25
           (45, {"faster": 5}),                 # x 1.25^2
           (50, {"slower": 2}),                 # / 1.25
           (55, {"slower": 40}),                # far down: clipped at K_P_RANGE[0]
           (60, {"faster": 60}),                # far up: clipped at K_P_RANGE[1]
           (70, {"home": 5})]                   # the hand target home


def _counters(k: int) -> dict:
    fields: dict = {}
    for at, change in PRESSES:
        if k >= at:
            fields.update(change)
    return fields


def test_presses_act_once_at_the_step_they_are_read(tele):
    """Each new press acts at the step it is read: the clutch toggles per press (two presses
    between reads cancel), the reflection toggles between 0 and the controller's k_f, the
    motion scale steps by K_P_STEP within K_P_RANGE, home sends the raw target home; the
    counts a device had before the run do nothing. The session's command columns record
    what was in effect at every step."""
    clock = FakeClock()
    motion = (0.1, 0.0, 0.0, 0.0, 0.0, 0.0)
    device = Script(clock, at=lambda k: {"motion": motion, **_counters(k)})
    runner, ctrl = _runner(tele, clock, input=device, duration=0.1)
    log = runner.run()
    # (k_p to a few ulps: 1.25^3 / 1.25 need not round to 1.25^2)
    k_p = [K_P_STEP, K_P_STEP ** 3, K_P_STEP ** 2, K_P_RANGE[0], K_P_RANGE[1]]
    want_calls = [(10, "clutch", False), (20, "clutch", True), (30, "reflection", 0.0), (35, "reflection", 0.8),
                  *((at, "motion_scale", value) for at, value in zip((40, 45, 50, 55, 60), k_p))]
    assert [c[:2] for c in ctrl.calls] == [c[:2] for c in want_calls]
    assert [c[2] for c in ctrl.calls] == pytest.approx([c[2] for c in want_calls], rel=1e-15, abs=0)
    want = np.zeros((100, 3))
    want[:, 0] = 1.0
    want[10:20, 0] = 0.0
    want[:, 1] = 0.8
    want[30:35, 1] = 0.0
    want[:, 2] = 1.0
    for at, value in zip((40, 45, 50, 55, 60), k_p):
        want[at:, 2] = value
    assert np.array_equal(log["command"][:, :2], want[:, :2])
    assert log["command"][:, 2] == pytest.approx(want[:, 2], rel=1e-15, abs=0)
    ref = HandTarget(False)
    hand = np.empty((100, 3))
    for k in range(100):
        if k == 70:
            ref.home()
        ref.motion[:] = motion
        hand[k] = ref.step(True, DT)[:3]
    assert np.array_equal(log["hand"], hand)


def test_a_target_device_sets_the_hand_target_itself(tele):
    """A device in TARGET mode (sliders) gives the raw target, not its velocity: the raw
    target is the command from the loop's first step on."""
    clock = FakeClock()
    device = Script(clock, at=lambda k: {"mode": TARGET, "motion": (0.02, -0.01, 0.03, 0.0, 0.0, 0.0)})
    runner, _ = _runner(tele, clock, input=device, duration=0.05)
    log = runner.run()
    assert np.array_equal(runner.hand.raw[:3], [0.02, -0.01, 0.03])
    assert np.all(np.sign(log["hand"][-1]) == [1.0, -1.0, 1.0])


def test_the_prefault_commits_rows_ahead_and_never_rewrites_the_loops(tele):
    """The prefault helper zeroes the rows ahead of the loop and leaves those the loop has
    written (below ``written``) alone; it never writes past the shortest array."""
    a, b = np.full((50, 3), 7.0), np.full(40, 7, dtype=np.int64)
    pre = rn._Prefault([a, b], ahead_rows=10)
    pre.upto(10)
    assert np.all(a[:10] == 0.0) and np.all(a[10:] == 7.0) and np.all(b[:10] == 0) and pre.done == 10
    a[10:15], b[10:15] = 5.0, 5
    pre.upto(25, written=15)
    assert np.all(a[10:15] == 5.0) and np.all(b[10:15] == 5) and np.all(a[15:25] == 0.0) and np.all(a[25:] == 7.0)
    pre.upto(100)
    assert pre.done == 40 and np.all(a[40:] == 7.0) and np.all(a[10:15] == 5.0)


def test_the_prefault_thread_follows_the_loop(tele):
    """Started, the thread keeps the rows up to the loop's latest step + 1 + ahead written
    ahead, skipping the rows the loop may be writing (up to latest + 3)."""
    import time

    class Loop:
        latest = -1
    a = np.full((400, 2), 7.0)
    pre = rn._Prefault([a], ahead_rows=100)
    loop = Loop()
    pre.start(loop)
    try:
        assert pre.done == 100 and np.all(a[:100] == 0.0)
        a[:150] = 5.0          # the loop's rows
        loop.latest = 147
        deadline = time.monotonic() + 60
        while pre.done < 248 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        pre.stop()
    assert pre.done == 248
    assert np.all(a[:150] == 5.0) and np.all(a[150:248] == 0.0) and np.all(a[248:] == 7.0)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "200"])
def test_max_overruns_must_be_a_positive_integer(tele, bad):
    """A stop after 0 overruns (or after "200") is no policy: refused up front."""
    with pytest.raises(RedteleopError, match="max_overruns"):
        _runner(tele, FakeClock(), max_overruns=bad)
