"""Figures of a run (matplotlib): errors, forces and their estimates, the null-space
velocity, the sub-task, and the end-effector paths.

Every panel function takes ``(ax, log, tele, ...)`` and draws into one Axes; a log
without the signal a panel needs (a baseline controller logs only t, q, v, tau, F, x)
gets the panel with a note instead of a plot. :func:`plot_run` puts them together.
Figures are built with ``matplotlib.figure.Figure`` (no pyplot state, no display needed)
and saved through the Agg canvas.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .analysis.labels import axis_label, describe
from .analysis.metrics import error_norms, joint_margins
from .errors import RedteleopError
from .model import Teleoperator
from .plot_layout import BACKGROUND, legend, settle
from .sim.scenario import OPERATORS

#: Panel key -> title; ``plot_run`` draws them in this order (two columns).
PANELS: dict[str, str] = {
    "errors": "Tracking / coordination errors ||e1||, ||e2|| (46)-(48)",
    "e_N_dot": "Null-space velocity error ||e_N_dot|| (71)",
    "F_master": "F and F_hat per joint: master (user force F_H) (37)",
    "F_slave": "F and F_hat per joint: slave (environment force F_E) (37)",
    "F_T": "Task-space force F_T_bar = S J_f F and its estimate F_T_hat (56), (64)",
    "subtask": "Sub-task y_a and joint-limit margins (77), (78)",
    "paths_xy": "End-effector paths, top view (x-y)",
    "paths_yz": "End-effector paths, front view (y-z)",
    "contact": "Tool-point forces (N): operator on the master, environment on the slave, estimate",
}
ROLE_COLORS = {"master": "#1f77b4", "slave": "#ff7f0e", "target": "#d62728", "hand": "#2ca02c",
               "contour": "#9467bd", "wall": "#7f7f7f"}
_AXES = "xyz"


#: Rows a time-series panel draws at most: a panel is ~700 px wide, and legend placement
#: and rendering cost grows with the vertices.
MAX_POINTS = 3000


class _Thinned(Mapping):
    """Every ``stride``-th row of a log (the last one kept), sliced on access."""

    def __init__(self, log: Mapping, max_points: int = MAX_POINTS):
        self._log = log
        self.meta = getattr(log, "meta", {}) or {}
        K = len(np.asarray(log["t"]))
        stride = max(int(np.ceil(K / max_points)), 1)
        self._rows = np.unique(np.r_[np.arange(0, K, stride), K - 1]) if K else np.arange(0)

    @property
    def full(self) -> Mapping:
        return self._log

    @property
    def rows(self) -> np.ndarray:
        return self._rows

    def __getitem__(self, key):
        return np.asarray(self._log[key])[self._rows]

    def __iter__(self):
        return iter(self._log)

    def __len__(self) -> int:
        return len(self._log)

    def __contains__(self, key) -> bool:
        return key in self._log


def _missing(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"not in this log:\n{what}", ha="center", va="center", transform=ax.transAxes,
            color="0.4", fontsize=10)
    ax.set_xticks([])
    ax.set_yticks([])


def _positive(a: np.ndarray) -> np.ndarray:
    # a log axis cannot show exact zeros (e.g. e at t0 when starting on target)
    return np.where(a > 0, a, np.nan)


def _log_floor(ax, values: np.ndarray, decades: float = 6.0) -> None:
    """Keep a log axis to ``decades`` below the largest value: an exact zero at t0 (a run
    that starts on target) would otherwise stretch it over 15 decades."""
    v = values[np.isfinite(values) & (values > 0)]
    if v.size:
        top = float(v.max())
        ax.set_ylim(max(float(v.min()), top * 10.0 ** -decades) / 1.5, top * 1.5)


def _running_rms(y: np.ndarray, width: int) -> np.ndarray:
    if width <= 1 or len(y) < width:
        return y
    c = np.cumsum(np.concatenate([[0.0], y * y]))
    out = np.sqrt(np.maximum(c[width:] - c[:-width], 0.0) / width)
    return np.concatenate([np.full(width - 1, np.nan), out])


def panel_errors(ax, log: Mapping, tele: Teleoperator) -> None:
    t = np.asarray(log["t"])
    e1, e2 = error_norms(log, tele.m)
    if np.isfinite(e1).any():
        ax.semilogy(t, _positive(e1), color=ROLE_COLORS["master"], label="||e1|| = ||xi_1 - x_m|| (master tracking)")
    ax.semilogy(t, _positive(e2), color=ROLE_COLORS["slave"], label="||e2|| = ||x_s - x_m|| (coordination)")
    if not np.isfinite(e1).any():
        ax.text(0.02, 0.04, "no xi_d in this log: ||e1|| not shown", transform=ax.transAxes, color="0.4")
    _log_floor(ax, np.concatenate([e1[np.isfinite(e1)], e2]))
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("error (m)" if tele.task == "position" else "error (m, rad)")
    legend(ax)
    ax.grid(True, alpha=0.3)


def panel_e_N_dot(ax, log: Mapping, tele: Teleoperator) -> None:
    if "e_N_dot" not in log:
        _missing(ax, "e_N_dot (the paper's controller logs it)")
        return
    # the RMS is taken over every step, then thinned like the other series
    full = getattr(log, "full", log)
    rows = getattr(log, "rows", slice(None))
    t_all = np.asarray(full["t"])
    e = np.asarray(full["e_N_dot"])
    t = t_all[rows]
    total_all = np.linalg.norm(e, axis=1)
    total = total_all[rows]
    dt = float(t_all[1] - t_all[0]) if len(t_all) > 1 else 1.0
    width = max(int(round(0.2 / dt)), 1)   # 200 ms: many periods of the sgn limit cycle
    ax.semilogy(t, _positive(total), color="0.7", lw=0.5, label="||e_N_dot|| both arms, every step")
    for role, s in zip(("master", "slave"), tele.slices):
        rms = _running_rms(np.linalg.norm(e[:, s], axis=1), width)[rows]
        ax.semilogy(t, _positive(rms), color=ROLE_COLORS[role], lw=1.5, label=f"{role} rows, 200 ms RMS")
    ax.semilogy(t, _positive(_running_rms(total_all, width)[rows]), color="k", lw=1.5, label="both arms, 200 ms RMS")
    _log_floor(ax, total, decades=3.0)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("||e_N_dot|| = ||P (g - theta_f)|| (N m s)")
    legend(ax)
    ax.grid(True, alpha=0.3)


def _joint_colors(n: int):
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(j % 10) for j in range(n)]


def _running_mean(y: np.ndarray, width: int) -> np.ndarray:
    """Trailing mean over ``width`` rows along axis 0 (the first rows: over what there is)."""
    if width <= 1 or len(y) < 2:
        return y
    c = np.cumsum(np.concatenate([np.zeros((1,) + y.shape[1:]), y]), axis=0)
    k = np.arange(1, len(y) + 1)
    lo = np.maximum(k - width, 0)
    return (c[k] - c[lo]) / (k - lo).reshape((-1,) + (1,) * (y.ndim - 1))


#: Window of the running mean drawn over the chattering F_hat, s: many sgn
#: periods, short against the forces' own variation.
FORCE_MEAN_WINDOW = 0.05


def _on_intervals(t: np.ndarray, on: np.ndarray, gap: float) -> list[tuple[float, float]]:
    """The [start, end] times where ``on`` holds, intervals closer than ``gap`` merged."""
    if not on.any():
        return []
    edges = np.flatnonzero(np.diff(np.r_[0, on.astype(np.int8), 0]))
    out: list[list[float]] = []
    for a, b in zip(edges[::2], edges[1::2]):
        t0, t1 = float(t[a]), float(t[min(b, len(t) - 1)])
        if out and t0 - out[-1][1] <= gap:
            out[-1][1] = t1
        else:
            out.append([t0, t1])
    return [(a, b) for a, b in out]


#: Colours of the passivity controller's spans, per site (master, slave).
DAMPER_COLORS = ("#bcbd22", "#17becf")


def _damper_spans(ax, log: Mapping, site: int) -> list:
    """Shade the times the passivity controller of ``site`` (0 master, 1 slave) damps its
    arm (from every step, not the thinned rows): that site's observer (37) sees the damper
    as one more external force, so its F_hat moves there while the true F does not.
    Returns the legend handle it drew (none when the damper never acted)."""
    full = getattr(log, "full", log)
    if "alpha_pc" not in full:
        return []
    t = np.asarray(full["t"])
    spans = _on_intervals(t, np.asarray(full["alpha_pc"])[:, site] > 0, 0.005 * float(t[-1] - t[0]))
    out = []
    for k, (a, b) in enumerate(spans):
        art = ax.axvspan(a, b, color=DAMPER_COLORS[site], alpha=0.25, lw=0,
                         label="passivity damper on" if k == 0 else None)
        art.set_gid(BACKGROUND)
        if k == 0:
            out.append(art)
    return out


def panel_forces(ax, log: Mapping, tele: Teleoperator, arm: int) -> None:
    t = np.asarray(log["t"])
    s = tele.slices[arm]
    F = np.asarray(log["F"])[:, s]
    colors = _joint_colors(F.shape[1])
    has_hat = "F_hat" in log
    if has_hat:
        # the estimate chatters (sgn terms): the raw trace faint, and its 50 ms
        # running mean, taken over every step before thinning, on top
        full = getattr(log, "full", log)
        rows = getattr(log, "rows", slice(None))
        t_all = np.asarray(full["t"])
        dt = float(t_all[1] - t_all[0]) if len(t_all) > 1 else 1.0
        Fh_all = np.asarray(full["F_hat"])[:, s]
        mean = _running_mean(Fh_all, max(int(round(FORCE_MEAN_WINDOW / dt)), 1))[rows]
        Fh = Fh_all[rows]
        for j in range(F.shape[1]):
            ax.plot(t, Fh[:, j], color=colors[j], lw=0.5, alpha=0.2)
            ax.plot(t, mean[:, j], color=colors[j], lw=1.0)
    for j in range(F.shape[1]):
        ax.plot(t, F[:, j], color=colors[j], lw=1.6, ls="--", label=f"joint {j + 1}")
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    handles += [Line2D([], [], color="k", ls="--", lw=1.6), Line2D([], [], color="k", lw=1.0),
                Line2D([], [], color="k", lw=0.5, alpha=0.2)]
    labels += ["F true (hidden)", f"F_hat {FORCE_MEAN_WINDOW * 1e3:.0f} ms mean" if has_hat else "F_hat: not in log",
               "F_hat every step"]
    spans = _damper_spans(ax, log, arm)
    handles += spans
    labels += [a.get_label() for a in spans]
    legend(ax, handles, labels, where="below", ncol=5)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("joint force (N m)")
    ax.grid(True, alpha=0.3)


def panel_task_forces(ax, log: Mapping, tele: Teleoperator) -> None:
    if "F_T_hat" not in log:
        _missing(ax, "F_T_hat (the paper's controller logs it)")
        return
    t = np.asarray(log["t"])
    Fb = np.asarray(log["F_T_bar"])
    Fh = np.asarray(log["F_T_hat"])
    m = tele.m
    names = [f"{a}" for a in _AXES] + (["rx", "ry", "rz"] if m == 6 else [])
    colors = _joint_colors(2 * m)
    for c in range(2 * m):
        ax.plot(t, Fh[:, c], color=colors[c], lw=0.6, alpha=0.55)
    for c in range(2 * m):
        half = "F_T,m" if c < m else "F_T,m - F_T,s"
        ax.plot(t, Fb[:, c], color=colors[c], lw=1.6, ls="--", label=f"{half} {names[c % m]}")
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    handles += [Line2D([], [], color="k", ls="--", lw=1.6), Line2D([], [], color="k", lw=0.6, alpha=0.55)]
    labels += ["F_T_bar (true)", "F_T_hat (observer)"]
    for site in (0, 1):
        spans = _damper_spans(ax, log, site)
        handles += spans
        labels += [f"{('master', 'slave')[site]} site's damper on" for a in spans]
    legend(ax, handles, labels, where="below", ncol=4 if m == 3 else 5)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("task force J_f F (m/s^2)" if m == 3 else "task force J_f F (m/s^2, rad/s^2)")
    ax.grid(True, alpha=0.3)


def panel_subtask(ax, log: Mapping, tele: Teleoperator) -> None:
    t = np.asarray(log["t"])
    margins = joint_margins(np.asarray(log["q"]), tele)
    lines = []
    if "y_a" in log:
        lines += ax.plot(t, np.asarray(log["y_a"]).reshape(len(t), -1)[:, 0], color="k", lw=1.5,
                         label="y_a = y_a1 + y_a2 (left axis)")
        ax.set_ylabel("y_a (dimensionless)")
    else:
        ax.text(0.02, 0.9, "no y_a in this log", transform=ax.transAxes, color="0.4")
        ax.set_yticks([])
    ax2 = ax.twinx()
    # the master wide and pale under the slave's dashed line: two arms with the same
    # margin (a symmetric start) both stay visible
    styles: dict[str, dict[str, Any]] = {"master": {"lw": 4.0, "alpha": 0.45}, "slave": {"lw": 1.4, "ls": "--"}}
    for role, s in zip(("master", "slave"), tele.slices):
        mm = margins[:, s]
        worst = int(np.argmin(mm.min(axis=0)))
        lines += ax2.plot(t, mm.min(axis=1), color=ROLE_COLORS[role], **styles[role],
                          label=f"{role}: min joint-limit margin, closest joint {worst + 1} (right axis)")
    ax2.set_ylabel("margin to nearest limit (fraction of range)")
    ax2.set_ylim(0.0, 0.5)
    ax.set_xlabel("time t (s)")
    # on the twin, drawn last: a legend of the first axes would sit under the twin's lines
    legend(ax2, lines, [ln.get_label() for ln in lines])
    ax.grid(True, alpha=0.3)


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

    a, b = (_AXES.index(c) for c in plane)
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


def panel_contact(ax, log: Mapping, tele: Teleoperator) -> None:
    """|f_h| (the operator's force at the master's tool point) and |f_e| (the
    environment's at the slave's), from the plant's logged truth through the dynamically
    consistent inverse, and the controller's estimate |f_e_hat| (50 ms running mean): what
    the operator feels against what the environment receives."""
    from .analysis.contact import tool_forces

    if not {"q", "v", "F"} <= set(log):
        _missing(ax, "q, v, F")
        return
    full = getattr(log, "full", log)
    stride = max(len(full["t"]) // 1500, 1)
    tf = tool_forces(full, tele, stride)
    ax.plot(tf.t, np.linalg.norm(tf.operator, axis=1), color=ROLE_COLORS["hand"], lw=1.2, label="|f_h| operator")
    ax.plot(tf.t, np.linalg.norm(tf.environment, axis=1), color=ROLE_COLORS["slave"], lw=1.2, label="|f_e| environment")
    if "f_hat" in full:
        m = tele.m
        t = np.asarray(full["t"])
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        # the mean of the vector, then its norm: the norm of zero-mean sgn chatter is not zero
        est = _running_mean(np.asarray(full["f_hat"])[:, m:m + 3], max(int(round(FORCE_MEAN_WINDOW / dt)), 1))
        mean = np.linalg.norm(est, axis=1)
        ax.plot(t[::stride], mean[::stride], color=ROLE_COLORS["slave"], lw=0.8, ls="--",
                label=f"|f_e_hat| estimate ({FORCE_MEAN_WINDOW * 1e3:.0f} ms mean)")
    kf = (getattr(log, "meta", {}) or {}).get("reflection")
    if kf:
        ax.text(0.01, 0.97, f"reflection k_f = {kf:g}", transform=ax.transAxes, fontsize=9, va="top")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("force at the tool point (N)")
    legend(ax)
    ax.grid(True, alpha=0.3)


#: Rows of :func:`plot_run`'s panels (a key twice: the panel spans the row).
LAYOUT = (("errors", "e_N_dot"), ("F_master", "F_slave"), ("F_T", "subtask"), ("paths_xy", "paths_yz"),
          ("contact", "contact"))


def channel_text(meta: Mapping) -> str:
    """The channel of a run split at two sites, in words: delays, jitter, loss (with the
    packets lost), the passivity controller; "" for a run in one process."""
    ch = meta.get("channel")
    if not ch:
        return ""
    counts = ch.get("counts", {})
    lost = sum(c["lost"] for c in counts.values())
    sent = sum(c["sent"] for c in counts.values())
    d = ch["delay"]
    delay = (f"delay {1e3 * d[0]:g} ms each way" if d[0] == d[1]
             else f"delay {1e3 * d[0]:g} / {1e3 * d[1]:g} ms (m->s / s->m)")
    return (f"two sites: {delay}, jitter {1e3 * ch['jitter']:g} ms, loss {100 * ch['loss']:g} %"
            + (f" ({lost} of {sent} packets lost)" if sent else "")
            + f", passivity controller {'on' if meta.get('passivity') else 'off'}")


#: Whose site each panel's estimates are, in a run split at two sites (``TwoSites`` takes
#: each arm's joint rows from its own site, each half of a task signal from its own site).
SITE_NOTES = {
    "errors": "e1: xi_1 of the master site; x_m, x_s: each arm's own",
    "F_master": "F_hat: the master site's observer; shaded: its passivity damper, seen as a force",
    "F_slave": "F_hat: the slave site's observer; shaded: its passivity damper, seen as a force",
    "F_T": "F_T_hat: upper half the master site's, lower half the slave site's (shaded: passivity dampers)",
    "contact": "f_e_hat: the slave site's",
}


def plot_run(log: Mapping, tele: Teleoperator | None, path: str | Path | None = None, scene: Mapping | None = None,
             title: str | None = None):
    """The multi-panel figure of a run: ``redteleop run ... --plot run.png`` and
    ``redteleop plot run.npz`` both draw it (:func:`figures`).

    ``tele``: None for a :class:`~redteleop.Log` that records its teleoperator (a saved one).
    ``scene``: the Setup's scene; by default the log's (:func:`run_scene`: wall, contour,
    obstacles, MuJoCo objects and the operator's hand target rebuilt from the recorded
    scenario), drawn in the path panels. A run split at two sites gives its channel in the
    title and, in the panels' titles, whose site each estimate is. Returns the
    ``matplotlib.figure.Figure``; with ``path`` it is also written (PNG, PDF, SVG: by the
    suffix) through the Agg canvas.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if tele is None:  # a saved log knows its teleoperator
        if not callable(getattr(log, "teleoperator", None)):
            raise RedteleopError("plot_run: give tele (this log is not a redteleop Log)")
        tele = log.teleoperator()  # type: ignore[attr-defined]
    scene = run_scene(log, tele, scene)
    full, log = log, _Thinned(log)
    meta = getattr(full, "meta", {}) or {}
    fig = Figure(figsize=(15, 27), layout="constrained")
    FigureCanvasAgg(fig)
    # a sub-figure per row: each row's legends and twin axes set its own margins, not
    # the whole column's
    axes: dict = {}
    rows: Any = fig.subfigures(len(LAYOUT), 1, height_ratios=[1.0, 1.0, 1.0, 1.2, 0.8])
    for sub, row in zip(rows, LAYOUT):
        axes.update(sub.subplot_mosaic([list(row)]))
    draw = {
        "errors": lambda ax: panel_errors(ax, log, tele),
        "e_N_dot": lambda ax: panel_e_N_dot(ax, log, tele),
        "F_master": lambda ax: panel_forces(ax, log, tele, 0),
        "F_slave": lambda ax: panel_forces(ax, log, tele, 1),
        "F_T": lambda ax: panel_task_forces(ax, log, tele),
        "subtask": lambda ax: panel_subtask(ax, log, tele),
        "paths_xy": lambda ax: panel_paths(ax, log, tele, "xy", scene),
        "paths_yz": lambda ax: panel_paths(ax, log, tele, "yz", scene),
        "contact": lambda ax: panel_contact(ax, full, tele),
    }
    two_sites = bool(meta.get("channel"))
    for key, label in PANELS.items():
        ax = axes[key]
        draw[key](ax)
        if two_sites and key in SITE_NOTES:
            label = f"{label}\n{SITE_NOTES[key]}"
        ax.set_title(label, fontsize=10, loc="left")
        ax.set_gid(key)
    if title is None:
        sc = (meta.get("scenario") or {}).get("name", "run")
        title = (f"{sc}: {tele.master.name} / {tele.slave.name}, task = {tele.task}, "
                 f"dt = {meta.get('dt', float(np.diff(np.asarray(full['t'][:2]))[0]) if len(full['t']) > 1 else 0):g} s, "
                 f"{meta.get('controller', '')}")
        if two_sites:
            title += "\n" + channel_text(meta)
    fig.suptitle(title, fontsize=12)
    return _saved(fig, path)


