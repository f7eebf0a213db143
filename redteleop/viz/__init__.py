"""See a run: both arms in one meshcat scene, live or replayed, and a self-contained HTML replay.

The two arms go under the scene nodes ``master`` and ``slave`` at their base placements,
each through its own ``pinocchio.visualize.MeshcatVisualizer`` with its own
``pinocchio.Data`` and ``GeometryData`` (never the controller's). Extras go under
``scene/``: the target xi_1 (46), the operator's hand target, the end-effector traces,
the assist contour (gamma = 1, (51)), the wall and the obstacles of the scenario.

- :class:`Viewer`: ``display(q)``, ``play(log, speed)`` at the real rate;
- :class:`LiveView`: a ``simulate`` monitor that only stores the latest state; a
  background thread draws it at <= ``fps`` frames per second (a frame costs milliseconds,
  a control step microseconds, so the loop never waits for the viewer);
- :func:`replay`: rebuild the teleoperator of a log and play it;
- :func:`write_html_replay`: one HTML file (meshcat's static export plus a meshcat
  animation) that plays in any browser, offline.

The meshcat server (a local zmq + http subprocess, it needs no network) is started when
no ``meshcat.Visualizer`` is given, and stopped by ``close()``.
"""

from __future__ import annotations

import contextlib
import io

import threading
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pinocchio as pin

from .._checks import as_array
from ..errors import RedteleopError
from ..model import Teleoperator
from ..robot import Arm

ROLES = ("master", "slave")
COLORS = {"master": 0x1F77B4, "slave": 0xFF7F0E, "target": 0xD62728, "hand": 0x2CA02C,
          "contour": 0x9467BD, "wall": 0x7F7F7F, "obstacle": 0xD62728}
#: Points kept in a live trace (about 20 s at 30 frames per second).
TRACE_POINTS = 600

MESHES = ("visual", "collision")


def _import_meshcat():
    try:
        import meshcat
        import meshcat.geometry as mg
        import meshcat.transformations as mtf
    except ImportError as err:  # pragma: no cover - meshcat is in the [viz] extra
        raise RedteleopError("the viewer needs meshcat: pip install 'redteleop[viz]'") from err
    return meshcat, mg, mtf


def visual_model(arm: Arm, meshes: str = "visual") -> pin.GeometryModel:
    """The arm's geometry, reduced and placed like its model: ``"visual"`` meshes
    (``arm.visual_model``) or the much lighter ``"collision"`` meshes (a small HTML replay)."""
    if meshes not in MESHES:
        raise RedteleopError(f"meshes must be one of {list(MESHES)}, got {meshes!r}")
    return arm.visual_model if meshes == "visual" else arm.collision_model


def start_server():
    """A ``meshcat.Visualizer`` with its own local server subprocess (works offline)."""
    meshcat, _, _ = _import_meshcat()
    return meshcat.Visualizer()


def stop_server(viewer) -> None:
    """Stop the server subprocess that ``viewer`` started (no-op for a borrowed server)."""
    window = viewer.window
    sock = getattr(window, "zmq_socket", None)
    if sock is not None and not sock.closed:
        sock.close(linger=0)
    proc = getattr(window, "server_proc", None)
    if proc is not None:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def _msgpack_str(text: str) -> bytes:
    raw = text.encode("utf-8")
    n = len(raw)
    if n < 32:
        return bytes([0xA0 | n]) + raw
    if n < 256:
        return bytes([0xD9, n]) + raw
    return bytes([0xDA]) + n.to_bytes(2, "big") + raw


_FLOAT64 = np.dtype([("tag", "u1"), ("value", ">f8")])


def pack_set_transform(path: str, T: np.ndarray) -> bytes:
    """meshcat's ``set_transform`` command, msgpack-encoded: the same bytes as
    ``umsgpack.packb(SetTransform(T, path).lower())`` at a fraction of the cost (the
    live view sends ~25 of them a frame)."""
    rec = np.empty(16, dtype=_FLOAT64)
    rec["tag"] = 0xCB
    rec["value"] = np.asarray(T, dtype=float).T.ravel()   # column-major, as meshcat sends it
    return (b"\x83" + _msgpack_str("type") + _msgpack_str("set_transform") + _msgpack_str("path")
            + _msgpack_str(path) + _msgpack_str("matrix") + b"\xdc\x00\x10" + rec.tobytes())


