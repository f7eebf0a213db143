"""What a meshcat scene shows besides the arms: the colour of each role and marker, the
scene of a Setup or a log normalized, and the placements of its walls and markers."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import pinocchio as pin

ROLES = ("master", "slave")
COLORS = {"master": 0x1F77B4, "slave": 0xFF7F0E, "target": 0xD62728, "hand": 0x2CA02C,
          "contour": 0x9467BD, "wall": 0x7F7F7F, "obstacle": 0xD62728}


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


def wall_transform(point: np.ndarray, normal: np.ndarray) -> np.ndarray:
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


def translation_matrix(p) -> np.ndarray:
    """A 4x4 moving the origin to ``p``, without rotation."""
    T = np.eye(4)
    T[:3, 3] = p
    return T
