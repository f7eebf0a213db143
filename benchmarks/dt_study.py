"""Pitfall 3: the sgn terms of (37), (64) chatter in discrete time. How the estimate and
tracking errors and the felt ripple scale with dt, for the observers' discretisations
(``Gains.observer``): the paper's explicit Euler with its exact sgn and with the smooth
tanh option, and the implicit (backward-Euler) observer, the default.

    python benchmarks/dt_study.py [--scenario free-motion] [--duration 6] [--dts ...]
        [--variants paper paper-tanh implicit] [--eps 0.01]

The ripple is the master torque's high-frequency RMS over the late 25 %
(``redteleop.analysis.ripple``: the signal minus its 20 ms centred moving average, max over
joints), N m.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from redteleop.sim import scenario as scn
from redteleop.analysis.metrics import summary

VARIANTS = ("paper", "paper-tanh", "implicit")


def gains_of(variant: str, eps: float) -> dict:
    if variant == "paper-tanh":
        return {"observer": "paper", "sign_epsilon": eps}
    return {"observer": variant}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="free-motion", help="scenario name (default free-motion)")
    p.add_argument("--duration", type=float, default=6.0, help="simulated time per run, s (default 6)")
    p.add_argument("--dts", type=float, nargs="+", default=[2e-3, 1e-3, 5e-4, 2.5e-4, 1e-4],
                   help="control steps dt to compare, s")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS,
                   help="observer variants (paper-tanh: the paper's with tanh(e / eps))")
    p.add_argument("--eps", type=float, default=0.01, help="sign_epsilon of paper-tanh")
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "dt_study.json",
                   help="the JSON file written")
    args = p.parse_args()
    rows = []
    print(f"{'variant':>10s} {'dt':>8s} {'RMS|F^-F|':>10s} {'rel':>7s} {'rel F_T':>8s} "
          f"{'e1 final':>10s} {'e2 final':>10s} {'|eN| late':>10s} {'ripple':>9s}")
    for variant in args.variants:
        for dt in args.dts:
            setup = scn.build(scn.load_scenario(args.scenario), dt=dt, duration=args.duration,
                              gains=gains_of(variant, args.eps))
            log = scn.run(setup, progress=False)
            s = summary(log, setup.tele)
            rows.append({"variant": variant, "eps": args.eps if variant == "paper-tanh" else 0.0, "dt": dt, **s})
            print(f"{variant:>10s} {dt:8.1e} {s['F_hat_err_late_rms']:10.3e} {s['F_hat_rel_err_late']:7.4f} "
                  f"{s['F_T_hat_rel_err_late']:8.4f} {s['e1_final']:10.3e} {s['e2_final']:10.3e} "
                  f"{s['e_N_dot_late_rms']:10.3e} {s['tau_master_ripple']:9.2e}", flush=True)
    for variant in args.variants:
        sel = [r for r in rows if r["variant"] == variant]
        dts = np.array([r["dt"] for r in sel])
        err = np.array([r["F_hat_err_late_rms"] for r in sel])
        slope = np.polyfit(np.log(dts), np.log(err), 1)[0]
        print(f"{variant}: RMS |F_hat - F| ~ dt^{slope:.2f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
