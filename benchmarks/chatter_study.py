"""The sgn chatter of the observers (37), (64) and what the operator feels of it, per
observer variant and gains: at dt = 1e-3 over the late 25 % of a 10 s run, the
high-frequency RMS (the signal minus its 20 ms centred moving average,
``redteleop.analysis.ripple``) of the master's and the slave's torque (max over joints, N m)
and of the reflected tool-point force f_hat_e (max over axes, N), the late
||F_hat - F|| / ||F||, e_2's late RMS (position part, m; orientation part, rad, pose
task) and whether every condition of the report held.

    python benchmarks/chatter_study.py [--scenarios rigid-contact-feedback free-motion]
        [--pairs panda/panda panda/xarm7] [--tasks position pose]
        [--variants paper paper-previous implicit] [--duration 10] [--dt 1e-3]
        [--out benchmarks/results/chatter_study.json] [--no-conditions] [--backend auto]
    python benchmarks/chatter_study.py --shipped      # every shipped scenario, both tasks, own duration
    python benchmarks/chatter_study.py --figure       # results/chatter_reflected_force.png
    python benchmarks/chatter_study.py --table benchmarks/results/chatter_study.json

A variant is a name of :data:`VARIANTS` (gain overrides of the scenario's [gains]).

Before the implicit observer was chosen, these candidates were measured on the same rows
with a prototype kernel (not kept; ``results/chatter_candidates.json``): a boundary layer
sat(e / eps) with eps = 3, 10, 30 x beta dt / (K + 1) (the in-layer loop's discrete
stability limit is 1x); gains adapted from the sliding variable (beta grows while |e|
leaves a band, leaks back to a quarter); the sgn integrals sub-stepped 4 and 16 times per
period with the measured error interpolated, and the exact integral along the predicted
error; the estimate averaged over two samples; the implicit joint observer alone, and with
a boundary layer on (64). Only the implicit pair removed the ripple without costing e_2.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from redteleop.sim import scenario as scn
from redteleop.analysis.conditions import all_held, condition_report
from redteleop.analysis.metrics import error_parts, summary
from redteleop.analysis.ripple import ripple_rms

#: Gain overrides per variant: the paper's explicit observer with today's sgn gains (the
#: defaults before Gains.observer) and with the gains before they were sized on Theorems 1
#: and 2 (beta1 = 2, beta3 = 2 on every row, beta4 = 0.5), and the implicit observer with
#: today's sgn gains (the default).
VARIANTS: dict[str, dict] = {
    "paper": {"observer": "paper"},
    "paper-previous": {"observer": "paper", "beta1": 2.0, "beta3": 2.0, "beta4": 0.5},
    "implicit": {"observer": "implicit"},
}


def step_rate(signal, dt: float, start: int) -> np.ndarray:
    """max |x_k - x_k-1| / dt per column over rows ``start:``: the raw rate per step, what
    the implicit observer's sliding set needs its sgn gain to beat (redteleop.law.observers)."""
    return np.max(np.abs(np.diff(signal[start:], axis=0)), axis=0) / dt