def figures(log: Mapping, tele: Teleoperator | None, path: str | Path) -> list[Path]:
    """Every figure of a run: :func:`plot_run` at ``path`` and, for a run split at two
    sites, :func:`plot_network` at ``<stem>_network<suffix>``. ``redteleop run --plot``
    and ``redteleop plot`` both call it, with the log alone. Returns the files written."""
    path = Path(path)
    if tele is None:
        if not callable(getattr(log, "teleoperator", None)):
            raise RedteleopError("figures: give tele (this log is not a redteleop Log)")
        tele = log.teleoperator()  # type: ignore[attr-defined]
    plot_run(log, tele, path)
    out = [path]
    if "E_channel" in log:
        net = path.with_name(f"{path.stem}_network{path.suffix}")
        plot_network(log, tele, net)
        out.append(net)
    return out


def _saved(fig, path: str | Path | None):
    """``fig`` with its legends settled (moved off the data they would cover), also written
    to ``path`` (PNG, PDF, SVG: by the suffix) when one is given."""
    settle(fig)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100)
    return fig


def panel_titles(fig) -> dict[str, str]:
    """Panel key -> title of a figure made by :func:`plot_run`."""
    return {ax.get_gid(): ax.get_title(loc="left") for ax in fig.axes if ax.get_gid() in PANELS}


