"""Figures of a run (matplotlib): errors, forces and their estimates, the null-space
velocity, the sub-task, and the end-effector paths.

Every panel function takes ``(ax, log, tele, ...)`` and draws into one Axes; a log
without the signal a panel needs (a baseline controller logs only t, q, v, tau, F, x)
gets the panel with a note instead of a plot. :func:`plot_run` puts them together.
Figures are built with ``matplotlib.figure.Figure`` (no pyplot state, no display needed)
and saved through the Agg canvas.

One module per concept: :mod:`.run` (the run's figure, :func:`figures`), :mod:`.tracking`
(errors, null-space velocity, sub-task and margins), :mod:`.estimates` (forces and their
estimates), :mod:`.paths` (the end-effector paths in their scene), :mod:`.two_sites` (a run
split across a network), :mod:`.sweeps` (a sweep's table); under them :mod:`.style`
(colours, shared marks), :mod:`.series` (thinning, running statistics) and :mod:`.layout`
(legends kept off the data).
"""

from __future__ import annotations

from .estimates import FORCE_MEAN_WINDOW, panel_contact, panel_forces, panel_task_forces
from .paths import MIN_PATH_SPAN, panel_paths, run_scene
from .run import LAYOUT, PANELS, SITE_NOTES, figures, panel_titles, plot_run
from .series import MAX_POINTS
from .series import Thinned as _Thinned  # noqa: F401  (the name tests/network/test_network.py uses)
from .style import DAMPER_COLORS, ROLE_COLORS
from .sweeps import FLAT_LINE, FLAT_SPREAD, SWEEP_KINDS, plot_sweep
from .tracking import panel_e_N_dot, panel_errors, panel_subtask
from .two_sites import NETWORK_PANELS, channel_text, panel_channel_energy, panel_received, plot_network

__all__ = ["DAMPER_COLORS", "FLAT_LINE", "FLAT_SPREAD", "FORCE_MEAN_WINDOW", "LAYOUT", "MAX_POINTS", "MIN_PATH_SPAN",
           "NETWORK_PANELS", "PANELS", "ROLE_COLORS", "SITE_NOTES", "SWEEP_KINDS", "channel_text", "figures",
           "panel_channel_energy", "panel_contact", "panel_e_N_dot", "panel_errors", "panel_forces", "panel_paths",
           "panel_received", "panel_subtask", "panel_task_forces", "panel_titles", "plot_network", "plot_run",
           "plot_sweep", "run_scene"]
