"""The real-time loop: one controller step and one plant step per period of the wall clock.

:class:`RealtimeRunner` runs the paper's controller (``step_into``) against a plant
(``force_into``, ``advance``) at t_k = t_0 + k dt on ``time.perf_counter_ns``: an absolute
schedule (no drift), each step started by sleeping until :data:`SPIN` before its deadline
and spinning the rest. Per step it records, in preallocated arrays (nothing is
allocated in the loop), the lateness (start - deadline), the compute time of the whole
step and of the controller step alone, the hand target and the commands in effect (the
*session*: what a replay needs).

Policy for a late step: it runs at once (the schedule is absolute, so the loop catches up
on the steps it missed; the simulated time stays t_0 + k dt). A step that ends after the
next deadline is an *overrun*; :data:`MAX_OVERRUNS` consecutive overruns (a stall of about
0.2 s at 1 kHz, or a machine that cannot keep the period) stop the run safely: the clutch
is released (``controller.clutch(False)``: the slave comes to rest within a fifth of the
clutch ramp and holds), the loop runs :data:`HOLD` more seconds with the hand target held,
and the log is saved. An input device that reports an error, or whose heartbeat stops for
:data:`STALL` s, stops the run the same way, and so does :meth:`RealtimeRunner.request_stop`
(a hook's or another thread's cause: a site whose peer fell silent). Quit (Esc) and
Ctrl-C stop at once.

Nothing slow runs inside the period: the input device polls in its own thread, the status
line prints from its own thread, the live view draws in its own process; they exchange the
latest values through single-slot handoffs (a tuple, an int, a shared-memory block under a
sequence counter) and the loop never waits for them. Python's GIL still lets any other
Python thread delay the loop: during the run the interpreter's switch interval is lowered
(:data:`SWITCH_INTERVAL`, so a busy thread hands the GIL back within about that long),
the cyclic garbage collector is frozen and disabled, and the loop thread's timer slack is
set to 1 ns (Linux), so a sleep ends on time. What remains is measured
(``benchmarks/realtime.py``, README "Teleoperate it yourself").

The runner knows nothing of where the controller's inputs come from: ``before_step(k, t,
q, v)`` and ``after_step(k, t, q, v, tau)`` hooks run around each controller step. ``q``
and ``v`` are the session's row of step k: a hook may write into them in place (a site
of a split teleoperator puts the other arm's state as last received there, and sends its
own after the step), and the log records what the controller saw. The controller is any
ported controller (``redteleop.controllers.protocol``: ``output_spec``, ``reset``,
``step_into``, ``log_meta``); the clutch, reflection and motion-scale presses need its
``clutch``, ``set_reflection`` and ``set_motion_scale``.
"""

from __future__ import annotations

import gc
import os
import sys
import threading
import time
from typing import Any, Callable, NamedTuple

import numpy as np

from ..controllers.protocol import Clutched, MotionScaled, Reflecting
from ..errors import RedteleopError
from ..model import Teleoperator
from ..plants.protocol import port_plant
from ..sim import logfile
from ..sim.recording import PlantRecorder, divergence_error, keep_partial, log_bytes, rows_kept, run_meta
from ..sim.simulation import Log
from .hand import HandTarget
from .inputs.base import K_P_RANGE, K_P_STEP, TARGET, Command

#: Consecutive overruns that stop a run safely (0.2 s behind at 1 kHz).
MAX_OVERRUNS = 200
#: After a safe stop the loop runs this long (s) with the clutch released and the hand held.
HOLD = 0.5
#: An input device whose heartbeat is older than this (s) has stalled.
STALL = 0.5
#: The interpreter's switch interval during a run (s; CPython's default is 0.005).
SWITCH_INTERVAL = 1e-4
#: The loop sleeps until this long (s) before a deadline, then spins: a sleep can end late
#: by more than the timer's slack (a virtual CPU that idles wakes up late), and the spin
#: absorbs that at the cost of CPU; the lateness per spin is measured by
#: ``benchmarks/realtime.py`` (``benchmarks/results/measurements.md``).
SPIN = 200e-6
#: The longest session a runner preallocates without being told (s).
DEFAULT_DURATION = 600.0

_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30