# -- two sites across a network (redteleop.network) ---------------------------------------------

#: Panel key -> title of :func:`plot_network`.
NETWORK_PANELS: dict[str, str] = {
    "channel_energy": "Energy the channel two-port generated, and the passivity controller's (J): "
                      "each site's E_in, E_out, E_pc at its own arm's port",
    "received": "Sent vs received: the most-moving joint of each arm as the other site holds it, "
                "and the age of that data",
}


def panel_channel_energy(ax, log: Mapping, tele: Teleoperator) -> None:
    if "E_channel" not in log:
        _missing(ax, "E_channel (a run split at two sites logs it)")
        return
    t = np.asarray(log["t"])
    ax.plot(t, log["E_channel"], color="k", label="E_channel (> 0: the network generated)")
    for i, role in enumerate(("master", "slave")):
        c = ROLE_COLORS[role]
        ax.plot(t, np.asarray(log["E_in"])[:, i], color=c, ls="--", lw=1, label=f"E_in {role} site")
        ax.plot(t, np.asarray(log["E_out"])[:, i], color=c, ls=":", lw=1.2, label=f"E_out {role} site")
        if np.any(np.asarray(log["E_pc"])[:, i] > 0):
            ax.plot(t, np.asarray(log["E_pc"])[:, i], color=c, lw=2.5, alpha=0.5,
                    label=f"E_pc {role} site (dissipated)")
    for site in (0, 1):
        for span in _damper_spans(ax, log, site):
            span.set_label(f"{('master', 'slave')[site]} site's damper on")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("energy (J)")
    legend(ax, where="below", ncol=4)
    ax.grid(True, alpha=0.3)


