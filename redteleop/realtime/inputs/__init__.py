"""Input devices: each a small class of one protocol (:class:`InputDevice`), with its
bindings in its module's docstring.

- :class:`KeyboardInput` (``keyboard``): the terminal's keys, Isaac Lab's layout;
- :class:`WidgetsInput` (``widgets``): Jupyter sliders and toggles (ipywidgets);
- :class:`SpaceMouseInput` (``spacemouse``): a 3Dconnexion SpaceMouse over HID (hidapi);
- :class:`GamepadInput` (``gamepad``): a gamepad (Linux joystick device, or pygame);
- :class:`RecordedInput` (``recorded``): hand targets and commands played back.

The optional ones import their library when opened and say which extra to install when
it is missing.
"""

from ..devices import REGISTRY, make_input
from .base import TARGET, VELOCITY, Command, InputBase, InputDevice
from .gamepad import GamepadInput
from .keyboard import KeyboardInput
from .recorded import RecordedInput
from .spacemouse import SpaceMouseInput
from .widgets import WidgetsInput

__all__ = ["Command", "GamepadInput", "InputBase", "InputDevice", "KeyboardInput", "REGISTRY", "RecordedInput",
           "SpaceMouseInput", "TARGET", "VELOCITY", "WidgetsInput", "make_input"]
