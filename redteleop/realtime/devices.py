"""The input devices a person drives the master with, by name (``redteleop teleop --input
NAME``), light to import: the command line lists and checks the names without loading a
device. Each entry is a class taking ``speed`` and ``angular_speed``, imported when first
made; a new device is its own module in ``redteleop.realtime.inputs`` and one line here.
(``RecordedInput`` replays a session: it is made from a log, not by name.)"""

from __future__ import annotations

from typing import Any

from ..registry import Registry

#: name -> the device's class ("module:attribute", imported when first made).
REGISTRY: Registry = Registry("input device", {
    "keyboard": "redteleop.realtime.inputs.keyboard:KeyboardInput",
    "widgets": "redteleop.realtime.inputs.widgets:WidgetsInput",
    "spacemouse": "redteleop.realtime.inputs.spacemouse:SpaceMouseInput",
    "gamepad": "redteleop.realtime.inputs.gamepad:GamepadInput",
})


def make_input(name: str, **options: Any) -> Any:
    """The input device registered as ``name``, made with ``options`` (``speed``,
    ``angular_speed``); an unknown name is a RedteleopError listing the known ones."""
    return REGISTRY.make(name, where="--input: ", **options)
