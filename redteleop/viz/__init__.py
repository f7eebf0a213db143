"""See a run: both arms in one meshcat scene, live or replayed, and a self-contained HTML replay.

The two arms go under the scene nodes ``master`` and ``slave`` at their base placements,
each through its own ``pinocchio.visualize.MeshcatVisualizer`` with its own
``pinocchio.Data`` and ``GeometryData`` (never the controller's). Extras go under
``scene/``: the target xi_1 (46), the operator's hand target, the end-effector traces,
the assist contour (gamma = 1, (51)), the wall and the obstacles of the scenario.

- :class:`Viewer` (:mod:`.viewer`): ``display(q)``, ``play(log, speed)`` at the real rate;
- :class:`LiveView` (:mod:`.live`): a ``simulate`` monitor that only stores the latest
  state; a background thread draws it at <= ``fps`` frames per second (a frame costs
  milliseconds, a control step microseconds, so the loop never waits for the viewer);
- :func:`replay` (:mod:`.playback`): rebuild the teleoperator of a log and play it;
- :func:`write_html_replay` (:mod:`.html_replay`): one HTML file (meshcat's static export
  plus a meshcat animation) that plays in any browser, offline.

Under them: :mod:`.scene` (colours, the scene normalized, placements of its extras),
:mod:`.pipe` (``set_transform`` commands sent in batches) and :mod:`.server`. The meshcat
server (a local zmq + http subprocess, it needs no network) is started when no
``meshcat.Visualizer`` is given, and stopped by ``close()``.
"""

from __future__ import annotations

from .html_replay import replay_overlay, write_html_replay
from .live import TRACE_POINTS, LiveView
from .pipe import pack_set_transform
from .playback import replay, setup_from_log
from .scene import COLORS, ROLES, normalize_scene
from .server import import_meshcat, start_server, stop_server
from .viewer import MESHES, Viewer, visual_model

__all__ = ["COLORS", "MESHES", "ROLES", "TRACE_POINTS", "LiveView", "Viewer", "import_meshcat", "normalize_scene",
           "pack_set_transform", "replay", "replay_overlay", "setup_from_log", "start_server", "stop_server",
           "visual_model", "write_html_replay"]
