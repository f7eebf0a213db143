"""The panels of the forces and their estimates: F and the observer's F_hat per joint (37),
the task-space force F_T_bar and F_T_hat (56), (64), and the forces at the tool points
(the operator's on the master, the environment's on the slave, the estimate)."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from ..model import Teleoperator
from .layout import legend
from .series import running_mean
from .style import AXES, ROLE_COLORS, damper_spans, joint_colors, not_in_log

#: Window of the running mean drawn over the chattering F_hat, s: many sgn
#: periods, short against the forces' own variation.
FORCE_MEAN_WINDOW = 0.05


def panel_forces(ax, log: Mapping, tele: Teleoperator, arm: int) -> None:
    t = np.asarray(log["t"])
    s = tele.slices[arm]
    F = np.asarray(log["F"])[:, s]
    colors = joint_colors(F.shape[1])
    has_hat = "F_hat" in log
    if has_hat:
        # the estimate chatters (sgn terms): the raw trace faint, and its 50 ms
        # running mean, taken over every step before thinning, on top
        full = getattr(log, "full", log)
        rows = getattr(log, "rows", slice(None))
        t_all = np.asarray(full["t"])
        dt = float(t_all[1] - t_all[0]) if len(t_all) > 1 else 1.0
        Fh_all = np.asarray(full["F_hat"])[:, s]
        mean = running_mean(Fh_all, max(int(round(FORCE_MEAN_WINDOW / dt)), 1))[rows]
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
    spans = damper_spans(ax, log, arm)
    handles += spans
    labels += [a.get_label() for a in spans]
    legend(ax, handles, labels, where="below", ncol=5)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("joint force (N m)")
    ax.grid(True, alpha=0.3)


def panel_task_forces(ax, log: Mapping, tele: Teleoperator) -> None:
    if "F_T_hat" not in log:
        not_in_log(ax, "F_T_hat (the paper's controller logs it)")
        return
    t = np.asarray(log["t"])
    Fb = np.asarray(log["F_T_bar"])
    Fh = np.asarray(log["F_T_hat"])
    m = tele.m
    names = [f"{a}" for a in AXES] + (["rx", "ry", "rz"] if m == 6 else [])
    colors = joint_colors(2 * m)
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
        spans = damper_spans(ax, log, site)
        handles += spans
        labels += [f"{('master', 'slave')[site]} site's damper on" for a in spans]
    legend(ax, handles, labels, where="below", ncol=4 if m == 3 else 5)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("task force J_f F (m/s^2)" if m == 3 else "task force J_f F (m/s^2, rad/s^2)")
    ax.grid(True, alpha=0.3)


def panel_contact(ax, log: Mapping, tele: Teleoperator) -> None:
    """|f_h| (the operator's force at the master's tool point) and |f_e| (the
    environment's at the slave's), from the plant's logged truth through the dynamically
    consistent inverse, and the controller's estimate |f_e_hat| (50 ms running mean): what
    the operator feels against what the environment receives."""
    from ..analysis.contact import tool_forces

    if not {"q", "v", "F"} <= set(log):
        not_in_log(ax, "q, v, F")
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
        est = running_mean(np.asarray(full["f_hat"])[:, m:m + 3], max(int(round(FORCE_MEAN_WINDOW / dt)), 1))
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
