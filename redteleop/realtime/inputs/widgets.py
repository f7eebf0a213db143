"""Jupyter widgets (ipywidgets, extra ``notebooks``): sliders for the hand target, toggles
for the clutch and the reflection, buttons for the motion scale and home, and a live
readout of the forces and the timing.

The sliders give the hand target itself (``TARGET`` mode): x, y, z (m, the offset from the
master's home tool point, world frame) and, in the pose task, rotations about x, y, z (rad,
a rotation vector). The controls act when their value changes, from the browser or from
Python (``inp.sliders["z"].value = -0.05``): a notebook runs the loop in a thread
(``RealtimeRunner.start()``) so that its own thread stays free to deliver the widgets'
events. ``inp.widget`` is the panel to display; ``inp.readout`` the label the status line
writes into (``StatusLine(sink=inp.show)``).
"""

from __future__ import annotations

import time

from ...errors import RedteleopError
from .base import TARGET, InputBase

#: Slider ranges: position (m), rotation (rad).
POSITION_RANGE, ROTATION_RANGE = 0.2, 1.0


class WidgetsInput(InputBase):
    """A panel of ipywidgets for the hand target and the commands; ``task`` "position" or
    "pose" (three rotation sliders more)."""

    name = "widgets"
    period = 0.05

    def __init__(self, task: str = "position") -> None:
        super().__init__()
        try:
            import ipywidgets as w
        except ImportError as err:
            raise RedteleopError("--input widgets needs ipywidgets: pip install 'redteleop[notebooks]'") from err
        self._w = w
        axes = ["x", "y", "z"] + (["rx", "ry", "rz"] if task == "pose" else [])
        self.sliders = {}
        for name in axes:
            r = POSITION_RANGE if name in "xyz" else ROTATION_RANGE
            self.sliders[name] = w.FloatSlider(value=0.0, min=-r, max=r, step=r / 200, description=name,
                                               readout_format=".3f", continuous_update=True)
        self.clutch = w.ToggleButton(value=True, description="clutch engaged", icon="link")
        self.reflection = w.ToggleButton(value=True, description="reflection on", icon="hand-paper-o")
        self.faster = w.Button(description="k_p x1.25")
        self.slower = w.Button(description="k_p /1.25")
        self.home_button = w.Button(description="home")
        self.quit_button = w.Button(description="stop", button_style="danger")
        self.readout = w.HTML(value="<tt>not running</tt>")
        self._counts = {"clutch": 0, "reflection": 0, "faster": 0, "slower": 0, "home": 0}
        for s in self.sliders.values():
            s.observe(self._moved, names="value")
        self.clutch.observe(lambda ch: self._press("clutch", ch), names="value")
        self.reflection.observe(lambda ch: self._press("reflection", ch), names="value")
        self.faster.on_click(lambda b: self._press("faster"))
        self.slower.on_click(lambda b: self._press("slower"))
        self.home_button.on_click(lambda b: self._home())
        self.quit_button.on_click(lambda b: self._publish(quit=True))
        self.widget = w.VBox([w.HBox(list(self.sliders.values())[:3]), *(
            [w.HBox(list(self.sliders.values())[3:])] if task == "pose" else []),
            w.HBox([self.clutch, self.reflection, self.slower, self.faster, self.home_button, self.quit_button]),
            self.readout])
        self._publish(mode=TARGET, motion=self._motion())

    def _motion(self) -> tuple:
        values = [s.value for s in self.sliders.values()]
        return tuple(values + [0.0] * (6 - len(values)))

    def _moved(self, change=None) -> None:
        self._publish(motion=self._motion(), pressed=time.perf_counter_ns())

    def _press(self, name: str, change=None) -> None:
        if name == "clutch":
            self.clutch.description = "clutch engaged" if self.clutch.value else "clutch released"
        if name == "reflection":
            self.reflection.description = "reflection on" if self.reflection.value else "reflection off"
        self._counts[name] += 1
        self._publish(**{name: self._counts[name]}, pressed=time.perf_counter_ns())

    def _home(self) -> None:
        for s in self.sliders.values():   # each slider's observer publishes its new value
            s.value = 0.0

    def _poll_once(self) -> None:
        time.sleep(self.period)   # the widgets push their changes; the thread is the heartbeat

    def show(self, text: str) -> None:
        """Put a status line into the readout (``StatusLine(sink=inp.show)``)."""
        self.readout.value = "<tt>" + text.replace("|", "<br>") + "</tt>"
