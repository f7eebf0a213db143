"""Figures of merit of a run, computed from its log (the summary table of ``redteleop run``)."""

from __future__ import annotations

import numpy as np

from ..model import Teleoperator
from .contact import contact_metrics
from .labels import signal_label
from .ripple import ripple_metrics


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


def error_parts(log, m: int, late: float = 0.25) -> dict[str, float]:
    """Late RMS and final of ||e_1|| and ||e_2|| split into their position rows (m) and, in
    the pose task (m = 6), their orientation rows (rad): keys like ``e2_orientation_late_rms``."""
    x = log["x"]
    K = len(x)
    k0 = min(int((1.0 - late) * K), K - 1)
    errors = {"e1": log["xi_d"][:, :m] - x[:, :m], "e2": x[:, m:] - x[:, :m]}
    parts = {"position": slice(0, 3)} if m == 3 else {"position": slice(0, 3), "orientation": slice(3, 6)}
    out = {}
    for e, rows in errors.items():
        for part, s in parts.items():
            norm = np.linalg.norm(rows[:, s], axis=1)
            out[f"{e}_{part}_late_rms"] = _rms(norm[k0:])
            out[f"{e}_{part}_final"] = float(norm[-1])
    return out


def joint_margins(q: np.ndarray, tele: Teleoperator) -> np.ndarray:
    """Distance of every joint to its nearest limit, as a fraction of the range (rows x 2n),
    from the configurations q (Pinocchio's, rows x nq); inf for a continuous joint."""
    theta = tele.angles(q)
    if tele.euclidean:
        return np.minimum(theta - tele.lower, tele.upper - theta) / (tele.upper - tele.lower)
    bounded = np.isfinite(tele.upper - tele.lower)
    lo, hi = np.where(bounded, tele.lower, -1.0), np.where(bounded, tele.upper, 1.0)
    return np.where(bounded, np.minimum(theta - lo, hi - theta) / (hi - lo), np.inf)


def summary(log, tele: Teleoperator, late: float = 0.25) -> dict[str, float]:
    """The numbers of the summary table. ``late``: the final fraction of the run's rows
    (default the last 25 %) used for the "late" figures."""
    m = tele.m
    K = log.steps
    k0 = min(int((1.0 - late) * K), K - 1)
    e1, e2 = error_norms(log, m)
    out: dict[str, float] = {
        "m": float(m),  # the task dimension: the table's unit (m, or m and rad)
        "late": float(late),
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
        out["e_N_dot_initial"] = float(eN[0])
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
    out.update(ripple_metrics(log, tele, late))
    out.update(contact_metrics(log, tele, late))
    channel = getattr(log, "meta", {}).get("channel")
    if channel:   # a run split at two sites (redteleop.network)
        out["delay_master_to_slave"], out["delay_slave_to_master"] = (float(d) for d in channel["delay"])
        out["jitter"], out["loss"] = float(channel["jitter"]), float(channel["loss"])
        counts = channel.get("counts", {})
        out["packets_sent"] = float(sum(c["sent"] for c in counts.values()))
        out["packets_lost"] = float(sum(c["lost"] for c in counts.values()))
    if "E_channel" in log:
        out["E_channel_final"] = float(log["E_channel"][-1])
        out["E_channel_max"] = float(np.max(log["E_channel"]))
    return out


#: Width of the label column and of each value column of the table.
LABEL_WIDTH, VALUE_WIDTH = 40, 14


def format_summary(s: dict[str, float], title: str = "") -> str:
    """The summary as plain text: a table of the signals with an initial, a final and a
    late value (columns ``initial``, ``final``, ``late RMS``), then one line per single
    figure, its label saying what it is. "late": the last 25 % of the run's rows
    (``summary(late=0.25)``); the errors are in m (position task) or in m and rad mixed
    (pose task: position and rotation-vector rows)."""
    L, W = LABEL_WIDTH, VALUE_WIDTH
    unit = "m, rad" if s.get("m", 3) == 6 else "m"
    lines = [title] if title else []
    lines.append(f"{'signal':{L}s} {'initial':>{W}s} {'final':>{W}s} {'late RMS':>{W}s}")

    def signal(label: str, key: str, fmt: str = ".3e", late: bool = True) -> None:
        values = [s.get(f"{key}_initial"), s.get(f"{key}_final"), s.get(f"{key}_late_rms") if late else None]
        cells = ["" if v is None else f"{v:{fmt}}" for v in values]
        lines.append(f"{label:{L}s} " + " ".join(f"{c:>{W}s}" for c in cells))

    signal(f"||e1|| tracking ({unit})", "e1")
    signal(f"||e2|| coordination ({unit})", "e2")
    if "e_N_dot_final" in s:
        signal(signal_label("e_N_dot"), "e_N_dot")
    if "y_a_initial" in s:
        signal("y_a = sum exp(-k rho), (77), (78)", "y_a", ".4f", late=False)
    signal("joint-limit margin (fraction of range)", "joint_margin", ".4f", late=False)
    lines.append("")
    lines.append(f"{'figure':{L}s} {'value':>{W}s}")

    def figure(label: str, key: str, fmt: str = ".3e", scale: float = 1.0) -> None:
        if key in s:
            lines.append(f"{label:{L}s} {scale * s[key]:{W}{fmt}}")

    figure("||F_hat - F|| / ||F|| (late RMS)", "F_hat_rel_err_late")
    figure("||F_T_hat - F_T_bar|| / ||F_T_bar||", "F_T_hat_rel_err_late")
    figure(f"max {signal_label('e_N_dot')}", "e_N_dot_max")
    if "y_a_min" in s:
        span = f"{s['y_a_min']:.4f}..{s['y_a_max']:.4f}"
        lines.append(f"{'y_a range (min..max)':{L}s} {span:>{W}s}")
    figure("min joint-limit margin", "joint_margin_min", ".4f")
    figure("contact force max, N", "contact_force_max", ".3f")
    figure("contact force late mean, N", "contact_force_late", ".3f")
    figure("operator force at master tool late, N", "operator_force_late", ".3f")
    figure("|f_contact| / |f_operator| (late)", "force_ratio_late", ".3f")
    figure(f"||e2|| in contact (late RMS, {unit})", "e2_contact_late")
    figure("energy into the environment, J", "contact_energy", ".4f")
    figure("channel delay master -> slave, ms", "delay_master_to_slave", ".3g", 1e3)
    figure("channel delay slave -> master, ms", "delay_slave_to_master", ".3g", 1e3)
    figure("channel jitter, ms", "jitter", ".3g", 1e3)
    figure("channel loss, %", "loss", ".3g", 100.0)
    figure("packets sent", "packets_sent", ".0f")
    figure("packets lost", "packets_lost", ".0f")
    figure("channel energy generated, final, J", "E_channel_final")
    figure("channel energy generated, max, J", "E_channel_max")
    # redteleop.analysis.ripple: what the operator's hand feels of the chatter
    figure("master torque ripple, N m (HF RMS)", "tau_master_ripple")
    figure("slave torque ripple, N m (HF RMS)", "tau_slave_ripple")
    figure("reflected force f_hat_e ripple, N", "f_hat_e_ripple")
    figure("max |tau| / effort limit", "tau_over_limit_max", ".3f")
    figure("max |v| / velocity limit", "v_over_limit_max", ".3f")
    lines.append(f"(late: the last {100 * s.get('late', 0.25):g} % of the run's rows)")
    return "\n".join(lines)
