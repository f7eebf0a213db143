"""What a run's analysis costs against the run: ``summary`` (a sweep row's metrics and the
table of ``redteleop run``/``summary``) and the condition report, as ratios to the
simulation that made the log, at dt = 1e-5, 1e-4, 1e-3 (free-motion; the first row pays
SciPy's import for the spline). Ratios measured side by side in one process; the machine's
load moves each time, not much the ratios.

    python benchmarks/analysis_cost.py [--scenario free-motion]
"""

from __future__ import annotations

import argparse
import time

from redteleop.analysis.conditions import condition_report
from redteleop.analysis.metrics import summary
from redteleop.sim import scenario as scn


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="free-motion")
    args = p.parse_args()
    print(f"{'dt':>8s} {'duration':>9s} {'run s':>8s} {'summary s':>10s} {'x run':>7s} {'report s':>9s} {'x run':>7s}")
    for dt, duration in ((1e-5, 1.0), (1e-4, 4.0), (1e-3, 10.0)):
        setup = scn.build(scn.apply_settings(scn.load_scenario(args.scenario), [("dt", dt), ("duration", duration)]))
        a = time.perf_counter()
        log = scn.run(setup, progress=False)
        b = time.perf_counter()
        summary(log, setup.tele)
        c = time.perf_counter()
        condition_report(log, setup.tele)
        d = time.perf_counter()
        run, s, r = b - a, c - b, d - c
        print(f"{dt:8g} {duration:9g} {run:8.2f} {s:10.3f} {s / run:7.3f} {r:9.3f} {r / run:7.3f}")


if __name__ == "__main__":
    main()
