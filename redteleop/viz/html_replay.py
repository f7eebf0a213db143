"""A log as one self-contained HTML file that replays it in any browser, offline: meshcat's
static export, a meshcat animation of both arms, and an overlay naming what is shown."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Mapping

import numpy as np
import pinocchio as pin

from ..errors import RedteleopError
from ..model import Teleoperator
from .playback import setup_from_log
from .scene import COLORS, normalize_scene, translation_matrix
from .server import import_meshcat
from .viewer import Viewer


def _animation(view: Viewer, log: Mapping, fps: float):
    """A meshcat Animation of both arms (and the target, the hand) over the log, sampled at
    ``fps`` frames per simulated second; each arm placed with its own Data."""
    meshcat, _, _ = import_meshcat()
    from meshcat.animation import Animation

    t, q = np.asarray(log["t"]), np.asarray(log["q"])
    xi = np.asarray(log["xi_d"]) if "xi_d" in log else None
    anim = Animation(default_framerate=fps)
    n_frames = max(int(np.floor((t[-1] - t[0]) * fps)) + 1, 1)
    tele = view.tele
    for f in range(n_frames):
        k = min(int(np.searchsorted(t, t[0] + f / fps - 1e-12)), len(t) - 1)
        with anim.at_frame(view.viewer, f) as frame:
            for mv, s in zip(view.arms, tele.q_slices):
                pin.forwardKinematics(mv.model, mv.data, q[k, s])
                pin.updateGeometryPlacements(mv.model, mv.data, mv.visual_model, mv.visual_data)
                for gid, go in enumerate(mv.visual_model.geometryObjects):
                    node = frame[mv.getViewerNodeName(go, pin.GeometryType.VISUAL)]
                    node.set_transform(mv.visual_data.oMg[gid].homogeneous)
                    if not np.allclose(go.meshScale, 1.0):
                        node.set_property("scale", "vector3", list(map(float, go.meshScale)))
            if xi is not None:
                frame["scene"]["target"].set_transform(
                    translation_matrix(tele.home_placements[0].translation + xi[k, :3]))
            if "hand" in view.scene:
                frame["scene"]["hand"].set_transform(translation_matrix(view.scene["hand"].hand(float(t[k]))))
    return anim


def _hex(color: int) -> str:
    return f"#{color:06x}"


def replay_overlay(tele: Teleoperator, log: Mapping, scene: Mapping) -> str:
    """The HTML a replay shows over the 3-D view: which arm is the master (the operator's)
    and which the slave, by the colour of the disc under each base, what the markers are,
    and the simulated time of the frame shown (read from meshcat's animation clock)."""
    import html as _html

    meta = getattr(log, "meta", {}) or {}
    t = np.asarray(log["t"])
    name = (meta.get("scenario") or {}).get("name", "run")
    rows = [f"<b>{_html.escape(str(name))}</b>: {tele.task} task",
            f"<span style='color:{_hex(COLORS['master'])}'>&#9679;</span> master {_html.escape(tele.master.name)}: "
            "the operator's arm (blue disc under its base)",
            f"<span style='color:{_hex(COLORS['slave'])}'>&#9679;</span> slave {_html.escape(tele.slave.name)}: "
            "follows the master (orange disc)"]
    if "xi_d" in log:
        rows.append(f"<span style='color:{_hex(COLORS['target'])}'>&#9679;</span> target xi_1 of the master")
    if "hand" in scene:
        rows.append(f"<span style='color:{_hex(COLORS['hand'])}'>&#9679;</span> operator's hand target")
    if scene.get("wall") or scene.get("objects"):
        rows.append(f"<span style='color:{_hex(COLORS['wall'])}'>&#9632;</span> "
                    + ("wall" if scene.get("wall") else "MuJoCo objects") + " (slave side)")
    rows.append("<span id='redteleop-time'>t = %.3f s</span> of %.3f s" % (t[0], t[-1]))
    box = ("<div id='redteleop-overlay' style='position:fixed;left:12px;top:12px;z-index:10;"
           "font:14px/1.45 sans-serif;background:rgba(255,255,255,0.88);padding:8px 12px;border-radius:4px;"
           "pointer-events:none'>" + "<br>".join(rows) + "</div>")
    clock = ("<script>(function(){var t0=%r,el=document.getElementById('redteleop-time');"
             "function tick(){var a=viewer.animator;if(a){el.textContent='t = '+(t0+a.time).toFixed(3)+' s';}"
             "requestAnimationFrame(tick);}tick();})();</script>" % float(t[0]))
    return box + clock


def write_html_replay(log, path: str | Path, fps: float = 30.0, tele: Teleoperator | None = None,
                      scene: Mapping | None = None, repetitions: int = 1, meshes: str = "visual") -> Path:
    """Write one self-contained HTML file that replays ``log`` in a browser: meshcat's
    static export (viewer code, meshes and scene inlined) with a meshcat animation of both
    arms, the target and the hand at the real rate (play / pause / time slider in the
    meshcat panel), and a legend naming the master and the slave with the simulated time
    of the frame shown (:func:`replay_overlay`). Works offline; a short-lived local meshcat server assembles the file.
    With the Panda's visual meshes the file is ~30 MB (~10 MB zipped); ``meshes="collision"``
    gives a ~2 MB file with coarser arms."""
    if fps <= 0:
        raise RedteleopError(f"write_html_replay: fps must be > 0, got {fps}")
    if len(np.asarray(log["t"])) == 0:
        raise RedteleopError("write_html_replay: the log is empty")
    if tele is None:
        tele, found = setup_from_log(log)
        scene = found if scene is None else scene
    elif scene is None:   # the objects the log records (wall, MuJoCo objects, contour)
        scene = normalize_scene((getattr(log, "meta", {}) or {}).get("scene"))
    path = Path(path)
    # the server only assembles the file: its "open the visualizer at URL" line is noise
    with contextlib.redirect_stdout(io.StringIO()):
        view = Viewer(tele, scene=scene, meshes=meshes)
    with view:
        view.display(np.asarray(log["q"])[0], float(log["t"][0]),
                     np.asarray(log["xi_d"])[0] if "xi_d" in log else None)
        if "x" in log:
            view.draw_traces(view.ee_positions(log))
        view.viewer.set_animation(_animation(view, log, fps), play=True, repetitions=repetitions)
        html = view.static_html()
        overlay = replay_overlay(tele, log, view.scene)
    # the legend and the clock after meshcat's own scripts (they read its ``viewer``)
    at = html.rfind("</body>")
    html = html[:at] + overlay + html[at:] if at >= 0 else html + overlay
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(html, encoding="utf-8")
    return path
