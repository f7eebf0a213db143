"""The compiled step's cost per task, to compare two checkouts side by side (the machine's
load swings between processes, so run them alternately, several times, and compare the
10th percentiles, which the load inflates least):

    for i in 1 2 3 4 5 6; do
      PYTHONPATH=/path/to/other/checkout python benchmarks/step_cost.py
      python benchmarks/step_cost.py --observer implicit
      python benchmarks/step_cost.py --observer paper
    done

Prints one JSON line: per task, the median and the 10th percentile of ``step_into``'s wall
time (us) over 15 rounds of a 400-step closed-loop trajectory of panda/panda (the
``control_rate.py`` set-up, gamma = 0). ``--observer`` is omitted for a checkout without
``Gains.observer``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import redteleop as rt
from redteleop.forces import SpringOperator


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--observer", help="Gains.observer (omit for a checkout without it)")
    p.add_argument("--tasks", nargs="+", default=["position", "pose"])
    args = p.parse_args()
    gains = rt.Gains(**({"observer": args.observer} if args.observer else {}))
    out = {}
    for task in args.tasks:
        tele = rt.Teleoperator("panda", "panda", task=task)
        op = SpringOperator(tele.master, stiffness=100.0, damping=20.0, amplitude=(0.0, 0.05, 0.05),
                            frequency=(0.0, 0.25, 0.25))
        q0 = tele.q_home.copy()
        q0[tele.slices[0]][[1, 3]] += (0.1, 0.1)
        q0[tele.slices[1]][[1, 3]] += (-0.1, 0.15)
        log = rt.simulate(tele, rt.RedundantTeleopController(tele, 1e-3, gains), q0, duration=0.4, operator=op,
                          progress=False)
        T, Q, V = log["t"], np.ascontiguousarray(log["q"]), np.ascontiguousarray(log["v"])
        ctrl = rt.RedundantTeleopController(tele, 1e-3, gains)
        buf = np.empty(ctrl.output_size)
        samples = []
        for _ in range(15):
            ctrl.reset(Q[0], V[0], T[0])
            for k in range(len(T)):
                t0 = time.perf_counter_ns()
                ctrl.step_into(T[k], Q[k], V[k], buf)
                samples.append(time.perf_counter_ns() - t0)
        out[task] = {"median_us": round(float(np.median(samples)) / 1e3, 2),
                     "p10_us": round(float(np.percentile(samples, 10)) / 1e3, 2)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