def measure(scenario: str, pair: str, task: str, variant: str, duration: float, dt: float,
            conditions: bool = True, backend: str = "auto") -> dict:
    master, slave = pair.split("/")
    setup = scn.build(scn.load_scenario(scenario), master=master, slave=slave, task=task, dt=dt,
                      duration=duration, gains=dict(VARIANTS[variant]), backend=backend)
    t0 = time.perf_counter()
    log = scn.run(setup, progress=False)
    wall = time.perf_counter() - t0
    tele = setup.tele
    n1, m = tele.n[0], tele.m
    k0 = min(int(0.75 * log.steps), log.steps - 1)
    tau = log["tau"]
    s = summary(log, tele)
    parts = error_parts(log, m)
    report = condition_report(log, tele) if conditions else []
    row = {
        "scenario": scenario, "pair": pair, "task": task, "variant": variant, "dt": dt, "duration": duration,
        "backend": setup.controller.backend,
        "tau_master_hf": float(ripple_rms(tau[:, :n1], dt, k0).max()),
        "tau_slave_hf": float(ripple_rms(tau[:, n1:], dt, k0).max()),
        "f_hat_e_hf": float(ripple_rms(log["f_hat"][:, m:m + 3], dt, k0).max()),
        "F_hat_rel_err_late": s["F_hat_rel_err_late"],
        "F_T_hat_rel_err_late": s["F_T_hat_rel_err_late"],
        "e2_position_late_rms": parts["e2_position_late_rms"],
        "e2_orientation_late_rms": parts.get("e2_orientation_late_rms", float("nan")),
        "conditions_held": int(sum(c.held for c in report)), "conditions": len(report),
        "all_held": all_held(report),
        "violated": [f"{c.name} [{c.where}] {c.lhs:.3g} <= {c.rhs:.3g}" for c in report if not c.held],
        # the implicit observer's discrete sliding condition: sgn gain against the raw rate per step
        "F_step_rate_max": float(step_rate(log["F"], dt, k0).max()),
        "beta_f": float(setup.controller.gains.beta1 + setup.controller.gains.beta2),
        "F_T_bar_step_rate_over_beta_max": float(np.max(step_rate(log.tail("F_T_bar", k0), dt, 0) / (
            setup.controller.gains.diagonal("beta3", m) + setup.controller.gains.diagonal("beta4", m)))),
        "wall_s": wall,
    }
    return row


DEFAULT_OUT = Path(__file__).parent / "results" / "chatter_study.json"

HEADER = (f"{'scenario':23s} {'pair':12s} {'task':8s} {'variant':15s} {'tau_m HF':>9s} {'tau_s HF':>9s} "
          f"{'f_e HF N':>9s} {'F rel':>9s} {'e2 pos':>9s} {'e2 rot':>9s} held")


def line(r: dict) -> str:
    return (f"{r['scenario']:23s} {r['pair']:12s} {r['task']:8s} {r['variant']:15s} {r['tau_master_hf']:9.2e} "
            f"{r['tau_slave_hf']:9.2e} {r['f_hat_e_hf']:9.2e} {r['F_hat_rel_err_late']:9.2e} "
            f"{r['e2_position_late_rms']:9.2e} {r['e2_orientation_late_rms']:9.2e} "
            f"{r['conditions_held']}/{r['conditions']}")


def print_table(rows) -> None:
    print(HEADER)
    for r in rows:
        print(line(r))
        for v in r["violated"]:
            print(f"    VIOLATED {v}")


