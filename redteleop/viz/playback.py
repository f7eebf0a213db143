"""A saved log played again: the teleoperator and scene it was made with, and its replay
in a meshcat viewer at the real rate."""

from __future__ import annotations

from ..errors import RedteleopError
from ..model import Teleoperator
from .scene import normalize_scene
from .viewer import Viewer


def setup_from_log(log) -> tuple[Teleoperator, dict]:
    """The teleoperator and scene a log was made with: ``redteleop.sim.scenario.from_log``
    when the log records a scenario, else its ``meta["teleoperator"]``."""
    meta = getattr(log, "meta", {}) or {}
    if meta.get("scenario"):
        from ..sim.scenario import from_log

        setup = from_log(log)
        return setup.tele, setup.scene
    tele = getattr(log, "tele", None)
    if tele is None:
        t = meta.get("teleoperator")
        if not t:
            raise RedteleopError("this log records neither a scenario nor a teleoperator: nothing to show it on")
        tele = Teleoperator(t["master"], t["slave"], task=t["task"], bases=t["bases"], delta=0.0,
                            delta_relative=0.0, preflight=False)
    return tele, normalize_scene(meta.get("scene"))


def replay(log, speed: float = 1.0, viewer=None, open: bool = True, wait: bool = True,
           close: bool = True) -> Viewer:
    """Play a log in a meshcat viewer at ``speed`` x the real rate.

    Without ``viewer`` a local server is started, a browser tab opened (``open``) and,
    with ``wait``, the replay waits for a browser to connect (meshcat's ``wait``) so that
    it is seen from the start. ``close`` stops that server at the end.
    """
    tele, scene = setup_from_log(log)
    view = Viewer(tele, viewer=viewer, open=open and viewer is None, scene=scene)
    try:
        if wait and viewer is None:
            print(f"waiting for a browser on {view.url()} ...", flush=True)
            view.viewer.wait()
        view.play(log, speed=speed)
    finally:
        if close:
            view.close()
    return view