def _timer_slack(ns: int | None) -> int | None:
    """Set the calling thread's timer slack (Linux prctl) and return the old one; None
    where prctl is unavailable. A sleep ends up to the slack late (50 us by default)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        old = libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
        if ns is not None and libc.prctl(_PR_SET_TIMERSLACK, int(ns), 0, 0, 0) != 0:
            return None
        return int(old)
    except (OSError, AttributeError):
        return None


def _fifo(priority: int | None) -> tuple[Any, str]:
    """Put the calling thread under SCHED_FIFO at ``priority`` (Linux; needs the
    privilege, CAP_SYS_NICE or root); returns (the old policy and parameter, or None, and
    a note: what happened)."""
    if priority is None:
        return None, "not asked"
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return old, f"SCHED_FIFO {int(priority)}"
    except (AttributeError, OSError) as err:   # not Linux, or not permitted: run as before
        return None, f"not available ({getattr(err, 'strerror', None) or err})"


#: The rows of the session's arrays kept written ahead of the loop, s.
PREFAULT_AHEAD = 2.0


class _Prefault:
    """Keeps the session's arrays committed ahead of the loop: a thread writes zeros into
    the rows of the next :data:`PREFAULT_AHEAD` s (``ctypes.memset``, which runs without
    the GIL), so the loop never takes the page fault of a first write, which can cost
    milliseconds (``benchmarks/realtime.py``; ``benchmarks/results/measurements.md``)."""

    def __init__(self, arrays, ahead_rows: int):
        import ctypes

        self._memset = ctypes.memset
        self._arrays = [(a.ctypes.data, a.strides[0], len(a)) for a in arrays if a.size]
        self.ahead = int(ahead_rows)
        self.done = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def upto(self, rows: int, written: int = 0) -> None:
        """Commit the rows below ``rows``, skipping those below ``written`` (the loop's)."""
        rows = min(rows, min(n for _, _, n in self._arrays))
        start = max(self.done, written)
        if rows > start:
            for address, stride, _ in self._arrays:
                self._memset(address + start * stride, 0, (rows - start) * stride)
        self.done = max(self.done, rows)

    def start(self, runner) -> None:
        self.upto(self.ahead)

        def run():
            while not self._stop.wait(0.1):
                k = runner.latest
                self.upto(k + 1 + self.ahead, written=k + 3)
        self._thread = threading.Thread(target=run, name="redteleop-prefault", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


def _thread_usage() -> dict[str, int]:
    """The calling thread's page faults and context switches so far (Linux), or {}."""
    try:
        import resource

        ru = resource.getrusage(resource.RUSAGE_THREAD)
    except (ImportError, AttributeError, OSError):
        return {}
    return {"minor_faults": ru.ru_minflt, "major_faults": ru.ru_majflt, "voluntary_switches": ru.ru_nvcsw,
            "involuntary_switches": ru.ru_nivcsw}


def percentiles(x_ns: np.ndarray) -> dict[str, float]:
    """p50, p99, p99.9, max and mean of a timing array (ns in, us out)."""
    if not len(x_ns):
        return {"p50": float("nan"), "p99": float("nan"), "p99.9": float("nan"), "max": float("nan"),
                "mean": float("nan")}
    p = np.percentile(x_ns, [50.0, 99.0, 99.9]) * 1e-3
    return {"p50": float(p[0]), "p99": float(p[1]), "p99.9": float(p[2]), "max": float(np.max(x_ns)) * 1e-3,
            "mean": float(np.mean(x_ns)) * 1e-3}


class Stop(NamedTuple):
    """Why and where a run stopped: ``kind`` one of "duration", "quit", "interrupt",
    "input", "overrun", "error", or the kind given to :meth:`RealtimeRunner.request_stop`
    ("peer": a site's peer fell silent); ``step``, ``time``: where the cause was seen; ``safe``:
    the clutch was released there and the slave held for the hold period; ``rows``: the
    steps the log holds."""

    kind: str
    message: str
    step: int
    time: float
    safe: bool = False
    rows: int = 0


class RealtimeRunner:
    """Run ``controller`` against ``plant`` in real time, the hand target from ``input``.

    ``tele``, ``controller`` (a :class:`~redteleop.RedundantTeleopController`, or any
    ported controller: module docstring), ``plant`` (:class:`~redteleop.plants.PlantLike`
    whose operator is ``coupling``, a :class:`~redteleop.realtime.VirtualCoupling` on the
    master; ``coupling=None``: the plant's own operator, e.g. a scripted one), ``q0`` (and ``v0``), the
    period ``dt`` (s). ``input``: an :class:`~redteleop.realtime.inputs.InputDevice` (None:
    the hand stays at home). ``duration``: the longest run (s; the session preallocates for
    it; None: :data:`DEFAULT_DURATION`); the person ends it earlier with quit.

    ``view``: an object with ``publish(runner, k)`` and an ``every`` attribute (steps),
    called after every ``every``-th step (:class:`~redteleop.realtime.view.LiveProcess`);
    ``status``: an object with ``start(runner)`` and ``stop()`` (a status line thread).
    ``xi_d0``: the controller's target start (``reset``). ``reflection_on``: the k_f the
    reflection key turns back on (default the controller's, or 1 if that is 0).
    ``max_overruns``, ``hold``, ``stall``: the safe-stop policy (module docstring).
    ``filter_hz``: the hand filter (``redteleop.realtime.hand``). ``gc_off``,
    ``switch_interval``, ``spin``, ``timer_slack``: the loop's measures against jitter
    (``None`` / False: leave the interpreter alone). ``priority``: run the loop thread
    under SCHED_FIFO at this priority (1-99; Linux, needs root or CAP_SYS_NICE; without
    the privilege the run goes on as before and ``meta["timing"]["settings"]`` says so):
    on a loaded machine the scheduler's wake-up latency, not the loop, sets the tail.
    ``before_step``, ``after_step``: hooks around the controller step (module docstring).
    ``on_stop``: called with the :class:`Stop` at the step where a safe stop begins (a
    site's link holds from there, whatever arrives). ``meta``: added to the log's metadata.
    ``start_ns``: the ``time.perf_counter_ns`` of step 0's deadline (two sites of a split
    teleoperator start together; an instant already past starts as soon as the loop is
    ready, as None does). ``clock``, ``sleep``: the loop's
    clock (ns, default ``time.perf_counter_ns``) and sleep (s, default ``time.sleep``), for a
    test that runs the schedule on a fake clock.

    :meth:`run` blocks and returns the :class:`~redteleop.Log`; :meth:`start` runs it in a
    thread (a notebook, whose main thread must stay free for its widgets), :meth:`stop`
    asks it to quit and :meth:`join` returns the log.
    """

    def __init__(self, tele: Teleoperator, controller: Any, plant: Any, q0: Any, dt: float, *, input: Any = None,
                 coupling: Any = None, v0: Any = None, t0: float = 0.0, duration: float | None = None,
                 view: Any = None, status: Any = None, xi_d0: Any = None, reflection_on: float | None = None,
                 max_overruns: int = MAX_OVERRUNS, hold: float = HOLD, stall: float = STALL, filter_hz: float = 3.0,
                 gc_off: bool = True, switch_interval: float | None = SWITCH_INTERVAL, spin: float = SPIN,
                 timer_slack: bool = True, priority: int | None = None,
                 before_step: Callable[[int, float, np.ndarray, np.ndarray], None] | None = None,
                 after_step: Callable[[int, float, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
                 on_stop: Callable[[Stop], None] | None = None,
                 velocity_factor: float = 3.0, torque_factor: float = 5.0, meta: dict | None = None,
                 start_ns: int | None = None, clock: Callable[[], int] | None = None,
                 sleep: Callable[[float], None] | None = None) -> None:
        try:
            dt = float(dt)
        except (TypeError, ValueError) as err:
            raise RedteleopError(f"RealtimeRunner: dt must be a number of seconds, got {dt!r}") from err
        if not (np.isfinite(dt) and dt > 0):
            raise RedteleopError(f"RealtimeRunner: dt must be > 0, got {dt}")
        if abs(getattr(controller, "dt", dt) - dt) > 1e-15:
            raise RedteleopError(f"RealtimeRunner: dt = {dt:g} differs from the controller's dt = {controller.dt:g}")
        spec = getattr(controller, "output_spec", None)
        if not callable(getattr(controller, "step_into", None)) or spec is None:
            raise RedteleopError(f"RealtimeRunner: the controller {type(controller).__name__} has no step_into and "
                                 "output_spec (a ported controller, redteleop.controllers.protocol)")
        if isinstance(max_overruns, bool) or not isinstance(max_overruns, int) or max_overruns < 1:
            raise RedteleopError(f"RealtimeRunner: max_overruns must be an integer >= 1, got {max_overruns!r}")
        duration = DEFAULT_DURATION if duration is None else float(duration)
        if not (np.isfinite(duration) and duration >= dt):
            raise RedteleopError(f"RealtimeRunner: duration must be at least one step dt = {dt:g} s, got {duration}")
        self.tele, self.controller, self.plant, self.dt = tele, controller, plant, dt
        self._plant = port_plant(plant, "RealtimeRunner")
        #: Where each logged output lies in a row of :attr:`OUT`: name -> slice or index.
        self.outputs: dict[str, Any] = dict(spec.fields)
        self._width = int(spec.size)
        self.input, self.coupling, self.view, self.status = input, coupling, view, status
        self.t0 = float(t0)
        self.q0, self.v0 = tele.check_state(q0, np.zeros(tele.nv) if v0 is None else v0, "q0/v0: ")
        self.xi_d0 = xi_d0
        self.max_steps = int(round(duration / dt))
        self.max_overruns, self.hold, self.stall = max_overruns, float(hold), float(stall)
        self.gc_off, self.switch_interval, self.spin, self.timer_slack = gc_off, switch_interval, spin, timer_slack
        self.priority = priority
        self._priority_note = "not asked"
        self.before_step, self.after_step, self.on_stop = before_step, after_step, on_stop
        # a safe stop asked from outside the loop: (kind, message), read once per step
        self._requested: tuple[str, str] | None = None
        self.velocity_factor, self.torque_factor = velocity_factor, torque_factor
        self.extra_meta = dict(meta or {})
        self.start_at_ns = None if start_ns is None else int(start_ns)
        self._clock = time.perf_counter_ns if clock is None else clock
        self._sleep = time.sleep if sleep is None else sleep
        k_f = float(controller.reflection) if isinstance(controller, Reflecting) else 0.0
        self.reflection_on = float(reflection_on) if reflection_on is not None else (k_f if k_f > 0 else 1.0)
        self.hand = HandTarget(tele.task == "pose", filter_hz)
        if coupling is not None and getattr(coupling, "size", self.hand.size) != self.hand.size:
            raise RedteleopError(f"RealtimeRunner: the coupling's target has {coupling.size} values, the "
                                 f"{tele.task} task {self.hand.size}")
        need = log_bytes(self.max_steps, tele, self._width) + self.max_steps * (8 * (self.hand.size + 3) + 24)
        bound = logfile.max_log_bytes()
        if need > bound:
            raise RedteleopError(f"RealtimeRunner: a session of {duration:g} s at dt = {dt:g} would take "
                                 f"{need / 1e9:.2f} GB, over the {bound / 1e9:.2f} GB bound; give a shorter duration")
        #: Index of the last completed step (-1 before the first): what the status line and
        #: the view read (an int: its assignment is the handoff).
        self.latest = -1
        self.stopped: Stop | None = None
        self._quit = threading.Event()
        self._thread: threading.Thread | None = None
        self._result: Log | None = None
        self._error: BaseException | None = None
        self._allocate()

    # -- buffers ---------------------------------------------------------------------------
    def _allocate(self) -> None:
        """Every array the loop writes, for ``max_steps`` steps (np.empty: pages are
        committed as they are first written, so a long maximum costs only what runs)."""
        K, nv = self.max_steps, self.tele.nv
        self.T = np.empty(K)
        self.Q, self.V = np.empty((K + 1, nv)), np.empty((K + 1, nv))
        self.FF = np.zeros((K, nv))
        self.OUT = np.empty((K, self._width))
        self.HAND = np.empty((K, self.hand.size))
        self.COMMAND = np.empty((K, 3))
        self.LATE = np.zeros(K, dtype=np.int64)
        self.COMPUTE = np.zeros(K, dtype=np.int64)
        self.CONTROL = np.zeros(K, dtype=np.int64)
        try:
            self._plant_rec = PlantRecorder(self._plant, K, ("hand", "command", "late", "compute", "control",
                                                             *self.outputs))
        except RedteleopError as err:
            raise RedteleopError(f"RealtimeRunner: {err}") from None
        #: The plant's own signals (its log_keys), a row per step.
        self.PLANT = self._plant_rec.arrays

    # -- public ----------------------------------------------------------------------------
    def run(self) -> Log:
        """Run until the duration, quit or a safe stop; returns the log (a partial one, with
        ``err.log``, when the controller or the plant raises)."""
        self._run()
        assert self._result is not None
        return self._result

    def start(self) -> threading.Thread:
        """:meth:`run` in a thread (returns it); :meth:`join` gives the log."""
        if self._thread is not None:
            raise RedteleopError("RealtimeRunner.start: already started")

        def target():
            try:
                self._run()
            except BaseException as err:  # re-raised by join
                self._error = err
        self._thread = threading.Thread(target=target, name="redteleop-realtime", daemon=True)
        self._thread.start()
        return self._thread

    def stop(self) -> None:
        """Ask the loop to quit at its next step (from any thread)."""
        self._quit.set()

    def request_stop(self, kind: str, message: str) -> None:
        """Ask for a safe stop at the loop's next step (from a hook or any thread), as an
        overrun or a failed input stops it: the clutch released, the hand held for the hold
        period; the log's stop says ``kind`` and ``message``. The first request counts."""
        if not (isinstance(kind, str) and kind and isinstance(message, str)):
            raise RedteleopError(f"RealtimeRunner.request_stop: kind and message are strings, got {kind!r}, "
                                 f"{message!r}")
        if self._requested is None:
            self._requested = (kind, message)

    def join(self, timeout: float | None = None) -> Log | None:
        """Wait for a :meth:`start`-ed run; its log (None if still running after ``timeout``)."""
        if self._thread is None:
            raise RedteleopError("RealtimeRunner.join: not started")
        self._thread.join(timeout)
        if self._thread.is_alive():
            return None
        if self._error is not None:
            err, self._error = self._error, None
            raise err
        return self._result

    @property
    def running(self) -> bool:
        return self.latest >= 0 and self.stopped is None

    # -- the loop --------------------------------------------------------------------------
    def warm_up(self) -> None:
        """One step of everything the loop calls, on scratch memory, before the clock
        starts (:meth:`run` does it first; a site calls it before agreeing on a start):
        numba compiles (or loads) the plant's and the hand's functions at their first call,
        which must not be the loop's first step. The controller steps on a copy (a second
        data of its model) where it has one."""
        ctrl, plant, tele = self.controller, self._plant, self.tele
        tau = np.zeros(tele.nv)
        if callable(getattr(ctrl, "copy", None)):
            scratch_ctrl = ctrl.copy()
            scratch_ctrl.reset(self.q0.copy(), self.v0.copy(), self.t0)
            tau = scratch_ctrl.step_into(self.t0, self.q0, self.v0, np.empty(self._width)).copy()
        F = plant.force_into(self.t0, self.q0, self.v0, np.zeros(tele.nv))
        inf = np.full(tele.nv, np.inf)
        plant.advance(self.q0, self.v0, tau, F, self.dt, inf, inf, np.empty(tele.nv), np.empty(tele.nv))
        scratch = HandTarget(self.hand.pose)
        scratch.step(True, self.dt)
        scratch.step(False, self.dt)

    def _run(self) -> None:
        ctrl, dt = self.controller, self.dt
        self.warm_up()
        self._plant.reset()
        if self.xi_d0 is None:
            ctrl.reset(self.q0.copy(), self.v0.copy(), self.t0)
        else:
            ctrl.reset(self.q0.copy(), self.v0.copy(), self.t0, xi_d0=self.xi_d0)
        engaged = bool(ctrl.engaged) if isinstance(ctrl, Clutched) else True
        k_f = float(ctrl.reflection) if isinstance(ctrl, Reflecting) else 0.0
        k_p = float(ctrl.motion_scale) if isinstance(ctrl, MotionScaled) else 1.0
        device = self.input
        self._load_before = os.getloadavg()
        k = 0
        stop: Stop | None = None
        policy_was = None
        gc_was = gc.isenabled()
        if self.gc_off:   # before the input starts: a full collection of a big process takes a while
            gc.collect()
            gc.freeze()
            gc.disable()
        prefault = _Prefault([self.T, self.Q, self.V, self.FF, self.OUT, self.HAND, self.COMMAND, self.LATE,
                              self.COMPUTE, self.CONTROL, *self.PLANT.values()],
                             int(round(PREFAULT_AHEAD / dt)))
        try:
            if self.view is not None and callable(getattr(self.view, "start", None)):
                self.view.start(self)   # (a process: it keeps the normal policy)
            # SCHED_FIFO from here on: the input's and the status line's threads inherit it,
            # so a thread holding the GIL when the loop wakes is never stuck behind the
            # machine's other work (the GIL would hand the loop that wait)
            policy_was, self._priority_note = _fifo(self.priority)
            prefault.start(self)
            self.Q[0], self.V[0] = self.q0, self.v0
            if device is not None:
                device.start()
            if self.status is not None:
                self.status.start(self)
            stop = self._loop(engaged, k_f, k_p)
        except KeyboardInterrupt as err:
            k = self.latest + 1
            stop = Stop("interrupt", "interrupted", k, self.t0 + k * dt, rows=k)
            self.stopped = stop
            self._result = self._log(k, stop)
            err.log, err.step, err.time = self._result, k, stop.time  # type: ignore[attr-defined]
            raise
        except RedteleopError as err:
            k = rows_kept(err, self.latest + 1)
            stop = Stop("error", str(err).splitlines()[0], k, self.t0 + k * dt, rows=k)
            self.stopped = stop
            self._result = self._log(k, stop)
            keep_partial(err, self._result, k, stop.time)
            raise
        finally:
            self.stopped = self.stopped or stop
            if device is not None:
                device.close()
            if self.status is not None:
                self.status.stop()
            prefault.stop()
            if self.gc_off:
                gc.unfreeze()
                if gc_was:
                    gc.enable()
            if policy_was is not None:
                try:
                    os.sched_setscheduler(0, *policy_was)
                except OSError:
                    pass
            if self.view is not None and callable(getattr(self.view, "stop", None)):
                self.view.stop()
        self._result = self._log(stop.rows, stop)

    def _loop(self, engaged: bool, k_f: float, k_p: float) -> Stop:
        ctrl, plant, tele, dt = self.controller, self._plant, self.tele, self.dt
        dt_ns = int(round(dt * 1e9))
        spin_ns = int(self.spin * 1e9)
        vmax = self.velocity_factor * tele.velocity_limit
        tmax = self.torque_factor * tele.effort_limit
        step_into, force_into, advance = ctrl.step_into, plant.force_into, plant.advance
        T, Q, V, FF, OUT, HAND, COMMAND = self.T, self.Q, self.V, self.FF, self.OUT, self.HAND, self.COMMAND
        LATE, COMPUTE, CONTROL = self.LATE, self.COMPUTE, self.CONTROL
        record_plant = self._plant_rec.record
        plant_signals = bool(self._plant_rec.arrays)   # most plants log nothing of their own
        hand, size = self.hand, self.hand.size
        target = self.coupling.target if self.coupling is not None else np.zeros(size)
        device = self.input
        before, after = self.before_step, self.after_step
        view = self.view
        view_every = int(getattr(view, "every", 0) or 0) if view is not None else 0
        perf_ns, sleep, quit_flag = self._clock, self._sleep, self._quit
        t0, max_steps, hold_steps = self.t0, self.max_steps, max(int(round(self.hold / dt)), 1)
        stall_ns = int(self.stall * 1e9)
        velocity = True
        # what the person's presses can reach: a controller without a clutch, a reflection
        # or a motion scale ignores that press (the log's commands say what was in effect)
        clutched, reflecting, scaled = (isinstance(ctrl, P) for P in (Clutched, Reflecting, MotionScaled))
        last = device.read() if device is not None else Command()
        seen = last            # counters already acted on (presses before the run do nothing)
        if last.mode == TARGET:
            velocity = False
            hand.motion[:] = last.motion
        overruns = consecutive = worst_run = missed = 0
        stopping: Stop | None = None
        stop_at = max_steps
        cpu0, thread0 = time.process_time(), time.thread_time()
        ru0 = _thread_usage()
        # the measures against jitter, undone in the finally below (the collector's in _run)
        switch_was = sys.getswitchinterval()
        slack_was = _timer_slack(1) if self.timer_slack else None
        if self.switch_interval is not None:
            sys.setswitchinterval(self.switch_interval)
        start_ns = perf_ns() + 2 * dt_ns
        if self.start_at_ns is not None:   # an instant agreed with another site (if still ahead)
            start_ns = max(start_ns, self.start_at_ns)
        #: perf_counter_ns of step 0's deadline (step k's is start_ns + k dt).
        self.start_ns = start_ns
        k = 0
        try:
            for k in range(max_steps):
                if k >= stop_at:
                    break
                deadline = start_ns + k * dt_ns
                now = perf_ns()
                if now < deadline:
                    if deadline - now > spin_ns:
                        sleep((deadline - now - spin_ns) * 1e-9)
                    while perf_ns() < deadline:
                        pass
                begin = perf_ns()
                LATE[k] = begin - deadline
                t = t0 + k * dt
                # -- the person: the latest command of the device (k = 0 runs as configured)
                if device is not None and stopping is None:
                    cmd = device.read()
                    if cmd is not last:
                        last = cmd
                        if cmd.error is not None:
                            stopping = Stop("input", f"input {device.name} failed: {cmd.error}", k, t, True)
                        elif cmd.quit:
                            return Stop("quit", "quit", k, t, rows=k)
                        else:
                            velocity = cmd.mode != TARGET
                            m = cmd.motion
                            for i in range(6):
                                hand.motion[i] = m[i]
                            if k > 0:
                                if clutched and cmd.clutch != seen.clutch:
                                    if (cmd.clutch - seen.clutch) % 2:
                                        engaged = not engaged
                                        ctrl.clutch(engaged)
                                if reflecting and cmd.reflection != seen.reflection:
                                    if (cmd.reflection - seen.reflection) % 2:
                                        k_f = 0.0 if k_f > 0.0 else self.reflection_on
                                        ctrl.set_reflection(k_f)
                                steps = (cmd.faster - seen.faster) - (cmd.slower - seen.slower)
                                if scaled and steps:
                                    new = min(max(k_p * K_P_STEP ** steps, K_P_RANGE[0]), K_P_RANGE[1])
                                    if new != k_p:
                                        k_p = new
                                        ctrl.set_motion_scale(k_p)
                                if cmd.home != seen.home:
                                    hand.home()
                                seen = cmd
                    elif begin - int(cmd.stamp * 1e9) > stall_ns:
                        stopping = Stop("input", f"input {device.name} stalled: no update for "
                                        f"{(begin - int(cmd.stamp * 1e9)) * 1e-9:.2f} s", k, t, True)
                if quit_flag.is_set() and stopping is None:
                    return Stop("quit", "stopped", k, t, rows=k)
                if self._requested is not None and stopping is None:
                    stopping = Stop(*self._requested, k, t, True)
                if stopping is not None and stop_at == max_steps:
                    # the safe stop: release the clutch, hold the hand, run hold_steps more
                    # (a controller without a clutch keeps its coupling: only the hand holds)
                    if clutched:
                        engaged = False
                        ctrl.clutch(False)
                    for i in range(6):
                        hand.motion[i] = 0.0
                    velocity = True
                    stop_at = min(k + hold_steps, max_steps)
                    if self.on_stop is not None:
                        self.on_stop(stopping)
                target[:] = hand.step(velocity, dt)[:size]
                HAND[k] = target
                COMMAND[k, 0] = 1.0 if engaged else 0.0
                COMMAND[k, 1] = k_f
                COMMAND[k, 2] = k_p
                T[k] = t
                q, v = Q[k], V[k]
                # -- the controller and the plant
                if before is not None:
                    before(k, t, q, v)
                c0 = perf_ns()
                tau = step_into(t, q, v, OUT[k])
                CONTROL[k] = perf_ns() - c0
                F = force_into(t, q, v, FF[k])
                status = advance(q, v, tau, F, dt, vmax, tmax, Q[k + 1], V[k + 1])
                if plant_signals:
                    record_plant(k)
                if status:
                    self.latest = k
                    raise divergence_error(status, k, t, dt, tau, Q[k + 1], V[k + 1], vmax, tmax, tele,
                                           self.velocity_factor, self.torque_factor)
                if after is not None:
                    after(k, t, q, v, tau)
                self.latest = k
                if view_every and k % view_every == 0:
                    view.publish(self, k)
                end = perf_ns()
                COMPUTE[k] = end - begin
                if end > deadline + dt_ns:   # the next step starts late
                    overruns += 1
                    consecutive += 1
                    if consecutive > worst_run:
                        worst_run = consecutive
                    if consecutive >= self.max_overruns and stopping is None:
                        stopping = Stop("overrun", f"{consecutive} consecutive overruns (the loop could not keep "
                                        f"the period of {dt * 1e3:g} ms)", k + 1, t + dt, True)
                else:
                    consecutive = 0
                if begin - deadline >= dt_ns:
                    missed += 1
            else:
                k = max_steps
            if stopping is not None:
                return stopping._replace(rows=k)
            return Stop("duration", "the session's duration", k, t0 + k * dt, rows=k)
        finally:
            if self.switch_interval is not None:
                sys.setswitchinterval(switch_was)
            if slack_was is not None:
                _timer_slack(slack_was)
            ru1 = _thread_usage()
            self._counts = {"overruns": overruns, "max_consecutive_overruns": worst_run, "missed_deadlines": missed,
                            "cpu_process": time.process_time() - cpu0, "cpu_loop_thread": time.thread_time() - thread0,
                            "wall": (perf_ns() - start_ns) * 1e-9,
                            "loop_thread": {k: ru1[k] - ru0[k] for k in ru0} if ru0 and ru1 else {}}

    # -- the log ---------------------------------------------------------------------------
    def timing(self, n: int) -> dict[str, Any]:
        """The timing statistics of the first ``n`` steps (us), as ``log.meta["timing"]``."""
        dt_ns = self.dt * 1e9
        late, compute, control = self.LATE[:n], self.COMPUTE[:n], self.CONTROL[:n]
        counts = getattr(self, "_counts", {})
        wall = counts.get("wall", float("nan"))
        return {"steps": int(n), "period_us": self.dt * 1e6, "lateness": percentiles(late),
                "compute": percentiles(compute), "control": percentiles(control),
                "overruns": int(counts.get("overruns", 0)),
                "max_consecutive_overruns": int(counts.get("max_consecutive_overruns", 0)),
                "missed_deadlines": int(counts.get("missed_deadlines", 0)),
                "late_over_period": int(np.count_nonzero(late >= dt_ns)),
                "max_overruns": self.max_overruns,
                "cpu_process": counts.get("cpu_process", float("nan")) / wall if wall > 0 else float("nan"),
                "cpu_loop_thread": counts.get("cpu_loop_thread", float("nan")) / wall if wall > 0 else float("nan"),
                "wall_s": wall, "load_before": list(getattr(self, "_load_before", ())),
                "start_ns": int(getattr(self, "start_ns", 0)),
                "loop_thread": counts.get("loop_thread", {}),
                "load_after": list(os.getloadavg()),
                "settings": {"gc_off": bool(self.gc_off), "switch_interval": self.switch_interval,
                             "spin_us": self.spin * 1e6, "timer_slack": bool(self.timer_slack),
                             "priority": self._priority_note,
                             "view": type(self.view).__name__ if self.view is not None else None,
                             "input": getattr(self.input, "name", None)}}

    def _log(self, n: int, stop: Stop) -> Log:
        """The log of the first ``n`` steps: the usual keys (t, q, v, F, tau and the
        controller's signals, the plant's), the session (``hand``: the smoothed hand target
        of each step; ``command``: clutch engaged, k_f, k_p in effect) and the timing per
        step (``late``, ``compute``, ``control``, s); ``meta["timing"]`` the statistics,
        ``meta["stop"]`` why it stopped."""
        ctrl = self.controller
        rows = {"t": self.T[:n], "q": self.Q[:n], "v": self.V[:n], "F": self.FF[:n]}
        for key, where in self.outputs.items():
            rows[key] = np.ascontiguousarray(self.OUT[:n, where])
        rows.update(self._plant_rec.upto(n))
        rows["hand"], rows["command"] = self.HAND[:n], self.COMMAND[:n]
        for key, arr in (("late", self.LATE), ("compute", self.COMPUTE), ("control", self.CONTROL)):
            rows[key] = arr[:n] * 1e-9
        meta = run_meta(self.tele, ctrl.log_meta(), dt=self.dt, duration=n * self.dt, t0=self.t0, steps=n, extra={
            "realtime": True, "timing": self.timing(n),
            "stop": {"kind": stop.kind, "message": stop.message, "step": stop.step, "time": stop.time,
                     "safe": stop.safe},
            "session": {"hand": "hand", "command": "command", "columns": ["engaged", "k_f", "k_p"],
                        "input": getattr(self.input, "name", None), "coupling": self._coupling_meta()}})
        if n:   # the k_f and k_p the session started with (the log_meta's are the model's)
            meta["reflection"], meta["motion_scale"] = float(self.COMMAND[0, 1]), float(self.COMMAND[0, 2])
        meta.update(self.extra_meta)
        return Log(rows, meta, self.tele)

    def _coupling_meta(self) -> dict[str, float] | None:
        c = self.coupling
        if c is None:
            return None
        return {"stiffness": c.stiffness, "damping": c.damping, "rotational_stiffness": c.rotational_stiffness,
                "rotational_damping": c.rotational_damping, "filter_hz": self.hand.omega / (2 * np.pi)}


def run_keeping_partial(runner: "RealtimeRunner", finish: Any, saved: str) -> Any:
    """``runner.run()``; when it stops with an error or Ctrl-C after some steps, the partial
    log goes through ``finish`` (the caller's save) first and the error says where
    (``saved``) before it is raised again."""
    try:
        return runner.run()
    except (RedteleopError, KeyboardInterrupt) as err:
        partial = getattr(err, "log", None)
        if partial is not None and partial.steps:
            finish(partial)
            err.saved = saved  # type: ignore[union-attr]
        raise
