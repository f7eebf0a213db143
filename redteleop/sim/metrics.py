"""Figures of merit of a run, computed from its log (the summary table of ``redteleop run``)."""

from __future__ import annotations

import numpy as np

from ..model import Teleoperator


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a)))) if a.size else float("nan")


def error_norms(log, m: int) -> tuple[np.ndarray, np.ndarray]:
    """||e_1|| = ||xi_1 - x_m|| and ||e_2|| = ||x_s - x_m|| per row (NaN e_1 without xi_d)."""
    x = log["x"]
    e2 = np.linalg.norm(x[:, m:] - x[:, :m], axis=1)
    if "xi_d" in log:
        e1 = np.linalg.norm(log["xi_d"][:, :m] - x[:, :m], axis=1)
    else:
        e1 = np.full(len(x), np.nan)
    return e1, e2


def joint_margins(q: np.ndarray, tele: Teleoperator) -> np.ndarray:
    """Distance of every joint to its nearest limit, as a fraction of the range (rows x 2n)."""
    return np.minimum(q - tele.lower, tele.upper - q) / (tele.upper - tele.lower)


def summary(log, tele: Teleoperator, late: float = 0.25) -> dict[str, float]:
    """The numbers of the summary table. ``late``: the final fraction of the run used for
    the late RMS figures."""
    m = tele.m
    K = log.steps
    k0 = min(int((1.0 - late) * K), K - 1)
    e1, e2 = error_norms(log, m)
    out: dict[str, float] = {
        "e1_initial": float(e1[0]), "e1_final": float(e1[-1]), "e1_late_rms": _rms(e1[k0:]),
        "e2_initial": float(e2[0]), "e2_final": float(e2[-1]), "e2_late_rms": _rms(e2[k0:]),
    }
    F = log["F"]
    if "F_hat" in log:
        out["F_hat_rel_err_late"] = _rms(np.linalg.norm(log["F_hat"][k0:] - F[k0:], axis=1)) / max(
            _rms(np.linalg.norm(F[k0:], axis=1)), 1e-12)
        out["F_hat_err_late_rms"] = _rms(np.linalg.norm(log["F_hat"][k0:] - F[k0:], axis=1))
    if "F_T_hat" in log:
        # the truth of the late rows only: F_T_bar is derived per row, the costly part
        FTb = log.tail("F_T_bar", k0) if hasattr(log, "tail") else log["F_T_bar"][k0:]
        out["F_T_hat_rel_err_late"] = _rms(np.linalg.norm(log["F_T_hat"][k0:] - FTb, axis=1)) / max(
            _rms(np.linalg.norm(FTb, axis=1)), 1e-12)
    if "e_N_dot" in log:
        eN = np.linalg.norm(log["e_N_dot"], axis=1)
        out["e_N_dot_final"] = float(eN[-1])
        out["e_N_dot_late_rms"] = _rms(eN[k0:])
        out["e_N_dot_max"] = float(eN.max())
    if "y_a" in log:
        out["y_a_min"] = float(np.min(log["y_a"]))
        out["y_a_max"] = float(np.max(log["y_a"]))
        out["y_a_initial"] = float(log["y_a"][0])
        out["y_a_final"] = float(log["y_a"][-1])
    margins = joint_margins(log["q"], tele)
    out["joint_margin_min"] = float(margins.min())
    out["joint_margin_initial"] = float(margins[0].min())
    out["joint_margin_final"] = float(margins[-1].min())
    out["tau_over_limit_max"] = float(np.max(np.abs(log["tau"]) / tele.effort_limit))
    out["v_over_limit_max"] = float(np.max(np.abs(log["v"]) / tele.velocity_limit))
    out["F_norm_max"] = float(np.max(np.linalg.norm(F, axis=1)))
    return out


_ROWS = [
    ("||e1|| tracking (m)", "e1_initial", "e1_final", "e1_late_rms"),
    ("||e2|| coordination (m)", "e2_initial", "e2_final", "e2_late_rms"),
]


def format_summary(s: dict[str, float], title: str = "") -> str:
    """The summary as a plain-text table."""
    lines = []
    if title:
        lines.append(title)
    lines.append(f"{'quantity':34s} {'initial':>11s} {'final':>11s} {'late RMS':>11s}")
    for label, a, b, c in _ROWS:
        lines.append(f"{label:34s} {s[a]:11.3e} {s[b]:11.3e} {s[c]:11.3e}")
    def row(label, value, fmt="{:11.3e}"):
        lines.append(f"{label:34s} {'':11s} {'':11s} {fmt.format(value)}")
    if "F_hat_rel_err_late" in s:
        row("||F_hat - F|| / ||F|| (late)", s["F_hat_rel_err_late"])
    if "F_T_hat_rel_err_late" in s:
        row("||F_T_hat - F_T_bar|| / ||F_T_bar||", s["F_T_hat_rel_err_late"])
    if "e_N_dot_final" in s:
        lines.append(f"{'||e_N_dot|| (max / final / late)':34s} {s['e_N_dot_max']:11.3e} {s['e_N_dot_final']:11.3e} "
                     f"{s['e_N_dot_late_rms']:11.3e}")
    if "y_a_min" in s:
        lines.append(f"{'y_a (initial / final / range)':34s} {s['y_a_initial']:11.4f} {s['y_a_final']:11.4f} "
                     f"{s['y_a_min']:.4f}..{s['y_a_max']:.4f}")
    lines.append(f"{'joint-limit margin (initial/final/min)':34s} {s['joint_margin_initial']:11.4f} "
                 f"{s['joint_margin_final']:11.4f} {s['joint_margin_min']:11.4f}")
    row("max |tau| / effort limit", s["tau_over_limit_max"], "{:11.3f}")
    row("max |v| / velocity limit", s["v_over_limit_max"], "{:11.3f}")
    return "\n".join(lines)
