"""The delay study: the paper's law and the bilateral impedance baseline, split at two sites
across a network, with and without the time-domain passivity controller, and the delay
compensations of force reflection (``redteleop.network.compensation``).

    python benchmarks/delay_study.py [--duration S] [--delays-ms 0 1 2 ...] [--out benchmarks/results]
    python benchmarks/delay_study.py --controllers "paper k_f=1" "paper k_f=1 predictor" --environments free
    python benchmarks/delay_study.py --from-json benchmarks/results/delay_study.json   # figures + tables only

(``make delay``.) Grid: one-way delays 0, 1, 2, 5, 10, 20, 50, 100, 200, 300 ms; a clean
channel and a jittered lossy one (jitter uniform in [0, delay / 4], 5 % loss); free motion
and contact with a soft (400 N/m) and a stiff (2e4 N/m) SoftWall; controllers: the paper's
law (k_f = 0 and k_f = 1), each with and without passivity control, the bilateral
impedance baseline (k_f = 1, coupling 2000 N/m, critical damping) with and without it, and
the paper's law with k_f = 1 under each delay compensation: the shipped ones
(``predictor``, ``predictor+passivity``, ``observed-passivity``) and two that were tried
and not shipped, defined here (:class:`EnergyBounded`, :class:`Wave`). The rows "paper
k_f=1" and "paper k_f=1 +PC" are the uncompensated law (``delay_compensation="none"``). The passivity controllers start with no
energy budget (``TwoSites(initial_energy=0)``): crediting the coupling spring's initial
½ K |x_m - x_s|² (about 7 J in free motion) let the 100 and 200 ms runs spend it on a
sustained oscillation (measured: late ||e2|| 35 and 48 mm). Rigid contact: MuJoCo's box of
the ``wall-contact-rigid`` scenario (the plant owns the contact).

The operator holds the master lightly (spring 30 N/m, 1 N s/m, the free-motion scenario's
initial offsets, a 7 cm push in contact, no sinusoid): a light grip is what lets a delayed
coupling oscillate. Each run is ``--duration`` s (default 3); the operator's target is
still after 0.3 s, so a stable run settles.

Per run: ``status`` ("stable"; "unstable": the slave's end-effector still moves at more than
OSCILLATION m/s RMS over the last quarter, a sustained oscillation; "diverged": the
simulation's envelope was left, with ``failed_at``), late RMS ||e2||, the largest contact
force (N), the operator/contact force ratio over the last quarter (1 = the operator feels
the wall), the channel energy generated (final and max, J) and the energy the passivity
controllers dissipated. Writes ``OUT/delay_study.json``, ``OUT/delay_study.png`` (the
stability map: delay x controller, one panel per environment and channel, late ||e2||
printed) and ``OUT/delay_map.png`` (the delay map: F_H/F_E over its 0 ms value against
delay per controller in contact, late ||e2|| in free motion; marker: stable, sustained
oscillation, diverged), and prints which of the issue's targets each controller meets
(:func:`targets`).
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import time
from pathlib import Path

import numpy as np

import redteleop as rt
from redteleop.analysis.contact import endpoint_forces as _endpoint_forces
from redteleop.controllers.impedance import CartesianImpedance
from redteleop.network import TwoSites
from redteleop.network.compensation import DEFAULT, DelayCompensation, _Kinematics
from redteleop.sim import scenario as scn
from redteleop.analysis.metrics import error_norms
from redteleop.sim.simulation import versions

DELAYS_MS = (0, 1, 2, 5, 10, 20, 50, 100, 200, 300)
#: m/s: late RMS end-effector speed of the slave above which a run oscillates
OSCILLATION = 0.05
LATE = 0.25
GRIP = {"operator.stiffness": 30.0, "operator.damping": 1.0, "operator.ramp": 0.3,
        "operator.amplitude": [0.0, 0.0, 0.0]}
ENVIRONMENTS = {
    "free": ("free-motion", {}),
    "soft 400 N/m": ("wall-contact", {"environment.stiffness": 400.0, "environment.point_offset": [0.02, 0.0, 0.0]}),
    "stiff 2e4 N/m": ("wall-contact", {"environment.stiffness": 2e4, "environment.point_offset": [0.02, 0.0, 0.0]}),
    # MuJoCo's rigid box 2 cm in front of the slave, like the walls (the plant owns the contact)
    "rigid (MuJoCo)": ("wall-contact-rigid", {"objects": [{"type": "box", "offset": [0.075, 0.0, 0.0],
                                                           "size": [0.1, 0.4, 0.4], "friction": 0.5}]}),
}
CHANNELS = {"clean": lambda d: rt.Channel(delay=d),
            "jitter + 5% loss": lambda d: rt.Channel(delay=d, jitter=d / 4.0, loss=0.05, seed=1)}
IMPEDANCE_STIFFNESS = 2000.0


def has_reflection() -> bool:
    return "reflection" in inspect.signature(rt.RedundantTeleopController).parameters


class EnergyBounded(DelayCompensation):
    """Tried, not shipped: energy-bounded reflection. The reflected force is scaled down,
    per step, by what keeps the reflection port passive seen from the master: the energy
    it has given the master, E_r = sum k_f f_ref . x_m_dot dt, never above 0 (it returns at
    most what the master put in against it). Stable at every delay (the port cannot feed
    an oscillation); measured: the master that overshot into the wall before the force
    arrived can never be pushed back out (that energy was never put in), the slave's
    integrals wind up against the wall and F_H/F_E falls to 0.1-0.35 (0 ms: 1.32 on the
    stiff wall, from 100 ms; 2.5 on the rigid box, from 20 ms)."""

    name = "energy-bounded"

    def reset(self, sites, q0, v0, t0):
        super().reset(sites, q0, v0, t0)
        self._kin = _Kinematics(sites.tele)
        self._kf = float(getattr(sites.sites[0], "reflection", 1.0))
        self.E = 0.0

    def reflect(self, sites, t, q_m, v_m, f, q_s, v_s, reference_stamp):
        _, xdot = self._kin.position(0, q_m, v_m)
        power = self._kf * float(f[:3] @ xdot)
        scale = 1.0
        if power > 0.0 and self.E + power * self.dt > 0.0:
            scale = max(0.0, -self.E / (power * self.dt))
        self.E += scale * power * self.dt
        return f if scale == 1.0 else scale * f


class Wave(DelayCompensation):
    """Tried, not shipped: wave-variable transmission of the reflected force (Niemeyer &
    Slotine) with the slave's own state: the slave sends v_s = (b x_s_dot + f_e) / sqrt(2 b),
    the master reflects b x_s_dot(t - T) + f_e(t - T) - b x_m_dot, i.e. the received force
    and a damper b on the master's velocity relative to the delayed slave's; b matched to
    the slave servo's damping (K_T + 1) A_2^-1 (``redteleop.network.compensation``), so that
    the wave is not reflected at the slave. The slave follows the master's position, not the
    wave, so the slave port is not the wave's termination and passivity does not follow;
    measured: a sustained oscillation in free motion at 10-50 ms (the damper on
    x_m_dot(t) - x_m_dot(t - 2T) is delayed velocity feedback), and in contact F_H/F_E
    leaves the +-25 % band from 50-100 ms (stiff wall: 2.2-2.9 times its 0 ms value at
    200 ms)."""

    name = "wave"

    def reset(self, sites, q0, v0, t0):
        super().reset(sites, q0, v0, t0)
        self._kin = _Kinematics(sites.tele)
        self._gain = sites.sites[0].gains.K_T + 1.0

    def reflect(self, sites, t, q_m, v_m, f, q_s, v_s, reference_stamp):
        _, xdot_m = self._kin.position(0, q_m, v_m)
        _, xdot_s = self._kin.position(1, q_s, v_s)
        b = self._gain * np.linalg.inv(self._kin.mobility(1, q_s))
        out = np.array(f, dtype=float)
        out[:3] -= b @ (xdot_m - xdot_s)
        return out


#: The compensations of the paper's law with k_f = 1 the study measures (row suffix ->
#: TwoSites delay_compensation): the shipped ones by name, the tried ones by class.
COMPENSATIONS = {"predictor": "predictor", "predictor+passivity": "predictor+passivity",
                 "observed-passivity": "observed-passivity", "energy-bounded": EnergyBounded, "wave": Wave}


def controllers(setup) -> dict:
    """name -> (channel -> TwoSites)."""
    tele, dt = setup.tele, setup.dt
    paper_kw = {"gains": setup.controller.gains, "subtask": setup.controller.subtasks}
    out = {}
    for kf in ((0.0, 1.0) if has_reflection() else (0.0,)):
        kw = dict(paper_kw, reflection=kf) if kf else paper_kw
        for pc in (False, True):
            out[f"paper k_f={kf:g}{' +PC' if pc else ''}"] = (
                lambda ch, kw=kw, pc=pc: TwoSites.paper(tele, dt, ch, passivity=pc, delay_compensation="none", **kw))
    for pc in (False, True):
        out[f"impedance-bilateral{' +PC' if pc else ''}"] = (
            lambda ch, pc=pc: TwoSites(tele, lambda: CartesianImpedance(tele, dt, stiffness=IMPEDANCE_STIFFNESS,
                                                                         feedback=1.0), ch, passivity=pc))
    if has_reflection():
        kw = dict(paper_kw, reflection=1.0)
        for suffix, comp in COMPENSATIONS.items():
            out[f"paper k_f=1 {suffix}"] = (
                lambda ch, comp=comp: TwoSites.paper(tele, dt, ch, delay_compensation=comp if isinstance(comp, str)
                                                     else comp(), **kw))
    return out


def _late_mean(a: np.ndarray) -> float:
    return float(np.mean(a[-max(len(a) // 4, 1):])) if len(a) else float("nan")


def measure(setup, env: str, make, channel) -> dict:
    row = {"status": "stable", "failed_at": None, "error": ""}
    start = time.perf_counter()
    try:
        log = rt.simulate(setup.tele, make(channel), setup.q0, None, setup.duration, setup.dt, progress=False,
                          **setup.plant_args())
    except rt.RedteleopError as err:
        log = err.log
        row.update(status="diverged", failed_at=float(err.time), error=str(err).splitlines()[0])
    row["wall_time"] = time.perf_counter() - start
    if log is None or log.steps < 10:
        return row
    tele, m = setup.tele, setup.tele.m
    e2 = error_norms(log, m)[1]
    k0 = int((1.0 - LATE) * log.steps)
    xdot_s = np.linalg.norm(log["xdot"][:, m:m + 3], axis=1)
    speed = float(np.sqrt(np.mean(xdot_s[k0:] ** 2)))
    if row["status"] == "stable" and speed > OSCILLATION:
        row["status"] = "unstable"
    stride = 5
    f_h = _endpoint_forces(tele, 0, log["q"], log["F"], stride)
    f_e = _endpoint_forces(tele, 1, log["q"], log["F"], stride)
    contact = env != "free"
    touching = contact and _late_mean(f_e) > 0.5   # N: a ratio means nothing without contact
    row.update(e2_late_rms=float(np.sqrt(np.mean(e2[k0:] ** 2))), slave_speed_late_rms=speed,
               contact_force_max=float(f_e.max()) if contact else None,
               force_ratio=_late_mean(f_h) / _late_mean(f_e) if touching else None,
               operator_force_late=_late_mean(f_h), contact_force_late=_late_mean(f_e) if contact else None,
               E_channel_final=float(log["E_channel"][-1]), E_channel_max=float(np.max(log["E_channel"])),
               E_pc=float(log["E_pc"][-1].sum()), packets_lost=int(log["lost"][-1].sum()))
    return row


def study(delays_ms, duration: float, progress=print, environments=None,
          names=None) -> tuple[list[dict], list[str]]:
    rows, notes = [], []
    if not has_reflection():
        notes.append("paper k_f = 1 skipped: RedundantTeleopController has no reflection= keyword yet")
    for env, (name, settings) in ENVIRONMENTS.items():
        if environments and env not in environments:
            continue
        setup = scn.build(scn.apply_settings(scn.load_scenario(name), {**GRIP, **settings}), duration=duration)
        makers = controllers(setup)
        for cname, make in makers.items():
            if names and cname not in names:
                continue
            for chname, channel in CHANNELS.items():
                for d in delays_ms:
                    row = {"environment": env, "controller": cname, "channel": chname, "delay_ms": d,
                           **measure(setup, env, make, channel(d / 1e3))}
                    rows.append(row)
                    progress(_line(row))
    return rows, notes


def _fmt(value, scale=1.0, spec="{:.3g}") -> str:
    return "-" if value is None or not np.isfinite(value) else spec.format(value * scale)


def _line(r: dict) -> str:
    status = r["status"] + (f" t={r['failed_at']:.2f}s" if r.get("failed_at") is not None else "")
    return (f"{r['environment']:14s} {r['controller']:32s} {r['channel']:17s} {r['delay_ms']:4g} ms  {status:18s} "
            f"e2 {_fmt(r.get('e2_late_rms'), 1e3)} mm  Fmax {_fmt(r.get('contact_force_max'))} N  "
            f"F_H/F_E {_fmt(r.get('force_ratio'))}  E {_fmt(r.get('E_channel_final'))} J "
            f"(max {_fmt(r.get('E_channel_max'))})  E_pc {_fmt(r.get('E_pc'))} J")


def tolerated(rows) -> dict:
    """Largest delay (ms) below which every delay of the grid was stable, per controller,
    environment and channel."""
    out: dict = {}
    for r in rows:
        key = f"{r['controller']} | {r['environment']} | {r['channel']}"
        out.setdefault(key, [])
        out[key].append((r["delay_ms"], r["status"] == "stable"))
    best = {}
    for key, cells in out.items():
        ok = None
        for d, stable in sorted(cells):
            if not stable:
                break
            ok = d
        best[key] = ok
    return best


def plot(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    envs = list(dict.fromkeys(r["environment"] for r in rows))
    chans = list(dict.fromkeys(r["channel"] for r in rows))
    names = list(dict.fromkeys(r["controller"] for r in rows))
    delays = sorted({r["delay_ms"] for r in rows})
    by = {(r["environment"], r["channel"], r["controller"], r["delay_ms"]): r for r in rows}
    code = {"stable": 0, "unstable": 1, "diverged": 2}
    cmap = ListedColormap(["#7fc97f", "#fdc086", "#e7298a"])
    fig, axes = plt.subplots(len(envs), len(chans), figsize=(5.5 * len(chans), 1.0 + 0.55 * len(names) * len(envs)),
                             squeeze=False, constrained_layout=True)
    for i, env in enumerate(envs):
        for j, ch in enumerate(chans):
            ax = axes[i, j]
            grid = np.full((len(names), len(delays)), np.nan)
            for a, name in enumerate(names):
                for b, d in enumerate(delays):
                    r = by.get((env, ch, name, d))
                    if r is None:
                        continue
                    grid[a, b] = code[r["status"]]
                    e2 = r.get("e2_late_rms")
                    txt = "x" if r["status"] == "diverged" else _fmt(e2, 1e3, "{:.2g}")
                    ax.text(b, a, txt, ha="center", va="center", fontsize=7)
            ax.imshow(grid, cmap=cmap, vmin=-0.5, vmax=2.5, aspect="auto")
            ax.set_xticks(range(len(delays)), [f"{d:g}" for d in delays], fontsize=8)
            ax.set_yticks(range(len(names)), names, fontsize=8)
            ax.set_title(f"{env}, {ch}", fontsize=9)
            if i == len(envs) - 1:
                ax.set_xlabel("one-way delay (ms)")
    fig.suptitle("Stability map (green stable, orange sustained oscillation, pink diverged x); "
                 "numbers: late RMS ||e2|| (mm)", fontsize=9)
    fig.savefig(path, dpi=110)


def markdown(rows, channel: str = "clean", delays=(0, 20, 50, 100, 200, 300)) -> str:
    """One Markdown table per environment: status, late ||e2||, max contact force, force
    ratio and channel energy per controller at ``delays`` (ms) on ``channel``."""
    out = []
    for env in dict.fromkeys(r["environment"] for r in rows):
        out += [f"\n{env}, {channel} channel:\n",
                "| controller | delay (ms) | status | e2 late (mm) | F_E max (N) | F_H/F_E late "
                "| E_channel end / max (J) | E_pc (J) |",
                "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            if r["environment"] != env or r["channel"] != channel or r["delay_ms"] not in delays:
                continue
            at = f" t={r['failed_at']:.2f}s" if r.get("failed_at") is not None else ""
            out.append(f"| {r['controller']} | {r['delay_ms']:g} | {r['status']}{at} | {_fmt(r.get('e2_late_rms'), 1e3)} | "
                       f"{_fmt(r.get('contact_force_max'))} | {_fmt(r.get('force_ratio'))} | "
                       f"{_fmt(r.get('E_channel_final'))} / {_fmt(r.get('E_channel_max'))} | {_fmt(r.get('E_pc'))} |")
    return "\n".join(out)


#: The issue's targets: environments, the largest delay (ms) they apply to, the delays
#: of the transparency target, and the bounds.
TARGET_CONTACT = ("stiff 2e4 N/m", "rigid (MuJoCo)")
TARGET_FREE = "free"
TARGET_MAX_DELAY = 200
TARGET_RATIO_DELAYS = (20, 50, 100, 200)
RATIO_BAND = 0.25          # F_H/F_E within +-25 % of the same controller's 0 ms value
E2_CONTACT = 2e-3          # m, late ||e2|| in contact
FREE_MARGIN = 1.05         # free motion: late ||e2|| at most 5 % above the paper's law with k_f = 0
E_CHANNEL = 0.01           # J, the channel's generated energy at the end of the run
FREE_REFERENCE = "paper k_f=0"


def targets(rows) -> dict:
    """Per controller, each target: (met, failures, cells checked) on the rows at delays
    up to TARGET_MAX_DELAY ms, both channels (module docstring of the issue's targets:
    stability in every case, transparency, ||e2|| in contact and in free motion, channel
    energy); ``E_channel_max`` the largest E_channel anywhere in those rows (J)."""
    by = {(r["controller"], r["environment"], r["channel"], r["delay_ms"]): r for r in rows}
    out = {}
    for name in dict.fromkeys(r["controller"] for r in rows):
        mine = [r for r in rows if r["controller"] == name and r["delay_ms"] <= TARGET_MAX_DELAY
                and r["environment"] in (*TARGET_CONTACT, TARGET_FREE)]
        checks = {"stable": [], "ratio": [], "e2 contact": [], "e2 free": [], "E_channel": []}
        for r in mine:
            env, ch, d = r["environment"], r["channel"], r["delay_ms"]
            checks["stable"].append(r["status"] == "stable")
            e2 = r.get("e2_late_rms")
            checks["E_channel"].append(r.get("E_channel_final") is not None and r["E_channel_final"] <= E_CHANNEL)
            if env in TARGET_CONTACT:
                checks["e2 contact"].append(e2 is not None and e2 <= E2_CONTACT)
                if d in TARGET_RATIO_DELAYS:
                    zero = by.get((name, env, ch, 0))
                    ratio, ref = r.get("force_ratio"), zero and zero.get("force_ratio")
                    checks["ratio"].append(ratio is not None and ref is not None and abs(ratio / ref - 1.0) <= RATIO_BAND)
            else:
                ref = by.get((FREE_REFERENCE, env, ch, d))
                checks["e2 free"].append(e2 is not None and ref is not None and ref.get("e2_late_rms") is not None
                                         and e2 <= FREE_MARGIN * ref["e2_late_rms"])
        out[name] = {k: (all(v) and bool(v), sum(not x for x in v), len(v)) for k, v in checks.items()}
        out[name]["E_channel_max"] = max((r.get("E_channel_max") or -np.inf for r in mine), default=None)
    return out


def targets_markdown(result: dict) -> str:
    head = ["stable <= 200 ms", "F_H/F_E +-25 %", "e2 contact <= 2 mm", "e2 free <= k_f=0", "E_channel end <= 0.01 J"]
    keys = ["stable", "ratio", "e2 contact", "e2 free", "E_channel"]
    lines = ["| controller | " + " | ".join(head) + " | E_channel max (J) |", "|---" * (len(head) + 2) + "|"]
    for name, res in result.items():
        cells = []
        for k in keys:
            ok, bad, n = res[k]
            cells.append("-" if n == 0 else ("yes" if ok else f"no ({bad}/{n} fail)"))
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {_fmt(res['E_channel_max'])} |")
    return "\n".join(lines)


def plot_map(rows, path: Path) -> None:
    """The delay map: per environment (rows) and channel (columns), F_H/F_E over the same
    controller's 0 ms value against delay in contact (the +-25 % band shaded), late
    ||e2|| in free motion; a filled marker is a stable run, an open one a sustained
    oscillation, x a diverged run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(r["environment"] for r in rows))
    chans = list(dict.fromkeys(r["channel"] for r in rows))
    names = list(dict.fromkeys(r["controller"] for r in rows))
    delays = sorted({r["delay_ms"] for r in rows})
    by = {(r["environment"], r["channel"], r["controller"], r["delay_ms"]): r for r in rows}
    colors = plt.get_cmap("tab20")(np.linspace(0.0, 1.0, 20))[:max(len(names), 1)]
    styles = ["-", "--", "-.", ":"]
    fig, axes = plt.subplots(len(envs), len(chans), figsize=(7.0 * len(chans), 3.2 * len(envs)), squeeze=False,
                             constrained_layout=True)
    for i, env in enumerate(envs):
        for j, ch in enumerate(chans):
            ax = axes[i, j]
            free = env == TARGET_FREE or all(by.get((env, ch, n, d), {}).get("force_ratio") is None
                                             for n in names for d in delays)
            if not free:
                ax.axhspan(1.0 - RATIO_BAND, 1.0 + RATIO_BAND, color="0.9", zorder=0)
            for a, name in enumerate(names):
                xs, ys, status = [], [], []
                zero = by.get((env, ch, name, 0))
                for b, d in enumerate(delays):
                    r = by.get((env, ch, name, d))
                    if r is None:
                        continue
                    if free:
                        y = r.get("e2_late_rms")
                        y = None if y is None else y * 1e3
                    else:
                        ratio, ref = r.get("force_ratio"), zero and zero.get("force_ratio")
                        y = None if ratio is None or not ref else ratio / ref
                    if y is None or not np.isfinite(y) or y <= 0:
                        continue
                    xs.append(b)
                    ys.append(y)
                    status.append(r["status"])
                if not xs:
                    continue
                color = colors[a % len(colors)]
                shipped_default = name == f"paper k_f=1 {DEFAULT}"
                ax.plot(xs, ys, styles[a % len(styles)], color=color, lw=2.6 if shipped_default else 1.2,
                        label=name + (" (default)" if shipped_default else ""))
                for x, y, st in zip(xs, ys, status):
                    if st == "diverged":
                        ax.plot(x, y, "x", color=color, ms=7, mew=2)
                    else:
                        ax.plot(x, y, "o", color=color, ms=5, mfc=color if st == "stable" else "white")
            ax.set_yscale("log")
            ax.set_xticks(range(len(delays)), [f"{d:g}" for d in delays], fontsize=8)
            ax.set_title(f"{env}, {ch}", fontsize=9)
            ax.set_ylabel("late ||e2|| (mm)" if free else "F_H/F_E / its 0 ms value", fontsize=8)
            if i == len(envs) - 1:
                ax.set_xlabel("one-way delay (ms)")
            ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8)
    fig.suptitle("Delay map: transparency in contact (band: +-25 % of the 0 ms value), ||e2|| in free motion; "
                 "filled: stable, open: sustained oscillation, x: diverged", fontsize=9)
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=3.0, help="simulated seconds per run")
    p.add_argument("--delays-ms", type=float, nargs="+", default=list(DELAYS_MS), help="one-way delays, ms")
    p.add_argument("--environments", nargs="+", choices=list(ENVIRONMENTS), metavar="ENV",
                   help=f"a subset of {list(ENVIRONMENTS)} (default: all)")
    p.add_argument("--controllers", nargs="+", metavar="NAME",
                   help="a subset of the controllers' row names (default: all)")
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    p.add_argument("--from-json", type=Path, help="no runs: redraw the figure and print the tables of a JSON")
    args = p.parse_args(argv)
    if args.from_json is not None:
        doc = json.loads(args.from_json.read_text())
        plot(doc["rows"], args.from_json.with_suffix(".png"))
        plot_map(doc["rows"], args.from_json.with_name("delay_map.png"))
        for channel in CHANNELS:
            print(markdown(doc["rows"], channel))
        print(targets_markdown(targets(doc["rows"])))
        return 0
    start = time.perf_counter()
    rows, notes = study(args.delays_ms, args.duration, environments=args.environments, names=args.controllers)
    for note in notes:
        print("note:", note)
    best = tolerated(rows)
    print("\nlargest delay with every delay up to it stable (ms):")
    for key, d in best.items():
        print(f"  {key:70s} {d if d is not None else 'none'}")
    args.out.mkdir(parents=True, exist_ok=True)
    doc = {"command": " ".join(["python", "benchmarks/delay_study.py", *(argv or sys.argv[1:])]),
           "duration": args.duration, "oscillation_threshold_m_per_s": OSCILLATION,
           "impedance_stiffness": IMPEDANCE_STIFFNESS, "operator": GRIP, "notes": notes,
           "tolerated_delay_ms": best, "targets": targets(rows), "versions": versions(),
           "wall_time": time.perf_counter() - start, "rows": rows}
    (args.out / "delay_study.json").write_text(json.dumps(doc, indent=1))
    plot(rows, args.out / "delay_study.png")
    plot_map(rows, args.out / "delay_map.png")
    for channel in CHANNELS:
        print(markdown(rows, channel))
    print("\ntargets (delays up to 200 ms, both channels):\n" + targets_markdown(targets(rows)))
    print(f"wrote {args.out / 'delay_study.json'}, {args.out / 'delay_study.png'} and {args.out / 'delay_map.png'} "
          f"({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