def panel_received(ax, log: Mapping, tele: Teleoperator) -> None:
    if "q_recv" not in log:
        _missing(ax, "q_recv (a run split at two sites logs it)")
        return
    t = np.asarray(log["t"])
    q, q_recv = np.asarray(log["q"]), np.asarray(log["q_recv"])
    lines = []
    for role, s in zip(("master", "slave"), tele.slices):
        j = s.start + int(np.argmax(np.ptp(q[:, s], axis=0)))
        c = ROLE_COLORS[role]
        other = "slave" if role == "master" else "master"
        lines += ax.plot(t, q[:, j], color=c, label=f"{role} joint {j - s.start + 1}, sent")
        lines += ax.plot(t, q_recv[:, j], color=c, ls="--", label=f"{role} joint {j - s.start + 1}, as the {other} "
                         "site holds it")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("joint position (rad)")
    ax.grid(True, alpha=0.3)
    age = ax.twinx()
    a = 1e3 * np.asarray(log["age"])
    lines += age.plot(t, a[:, 0], color=ROLE_COLORS["master"], lw=0.6, alpha=0.4,
                      label="age at the master site (right axis)")
    lines += age.plot(t, a[:, 1], color=ROLE_COLORS["slave"], lw=0.6, alpha=0.4,
                      label="age at the slave site (right axis)")
    age.set_ylabel("age of the data held (ms)")
    age.set_ylim(0.0, max(1.0, 1.2 * float(a.max())))
    legend(age, lines, [ln.get_label() for ln in lines], where="below", ncol=3)


