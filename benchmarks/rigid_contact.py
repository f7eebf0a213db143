"""Rigid contact on the MuJoCo plant: how the contact force develops.

    python benchmarks/rigid_contact.py [SCENARIO ...] [--set KEY=VALUE ...] [--out DIR]

For each scenario (default: rigid-contact and wall-contact-rigid) the run's contact force
at the slave's tool (``log["contact_force"]``, N) at 2, 4, 8, 12, 16 and 20 s, the
operator's force at the master's tool (the logged F_H read back through the master's tool
Jacobian, N), the coordination error e2 = x_s - x_m, the deepest penetration, and the
largest |tau_j| / effort limit_j up to each time. The paper's law as written: no safety
limit and no feedback unless ``--set`` says otherwise (``--set safety.torque=effort --set
safety.task_force=effort`` for the default limits, ``--set teleop.reflection=1``). Writes a
table and ``DIR/rigid_contact.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from redteleop import RedteleopError
from redteleop.plants.mujoco import tool_point_force
from redteleop.sim import scenario as scn

HERE = Path(__file__).resolve().parent
TIMES = (2.0, 4.0, 8.0, 12.0, 16.0, 20.0)
#: The paper's law as written: the safety limits off (``--set`` can turn them on again).
AS_WRITTEN = ("safety.torque=none", "safety.task_force=none")


def study(name: str, settings) -> dict:
    settings = [*AS_WRITTEN, *settings]
    setup = scn.build(scn.apply_settings(scn.load_scenario(name), [scn.parse_setting(s) for s in settings]))
    try:
        log, stopped = scn.run(setup, progress=False), None
    except RedteleopError as err:  # a stopped run keeps what it computed
        log, stopped = err.log, str(err)
    tele, m = setup.tele, setup.tele.m
    fc = np.linalg.norm(log["contact_force"], axis=1)
    worst = np.maximum.accumulate((np.abs(log["tau"]) / tele.effort_limit).max(axis=1))
    sm = tele.slices[0]
    rows = []
    for T in TIMES:
        k = int(round(T / setup.dt)) - 1
        if k >= log.steps:
            break
        f_op = tool_point_force(tele, log["q"][k, sm], log["F"][k, sm], arm=0)
        rows.append({"t": T, "contact_N": float(fc[k]), "operator_N": float(np.linalg.norm(f_op)),
                     "e2_mm": float(np.linalg.norm(log["e_T"][k, m:]) * 1e3),
                     "depth_mm": float(log["contact_depth"][k] * 1e3), "max_tau_over_limit": float(worst[k])})
    return {"scenario": name, "settings": list(settings), "stopped": stopped, "rows": rows,
            "max_contact_N": float(fc.max()), "max_depth_mm": float(log["contact_depth"].max() * 1e3)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scenarios", nargs="*", default=["rigid-contact", "wall-contact-rigid"])
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", type=Path, default=HERE / "results")
    args = p.parse_args(argv)
    results = [study(name, args.set) for name in args.scenarios]
    for res in results:
        print(f"{res['scenario']} {' '.join(res['settings'])}" + (f" (stopped: {res['stopped']})" if res["stopped"] else ""))
        print(f"  {'t (s)':>6} {'|f_contact| N':>14} {'|f_operator| N':>15} {'ratio':>7} {'|e2| mm':>8} "
              f"{'depth mm':>9} {'max|tau|/limit':>15}")
        for r in res["rows"]:
            ratio = r["contact_N"] / r["operator_N"] if r["operator_N"] > 0 else float("nan")
            print(f"  {r['t']:6.1f} {r['contact_N']:14.2f} {r['operator_N']:15.2f} {ratio:7.1f} {r['e2_mm']:8.2f} "
                  f"{r['depth_mm']:9.3f} {r['max_tau_over_limit']:15.3f}")
        print(f"  max |f_contact| {res['max_contact_N']:.2f} N, max depth {res['max_depth_mm']:.3f} mm")
    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / "rigid_contact.json"
    out.write_text(json.dumps(results, indent=2))
    print(f"written {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
