"""The panels of how well the arms follow: the tracking and coordination errors (46)-(48),
the null-space velocity error (71), and the sub-task with the joint-limit margins (77), (78)."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..analysis.labels import signal_label
from ..analysis.metrics import error_norms, joint_margins
from ..model import Teleoperator
from .layout import legend
from .series import running_rms
from .style import ROLE_COLORS, not_in_log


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
        not_in_log(ax, "e_N_dot (the paper's controller logs it)")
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
    ax.semilogy(t, _positive(total), color="0.7", lw=0.5, label="||e_N_dot|| = ||P (g - theta_f)||, both arms, every step")
    for role, s in zip(("master", "slave"), tele.slices):
        rms = running_rms(np.linalg.norm(e[:, s], axis=1), width)[rows]
        ax.semilogy(t, _positive(rms), color=ROLE_COLORS[role], lw=1.5, label=f"{role} rows, 200 ms RMS")
    ax.semilogy(t, _positive(running_rms(total_all, width)[rows]), color="k", lw=1.5, label="both arms, 200 ms RMS")
    _log_floor(ax, total, decades=3.0)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel(signal_label("e_N_dot"))
    legend(ax)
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
