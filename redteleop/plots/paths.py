"""The path panels: both end-effectors in task coordinates, with the scene they move in (the
target, the operator's hand target, the assist contour, the wall, the obstacles, MuJoCo's
objects) cut or projected on the panel's plane."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..model import Teleoperator
from ..sim.scenario import OPERATORS
from .layout import BACKGROUND, legend
from .style import AXES, ROLE_COLORS


def run_scene(log: Mapping, tele: Teleoperator, scene: Mapping | None = None) -> dict:
    """The scene a run's figure draws: ``scene`` (a Setup's) or the log's recorded
    ``meta["scene"]`` (wall, contour, obstacles, MuJoCo objects), and the operator whose
    hand target the path panels draw. A saved log cannot hold the operator object: it is
    rebuilt from the scenario the log records, so a figure of the saved log is the figure
    of the run."""
    meta = getattr(log, "meta", {}) or {}
    out = dict(scene if scene is not None else meta.get("scene") or {})
    if out.get("hand") is None:
        table = (meta.get("scenario") or {}).get("operator", {"type": "none"})
        build = OPERATORS.get(table.get("type", "spring"))
        if build is not None:
            built: dict = {}
            build(tele, table, built)
            if built.get("hand") is not None:
                out["hand"] = built["hand"]
    return out


def _scene_rel(scene: Mapping | None, tele: Teleoperator, log: Mapping) -> dict:
    """The scene in task coordinates (relative to each arm's home end-effector)."""
    out: dict = {}
    if not scene:
        return out
    home_m = np.asarray(tele.home_placements[0].translation)
    home_s = np.asarray(tele.home_placements[1].translation)
    if scene.get("contour") is not None and len(scene["contour"]):
        out["contour"] = np.asarray(scene["contour"], dtype=float).reshape(-1, 3) - home_m
    if scene.get("wall"):
        out["wall"] = (np.asarray(scene["wall"]["point"], dtype=float) - home_s,
                       np.asarray(scene["wall"]["normal"], dtype=float))
    for o in scene.get("obstacles", []) or []:
        home = home_m if o.get("arm") == "master" else home_s
        out.setdefault("obstacles", []).append((np.asarray(o["center"], dtype=float) - home, float(o["radius"])))
    for o in scene.get("objects", []) or []:   # MuJoCo's rigid objects, touched by the slave
        out.setdefault("objects", []).append({"type": o["type"], "position": np.asarray(o["position"], dtype=float)
                                              - home_s, "size": np.asarray(o.get("size", []), dtype=float),
                                              "normal": np.asarray(o.get("normal", [0.0, 0.0, 1.0]), dtype=float)})
    hand = scene.get("hand")
    if hand is not None and hasattr(hand, "hand"):
        t = np.asarray(log["t"])
        ts = t[:: max(len(t) // 400, 1)]
        out["hand"] = np.array([hand.hand(float(tk)) for tk in ts]) - home_m
    return out


def _clip_halfplane(poly: np.ndarray, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The part of a convex polygon where normal . (p - point) <= 0 (one Sutherland-Hodgman pass)."""
    out = []
    d = (poly - point) @ normal
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if d[i] <= 0:
            out.append(poly[i])
        if (d[i] < 0) != (d[j] < 0) and d[i] != d[j]:
            out.append(poly[i] + (poly[j] - poly[i]) * d[i] / (d[i] - d[j]))
    return np.array(out)


#: Smallest side of a path panel's square view, m: a run that hardly moves in a plane (a
#: push straight down, seen from above) shows a still point, not a magnified smear.
MIN_PATH_SPAN = 0.05


def _halfspace(ax, point: np.ndarray, normal: np.ndarray, a: int, b: int, view: np.ndarray, label: str) -> list:
    """The trace of the plane through ``point`` (normal ``normal``) in the panel's plane
    and the shaded inside (normal . (p - point) < 0) within ``view`` (4 corners); nothing
    when the plane is nearly parallel to the panel (it has no line there)."""
    nn = np.array([normal[a], normal[b]])
    if np.linalg.norm(nn) <= 0.3 * np.linalg.norm(normal):
        return []
    nn = nn / np.linalg.norm(nn)
    p = np.array([point[a], point[b]])
    line = ax.axline(tuple(p), tuple(p + np.array([-nn[1], nn[0]])), color=ROLE_COLORS["wall"], lw=4, alpha=0.5,
                     label=f"{label} surface (slave side)")
    line.set_gid(BACKGROUND)
    out = [line]
    inside = _clip_halfplane(view, p, nn)
    if len(inside) >= 3:
        fill, = ax.fill(inside[:, 0], inside[:, 1], color=ROLE_COLORS["wall"], alpha=0.15, lw=0,
                        label=f"inside the {label}")
        fill.set_gid(BACKGROUND)
        out.append(fill)
    return out


def _objects(ax, objects: list, a: int, b: int, view: np.ndarray) -> list:
    """MuJoCo's objects in the panel's plane: a box as its outline projected on the plane,
    a sphere as its outline circle, a plane as a half-space; drawn behind the paths."""
    from matplotlib.patches import Circle, Rectangle

    out = []
    for o in objects:
        c = o["position"]
        patch: Any
        if o["type"] == "box":
            size = o["size"]
            patch = Rectangle((c[a] - size[a] / 2, c[b] - size[b] / 2), size[a], size[b], facecolor=ROLE_COLORS["wall"],
                              alpha=0.25, edgecolor="0.3", lw=1.0, label=f"box {' x '.join(f'{1e2 * v:g}' for v in size)}"
                              " cm (MuJoCo, slave side)")
        elif o["type"] == "sphere":
            patch = Circle((c[a], c[b]), float(o["size"][0]), facecolor=ROLE_COLORS["wall"], alpha=0.25,
                           edgecolor="0.3", lw=1.0, label=f"sphere r = {1e2 * float(o['size'][0]):g} cm (MuJoCo, slave side)")
        else:
            out += _halfspace(ax, c, o["normal"], a, b, view, "MuJoCo plane")
            continue
        patch.set_gid(BACKGROUND)
        patch.set_zorder(0.5)
        ax.add_patch(patch)
        out.append(patch)
    return out


def panel_paths(ax, log: Mapping, tele: Teleoperator, plane: str = "xy", scene: Mapping | None = None) -> None:
    """Both end-effectors in task coordinates (each relative to its home position, so the
    slave's path lies on the master's when they are coordinated), the target xi_1, the
    operator's hand target, the assist contour, the wall and MuJoCo's objects (where they
    cut or project on the plane), the obstacles. A square view of at least
    :data:`MIN_PATH_SPAN`, equal aspect; the legend beside the axes."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle
    from matplotlib.ticker import MaxNLocator

    a, b = (AXES.index(c) for c in plane)
    x = np.asarray(log["x"])
    m = tele.m
    xs = {"master": x[:, :3], "slave": x[:, m:m + 3]}
    extra = _scene_rel(scene, tele, log)
    if "hand" in extra:
        ax.plot(extra["hand"][:, a], extra["hand"][:, b], color=ROLE_COLORS["hand"], lw=1.2, ls=":",
                label="operator's hand target")
    if "contour" in extra:
        c = np.vstack([extra["contour"], extra["contour"][:1]])
        ax.plot(c[:, a], c[:, b], color=ROLE_COLORS["contour"], lw=2, alpha=0.6, label="assist contour (gamma = 1)")
    if "xi_d" in log:
        xi = np.asarray(log["xi_d"])[:, :3]
        ax.plot(xi[:, a], xi[:, b], color=ROLE_COLORS["target"], lw=1, ls="--", label="target xi_1")
    ax.plot(xs["master"][:, a], xs["master"][:, b], color=ROLE_COLORS["master"], lw=1.8, label="master x_m")
    ax.plot(xs["slave"][:, a], xs["slave"][:, b], color=ROLE_COLORS["slave"], lw=1.2, label="slave x_s")
    for role in ("master", "slave"):
        ax.plot(*xs[role][0, [a, b]], "o", color=ROLE_COLORS[role], ms=6)
        ax.plot(*xs[role][-1, [a, b]], "s", color=ROLE_COLORS[role], ms=6)
    for center, radius in extra.get("obstacles", []):
        ax.add_patch(Circle((center[a], center[b]), radius, color="#d62728", alpha=0.2, label="obstacle"))
    shown = [xs["master"][:, [a, b]], xs["slave"][:, [a, b]]]
    shown += [extra[k][:, [a, b]] for k in ("hand", "contour") if k in extra]
    if "wall" in extra:
        shown.append(extra["wall"][0][None, [a, b]])
    # limits from what was drawn (axline and patches do not set them), equal aspect
    pts = np.vstack(shown)
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2 * 1.15, MIN_PATH_SPAN / 2)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_aspect("equal", adjustable="box")
    view = np.array([[mid[0] - half, mid[1] - half], [mid[0] + half, mid[1] - half],
                     [mid[0] + half, mid[1] + half], [mid[0] - half, mid[1] + half]])
    if "wall" in extra:
        _halfspace(ax, extra["wall"][0], extra["wall"][1], a, b, view, "wall")
    _objects(ax, extra.get("objects", []), a, b, view)
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(MaxNLocator(5))
    ax.set_xlabel(f"{plane[0]} relative to home (m)")
    ax.set_ylabel(f"{plane[1]} relative to home (m)")
    handles, labels = ax.get_legend_handles_labels()
    handles += [Line2D([], [], marker="o", ls="", color="0.35", ms=6), Line2D([], [], marker="s", ls="", color="0.35", ms=6)]
    labels += ["start (each arm's colour)", "end"]
    legend(ax, handles, labels, where="right")
    ax.grid(True, alpha=0.3)
