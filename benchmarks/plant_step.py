"""How fast is the MuJoCo plant against the built-in one?

    python benchmarks/plant_step.py [--repeat R] [--steps K] [--out DIR]

Two closed-loop trajectories of K steps with the paper's controller are recorded first:
free-motion (no contact) and rigid-contact (the slave's tool pressed on a MuJoCo table
from 2 s on; the recorded window starts at 4 s, in contact). Then, in R interleaved rounds
(so that the machine's load weighs on every column alike), each plant steps through the
recorded states and torques (``force_into`` + ``advance``, what ``simulate`` calls per
step) and the median per-step time is kept:

(p)   the built-in plant (``redteleop.plants.Plant``: force models + one aba), free-motion;
(m)   ``MujocoPlant`` on the same free-motion states (no objects);
(mc)  ``MujocoPlant`` of rigid-contact on its in-contact states (one active contact);
(r)   of which: reading the contact force and depth after a step in contact
      (``MujocoPlant._record_contacts``);

and the closed-loop ``simulate`` of free-motion (K steps, logging on) on each plant.
Writes a table and ``DIR/plant_step.json``; ratios are the numbers to compare.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from redteleop import simulate
from redteleop.plants.euler import Plant
from redteleop.sim import scenario as scn
from redteleop.sim.simulation import versions

HERE = Path(__file__).resolve().parent


def _record(name: str, start: float, steps: int):
    """(setup, states Q, V, torques TAU) of a scenario's run, from t = start on."""
    setup = scn.build(scn.load_scenario(name), duration=start + steps * 1e-3)
    log = scn.run(setup, progress=False)
    k0 = int(round(start / setup.dt))
    return setup, log["t"][k0:], log["q"][k0:], log["v"][k0:], log["tau"][k0:]


def _time_plant(plant, T, Q, V, TAU, dt) -> float:
    """Seconds per step of force_into + advance over the recorded states."""
    nv = Q.shape[1]
    F, qn, vn, inf = np.zeros(nv), np.empty(nv), np.empty(nv), np.full(nv, np.inf)
    force_into, advance = plant.force_into, plant.advance
    t0 = time.perf_counter()
    for k in range(len(T)):
        F[:] = 0.0
        force_into(T[k], Q[k], V[k], F)
        advance(Q[k], V[k], TAU[k], F, dt, inf, inf, qn, vn)
    return (time.perf_counter() - t0) / len(T)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=15)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--out", type=Path, default=HERE / "results")
    args = p.parse_args(argv)

    free, *free_traj = _record("free-motion", 0.0, args.steps)
    contact, *contact_traj = _record("rigid-contact", 4.0, args.steps)
    assert np.linalg.norm(contact.plant.contact_force) > 1.0, "rigid-contact: the tool is not on the table"
    from redteleop.plants.mujoco import MujocoPlant

    builtin = Plant(free.tele, free.operator, free.environment)
    mujoco_free = MujocoPlant(free.tele, free.operator, free.environment)
    columns = {"p": (builtin, free_traj), "m": (mujoco_free, free_traj), "mc": (contact.plant, contact_traj)}
    samples: dict[str, list[float]] = {k: [] for k in (*columns, "r", "sim_p", "sim_m")}
    for _ in range(args.repeat):
        for key, (plant, traj) in columns.items():
            if hasattr(plant, "reset"):
                plant.reset()
            samples[key].append(_time_plant(plant, *traj, free.dt))
        t0 = time.perf_counter()
        for _ in range(args.steps):
            contact.plant._record_contacts()   # the state the (mc) column ended in: in contact
        samples["r"].append((time.perf_counter() - t0) / args.steps)
        for key, plant in (("sim_p", None), ("sim_m", mujoco_free)):
            kw = {"plant": plant} if plant is not None else {"operator": free.operator}
            t0 = time.perf_counter()
            simulate(free.tele, free.controller, free.q0, duration=args.steps * free.dt, dt=free.dt,
                     progress=False, **kw)
            samples[key].append((time.perf_counter() - t0) / args.steps)

    med = {k: float(np.median(v)) * 1e6 for k, v in samples.items()}
    rows = [("(p)  built-in plant, free-motion", med["p"]), ("(m)  MujocoPlant, free-motion", med["m"]),
            ("(mc) MujocoPlant, rigid-contact in contact", med["mc"]),
            ("(r)  of which reading the contact", med["r"]),
            ("simulate free-motion, built-in plant", med["sim_p"]), ("simulate free-motion, MujocoPlant", med["sim_m"])]
    for label, us in rows:
        print(f"{label:46s} {us:8.2f} us/step")
    ratios = {"m/p": med["m"] / med["p"], "mc/p": med["mc"] / med["p"], "sim_m/sim_p": med["sim_m"] / med["sim_p"]}
    for k, r in ratios.items():
        print(f"{k:12s} {r:6.3f}")
    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / "plant_step.json"
    out.write_text(json.dumps({"median_us": med, "ratios": ratios, "steps": args.steps, "repeat": args.repeat,
                               "versions": versions()}, indent=2, sort_keys=True))
    print(f"written {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
