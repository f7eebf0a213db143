"""The task observer's gains in both tasks. e_1 and e_2 (position and
orientation parts, late RMS and final) with the old defaults (beta3 = 2, beta4 = 0.5 on
every row, beta1 = 2) and the new ones, under smooth persistent forces of our own (a
sinusoidal hand on the master, a sinusoidal push on the slave's tool point), for
panda/panda and panda/xarm7, and the condition report of each run.

    python benchmarks/gains_study.py [--duration 8] [--dt 1e-3] [--report]
    python benchmarks/gains_study.py --shipped    # the bounds behind the defaults

``--shipped`` runs every shipped scenario in both tasks with the old and the default gains:
errors, estimate errors, conditions held, and the largest measured bounds per kind (joint
forces; position and orientation rows of F_T_bar): the defaults are 1.5x these maxima.
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

from redteleop import Gains, RedundantTeleopController, Teleoperator, simulate
from redteleop.forces import SpringOperator
from redteleop.controllers.paper import task_rows
from redteleop.sim import scenario as scn
from redteleop.analysis.conditions import condition_report, format_conditions, measure_bounds
from redteleop.analysis.metrics import error_parts, summary

#: The defaults before the per-row task defaults (README: "The sgn gains must beat the force rates").
OLD_GAINS = dict(beta1=2.0, beta3=2.0, beta4=0.5)


class SinusoidalPush:
    """A smooth persistent force f(t) = ramp(t) a sin(w t + phi) (per axis, world frame)
    at the arm's tool point, F = J^T f: C^infinity after a C2 ramp of 1 s."""

    def __init__(self, arm, amplitude=(2.0, 1.5, 3.0), omega=(0.9, 1.3, 0.6), phase=(0.0, 1.0, 2.0)):
        self.arm, self.data = arm, arm.create_data()
        self.a, self.w, self.phi = (np.asarray(x, dtype=float) for x in (amplitude, omega, phase))

    def __call__(self, t, q, v):
        s = min(max(t, 0.0), 1.0)
        ramp = s**3 * (10 - 15 * s + 6 * s * s)
        J = pin.computeFrameJacobian(self.arm.model, self.data, q, self.arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        return J[:3].T @ (ramp * self.a * np.sin(self.w * t + self.phi))


def persistent_forces(tele):
    """The study's forces: a hand of 100 N/m moving 2 cm at 0.1-0.27 Hz (1.5-3 N) on the
    master, :class:`SinusoidalPush` (1.5-3 N at 0.6-1.3 rad/s) on the slave."""
    hand = SpringOperator(tele.master, stiffness=100.0, damping=10.0, amplitude=(0.02, 0.02, 0.02),
                          frequency=(0.1, 0.27, 0.2), phase=(0.0, 1.0, 2.0), ramp=1.0)
    return hand, SinusoidalPush(tele.slave)


def run(master, slave, task, gains=None, duration=8.0, dt=1e-3):
    """(tele, log) of one run from 3 cm / 0.05 rad per joint off home, the study's forces."""
    tele = Teleoperator(master, slave, task=task)
    ctrl = RedundantTeleopController(tele, dt, gains)
    hand, push = persistent_forces(tele)
    q0 = tele.q_home + 0.05
    log = simulate(tele, ctrl, q0, None, duration, dt, hand, push, progress=False)
    return tele, log


def shipped() -> None:
    """Every shipped scenario, both tasks: the bounds with the default gains (their largest
    values set the defaults), the conditions held, and what the old and new defaults give
    (e_1, e_2 late RMS; the estimate errors and the e_N_dot floor, which the sgn chatter
    sets and which grow with the sgn gains)."""
    worst = {"F": 0.0, "position": 0.0, "orientation": 0.0}
    print(f"{'scenario':14s} {'task':8s} {'gains':5s} {'e1 late':>9s} {'e2 late':>9s} {'F_hat rel':>9s} "
          f"{'F_T rel':>9s} {'eN late':>9s}  held   bounds (new gains)")
    for name in scn.available_scenarios():
        for task in ("position", "pose"):
            for label, gains in (("old", OLD_GAINS), ("new", None)):
                setup = scn.build(scn.load_scenario(name), task=task, gains=gains)
                log = scn.run(setup, progress=False)
                s = summary(log, setup.tele)
                rep = condition_report(log, setup.tele)
                line = (f"{name:14s} {task:8s} {label:5s} {s['e1_late_rms']:9.2e} {s['e2_late_rms']:9.2e} "
                        f"{s['F_hat_rel_err_late']:9.3f} {s['F_T_hat_rel_err_late']:9.3f} {s['e_N_dot_late_rms']:9.2e}"
                        f"  {sum(c.held for c in rep):2d}/{len(rep)}")
                if label == "new":
                    b = measure_bounds(log)
                    kinds = np.array(task_rows(setup.tele.m))
                    here = {"F": b.F.max(), **{k: b.F_T_bar[kinds == k].max() for k in sorted(set(kinds))}}
                    line += "  " + "  ".join(f"{k} {v:.3f}" for k, v in here.items())
                    for k, v in here.items():
                        worst[k] = max(worst[k], float(v))
                print(line)
    print("largest:", "  ".join(f"{k} {v:.3f} (x1.5 = {1.5 * v:.2f})" for k, v in worst.items()))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=8.0)
    p.add_argument("--dt", type=float, default=1e-3)
    p.add_argument("--report", action="store_true", help="print each run's condition report")
    p.add_argument("--shipped", action="store_true", help="the bounds on the shipped scenarios (defaults)")
    args = p.parse_args()
    if args.shipped:
        shipped()
        return
    cols = ["e1_position", "e1_orientation", "e2_position", "e2_orientation"]
    print(f"{'pair':13s} {'task':8s} {'gains':5s} " + " ".join(f"{c + ' late/final':>27s}" for c in cols)
          + "  conditions held")
    for master, slave in (("panda", "panda"), ("panda", "xarm7")):
        for task in ("position", "pose"):
            for label, gains in (("old", Gains(**OLD_GAINS)), ("new", Gains())):
                tele, log = run(master, slave, task, gains, args.duration, args.dt)
                e = error_parts(log, tele.m)
                rep = condition_report(log, tele, gains)
                cells = [f"{e[c + '_late_rms']:.2e} / {e[c + '_final']:.2e}" if c + "_final" in e else "-"
                         for c in cols]
                print(f"{master + '/' + slave:13s} {task:8s} {label:5s} " + " ".join(f"{c:>27s}" for c in cells)
                      + f"  {sum(c.held for c in rep)}/{len(rep)}")
                if args.report:
                    print(format_conditions(rep))


if __name__ == "__main__":
    main()