def plot_network(log: Mapping, tele: Teleoperator, path: str | Path | None = None):
    """The channel's figure of a run split at two sites: :data:`NETWORK_PANELS`, titled
    with the channel (delay, jitter, loss, the passivity controller)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    full, log = log, _Thinned(log)
    fig = Figure(figsize=(12, 10), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1)
    draw = {"channel_energy": panel_channel_energy, "received": panel_received}
    for ax, (key, label) in zip(axes, NETWORK_PANELS.items()):
        draw[key](ax, log, tele)
        ax.set_title(label, fontsize=10, loc="left")
        ax.set_gid(key)
    meta = getattr(full, "meta", {}) or {}
    sc = (meta.get("scenario") or {}).get("name", "run")
    fig.suptitle(f"{sc}: {tele.master.name} / {tele.slave.name}, " + (channel_text(meta) or "one site (no channel)"),
                 fontsize=11)
    return _saved(fig, path)


# -- sweeps ---------------------------------------------------------------------------------

SWEEP_KINDS = ("auto", "line", "heatmap", "hist")
#: A heatmap whose cells differ by less than this fraction is drawn in one colour.
FLAT_SPREAD = 1e-3


#: A line panel whose values vary by less than this fraction of their size starts its
#: axis at zero: run-to-run noise of a flat metric is not drawn as a zig-zag.
FLAT_LINE = 0.2


def _sweep_limits(ax, values: np.ndarray, logy: bool) -> None:
    """Limits of a line panel: a non-negative metric whose spread is small against its
    size from 0 (linear) or over at least a decade around it (log), so the axis shows how
    much the metric changes, not its noise magnified."""
    v = values[np.isfinite(values)]
    if not v.size:
        return
    lo, hi = float(v.min()), float(v.max())
    if logy:
        if lo > 0 and hi / lo < 10.0:
            mid = np.sqrt(lo * hi)
            ax.set_ylim(mid / np.sqrt(10.0), mid * np.sqrt(10.0))
        return
    if lo >= 0 and hi > 0 and (hi - lo) < FLAT_LINE * hi:
        ax.set_ylim(0.0, 1.15 * hi)


def plot_sweep(df, x: str, y: str | list[str] | None = None, hue: str | None = None, *, kind: str = "auto",
               path: str | Path | None = None, logy: bool = False, bins: int = 20, title: str | None = None):
    """A figure of a sweep's table (``redteleop.sweep``), one panel per metric in ``y``.

    ``kind``: "line": y against x, one line per value of ``hue``; where several runs share
    a point (Monte-Carlo samples) the line is their median and the band their min..max.
    "heatmap": x across, ``hue`` up, the colour the median y of the cell (a gain map).
    "hist": the histogram of ``x``, one per value of ``hue``. "auto": hist without ``y``,
    line with it. Only rows with status ``ok`` are drawn; the title says how many others
    there were. Returns the Figure; with ``path`` it is also written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .errors import RedteleopError

    if kind not in SWEEP_KINDS:
        raise RedteleopError(f"plot_sweep: kind must be one of {list(SWEEP_KINDS)}, got {kind!r}")
    if kind == "auto":
        kind = "hist" if y is None else "line"
    ys = [None] if kind == "hist" else ([y] if isinstance(y, str) else list(y or []))
    if kind != "hist" and not ys:
        raise RedteleopError(f"plot_sweep: kind {kind!r} needs y (a metric column)")
    if kind == "heatmap" and hue is None:
        raise RedteleopError("plot_sweep: a heatmap needs hue (the second parameter, drawn up)")
    for col in [x, hue, *ys]:
        if col is not None and col not in df.columns:
            raise RedteleopError(f"plot_sweep: no column {col!r}; columns: {list(df.columns)}")
    ok = df[df["status"] == "ok"] if "status" in df.columns else df
    left_out = len(df) - len(ok)
    fig = Figure(figsize=(5.5 * len(ys), 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(1, len(ys)))
    groups = [(None, ok)] if hue is None else list(ok.groupby(hue, sort=True))
    for ax, metric in zip(axes, ys):
        flat = False
        if kind == "hist":
            values = ok[x].to_numpy(float)
            edges = np.histogram_bin_edges(values[np.isfinite(values)], bins=bins)
            for value, g in groups:
                ax.hist(g[x].to_numpy(float), bins=edges, alpha=0.6 if hue else 0.9, edgecolor="white",
                        label=None if hue is None else f"{describe(hue)[0]} = {value:g}")
            ax.set_xlabel(axis_label(x))
            ax.set_ylabel("runs")
        elif kind == "line":
            for value, g in groups:
                stats = g.groupby(x, sort=True)[metric].agg(["median", "min", "max"])
                xs = stats.index.to_numpy(float)
                line, = ax.plot(xs, stats["median"], "o-",
                                label=None if hue is None else f"{describe(hue)[0]} = {value:g}")
                if (stats["max"] > stats["min"]).any():
                    ax.fill_between(xs, stats["min"], stats["max"], color=line.get_color(), alpha=0.2)
            ax.set_xlabel(axis_label(x))
            ax.set_ylabel(axis_label(str(metric)))
            _sweep_limits(ax, ok[metric].to_numpy(float), logy)
        else:
            cells = ok.pivot_table(index=hue, columns=x, values=metric, aggfunc="median")
            data = cells.to_numpy(float)
            shown = np.log10(data) if logy else data
            lo, hi = np.nanmin(shown), np.nanmax(shown)
            flat = np.nanmax(data) - np.nanmin(data) <= FLAT_SPREAD * np.nanmax(np.abs(data))
            if flat:  # colours would only show rounding: one colour, said in the title
                lo, hi = lo - 1.0, hi + 1.0
                metric_title = f"{describe(str(metric))[0]} (the same in every cell to {100 * FLAT_SPREAD:g} %)"
            im = ax.imshow(shown, origin="lower", aspect="auto", cmap="viridis", vmin=lo, vmax=hi)
            ax.set_xticks(range(cells.shape[1]), [f"{v:g}" for v in cells.columns])
            ax.set_yticks(range(cells.shape[0]), [f"{v:g}" for v in cells.index])
            for (i, j), v in np.ndenumerate(data):
                dark = np.isfinite(shown[i, j]) and (shown[i, j] - lo) < 0.5 * (hi - lo)
                ax.text(j, i, "-" if not np.isfinite(v) else f"{v:.3g}", ha="center", va="center", fontsize=8,
                        color="w" if dark else "k")
            if not flat:
                unit = describe(str(metric))[1]
                # the title says what the colour is; the bar its scale
                bar = fig.colorbar(im, ax=ax, label=("log10 of the value" + (f" in {unit}" if unit else "")) if logy
                                   else (unit or "value"))
                bar.formatter.set_useOffset(False)  # type: ignore[attr-defined]
            ax.grid(False)
            ax.set_xlabel(axis_label(x))
            ax.set_ylabel(axis_label(str(hue)))
        if logy and kind == "line":
            ax.set_yscale("log")
        if hue is not None and kind != "heatmap":
            legend(ax)
        if kind != "heatmap":
            ax.grid(True, alpha=0.3)
        ax.set_title(metric_title if kind == "heatmap" and flat else describe(metric or x)[0], fontsize=10, loc="left")
    if title is None:
        title = f"{len(ok)} runs" + (f" ({left_out} diverged or failed, not drawn)" if left_out else "")
    fig.suptitle(title, fontsize=11)
    return _saved(fig, path)