def figure(path: Path, duration: float, dt: float, backend: str = "auto") -> None:
    """The reflected force f_hat_e (the slave half of the logged f_hat, z: the table's
    normal) in rigid-contact-feedback, panda/panda, position task, with the paper's
    observer (today's gains) and the implicit one, on one time axis: the whole run, and
    100 ms of the late window sample by sample."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    logs = {}
    for variant in ("paper", "implicit"):
        setup = scn.build(scn.load_scenario("rigid-contact-feedback"), task="position", dt=dt, duration=duration,
                          gains=dict(VARIANTS[variant]), backend=backend)
        logs[variant] = (scn.run(setup, progress=False), setup.tele)
    fig = Figure(figsize=(11, 7), layout="constrained")
    FigureCanvasAgg(fig)
    whole, zoom = fig.subplots(2, 1)
    colours = {"paper": "tab:red", "implicit": "tab:blue"}
    t_zoom = 0.9 * duration
    for variant, (log, tele) in logs.items():
        t, f = log["t"], log["f_hat"][:, tele.m + 2]
        k0 = int(0.75 * len(t))
        hf = ripple_rms(log["f_hat"][:, tele.m:tele.m + 3], dt, k0).max()
        label = f"{variant} observer (f_hat_e ripple {hf:.2g} N, HF RMS over the late 25 %)"
        whole.plot(t, f, color=colours[variant], lw=0.6, label=label)
        sel = (t >= t_zoom) & (t < t_zoom + 0.1)
        zoom.plot(t[sel], f[sel], ".-", color=colours[variant], lw=0.8, ms=3, label=variant)
    whole.set(xlabel="t (s)", ylabel="f_hat_e, z (N)",
              title="reflected force in rigid contact (rigid-contact-feedback, panda/panda, dt = 1e-3)")
    whole.axvspan(t_zoom, t_zoom + 0.1, color="0.85")
    whole.legend(loc="lower right")
    zoom.set(xlabel="t (s)", ylabel="f_hat_e, z (N)", title="100 ms of steady contact (the grey band above), every sample")
    zoom.legend(loc="upper right")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"figure saved to {path}")


def shipped(variants, out: Path, backend: str = "auto", tasks=("position", "pose")) -> None:
    """Every shipped scenario in each task at its own duration and dt, per variant: the
    conditions held (the report's count), the ripple and the estimate error."""
    rows = []
    print(f"{'scenario':23s} {'task':8s} {'variant':15s} {'held':>6s} {'tau_m HF':>9s} {'f_e HF N':>9s} "
          f"{'F rel':>7s} {'e2 pos':>9s} {'e2 rot':>9s}  violated", flush=True)
    for name in scn.available_scenarios():
        for task in tasks:
            for variant in variants:
                setup = scn.build(scn.load_scenario(name), task=task, gains=dict(VARIANTS[variant]), backend=backend)
                log = scn.run(setup, progress=False)
                tele = setup.tele
                s = summary(log, tele)
                parts = error_parts(log, tele.m)
                report = condition_report(log, tele)
                r = {"scenario": name, "task": task, "variant": variant,
                     "conditions_held": int(sum(c.held for c in report)), "conditions": len(report),
                     "violated": [f"{c.name} [{c.where}] {c.lhs:.3g} <= {c.rhs:.3g}" for c in report if not c.held],
                     "tau_master_hf": s.get("tau_master_ripple", float("nan")),
                     "f_hat_e_hf": s.get("f_hat_e_ripple", float("nan")),
                     "F_hat_rel_err_late": s["F_hat_rel_err_late"],
                     "e2_position_late_rms": parts["e2_position_late_rms"],
                     "e2_orientation_late_rms": parts.get("e2_orientation_late_rms", float("nan"))}
                rows.append(r)
                print(f"{name:23s} {task:8s} {variant:15s} {r['conditions_held']:>3d}/{r['conditions']:<2d} "
                      f"{r['tau_master_hf']:9.4f} {r['f_hat_e_hf']:9.4f} {r['F_hat_rel_err_late']:7.4f} "
                      f"{r['e2_position_late_rms']:9.2e} {r['e2_orientation_late_rms']:9.2e}  "
                      + "; ".join(r["violated"]), flush=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", nargs="+", default=["rigid-contact-feedback", "free-motion"])
    p.add_argument("--pairs", nargs="+", default=["panda/panda", "panda/xarm7"])
    p.add_argument("--tasks", nargs="+", default=["position", "pose"])
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--duration", type=float, default=10.0, help="s (default 10)")
    p.add_argument("--dt", type=float, default=1e-3, help="s (default 1e-3)")
    p.add_argument("--no-conditions", action="store_true", help="skip the condition report (faster)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    p.add_argument("--backend", default="auto", choices=["auto", "numba", "numpy"],
                   help="the law's backend (numpy: the same law without compiling a kernel per pair, task and observer)")
    p.add_argument("--shipped", action="store_true",
                   help="instead: every shipped scenario, both tasks, at its own duration (conditions held)")
    p.add_argument("--figure", type=Path, nargs="?", const=DEFAULT_OUT.with_name("chatter_reflected_force.png"),
                   help="instead: the figure of the reflected force in rigid contact, paper vs implicit")
    p.add_argument("--table", type=Path, help="instead: print the table of a JSON this script wrote")
    args = p.parse_args()
    if args.table is not None:
        print_table(json.loads(args.table.read_text()))
        return
    if args.figure is not None:
        figure(args.figure, args.duration, args.dt, args.backend)
        return
    if args.shipped:
        shipped(args.variants, args.out if args.out != DEFAULT_OUT else DEFAULT_OUT.with_name("chatter_shipped.json"),
                args.backend, args.tasks)
        return
    rows = []
    print(HEADER, flush=True)
    for scenario in args.scenarios:
        for pair in args.pairs:
            for task in args.tasks:
                for variant in args.variants:
                    r = measure(scenario, pair, task, variant, args.duration, args.dt, not args.no_conditions,
                                args.backend)
                    rows.append(r)
                    print(line(r), flush=True)
                    for v in r["violated"]:
                        print(f"    VIOLATED {v}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
