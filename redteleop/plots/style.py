"""What every panel shares: the colour of each role and joint, the note of a signal the log
lacks, and the shaded spans where a site's passivity controller damps its arm."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .layout import BACKGROUND
from .series import on_intervals

ROLE_COLORS = {"master": "#1f77b4", "slave": "#ff7f0e", "target": "#d62728", "hand": "#2ca02c",
               "contour": "#9467bd", "wall": "#7f7f7f"}
#: The task axes, in the order of a position's coordinates.
AXES = "xyz"


def not_in_log(ax, what: str) -> None:
    """The panel as a note that the log lacks ``what`` (a baseline controller logs only t, q, v,
    tau, F, x), in place of a plot."""
    ax.text(0.5, 0.5, f"not in this log:\n{what}", ha="center", va="center", transform=ax.transAxes,
            color="0.4", fontsize=10)
    ax.set_xticks([])
    ax.set_yticks([])


def joint_colors(n: int):
    """One colour per joint or axis (tab10, repeating past ten)."""
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(j % 10) for j in range(n)]


#: Colours of the passivity controller's spans, per site (master, slave).
DAMPER_COLORS = ("#bcbd22", "#17becf")


def damper_spans(ax, log: Mapping, site: int) -> list:
    """Shade the times the passivity controller of ``site`` (0 master, 1 slave) damps its
    arm (from every step, not the thinned rows): that site's observer (37) sees the damper
    as one more external force, so its F_hat moves there while the true F does not.
    Returns the legend handle it drew (none when the damper never acted)."""
    full = getattr(log, "full", log)
    if "alpha_pc" not in full:
        return []
    t = np.asarray(full["t"])
    spans = on_intervals(t, np.asarray(full["alpha_pc"])[:, site] > 0, 0.005 * float(t[-1] - t[0]))
    out = []
    for k, (a, b) in enumerate(spans):
        art = ax.axvspan(a, b, color=DAMPER_COLORS[site], alpha=0.25, lw=0,
                         label="passivity damper on" if k == 0 else None)
        art.set_gid(BACKGROUND)
        if k == 0:
            out.append(art)
    return out
