"""The status line of a real-time session: time, the loop's period and lateness, the
forces, the clutch and the gains, a few times a second from its own thread.

``StatusLine(stream)`` rewrites one terminal line (carriage return, erase to the end),
as wide as the terminal is at that moment less one column: the least important fields
are shortened and dropped first, the time and the clutch last (:func:`fit`);
``StatusLine(sink=callable)`` hands each line to a callable instead (a notebook's label).
The thread reads the runner's arrays at its last completed step (``runner.latest``) and
never blocks the loop; its own cost is a percentile over the last second of lateness
and a few vector norms per line.
"""

from __future__ import annotations

import shutil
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


class Field:
    """One part of the status line: its forms, longest first, and its rank (0 the most
    important). A field whose last form is empty may be dropped; one whose last form is
    not is only ever shortened."""

    def __init__(self, rank: int, *forms: str) -> None:
        if not forms:
            raise ValueError("a status field needs at least one form")
        if any(len(b) > len(a) for a, b in zip(forms, forms[1:])):
            raise ValueError(f"a status field's forms go from the longest to the shortest: {forms}")
        self.rank, self.forms = int(rank), forms


def fit(fields: list[Field], width: int | None) -> str:
    """The fields, in their order, joined by " | " within ``width`` characters (None: no
    limit). The least important field is shortened through its forms, then dropped, before
    the next one is touched, so what a person steers by (the time, the clutch) goes last;
    a line still too wide is cut."""
    chosen = [0] * len(fields)

    def line() -> str:
        return " | ".join(t for f, i in zip(fields, chosen) if (t := f.forms[i]))

    text = line()
    if width is None:
        return text
    for j in sorted(range(len(fields)), key=lambda j: -fields[j].rank):
        while len(text) > width and chosen[j] < len(fields[j].forms) - 1:
            chosen[j] += 1
            text = line()
    return text[:max(width, 0)]


def status_fields(runner: Any) -> list[Field]:
    """The status line's fields for the runner's last completed step: the time, the loop's
    lateness and overruns over the last second, the forces, the clutch and the gains, the
    input's own words."""
    k = runner.latest
    dt = runner.dt
    n = max(int(WINDOW / dt), 1)
    late = runner.LATE[max(0, k + 1 - n):k + 1]
    p99 = float(np.percentile(late, 99.0)) * 1e-3 if len(late) else float("nan")
    worst = float(late.max()) * 1e-3 if len(late) else float("nan")
    overruns = int(np.count_nonzero(runner.COMPUTE[max(0, k + 1 - n):k + 1] + late > dt * 1e9))
    hand, contact, reflected = forces(runner, k)
    engaged, k_f, k_p = runner.COMMAND[k]
    extra = runner.input.status() if runner.input is not None and hasattr(runner.input, "status") else ""
    t = float(runner.T[k])
    clutch = "on " if engaged else "OFF"
    return [
        Field(0, f"t {t:7.2f} s", f"t {t:.2f} s", f"{t:.1f}s"),
        Field(3, f"{dt * 1e3:g} ms: late p99 {p99:4.0f} us max {worst:5.0f} us, {overruns} overruns/s",
              f"late {p99:.0f}/{worst:.0f} us {overruns} overruns/s", f"{overruns} overruns/s", ""),
        Field(2, f"hand {hand:5.1f} N contact {contact:5.1f} N reflected {reflected:5.1f} N",
              f"hand {hand:.1f} contact {contact:.1f} reflected {reflected:.1f} N",
              f"hand {hand:.0f} contact {contact:.0f} refl {reflected:.0f} N", ""),
        Field(1, f"clutch {clutch} k_f {k_f:.2f} k_p {k_p:.2f}", f"clutch {clutch.strip()} k_f {k_f:.1f} k_p {k_p:.1f}",
              f"clutch {clutch.strip()}"),
        Field(4, extra, ""),
    ]


def status_text(runner: Any, columns: int | None = None) -> str:
    """One status line for the runner's last completed step; with ``columns`` (the
    terminal's width) at most ``columns - 1`` characters, since a line that reaches the last
    column wraps on some terminals and a carriage return cannot redraw a wrapped line."""
    width = None if columns is None else columns - 1
    if runner.latest < 0:
        return fit([Field(0, "starting ...")], width)
    return fit(status_fields(runner), width)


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

    def _text(self) -> str:
        # a sink has no terminal to wrap in; a terminal's width is read at each line, so a
        # window resized during a session gets lines that fit it
        if self.sink is not None:
            return status_text(self._runner)
        return status_text(self._runner, shutil.get_terminal_size().columns)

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
                self._emit(self._text())
                self.lines += 1
            except (OSError, ValueError):  # the terminal went away: nothing to show
                return

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
            try:
                self._emit(self._text(), end="\n")
            except (OSError, ValueError):
                pass
