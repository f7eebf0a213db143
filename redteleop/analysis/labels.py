"""What the columns of a sweep's table and the keys of ``metrics.summary`` are, in words
and units: the axis labels of figures (``plots.plot_sweep``), instead of raw column names.
"""

from __future__ import annotations

from ..law.params import Gains, SafetyLimits, Teleop

#: Error metrics are in m on the position task, in m and rad on the pose task.
_ERR = "m; m, rad for the pose task"

#: The signals both the summary table and a figure's axis show -> (name, unit): read from
#: here by both, so the two cannot disagree. e_N_dot = P (g - theta_f), (71), with theta_f
#: = M theta_dot, (16), a joint momentum: N m s (kg m^2/s), not rad/s.
SIGNALS: dict[str, tuple[str, str]] = {
    "e_N_dot": ("||e_N_dot||", "N m s"),
}


def signal_label(key: str) -> str:
    """The label of a signal of :data:`SIGNALS`, its unit in parentheses: a summary row's
    and the figure axis's."""
    name, unit = SIGNALS[key]
    return f"{name} ({unit})"


_E_N_DOT = SIGNALS["e_N_dot"][1]

#: summary key -> (what it is, unit; "" for a ratio).
METRICS: dict[str, tuple[str, str]] = {
    "e1_initial": ("||e1|| tracking, first row", _ERR),
    "e1_final": ("||e1|| tracking, last row", _ERR),
    "e1_late_rms": ("||e1|| tracking, late RMS", _ERR),
    "e2_initial": ("||e2|| coordination, first row", _ERR),
    "e2_final": ("||e2|| coordination, last row", _ERR),
    "e2_late_rms": ("||e2|| coordination, late RMS", _ERR),
    "F_hat_rel_err_late": ("force estimate error ||F_hat - F|| / ||F||, late RMS", ""),
    "F_hat_err_late_rms": ("force estimate error ||F_hat - F||, late RMS", "N m"),
    "F_T_hat_rel_err_late": ("task force estimate error ||F_T_hat - F_T_bar|| / ||F_T_bar||, late", ""),
    "e_N_dot_final": ("||e_N_dot|| null-space velocity error, last row", _E_N_DOT),
    "e_N_dot_late_rms": ("||e_N_dot|| null-space velocity error, late RMS", _E_N_DOT),
    "e_N_dot_max": ("||e_N_dot|| null-space velocity error, max", _E_N_DOT),
    "y_a_min": ("sub-task y_a, min", ""),
    "y_a_max": ("sub-task y_a, max", ""),
    "y_a_initial": ("sub-task y_a, first row", ""),
    "y_a_final": ("sub-task y_a, last row", ""),
    "joint_margin_min": ("smallest joint-limit margin", "fraction of range"),
    "joint_margin_initial": ("smallest joint-limit margin, first row", "fraction of range"),
    "joint_margin_final": ("smallest joint-limit margin, last row", "fraction of range"),
    "tau_over_limit_max": ("largest |tau| / effort limit", ""),
    "v_over_limit_max": ("largest |v| / velocity limit", ""),
    "F_norm_max": ("largest ||F||, hidden joint forces", "N m"),
    "contact_force_max": ("largest contact force |f_e|", "N"),
    "contact_force_late": ("contact force |f_e|, late mean", "N"),
    "operator_force_late": ("operator's force |f_h|, late mean", "N"),
    "operator_force_rms": ("operator's force |f_h|, RMS", "N"),
    "contact_energy": ("energy into the environment", "J"),
    "contact_fraction": ("fraction of the run in contact", ""),
    "force_ratio_late": ("|f_e| / |f_h| in late contact", ""),
    "e2_contact_late": ("||e2|| position in late contact, RMS", "m"),
    "wall_time": ("wall time of the run", "s"),
}

#: Scenario keys that are not declared parameters -> (what, unit).
SETTINGS: dict[str, tuple[str, str]] = {
    "dt": ("control step dt", "s"),
    "duration": ("duration", "s"),
    "seed": ("seed", ""),
    "operator.stiffness": ("operator's hand stiffness", "N/m"),
    "operator.damping": ("operator's hand damping", "N s/m"),
    "operator.ramp": ("operator's ramp", "s"),
    "environment.stiffness": ("wall stiffness", "N/m"),
    "environment.damping": ("wall damping", "N s/m"),
    "channel.delay": ("channel delay", "s"),
    "channel.jitter": ("channel jitter", "s"),
    "channel.loss": ("packet loss", "fraction"),
}


def _declared() -> dict[str, tuple[str, str]]:
    """The declared parameters' scenario keys -> (key and the paper's equation, unit)."""
    out = {}
    for cls in (Gains, Teleop, SafetyLimits):
        for name, spec in cls.specs().items():
            if spec.toml:
                eq = spec.doc.split(")")[0] + ")" if spec.doc.startswith("(") else ""
                out[spec.toml] = (f"{name} {eq}".strip(), spec.unit)
    return out


def describe(column: str) -> tuple[str, str]:
    """(what, unit) of a summary metric or a scenario key; (column, "") when unknown."""
    if column in METRICS:
        return METRICS[column]
    if column in SETTINGS:
        return SETTINGS[column]
    return _declared().get(column, (column, ""))


def axis_label(column: str) -> str:
    """An axis label for ``column``: what it is, and its unit in parentheses."""
    what, unit = describe(column)
    return f"{what} ({unit})" if unit else what
