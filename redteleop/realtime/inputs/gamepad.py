"""A gamepad: the Linux joystick device (``/dev/input/js*``, no library needed) or pygame's
joystick (optional extra ``gamepad``, any platform).

Bindings (an Xbox-layout pad as Linux's xpad driver and SDL number it):

=====================  ==========================================================
left stick              hand target forward / back (+x / -x), left / right (+y / -y)
right stick             up / down (+z / -z); left / right: rotation about +z / -z
D-pad                   rotation about +y / -y (up / down), +x / -x (left / right)
A                       clutch: release / engage
B                       force reflection off / on
X                       hand target home
RB / LB                 motion scale k_p up / down
Start                   quit
=====================  ==========================================================

A full stick moves the target at ``speed`` m/s (``angular_speed`` rad/s); a dead zone of
10 % of the travel absorbs the sticks' rest offset.

The Linux joystick API reads 8-byte events (``struct js_event``: u32 time in ms, s16
value, u8 type, u8 number; type 0x01 button, 0x02 axis, or'ed with 0x80 for the initial
state the driver sends on open), decoded by :func:`decode_js_event`; axes run from
-32767 to 32767, sticks positive right and down.
"""

from __future__ import annotations

import os
import select
import struct
import time
from typing import Any

from ...errors import RedteleopError
from .base import VELOCITY, InputBase

JS_EVENT = struct.Struct("<IhBB")
JS_BUTTON, JS_AXIS, JS_INIT = 0x01, 0x02, 0x80
AXIS_MAX = 32767.0
DEAD_ZONE = 0.1
#: Axis numbers: left stick x, y, right stick x, y, D-pad x, y (xpad / SDL).
LEFT_X, LEFT_Y, RIGHT_X, RIGHT_Y, PAD_X, PAD_Y = 0, 1, 3, 4, 6, 7
#: Button number -> the command it presses.
BUTTONS = {0: "clutch", 1: "reflection", 2: "home", 5: "faster", 4: "slower", 7: "quit"}


def decode_js_event(data: bytes) -> tuple[int, int, int, int]:
    """(time_ms, value, type, number) of one 8-byte ``js_event``."""
    if len(data) != JS_EVENT.size:
        raise ValueError(f"a js_event is {JS_EVENT.size} bytes, got {len(data)}")
    return JS_EVENT.unpack(data)


def apply_js_event(axes: dict, buttons: dict, event) -> str | None:
    """Update ``axes`` (number -> value in [-1, 1]) and ``buttons`` (number -> pressed)
    with one decoded event; returns the command a fresh button press (not the driver's
    initial state) asks for, else None."""
    _, value, kind, number = event
    if kind & JS_AXIS:
        axes[number] = max(-1.0, min(1.0, value / AXIS_MAX))
    elif kind & JS_BUTTON:
        was = buttons.get(number, False)
        buttons[number] = bool(value)
        if value and not was and not kind & JS_INIT:
            return BUTTONS.get(number)
    return None


def gamepad_motion(axes: dict, speed: float, angular_speed: float) -> tuple:
    """The hand target's velocity (6, world frame) from the axes (table in the module)."""
    def axis(n):
        x = axes.get(n, 0.0)
        return 0.0 if abs(x) < DEAD_ZONE else x
    return (-axis(LEFT_Y) * speed, -axis(LEFT_X) * speed, -axis(RIGHT_Y) * speed,
            -axis(PAD_X) * angular_speed, -axis(PAD_Y) * angular_speed, -axis(RIGHT_X) * angular_speed)


class GamepadInput(InputBase):
    """The gamepad at ``device`` (default ``/dev/input/js0``; ``backend="pygame"``: the
    first joystick pygame finds)."""

    name = "gamepad"

    def __init__(self, speed: float = 0.05, angular_speed: float = 0.5, device: str = "/dev/input/js0",
                 backend: str = "auto") -> None:
        super().__init__()
        if backend not in ("auto", "js", "pygame"):
            raise RedteleopError(f"gamepad backend must be 'auto', 'js' or 'pygame', got {backend!r}")
        self.speed, self.angular_speed = float(speed), float(angular_speed)
        self.device, self.backend = device, backend
        self._fd: int | None = None
        self._pg: Any = None
        self.axes: dict = {}
        self.buttons: dict = {}
        self._counts = {name: 0 for name in set(BUTTONS.values())}

    def _open(self) -> None:
        use_js = self.backend == "js" or (self.backend == "auto" and os.path.exists(self.device))
        if use_js:
            try:
                self._fd = os.open(self.device, os.O_RDONLY | os.O_NONBLOCK)
            except OSError as err:
                raise RedteleopError(f"cannot open the gamepad {self.device}: {err.strerror}") from err
        else:
            try:
                import pygame
            except ImportError as err:
                raise RedteleopError(f"no gamepad at {self.device}, and the pygame backend needs pygame: "
                                     "pip install 'redteleop[gamepad]'") from err
            pygame.init()
            pygame.joystick.init()
            if pygame.joystick.get_count() == 0:
                raise RedteleopError("no gamepad found (pygame sees no joystick)")
            self._pg = (pygame, pygame.joystick.Joystick(0))
        self._publish(mode=VELOCITY)

    def _press(self, name: str | None, changed: dict) -> None:
        if name is None:
            return
        if name == "quit":
            changed["quit"] = True
            return
        self._counts[name] += 1
        changed[name] = self._counts[name]

    def _poll_once(self) -> None:
        changed: dict = {}
        if self._fd is not None:
            ready, _, _ = select.select([self._fd], [], [], self.period)
            if ready:
                data = os.read(self._fd, 64 * JS_EVENT.size)
                for i in range(0, len(data) - JS_EVENT.size + 1, JS_EVENT.size):
                    self._press(apply_js_event(self.axes, self.buttons, decode_js_event(data[i:i + JS_EVENT.size])),
                                changed)
        else:
            pygame, joy = self._pg
            time.sleep(self.period)
            for ev in pygame.event.get():
                if ev.type == pygame.JOYBUTTONDOWN:
                    self._press(BUTTONS.get(ev.button), changed)
            for n in range(joy.get_numaxes()):
                self.axes[n] = joy.get_axis(n)
            if joy.get_numhats():
                hx, hy = joy.get_hat(0)
                self.axes[PAD_X], self.axes[PAD_Y] = float(hx), float(-hy)
        motion = gamepad_motion(self.axes, self.speed, self.angular_speed)
        if motion != self._latest.motion or changed:
            self._publish(motion=motion, pressed=time.perf_counter_ns(), **changed)

    def _release(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)
        if self._pg is not None:
            pygame, _ = self._pg
            self._pg = None
            pygame.quit()

    def status(self) -> str:
        return f"speed {100 * self.speed:.0f} cm/s {self.angular_speed:.2f} rad/s"
