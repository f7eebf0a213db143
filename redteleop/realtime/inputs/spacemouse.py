"""A 3Dconnexion SpaceMouse over raw HID (optional extra ``spacemouse``: the ``hidapi``
package), no 3Dconnexion driver needed.

The device sends input reports whose first byte is the report ID:

- ID 1: translation x, y, z as three little-endian int16 (bytes 1-6). Newer devices
  (SpaceMouse Wireless, Pro Wireless, Enterprise, the Universal Receiver) also put the
  rotation rx, ry, rz in the same report (bytes 7-12);
- ID 2: rotation rx, ry, rz, three little-endian int16 (bytes 1-6; older devices:
  SpaceNavigator, SpaceMouse Pro, Compact);
- ID 3: the buttons, one bit each from bit 0 of byte 1.

Axes are in the device's HID frame (x right, y toward the user, z down) with a full
deflection of about 350 counts. :func:`decode_report` turns a report into the device's
latest (translation, rotation, buttons); :func:`to_world` maps them to the hand target's
frame, as a person behind the robot's base sees it: push the cap away = +x, left = +y,
lift = +z, and the rotations about the same axes (:data:`AXES`, a proper rotation, so
the angular axes map like the linear ones).

Bindings: the cap moves the hand target at up to ``speed`` m/s and ``angular_speed``
rad/s (a dead zone of 5 % of full deflection); button 1 (left) toggles the clutch,
button 2 (right) the reflection, buttons 3 and 4 (where there are) step the motion scale
up and down. Quit with Ctrl-C in the terminal.
"""

from __future__ import annotations

import struct
import time
from typing import Any

from ...errors import RedteleopError
from .base import VELOCITY, InputBase

#: 3Dconnexion's USB vendor ids (Logitech-era and 3Dconnexion's own).
VENDORS = (0x046D, 0x256F)
#: Full deflection, counts.
FULL_SCALE = 350.0
#: Motion below this fraction of full deflection is ignored.
DEAD_ZONE = 0.05
#: HID axis (x right, y toward the user, z down; rx, ry, rz about them) -> world axis of the
#: hand target (x forward, y left, z up) and sign: x_world = -y_hid, y_world = -x_hid,
#: z_world = -z_hid, and the same for the rotations.
AXES = ((1, -1.0), (0, -1.0), (2, -1.0))
#: Button bit -> the command it presses (bits of byte 1 of report 3).
BUTTONS = {0: "clutch", 1: "reflection", 2: "faster", 3: "slower"}


def _int16s(report: bytes, start: int) -> tuple[int, int, int]:
    return struct.unpack_from("<hhh", bytes(report), start)


def decode_report(report, state: tuple | None = None) -> tuple:
    """The device state after ``report`` (a sequence of ints or bytes, report ID first):
    (translation (3), rotation (3), buttons) in HID counts, HID frame, buttons as an int
    bit mask; ``state`` the state before (report 1 of the old devices carries no rotation,
    report 2 no translation). An unknown report ID leaves the state as it was."""
    trans, rot, buttons = state or ((0, 0, 0), (0, 0, 0), 0)
    data = bytes(report)
    if not data:
        return trans, rot, buttons
    rid = data[0]
    if rid == 1 and len(data) >= 7:
        trans = _int16s(data, 1)
        if len(data) >= 13:
            rot = _int16s(data, 7)
    elif rid == 2 and len(data) >= 7:
        rot = _int16s(data, 1)
    elif rid == 3 and len(data) >= 2:
        buttons = int.from_bytes(data[1:], "little")
    return trans, rot, buttons


def to_world(trans, rot, speed: float, angular_speed: float) -> tuple:
    """The hand target's velocity (6, world frame) for HID counts: each axis scaled by
    :data:`FULL_SCALE`, clipped to [-1, 1], the dead zone removed, mapped by :data:`AXES`."""
    def scale(c):
        x = max(-1.0, min(1.0, c / FULL_SCALE))
        return 0.0 if abs(x) < DEAD_ZONE else x
    out = [0.0] * 6
    for world, (hid, sign) in enumerate(AXES):
        out[world] = speed * sign * scale(trans[hid])
        out[3 + world] = angular_speed * sign * scale(rot[hid])
    return tuple(out)


class SpaceMouseInput(InputBase):
    """The first 3Dconnexion device found (or ``vendor_id``, ``product_id``), read over
    HID in a thread."""

    name = "spacemouse"

    def __init__(self, speed: float = 0.05, angular_speed: float = 0.5, vendor_id: int | None = None,
                 product_id: int | None = None) -> None:
        super().__init__()
        self.speed, self.angular_speed = float(speed), float(angular_speed)
        self.ids = (vendor_id, product_id)
        self._dev: Any = None
        self._state: Any = None
        self._counts = {name: 0 for name in BUTTONS.values()}

    def _open(self) -> None:
        try:
            import hid
        except ImportError as err:
            raise RedteleopError("--input spacemouse needs hidapi: pip install 'redteleop[spacemouse]'") from err
        vid, pid = self.ids
        found = [d for d in hid.enumerate() if (vid is None and d["vendor_id"] in VENDORS)
                 or (d["vendor_id"] == vid and (pid is None or d["product_id"] == pid))]
        if not found:
            raise RedteleopError("no 3Dconnexion SpaceMouse found over HID (plugged in? on Linux, read access to "
                                 "/dev/hidraw*: a udev rule)")
        dev = hid.device()
        try:
            dev.open_path(found[0]["path"])
        except OSError as err:
            raise RedteleopError(f"cannot open the SpaceMouse {found[0].get('product_string')}: {err}") from err
        dev.set_nonblocking(False)
        self._dev = dev
        self._publish(mode=VELOCITY)

    def _poll_once(self) -> None:
        report = self._dev.read(64, int(self.period * 1000))
        if not report:
            return
        old = self._state[2] if self._state else 0
        self._state = decode_report(report, self._state)
        trans, rot, buttons = self._state
        changed: dict[str, Any] = {}
        for bit, name in BUTTONS.items():
            if buttons & (1 << bit) and not old & (1 << bit):   # a press, not a release
                self._counts[name] += 1
                changed[name] = self._counts[name]
        motion = to_world(trans, rot, self.speed, self.angular_speed)
        if motion != self._latest.motion or changed:
            self._publish(motion=motion, pressed=time.perf_counter_ns(), **changed)

    def _release(self) -> None:
        if self._dev is not None:
            dev, self._dev = self._dev, None
            dev.close()

    def status(self) -> str:
        return f"speed {100 * self.speed:.0f} cm/s {self.angular_speed:.2f} rad/s"
