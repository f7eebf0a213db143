"""The multi-panel figure of a run (:func:`plot_run`), and every figure of a run
(:func:`figures`: what ``redteleop run --plot`` and ``redteleop plot`` write)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import RedteleopError
from ..model import Teleoperator
from .estimates import panel_contact, panel_forces, panel_task_forces
from .layout import saved
from .paths import panel_paths, run_scene
from .series import Thinned
from .tracking import panel_e_N_dot, panel_errors, panel_subtask
from .two_sites import channel_text, plot_network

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

#: Rows of :func:`plot_run`'s panels (a key twice: the panel spans the row).
LAYOUT = (("errors", "e_N_dot"), ("F_master", "F_slave"), ("F_T", "subtask"), ("paths_xy", "paths_yz"),
          ("contact", "contact"))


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
    full, log = log, Thinned(log)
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
    return saved(fig, path)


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


def panel_titles(fig) -> dict[str, str]:
    """Panel key -> title of a figure made by :func:`plot_run`."""
    return {ax.get_gid(): ax.get_title(loc="left") for ax in fig.axes if ax.get_gid() in PANELS}