class _TransformPipe:
    """Sends a batch of set_transform commands to the meshcat server without waiting for
    each reply (a DEALER socket to the server's REP socket): one wait per frame instead of
    one per mesh, which matters most when a simulation holds the GIL."""

    def __init__(self, zmq_url: str):
        import zmq

        self._zmq = zmq
        self.socket: Any = zmq.Context.instance().socket(zmq.DEALER)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.connect(zmq_url)

    def send(self, items: Sequence[tuple[str, np.ndarray]]) -> None:
        for path, T in items:
            self.socket.send_multipart([b"", b"set_transform", path.encode("utf-8"), pack_set_transform(path, T)])
        for _ in items:
            if not self.socket.poll(10000):
                raise RedteleopError("the meshcat server did not answer within 10 s")
            self.socket.recv_multipart()

    def close(self) -> None:
        self.socket.close(linger=0)


def normalize_scene(scene: Mapping | None) -> dict:
    """The scene of a Setup or of ``log.meta["scene"]`` with numpy arrays (a saved log
    holds lists) and without empty entries."""
    out: dict[str, Any] = {}
    if not scene:
        return out
    if scene.get("wall"):
        w = scene["wall"]
        out["wall"] = {"point": np.asarray(w["point"], dtype=float),
                       "normal": np.asarray(w["normal"], dtype=float)}
    if scene.get("obstacles"):
        out["obstacles"] = [{"arm": o.get("arm", "slave"), "center": np.asarray(o["center"], dtype=float),
                             "radius": float(o["radius"])} for o in scene["obstacles"]]
    if scene.get("contour") is not None and len(scene["contour"]):
        out["contour"] = np.asarray(scene["contour"], dtype=float).reshape(-1, 3)
    if scene.get("hand") is not None and hasattr(scene["hand"], "hand"):
        out["hand"] = scene["hand"]
    if scene.get("objects"):  # MujocoPlant's rigid objects (world frame)
        out["objects"] = [{"type": o["type"], "position": np.asarray(o["position"], dtype=float),
                           "size": np.asarray(o["size"], dtype=float), "normal": np.asarray(o["normal"], dtype=float)}
                          for o in scene["objects"]]
    return out


