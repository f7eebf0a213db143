"""The status line of a real-time session: time, the loop's period and lateness, the
forces, the clutch and the gains, a few times a second from its own thread.

``StatusLine(stream)`` rewrites one terminal line (carriage return, erase to the end);
``StatusLine(sink=callable)`` hands each line to a callable instead (a notebook's label).
The thread reads the runner's arrays at its last completed step (``runner.latest``) and
never blocks the loop; its own cost is a percentile over the last second of lateness
and a few vector norms per line.
"""

from __future__ import annotations

import sys
import threading
from typing import Any, Callable

import numpy as np
import pinocchio as pin

from ..law.feedback import reflection_weight

#: The lines a second.
RATE = 5.0
#: The window of the live lateness statistics, s.
WINDOW = 1.0


def forces(runner: Any, k: int) -> tuple[float, float, float]:
    """(|hand force|, |contact force|, |reflected force|) at step k, N: the coupling's force
    on the master, the environment's on the slave (the plant's truth, for the person's
    eyes only), and k_f w(kappa) |f_e_hat| (the weight of
    ``redteleop.law.feedback.reflection_weight``), the part of the master's push-back that
    reflection adds (the controller's estimate)."""
    coupling = runner.coupling
    hand = float(np.linalg.norm(coupling.wrench[:3])) if coupling is not None else 0.0
    contact = contact_force(runner, k)
    out = runner.outputs
    row = runner.OUT[k]
    m = runner.tele.m
    f_e = row[out["f_hat"]][m:m + 3]
    reflected = float(row[out["k_f"]] * reflection_weight(float(row[out["kappa"]])) * np.linalg.norm(f_e))
    return hand, contact, reflected


def contact_force(runner: Any, k: int) -> float:
    """|contact force| on the slave's tool at step k: the plant's ``contact_force`` when it
    has one (MuJoCo), else the slave's row of F read at its tool point (the force whose
    image J^T f is closest to it)."""
    if "contact_force" in runner.PLANT:
        return float(np.linalg.norm(runner.PLANT["contact_force"][k]))
    tele = runner.tele
    arm, s = tele.slave, tele.slices[1]
    data = runner.__dict__.setdefault("_status_data", arm.create_data())
    J = pin.computeFrameJacobian(arm.model, data, runner.Q[k][s], arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
    return float(np.linalg.norm(np.linalg.lstsq(J.T, runner.FF[k][s], rcond=None)[0]))


def status_text(runner: Any) -> str:
    """One status line for the runner's last completed step."""
    k = runner.latest
    if k < 0:
        return "starting ..."
    dt = runner.dt
    n = max(int(WINDOW / dt), 1)
    late = runner.LATE[max(0, k + 1 - n):k + 1]
    p99 = float(np.percentile(late, 99.0)) * 1e-3 if len(late) else float("nan")
    worst = float(late.max()) * 1e-3 if len(late) else float("nan")
    overruns = int(np.count_nonzero(runner.COMPUTE[max(0, k + 1 - n):k + 1] + late > dt * 1e9))
    hand, contact, reflected = forces(runner, k)
    engaged, k_f, k_p = runner.COMMAND[k]
    extra = runner.input.status() if runner.input is not None and hasattr(runner.input, "status") else ""
    text = (f"t {runner.T[k]:7.2f} s | {dt * 1e3:g} ms: late p99 {p99:4.0f} us max {worst:5.0f} us, "
            f"{overruns} overruns/s | hand {hand:5.1f} N contact {contact:5.1f} N reflected {reflected:5.1f} N | "
            f"clutch {'on ' if engaged else 'OFF'} k_f {k_f:.2f} k_p {k_p:.2f}")
    return text + (f" | {extra}" if extra else "")


class StatusLine:
    """A thread printing :func:`status_text` ``rate`` times a second to ``stream``
    (default stderr), or handing it to ``sink``."""

    def __init__(self, stream: Any = None, sink: Callable[[str], None] | None = None, rate: float = RATE) -> None:
        self.stream = stream
        self.sink = sink
        self.period = 1.0 / float(rate)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.lines = 0

    def start(self, runner: Any) -> None:
        self._runner = runner
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="redteleop-status", daemon=True)
        self._thread.start()

    def _emit(self, text: str, end: str = "") -> None:
        if self.sink is not None:
            self.sink(text)
            return
        stream = self.stream or sys.stderr
        stream.write("\r" + text + "\x1b[K" + end)
        stream.flush()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            if self._runner.latest < 0:
                continue
            try:
                self._emit(status_text(self._runner))
                self.lines += 1
            except (OSError, ValueError):  # the terminal went away: nothing to show
                return

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
            try:
                self._emit(status_text(self._runner), end="\n")
            except (OSError, ValueError):
                pass
