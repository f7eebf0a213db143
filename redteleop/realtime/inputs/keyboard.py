"""The keyboard of a terminal (no display needed): Isaac Lab's ``Se3Keyboard`` bindings.

======================  ==============================================================
W / S, A / D, Q / E      hand target along +x / -x, +y / -y, +z / -z (world frame)
Z / X, T / G, C / V      rotation about +x / -x, +y / -y, +z / -z (pose task)
space                    clutch: release / engage
F                        force reflection off / on (back to the scenario's k_f)
+ (or =) / - (or _)      motion scale k_p up / down (x 1.25, within [0.1, 4])
H                        hand target back home
Esc, Ctrl-C              quit (the log is saved)
======================  ==============================================================

The terminal is put in cbreak mode (``tty.setcbreak``: no line buffering, no echo,
signals kept, so Ctrl-C still raises SIGINT and output still translates newlines) and
restored on exit, on Ctrl-C, on SIGTERM and on an exception (:meth:`KeyboardInput.close`,
called from the loop's ``finally``; an ``atexit`` hook as the last resort).

A terminal gives no key-release events: a held key arrives as a press, then, after the
auto-repeat delay (typically 250-600 ms; X11's default is 660 ms), repeated presses at the
repeat rate (typically 25-33 Hz, 30-40 ms apart). A key counts as *held* while its last
press is recent: within :data:`FIRST_HOLD` (0.6 s) of an isolated press, which bridges the
usual repeat delays so a held key moves without a stutter, and within :data:`REPEAT_HOLD`
(0.1 s, about three repeat intervals) once presses repeat, so the target stops within
0.1 s of the release. A single tap therefore moves the target for 0.6 s (3 cm at the
default 5 cm/s). A held key moves the hand target at ``speed`` (m/s) or ``angular_speed``
(rad/s); the status line shows both.
"""

from __future__ import annotations

import atexit
import os
import select
import sys
import time
from typing import Any

from ...errors import RedteleopError
from .base import VELOCITY, InputBase

#: How long an isolated press counts as held, s (bridges the auto-repeat delay).
FIRST_HOLD = 0.6
#: How long a repeated press counts as held, s (about three auto-repeat intervals).
REPEAT_HOLD = 0.1

#: Motion keys: (index in the 6-vector, sign). Isaac Lab's Se3Keyboard layout.
MOTION_KEYS = {"w": (0, 1.0), "s": (0, -1.0), "a": (1, 1.0), "d": (1, -1.0), "q": (2, 1.0), "e": (2, -1.0),
               "z": (3, 1.0), "x": (3, -1.0), "t": (4, 1.0), "g": (4, -1.0), "c": (5, 1.0), "v": (5, -1.0)}
#: Button keys -> the command counter they increment.
BUTTON_KEYS = {" ": "clutch", "f": "reflection", "+": "faster", "=": "faster", "-": "slower", "_": "slower",
               "h": "home"}
ESC = "\x1b"


def parse_keys(data: bytes) -> list[str]:
    """The keys in one read from the terminal, lower-cased: single characters, ``ESC``
    for a lone Escape; escape sequences (arrow and function keys: ESC [ ... or ESC O x)
    are dropped, not taken for Escape."""
    text = data.decode("latin-1")
    keys, i = [], 0
    while i < len(text):
        ch = text[i]
        if ch == ESC:
            if i + 1 < len(text) and text[i + 1] in "[O":
                j = i + 2
                while j < len(text) and not (text[j].isalpha() or text[j] == "~"):
                    j += 1
                i = j + 1
                continue
            keys.append(ESC)
        else:
            keys.append(ch.lower())
        i += 1
    return keys


class HeldKeys:
    """Which motion keys count as held, from their press times (see the module's note)."""

    def __init__(self, first_hold: float = FIRST_HOLD, repeat_hold: float = REPEAT_HOLD) -> None:
        self.first_hold = float(first_hold)
        self.repeat_hold = float(repeat_hold)
        self._last: dict[str, float] = {}
        self._previous: dict[str, float] = {}

    def press(self, key: str, now: float) -> None:
        self._previous[key] = self._last.get(key, -1e9)
        self._last[key] = now

    def held(self, now: float) -> list[str]:
        out = []
        for key, last in self._last.items():
            repeating = last - self._previous.get(key, -1e9) < self.first_hold
            if now - last < (self.repeat_hold if repeating else self.first_hold):
                out.append(key)
        return out

    def velocity(self, now: float, speed: float, angular_speed: float) -> tuple:
        v = [0.0] * 6
        for key in self.held(now):
            i, sign = MOTION_KEYS[key]
            v[i] = max(-1.0, min(1.0, v[i] + sign))
        return tuple(x * (speed if i < 3 else angular_speed) for i, x in enumerate(v))


class KeyboardInput(InputBase):
    """Keys of the terminal on ``fd`` (default: standard input), bindings in the module's
    table. ``speed`` (m/s), ``angular_speed`` (rad/s): the hand target's speed while a key
    is held."""

    name = "keyboard"

    def __init__(self, speed: float = 0.05, angular_speed: float = 0.5, fd: int | None = None,
                 first_hold: float = FIRST_HOLD, repeat_hold: float = REPEAT_HOLD) -> None:
        super().__init__()
        if not (speed > 0 and angular_speed > 0):
            raise RedteleopError(f"keyboard: speed and angular_speed must be > 0, got {speed}, {angular_speed}")
        self.speed, self.angular_speed = float(speed), float(angular_speed)
        self.fd = sys.stdin.fileno() if fd is None else int(fd)
        self.keys = HeldKeys(first_hold, repeat_hold)
        self._saved: Any = None
        self._counts = {"clutch": 0, "reflection": 0, "faster": 0, "slower": 0, "home": 0}

    def _open(self) -> None:
        import termios
        import tty

        if not os.isatty(self.fd):
            raise RedteleopError("--input keyboard needs a terminal on standard input (run it in a terminal, "
                                 "not through a pipe)")
        self._saved = termios.tcgetattr(self.fd)
        atexit.register(self._release)
        tty.setcbreak(self.fd, termios.TCSANOW)
        self._publish(mode=VELOCITY)

    def _poll_once(self) -> None:
        ready, _, _ = select.select([self.fd], [], [], self.period)
        now = time.perf_counter()
        changed: dict[str, Any] = {}
        if ready:
            data = os.read(self.fd, 256)
            if not data:
                raise RedteleopError("the terminal closed (end of file on standard input)")
            stamp = time.perf_counter_ns()
            for key in parse_keys(data):
                if key == ESC:
                    changed["quit"] = True
                elif key in MOTION_KEYS:
                    self.keys.press(key, now)
                    changed["pressed"] = stamp
                elif key in BUTTON_KEYS:
                    name = BUTTON_KEYS[key]
                    self._counts[name] += 1
                    changed[name] = self._counts[name]
                    changed["pressed"] = stamp
        motion = self.keys.velocity(now, self.speed, self.angular_speed)
        if motion != self._latest.motion or changed:
            self._publish(motion=motion, **changed)

    def _release(self) -> None:
        if self._saved is not None:
            import termios

            saved, self._saved = self._saved, None
            try:
                termios.tcsetattr(self.fd, termios.TCSADRAIN, saved)
            except (termios.error, OSError):  # the terminal is gone: nothing to restore
                pass

    def status(self) -> str:
        held = "".join(sorted(self.keys.held(time.perf_counter()))).upper()
        return f"speed {100 * self.speed:.0f} cm/s {self.angular_speed:.2f} rad/s" + (f" [{held}]" if held else "")