def _wall_transform(point: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """A 4x4 placing a box's local z axis along the wall normal, centred at ``point``."""
    n = normal / np.linalg.norm(normal)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, n)
    s, c = np.linalg.norm(axis), float(z @ n)
    R = np.eye(3) if s < 1e-9 else pin.exp3(axis / s * np.arctan2(s, c))
    if s < 1e-9 and c < 0:
        R = np.diag([1.0, -1.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = point
    return T


def _translation(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


class Viewer:
    """Both arms of ``tele`` in one meshcat scene (nodes ``master`` and ``slave``).

    ``viewer``: an existing ``meshcat.Visualizer`` (a notebook embeds it with
    ``viewer.jupyter_cell()``); without one a local server is started (``close()`` stops
    it). ``scene``: the Setup's scene (wall, obstacles, contour, hand) or
    ``log.meta["scene"]``. ``meshes``: ``"visual"`` or the lighter ``"collision"``.
    Not thread safe: one thread talks to a Viewer at a time.
    """

    def __init__(self, tele: Teleoperator, viewer=None, open: bool = False, scene: Mapping | None = None,
                 meshes: str = "visual"):
        from pinocchio.visualize import MeshcatVisualizer

        _import_meshcat()
        self.tele = tele
        self._owns_server = viewer is None
        self.viewer = start_server() if viewer is None else viewer
        self.scene = normalize_scene(scene)
        self._shown: set[str] = set()   # markers made visible
        self.arms: list = []
        for role, arm in zip(ROLES, tele.arms):
            geom = visual_model(arm, meshes)
            # own Data and GeometryData: displaying never touches the controller's
            mv = MeshcatVisualizer(arm.model, None, geom, data=arm.model.createData(),
                                   visual_data=geom.createData())
            mv.initViewer(viewer=self.viewer, loadModel=False)
            mv.loadViewerModel(rootNodeName=role)
            self.arms.append(mv)
        # meshcat node of every mesh, and the scale pinocchio folds into its transform
        self._nodes = [[(self.viewer[mv.getViewerNodeName(go, pin.GeometryType.VISUAL)].path.lower(),
                         np.asarray(go.meshScale, dtype=float)) for go in mv.visual_model.geometryObjects]
                       for mv in self.arms]
        zmq_url = getattr(self.viewer.window, "zmq_url", None)
        self._pipe = _TransformPipe(zmq_url) if zmq_url else None
        self._draw_scene()
        self.set_camera()
        self.display(tele.q_home)
        if open:
            self.viewer.open()

    # -- scene ---------------------------------------------------------------------------
    def _draw_scene(self) -> None:
        _, mg, _ = _import_meshcat()
        v = self.viewer["scene"]
        v.delete()
        for role, arm in zip(ROLES, self.tele.arms):
            # a flat coloured disc under each base tells the arms apart
            disc = v["bases"][role]
            disc.set_object(mg.Cylinder(0.01, 0.16), mg.MeshLambertMaterial(color=COLORS[role], opacity=0.8,
                                                                             transparent=True))
            T = arm.base.homogeneous.copy()
            T[:3, :3] = T[:3, :3] @ pin.utils.rotate("x", np.pi / 2)  # meshcat cylinders are y-up
            T[2, 3] -= 0.005
            disc.set_transform(T)
        v["target"].set_object(mg.Sphere(0.018), mg.MeshLambertMaterial(color=COLORS["target"]))
        v["target"].set_property("visible", False)
        if "hand" in self.scene:
            v["hand"].set_object(mg.Sphere(0.014), mg.MeshLambertMaterial(color=COLORS["hand"], opacity=0.7,
                                                                           transparent=True))
            v["hand"].set_property("visible", False)
        if "wall" in self.scene:
            w = self.scene["wall"]
            v["wall"].set_object(mg.Box([0.5, 0.5, 0.004]),
                                 mg.MeshLambertMaterial(color=COLORS["wall"], opacity=0.35, transparent=True))
            v["wall"].set_transform(_wall_transform(w["point"], w["normal"]))
        for i, o in enumerate(self.scene.get("objects", [])):
            node = v["objects"][str(i)]
            if o["type"] == "box":
                shape = mg.Box(o["size"].tolist())
            elif o["type"] == "sphere":
                shape = mg.Sphere(float(o["size"][0]))
            else:  # a plane: a thin square through its point
                shape = mg.Box([0.6, 0.6, 0.002])
            node.set_object(shape, mg.MeshLambertMaterial(color=COLORS["wall"], opacity=0.5, transparent=True))
            node.set_transform(_wall_transform(o["position"], o["normal"]) if o["type"] == "plane"
                               else _translation(o["position"]))
        for i, o in enumerate(self.scene.get("obstacles", [])):
            node = v["obstacles"][str(i)]
            node.set_object(mg.Sphere(o["radius"]),
                            mg.MeshLambertMaterial(color=COLORS["obstacle"], opacity=0.4, transparent=True))
            node.set_transform(_translation(o["center"]))
        if "contour" in self.scene:
            pts = self.scene["contour"].T.astype(np.float32)
            v["contour"].set_object(mg.LineLoop(mg.PointsGeometry(pts),
                                                mg.LineBasicMaterial(color=COLORS["contour"], linewidth=3)))

    def set_camera(self, center=None, offset=None) -> None:
        """Look at the world point ``center`` from ``center + offset`` (metres).

        meshcat's orbit controls always look at the scene origin, so the scene (arms,
        extras, grid and axes) is shifted to put ``center`` there; the default frames both
        arms from the front.
        """
        _, _, mtf = _import_meshcat()
        bases = np.array([a.base.translation for a in self.tele.arms])
        spread = max(float(np.ptp(bases[:, 1])), 0.6)
        if center is None:
            center = np.array([bases[:, 0].mean() + 0.3, bases[:, 1].mean(), bases[:, 2].mean() + 0.4])
        if offset is None:
            offset = np.array([0.6 + 0.5 * spread, 0.12 * spread, 0.2 + 0.2 * spread])
        center, offset = np.asarray(center, float), np.asarray(offset, float)
        shift = mtf.translation_matrix(-center)
        for node in ("/Grid", "/Axes"):
            self.viewer[node].set_transform(shift)
        self.viewer.set_transform(shift)
        # the camera sits in meshcat's y-up frame: (x, y, z) world -> (x, z, -y)
        self.viewer["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(offset[0]), float(offset[2]), float(-offset[1])])

    def draw_traces(self, points: Sequence[np.ndarray]) -> None:
        """End-effector paths (world positions, (K, 3) per arm) as lines."""
        _, mg, _ = _import_meshcat()
        for role, p in zip(ROLES, points):
            p = np.asarray(p, dtype=float)
            if len(p) < 2:
                continue
            self.viewer["scene"]["traces"][role].set_object(
                mg.Line(mg.PointsGeometry(p.T.astype(np.float32)),
                        mg.LineBasicMaterial(color=COLORS[role], linewidth=2)))

    def ee_positions(self, log: Mapping) -> tuple[np.ndarray, np.ndarray]:
        """World end-effector positions of both arms over a log (from its task coordinates)."""
        x = np.asarray(log["x"])
        return tuple(self.tele.home_placements[i].translation + x[:, ts][:, :3]
                     for i, ts in enumerate(self.tele.task_slices))

    # -- frames --------------------------------------------------------------------------
    def display(self, q, t: float | None = None, xi_d=None) -> None:
        """Both arms at q (2n); the target xi_1 when ``xi_d`` (2m) is given, the operator's
        hand target at time ``t`` when the scene has one."""
        q = as_array(q, (self.tele.nq,), "q")
        if self._pipe is None:   # a Visualizer without a zmq url: pinocchio's own path
            for mv, s in zip(self.arms, self.tele.q_slices):
                mv.display(q[s])
            items = []
        else:
            items = self._placements(q)
        if xi_d is not None:
            items.append(self._marker("target", self.tele.home_placements[0].translation
                                      + np.asarray(xi_d, dtype=float)[:3]))
        if t is not None and "hand" in self.scene:
            items.append(self._marker("hand", self.scene["hand"].hand(float(t))))
        self._send(items)

    def _marker(self, name: str, p) -> tuple[str, np.ndarray]:
        """(path, transform) of the marker scene/<name> at p; shown on first use."""
        node = self.viewer["scene"][name]
        if name not in self._shown:
            node.set_property("visible", True)
            self._shown.add(name)
        return node.path.lower(), _translation(p)

    def _send(self, items: Sequence[tuple[str, np.ndarray]]) -> None:
        if not items:
            return
        if self._pipe is not None:
            self._pipe.send(items)
        else:
            for path, T in items:
                self.viewer[path].set_transform(T)

    def _placements(self, q: np.ndarray) -> list[tuple[str, np.ndarray]]:
        """(meshcat path, 4x4) of every mesh of both arms at q, each arm with its own Data."""
        out = []
        for mv, nodes, s in zip(self.arms, self._nodes, self.tele.q_slices):
            pin.forwardKinematics(mv.model, mv.data, q[s])
            pin.updateGeometryPlacements(mv.model, mv.data, mv.visual_model, mv.visual_data)
            for (path, scale), M in zip(nodes, mv.visual_data.oMg):
                T = M.homogeneous
                T[:3, :3] = T[:3, :3] * scale   # meshcat applies no mesh scale itself
                out.append((path, T))
        return out

    def show_target(self, xi_d) -> None:
        """The target xi_1 (upper half of xi_d, task coordinates of the master) as a sphere."""
        self._send([self._marker("target", self.tele.home_placements[0].translation
                                 + np.asarray(xi_d, dtype=float)[:3])])

    def ee_world(self) -> tuple[np.ndarray, np.ndarray]:
        """World end-effector positions at the last displayed configuration."""
        out = []
        for mv, arm in zip(self.arms, self.tele.arms):
            pin.updateFramePlacement(arm.model, mv.data, arm.frame_id)
            out.append(mv.data.oMf[arm.frame_id].translation.copy())
        return tuple(out)

    def play(self, log: Mapping, speed: float = 1.0, fps: float = 30.0, traces: bool = True) -> int:
        """Replay a log at ``speed`` x the real rate (frames picked by the wall clock, at
        most ``fps`` a second). Returns the number of frames shown."""
        if speed <= 0 or fps <= 0:
            raise RedteleopError(f"play: speed and fps must be > 0, got speed={speed}, fps={fps}")
        t, q = np.asarray(log["t"]), np.asarray(log["q"])
        if len(t) == 0:
            raise RedteleopError("play: the log is empty")
        xi = np.asarray(log["xi_d"]) if "xi_d" in log else None
        if traces and "x" in log:
            self.draw_traces(self.ee_positions(log))
        period = 1.0 / fps
        start = time.perf_counter()
        frames = 0
        k = 0
        while True:
            sim_t = t[0] + (time.perf_counter() - start) * speed
            k = min(int(np.searchsorted(t, sim_t)), len(t) - 1)
            self.display(q[k], t[k], None if xi is None else xi[k])
            frames += 1
            if k == len(t) - 1:
                break
            time.sleep(max(0.0, start + frames * period - time.perf_counter()))
        return frames

    def jupyter_cell(self, height: int = 420):
        return self.viewer.jupyter_cell(height=height)

    def static_html(self) -> str:
        return self.viewer.static_html()

    def url(self) -> str:
        return self.viewer.url()

    def close(self) -> None:
        """Stop the server if this Viewer started it."""
        if self._pipe is not None:
            self._pipe.close()
            self._pipe = None
        if self._owns_server:
            stop_server(self.viewer)
            self._owns_server = False

    def __enter__(self) -> "Viewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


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


# -- logs --------------------------------------------------------------------------------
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


def _animation(view: Viewer, log: Mapping, fps: float):
    """A meshcat Animation of both arms (and the target, the hand) over the log, sampled at
    ``fps`` frames per simulated second; each arm placed with its own Data."""
    meshcat, _, _ = _import_meshcat()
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
                    _translation(tele.home_placements[0].translation + xi[k, :3]))
            if "hand" in view.scene:
                frame["scene"]["hand"].set_transform(_translation(view.scene["hand"].hand(float(t[k]))))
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
