"""What an input device gives the real-time loop, and how it hands it over.

A device is a small class with :meth:`InputDevice.start`, :meth:`InputDevice.read` and
:meth:`InputDevice.close`. Its own thread (or the caller, for a notebook's widgets) polls
the hardware and publishes the latest :class:`Command`, one immutable tuple replaced
whole: the loop's :meth:`~InputDevice.read` is one attribute read, never blocks and never
sees half an update (a single-slot handoff; no lock, the assignment is atomic).

A command carries either a velocity of the hand target (``mode = VELOCITY``: keyboard,
SpaceMouse, gamepad; the loop integrates it at each step) or the target itself (``mode =
TARGET``: sliders), and the buttons as press counters (the loop acts on each new press
once: a toggle of the clutch or of the reflection, a step of the motion scale, home),
plus a heartbeat (``stamp``: when the device last looked at the hardware), which the loop
watches to detect a stalled device, and the error that stopped the device, if any.
"""

from __future__ import annotations

import threading
import time
from typing import Any, NamedTuple, Protocol, runtime_checkable

#: Command modes: the motion is the hand target's velocity, or the hand target itself.
VELOCITY, TARGET = "velocity", "target"
_ZERO6 = (0.0,) * 6
#: A press of the motion scale buttons multiplies k_p by K_P_STEP (or divides), within K_P_RANGE.
K_P_STEP, K_P_RANGE = 1.25, (0.1, 4.0)


class Command(NamedTuple):
    """One snapshot of an input device.

    ``motion``: 6 numbers, world frame: in ``VELOCITY`` mode the hand target's linear
    (m/s) and angular (rad/s) velocity, in ``TARGET`` mode the target's offset from the
    master's home tool point (m) and its rotation vector (rad). The counters count presses
    since the device started: ``clutch`` and ``reflection`` toggle, ``faster`` /
    ``slower`` step the motion scale k_p, ``home`` sends the hand target home. ``quit``:
    the person asked to stop. ``stamp``: ``time.perf_counter()`` of the device's last look
    at the hardware; ``pressed``: ``time.perf_counter_ns()`` of the last key or button
    event that changed the command (0: none yet; for the latency measurement);
    ``error``: a one-line description of the fault that stopped the device."""

    stamp: float = 0.0
    mode: str = VELOCITY
    motion: tuple = _ZERO6
    clutch: int = 0
    reflection: int = 0
    faster: int = 0
    slower: int = 0
    home: int = 0
    quit: bool = False
    pressed: int = 0
    error: str | None = None


@runtime_checkable
class InputDevice(Protocol):
    """What the real-time loop needs of an input device."""

    name: str

    def start(self) -> None:
        """Open the device (and start its polling thread)."""

    def read(self) -> Command:
        """The latest command (cheap, never blocks)."""

    def close(self) -> None:
        """Stop polling and release the device (idempotent)."""


class InputBase:
    """The handoff shared by the shipped devices: ``_publish(**fields)`` (from the device's
    thread) replaces the latest :class:`Command`; :meth:`read` returns it. Subclasses with
    a thread implement :meth:`_poll_once` (look at the hardware once, at most ``period``
    s) and get the thread, the heartbeat and the error report from :meth:`start`."""

    name = "input"
    #: The polling thread's cycle, s (the heartbeat's period when nothing happens).
    period = 0.01

    def __init__(self) -> None:
        self._latest = Command(stamp=time.perf_counter())
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def read(self) -> Command:
        return self._latest

    def _publish(self, **fields: Any) -> None:
        self._latest = self._latest._replace(stamp=time.perf_counter(), **fields)

    def start(self) -> None:
        if self._thread is not None:
            return
        self._open()
        self._publish()   # a fresh heartbeat: the device may have been made long before
        self._thread = threading.Thread(target=self._run, name=f"redteleop-input-{self.name}", daemon=True)
        self._thread.start()

    def _open(self) -> None:
        """Open the hardware (in the caller's thread: an error here is the caller's)."""

    def _poll_once(self) -> None:  # pragma: no cover - every device defines it
        raise NotImplementedError

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._poll_once()
                self._publish()   # the heartbeat
        except Exception as err:  # the loop reads it and stops safely
            self._publish(error=f"{type(err).__name__}: {err}".splitlines()[0])

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._release()

    def _release(self) -> None:
        """Release the hardware (idempotent)."""

    def status(self) -> str:
        """A few words for the status line (e.g. the keyboard's speed)."""
        return ""

    def __enter__(self) -> "InputBase":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
