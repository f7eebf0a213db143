"""A run seen while it goes: :class:`LiveView`, the ``simulate`` monitor that keeps only the
latest state and a thread that draws it."""

from __future__ import annotations

import threading
import time
from typing import Mapping

import numpy as np

from ..errors import RedteleopError
from ..model import Teleoperator
from .viewer import Viewer

#: Points kept in a live trace (about 20 s at 30 frames per second).
TRACE_POINTS = 600


class LiveView:
    """A ``simulate`` monitor that shows the run while it goes.

    ``monitor(k, t, q)`` only keeps a copy of the latest (t, q); a daemon thread draws it
    at most ``fps`` times a second, with a growing trace of both end-effectors (and the
    target xi_1 when a ``controller`` with ``signals()`` is given). ``close()`` draws the
    final state and stops the thread (and the server, if this LiveView started it).
    ``wait=True`` blocks until a browser is connected before returning from ``__init__``.
    ``speed``: pace the run to ``speed`` x real time (1.0: one simulated second per wall
    second), so a short fast run is seen moving; None (default) lets it run flat out.
    """

    def __init__(self, tele: Teleoperator, scene: Mapping | None = None, viewer=None, fps: float = 30.0,
                 controller=None, open: bool = False, wait: bool = False, speed: float | None = None):
        if fps <= 0:
            raise RedteleopError(f"LiveView: fps must be > 0, got {fps}")
        if speed is not None and not (isinstance(speed, (int, float)) and 0 < speed < float("inf")):
            raise RedteleopError(f"LiveView: speed must be a positive number or None, got {speed!r}")
        self.speed = speed
        self._start: tuple[float, float] | None = None  # (wall, simulated) time of the first call
        self._owns_viewer = not isinstance(viewer, Viewer)
        self.viewer = viewer if isinstance(viewer, Viewer) else Viewer(tele, viewer=viewer, open=open, scene=scene)
        if wait:
            self.viewer.viewer.wait()
        self.period = 1.0 / fps
        self.controller = controller
        self._latest: tuple | None = None
        self._xi: np.ndarray | None = None
        self._next_xi = 0.0
        self._trace: tuple[list, list] = ([], [])
        self.frames = 0
        self.frame_time = 0.0   # wall time spent drawing, s (frames / frame_time = cost)
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="redteleop-liveview", daemon=True)
        self._thread.start()

    def __call__(self, k: int, t: float, q: np.ndarray) -> None:
        # the control loop's side: one copy and one assignment (atomic under the GIL)
        self._latest = (t, np.array(q, dtype=float))
        if self.speed is not None:  # hold the loop back to speed x real time
            now = time.perf_counter()
            if self._start is None:
                self._start = (now, t)
            ahead = (t - self._start[1]) / self.speed - (now - self._start[0])
            if ahead > 1e-3:
                time.sleep(ahead)
        if self.controller is not None:
            now = time.perf_counter()
            if now >= self._next_xi:
                self._next_xi = now + self.period
                self._xi = np.array(self.controller.signals()["xi_d"], dtype=float)

    def _draw(self, item) -> None:
        t, q = item
        t0 = time.perf_counter()
        self.viewer.display(q, t, self._xi)
        for trace, p in zip(self._trace, self.viewer.ee_world()):
            trace.append(p)
            del trace[:-TRACE_POINTS]
        if self.frames % 8 == 0:   # re-sending a line costs more than a frame: not every frame
            self.viewer.draw_traces([np.array(tr) for tr in self._trace])
        self.frames += 1
        self.frame_time += time.perf_counter() - t0

    def _run(self) -> None:
        shown = None
        try:
            while not self._stop.is_set():
                start = time.perf_counter()
                item = self._latest
                if item is not None and item is not shown:
                    self._draw(item)
                    shown = item
                self._stop.wait(max(0.0, self.period - (time.perf_counter() - start)))
            item = self._latest
            if item is not None and item is not shown:
                self._draw(item)
            self.viewer.draw_traces([np.array(tr) for tr in self._trace])
        except Exception as err:  # keep the simulation alive; report at close()
            self.error = err

    @property
    def frame_cost(self) -> float:
        """Mean wall time of one drawn frame, s."""
        return self.frame_time / self.frames if self.frames else float("nan")

    def close(self, stop_server: bool = True) -> None:
        """Draw the last state, stop the thread; stop the server if this LiveView started it."""
        if self._thread.is_alive():
            self._stop.set()
            self._thread.join(timeout=10)
        if stop_server and self._owns_viewer:
            self.viewer.close()
        if self.error is not None:
            err, self.error = self.error, None
            raise RedteleopError(f"live view failed: {err}") from err

    def __enter__(self) -> "LiveView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
