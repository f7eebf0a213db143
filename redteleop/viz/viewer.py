"""Both arms of a teleoperator in one meshcat scene: :class:`Viewer` displays a
configuration, the markers and traces, and plays a log at the real rate."""

from __future__ import annotations

import time
from typing import Mapping, Sequence

import numpy as np
import pinocchio as pin

from .._checks import as_array
from ..errors import RedteleopError
from ..model import Teleoperator
from ..robot import Arm
from .pipe import TransformPipe
from .scene import COLORS, ROLES, normalize_scene, translation_matrix, wall_transform
from .server import import_meshcat, start_server, stop_server

MESHES = ("visual", "collision")


def visual_model(arm: Arm, meshes: str = "visual") -> pin.GeometryModel:
    """The arm's geometry, reduced and placed like its model: ``"visual"`` meshes
    (``arm.visual_model``) or the much lighter ``"collision"`` meshes (a small HTML replay)."""
    if meshes not in MESHES:
        raise RedteleopError(f"meshes must be one of {list(MESHES)}, got {meshes!r}")
    return arm.visual_model if meshes == "visual" else arm.collision_model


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

        import_meshcat()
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
        self._pipe = TransformPipe(zmq_url) if zmq_url else None
        self._draw_scene()
        self.set_camera()
        self.display(tele.q_home)
        if open:
            self.viewer.open()

    # -- scene ---------------------------------------------------------------------------
    def _draw_scene(self) -> None:
        _, mg, _ = import_meshcat()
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
            v["wall"].set_transform(wall_transform(w["point"], w["normal"]))
        for i, o in enumerate(self.scene.get("objects", [])):
            node = v["objects"][str(i)]
            if o["type"] == "box":
                shape = mg.Box(o["size"].tolist())
            elif o["type"] == "sphere":
                shape = mg.Sphere(float(o["size"][0]))
            else:  # a plane: a thin square through its point
                shape = mg.Box([0.6, 0.6, 0.002])
            node.set_object(shape, mg.MeshLambertMaterial(color=COLORS["wall"], opacity=0.5, transparent=True))
            node.set_transform(wall_transform(o["position"], o["normal"]) if o["type"] == "plane"
                               else translation_matrix(o["position"]))
        for i, o in enumerate(self.scene.get("obstacles", [])):
            node = v["obstacles"][str(i)]
            node.set_object(mg.Sphere(o["radius"]),
                            mg.MeshLambertMaterial(color=COLORS["obstacle"], opacity=0.4, transparent=True))
            node.set_transform(translation_matrix(o["center"]))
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
        _, _, mtf = import_meshcat()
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
        _, mg, _ = import_meshcat()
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
        return node.path.lower(), translation_matrix(p)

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
