"""How fast is the control loop? (``make bench``)

    python benchmarks/control_rate.py [--repeat R] [--steps K] [--quick] [--out DIR|FILE.json] [--simulate-only]

For each configuration (robot pair, task, gamma) a closed-loop trajectory of K steps is
simulated first; then, in R interleaved rounds over that trajectory (so that the load of
the machine at any moment weighs on every column alike), each of these is timed per call
and summarised as the median:

(a)  the Pinocchio calls one step needs, both arms: computeCoriolisMatrix, crba,
     computeGeneralizedGravity, getFrameJacobian, getFrameJacobianTimeVariation on each
     arm's model (the floor); (a3) three of them once each on the combined model
     (``Teleoperator.model``, both arms per call): computeCoriolisMatrix, crba,
     computeGeneralizedGravity, the calls of the numpy backend's step; (a1)
     computeCoriolisMatrix alone on the combined model, the one call of the compiled step
     (it reads the frame Jacobians, M(q) and g(q) from the data that call fills,
     ``redteleop.law.dynamics``);
(b)  ``RedundantTeleopController.step`` as shipped (default backend), and (b_np) with
     backend="numpy"; (b_pp) the same step with the paper's explicit observer
     (``Gains(observer="paper")``; the default is the implicit one): (b)/(b_pp) is what
     the implicit observer costs;
(c)  the literal reference of the law, ``benchmarks/reference.py`` (full 2n x 2n
     matrices, explicit inverses), checked equal to the library's torque to 1e-9 (relative
     to the torque scale) over the whole trajectory;
(d)  the plant step: both hidden force models and the semi-implicit Euler step (one aba
     on the combined model, with the simulation's checks);
(e)  one full closed-loop step of ``simulate`` (controller, plant, log, checks): its wall
     time over a K-step run, divided by K.

Then the shipped sub-task and field against subclasses of them with no change
(``JointLimits``, ``CircleField``, target: at most 1.1 x the shipped class's step, both
in the kernel) and, for scale, subclasses that override the evaluation (Python fallback),
timed interleaved as (b).

Then the simulation throughput: ``simulate`` of the free-motion scenario at dt = 1e-3,
logging on (10 s of simulated time, 2 s with --quick), and the first step of a fresh
process (import, construction, the first step loading the cached compiled kernel).

Writes a table to stdout and ``DIR/control_rate.json``. Exit status 1 if a torque check
fails.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

HERE = Path(__file__).resolve().parent

from reference import ReferenceController  # noqa: E402 - the script's folder is on sys.path

import redteleop  # noqa: E402
from redteleop import Gains, RedundantTeleopController, Teleoperator, simulate  # noqa: E402
from redteleop.sim import scenario as scn  # noqa: E402
from redteleop.fields import CircleField  # noqa: E402
from redteleop.forces import SpringOperator  # noqa: E402
from redteleop.plants.euler import Plant  # noqa: E402
from redteleop.subtasks import JointLimits  # noqa: E402
from redteleop.sim.simulation import versions  # noqa: E402

CONFIGS = [(pair, task, gamma) for pair in (("panda", "panda"), ("panda", "ur5"))
           for task in ("position", "pose") for gamma in (0, 1)]
TOL = 1e-9
DT = 1e-3


def _setup(master, slave, task, gamma):
    tele = Teleoperator(master, slave, task=task)
    assist = CircleField(center=(0.0, 0.08, 0.0), normal=(1.0, 0.0, 0.0), m=tele.m) if gamma else None
    operator = SpringOperator(tele.master, stiffness=100.0, damping=20.0, amplitude=(0.0, 0.05, 0.05),
                              frequency=(0.0, 0.25, 0.25))
    q0 = tele.q_home.copy()
    q0[tele.slices[0]][[1, 3]] += (0.1, 0.1)       # both arms off home: errors to converge
    q0[tele.slices[1]][[1, 3]] += (-0.1, 0.15)
    return tele, assist, operator, q0


def _trajectory(tele, assist, operator, q0, steps):
    ctrl = RedundantTeleopController(tele, DT, assist=assist)
    log = simulate(tele, ctrl, q0, duration=steps * DT, operator=operator)
    return (log["t"].copy(), np.ascontiguousarray(log["q"]), np.ascontiguousarray(log["v"]),
            np.ascontiguousarray(log["tau"]))


def _floor(tele, T, Q, V, calls: int, out: list):
    """The Pinocchio calls of one step: (a, calls = 5) five per arm on each arm's model;
    (a3, calls = 3) the numpy backend's three, (a1, calls = 1) the compiled step's one, on
    the combined model (both arms per call)."""
    arms = [(a.model, a.create_data(), a.frame_id, s) for a, s in zip(tele.arms, tele.slices)]
    combined, cdata = tele.model, tele.model.createData()
    cor, crba, grav = pin.computeCoriolisMatrix, pin.crba, pin.computeGeneralizedGravity
    gj, gjd, lwa = pin.getFrameJacobian, pin.getFrameJacobianTimeVariation, pin.LOCAL_WORLD_ALIGNED
    clock = time.perf_counter_ns
    for k in range(len(T)):
        q, v = Q[k], V[k]
        t0 = clock()
        if calls == 5:
            for model, data, fid, s in arms:
                qi = q[s]
                cor(model, data, qi, v[s])
                crba(model, data, qi)
                grav(model, data, qi)
                gj(model, data, fid, lwa)
                gjd(model, data, fid, lwa)
        elif calls == 3:
            cor(combined, cdata, q, v)
            crba(combined, cdata, q)
            grav(combined, cdata, q)
        else:
            cor(combined, cdata, q, v)
        out.append(clock() - t0)


def _steps(ctrl, T, Q, V, out: list, taus=None):
    ctrl.reset(Q[0], V[0], T[0])
    clock = time.perf_counter_ns
    step = ctrl.step
    for k in range(len(T)):
        t0 = clock()
        tau = step(T[k], Q[k], V[k])
        out.append(clock() - t0)
        if taus is not None:
            taus.append(np.array(tau))


def _plant(tele, operator, T, Q, V, TAU, out: list):
    plant = Plant(tele, operator)
    vmax, tmax = 3.0 * tele.velocity_limit, 5.0 * tele.effort_limit
    F = np.zeros(tele.nv)
    qn, vn = np.empty(tele.nv), np.empty(tele.nv)
    clock = time.perf_counter_ns
    for k in range(len(T)):
        t0 = clock()
        plant.force_into(T[k], Q[k], V[k], F)
        plant.advance(Q[k], V[k], TAU[k], F, DT, vmax, tmax, qn, vn)
        out.append(clock() - t0)


def _closed_loop(tele, assist, operator, q0, steps) -> float:
    ctrl = RedundantTeleopController(tele, DT, assist=assist)
    t0 = time.perf_counter_ns()
    simulate(tele, ctrl, q0, duration=steps * DT, operator=operator, progress=False)
    return (time.perf_counter_ns() - t0) / steps


def _synchronised_errors(lib, lib_np, ref, T, Q, V) -> tuple[float, float]:
    """max |tau - tau_lib| / max(1, max |tau_lib|) of the numpy backend and the reference,
    each step taken from the library's state."""
    for c in (lib, lib_np, ref):
        c.reset(Q[0], V[0], T[0])
    taus = []
    for k in range(len(T)):
        lib_np.state.vector[:] = lib.state.vector
        ref.load_state(lib.state)
        taus.append((np.array(lib.step(T[k], Q[k], V[k])), lib_np.step(T[k], Q[k], V[k]),
                     ref.step(T[k], Q[k], V[k])))
    tau_lib, tau_np, tau_ref = (np.array([x[i] for x in taus]) for i in range(3))
    scale = max(1.0, float(np.max(np.abs(tau_lib))))
    return float(np.max(np.abs(tau_ref - tau_lib))) / scale, float(np.max(np.abs(tau_np - tau_lib))) / scale


def _us(samples) -> float:
    return float(np.median(samples)) / 1e3


def bench_config(master, slave, task, gamma, steps, repeat, ref_steps, numpy_steps):
    tele, assist, operator, q0 = _setup(master, slave, task, gamma)
    T, Q, V, TAU = _trajectory(tele, assist, operator, q0, steps)

    # (c) equals (b): every step of the trajectory through the library (default backend),
    # the numpy backend and the reference, each step from the library's state (see
    # ReferenceController.load_state), torques compared
    ref = ReferenceController(tele, DT, assist=assist)
    lib = RedundantTeleopController(tele, DT, assist=assist)
    lib_np = RedundantTeleopController(tele, DT, assist=assist, backend="numpy")
    err_ref, err_np = _synchronised_errors(lib, lib_np, ref, T, Q, V)

    lib_paper = RedundantTeleopController(tele, DT, Gains(observer="paper"), assist=assist)
    s = {key: [] for key in ("a", "a3", "a1", "b", "b_pp", "b_np", "c", "d", "e")}
    r = min(ref_steps, steps)
    rn = min(numpy_steps, steps)
    for _ in range(repeat):
        _floor(tele, T, Q, V, 5, s["a"])
        _floor(tele, T, Q, V, 3, s["a3"])
        _floor(tele, T, Q, V, 1, s["a1"])
        _steps(lib, T, Q, V, s["b"])
        _steps(lib_paper, T, Q, V, s["b_pp"])
        _steps(ref, T[:r], Q[:r], V[:r], s["c"])
        _steps(lib_np, T[:rn], Q[:rn], V[:rn], s["b_np"])
        _plant(tele, operator, T, Q, V, TAU, s["d"])
        s["e"].append(_closed_loop(tele, assist, operator, q0, steps))
    med = {key: _us(val) for key, val in s.items()}
    return {"master": master, "slave": slave, "task": task, "gamma": gamma, "backend": lib.backend,
            "steps": steps, "rounds": repeat, "median_us": med,
            "rate_hz": {key: 1e6 / val for key, val in med.items()},
            "ratio_b_over_a": med["b"] / med["a"], "ratio_b_over_a3": med["b"] / med["a3"],
            "ratio_b_over_a1": med["b"] / med["a1"],
            "ratio_c_over_b": med["c"] / med["b"], "ratio_b_over_b_paper": med["b"] / med["b_pp"],
            "max_rel_tau_diff_reference": err_ref, "max_rel_tau_diff_numpy": err_np}


class PlainJointLimits(JointLimits):
    """A user's subclass with no change: keeps the kernel's function."""


class PlainCircle(CircleField):
    """A user's subclass with no change."""


class OverriddenJointLimits(JointLimits):
    """Overrides the evaluation: the step calls it from Python."""

    def evaluate(self, q, v):
        return super().evaluate(q, v)


class OverriddenCircle(CircleField):
    def __call__(self, xi_1):
        return super().__call__(xi_1)


def subclass_ratios(steps: int, repeat: int) -> list[dict]:
    """(b) of a subclass over (b) of the shipped class, panda/panda position, the same
    trajectory, interleaved rounds: a no-change subclass (target <= 1.1) and an
    overriding one (the Python fallback)."""
    import warnings

    tele, _, operator, q0 = _setup("panda", "panda", "position", 1)
    out = []
    for kind, shipped, plain, overridden in (("JointLimits", JointLimits, PlainJointLimits, OverriddenJointLimits),
                                             ("CircleField", CircleField, PlainCircle, OverriddenCircle)):
        def make(cls, kind=kind):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", redteleop.FastPathWarning)
                if kind == "JointLimits":
                    return RedundantTeleopController(tele, DT, subtask=cls)
                return RedundantTeleopController(tele, DT, assist=cls(center=(0.0, 0.08, 0.0), m=tele.m))

        ctrls = {"shipped": make(shipped), "subclass": make(plain), "overridden": make(overridden)}
        T, Q, V, _ = _trajectory(tele, ctrls["shipped"].assist, operator, q0, steps)
        s = {key: [] for key in ctrls}
        for _ in range(repeat):
            for key, c in ctrls.items():
                _steps(c, T, Q, V, s[key])
        med = {key: _us(val) for key, val in s.items()}
        out.append({"class": kind, "median_us": med, "fast_path": {k: c.fast_path for k, c in ctrls.items()},
                    "ratio_subclass": med["subclass"] / med["shipped"],
                    "ratio_overridden": med["overridden"] / med["shipped"], "target": 1.1})
    return out


def _print_subclasses(rows: list[dict]) -> bool:
    print("Subclasses (panda/panda position, (b) in us): shipped, no-change subclass, overriding subclass")
    ok = True
    for r in rows:
        m = r["median_us"]
        good = r["ratio_subclass"] <= r["target"]
        ok &= good
        print(f"  {r['class']:12s} {m['shipped']:6.1f} {m['subclass']:6.1f} {m['overridden']:6.1f} | "
              f"subclass/shipped {r['ratio_subclass']:.2f} (target <= {r['target']:g}{'' if good else ', MISSED'}), "
              f"overriding/shipped {r['ratio_overridden']:.2f} | fast path {r['fast_path']}")
    return ok


def simulate_throughput(duration: float, runs: int = 5) -> dict:
    """simulate on the free-motion scenario at dt = 1e-3 with logging: steps per second."""
    setup = scn.build(scn.load_scenario("free-motion"), duration=duration, dt=DT)
    scn.run(scn.build(scn.load_scenario("free-motion"), duration=0.05, dt=DT))  # warm
    walls = []
    for _ in range(runs):
        setup = scn.build(scn.load_scenario("free-motion"), duration=duration, dt=DT)
        t0 = time.perf_counter()
        log = scn.run(setup, progress=False)
        walls.append(time.perf_counter() - t0)
    wall = float(np.median(walls))
    return {"scenario": "free-motion", "duration_s": duration, "dt": DT, "steps": log.steps,
            "wall_s_median": wall, "wall_s_all": walls, "steps_per_s": log.steps / wall,
            "us_per_step": wall / log.steps * 1e6, "backend": setup.controller.backend}


FRESH = """
import time
t0 = time.perf_counter()
import numpy as np
import redteleop
t1 = time.perf_counter()
tele = redteleop.Teleoperator("panda", "panda")
ctrl = redteleop.RedundantTeleopController(tele, 1e-3)
ctrl.reset(tele.q_home)
t2 = time.perf_counter()
ctrl.step(0.0, tele.q_home, np.zeros(tele.nv))
t3 = time.perf_counter()
ctrl.step(1e-3, tele.q_home, np.zeros(tele.nv))
t4 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2, t4 - t3, ctrl.backend)
"""


def fresh_process() -> dict:
    """A new interpreter: import, construction, first step (numba loads its cached code)."""
    out = subprocess.run([sys.executable, "-c", FRESH], capture_output=True, text=True, check=True)
    imp, build, first, second = (float(x) for x in out.stdout.split()[:4])
    return {"import_s": imp, "construct_s": build, "first_step_s": first, "second_step_s": second,
            "backend": out.stdout.split()[4]}


def allocations() -> list[dict]:
    """numba's allocations per compiled step beyond the call's own (``benchmarks/allocations.py``,
    panda/ur5 with the default sub-task, numba's allocation statistics)."""
    from allocations import count  # this script's folder is on sys.path

    return [{"task": task, "gamma": gamma, "allocations_per_step": count(task, gamma, "limits")}
            for task in ("position", "pose") for gamma in (0, 1)]


#: the targets of the loop-rate work: (b)/(a) and (e)/(a) per task, panda/panda (both gamma), and the
#: no-change subclass over the shipped class
TARGETS = {"b_over_a": {"position": 1.3, "pose": 1.8}, "e_over_a": {"position": 2.5, "pose": 3.3}, "subclass": 1.1}


def targets(rows: list[dict], subclasses: list[dict]) -> list[dict]:
    out = []
    for r in rows:
        if (r["master"], r["slave"]) != ("panda", "panda"):
            continue
        m = r["median_us"]
        for key, value in (("b_over_a", m["b"] / m["a"]), ("e_over_a", m["e"] / m["a"])):
            limit = TARGETS[key][r["task"]]
            out.append({"what": f"({key[0]})/(a) {r['task']} gamma={r['gamma']}", "value": value, "target": limit,
                        "met": value <= limit})
    for r in subclasses:
        out.append({"what": f"{r['class']} no-change subclass / shipped", "value": r["ratio_subclass"],
                    "target": TARGETS["subclass"], "met": r["ratio_subclass"] <= TARGETS["subclass"]})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=15, help="interleaved rounds per configuration")
    p.add_argument("--steps", type=int, default=400, help="trajectory steps per round")
    p.add_argument("--quick", action="store_true", help="fewer rounds and steps, 2 s of simulate")
    p.add_argument("--out", type=Path, default=HERE / "results",
                   help="a folder (writes control_rate.json in it) or a FILE.json (default benchmarks/results)")
    p.add_argument("--simulate-only", action="store_true",
                   help="only the simulate throughput (10 s of free-motion, 5 runs); prints, writes nothing")
    p.add_argument("--subclass-only", action="store_true",
                   help="only the subclass rows (shipped class vs subclasses); prints, writes nothing")
    args = p.parse_args(argv)
    if args.subclass_only:
        _print_subclasses(subclass_ratios(args.steps, args.repeat))
        return 0
    if args.simulate_only:
        thr = simulate_throughput(10.0)
        print(f"simulate (free-motion, panda/panda, dt = 1e-3, logging on): 10 s simulated in "
              f"{', '.join(f'{w:.3f}' for w in thr['wall_s_all'])} s: median {thr['steps_per_s']:.0f} steps/s, "
              f"best {thr['steps'] / min(thr['wall_s_all']):.0f} steps/s")
        return 0
    repeat, steps = (4, 150) if args.quick else (args.repeat, args.steps)
    ref_steps, numpy_steps = (30, 30) if args.quick else (60, 60)

    # warm-up: compile (or load) every kernel once before anything is timed
    tele, assist, operator, q0 = _setup("panda", "panda", "position", 1)
    _trajectory(tele, assist, operator, q0, 5)

    rows = []
    for (master, slave), task, gamma in CONFIGS:
        row = bench_config(master, slave, task, gamma, steps, repeat, ref_steps, numpy_steps)
        rows.append(row)
        print(f"  {master}/{slave} {task} gamma={gamma}: done", file=sys.stderr, flush=True)
    subclasses = subclass_ratios(steps, repeat)
    thr = simulate_throughput(2.0 if args.quick else 10.0)
    fresh = fresh_process()
    allocs = allocations() if redteleop.RedundantTeleopController(
        Teleoperator("panda", "panda"), DT).backend == "numba" else []
    goals = targets(rows, subclasses)

    head = (f"{'pair':12s} {'task':8s} {'g':>1s} | {'(a)':>6s} {'(a3)':>6s} {'(a1)':>6s} {'(b)':>6s} {'(b_np)':>7s} "
            f"{'(c)':>7s} {'(d)':>6s} {'(e)':>6s} | {'(b)/(a)':>7s} {'(b)/(a3)':>8s} {'(c)/(b)':>7s} {'(b)/(b_pp)':>10s} | "
            f"{'(b) Hz':>7s} {'(e) Hz':>7s} | {'|dtau| ref':>10s} {'numpy':>8s}")
    print(f"Control-loop rate: medians of per-call wall times in us ({repeat} rounds x {steps} steps, "
          f"backend {rows[0]['backend']}, dt = {DT:g})")
    print(head)
    print("-" * len(head))
    ok = True
    for r in rows:
        m = r["median_us"]
        good = r["max_rel_tau_diff_reference"] <= TOL and r["max_rel_tau_diff_numpy"] <= TOL
        ok &= good
        print(f"{r['master'] + '/' + r['slave']:12s} {r['task']:8s} {r['gamma']:1d} | {m['a']:6.1f} {m['a3']:6.1f} "
              f"{m['a1']:6.1f} "
              f"{m['b']:6.1f} {m['b_np']:7.1f} {m['c']:7.1f} {m['d']:6.1f} {m['e']:6.1f} | "
              f"{r['ratio_b_over_a']:7.2f} {r['ratio_b_over_a3']:8.2f} {r['ratio_c_over_b']:7.1f} "
              f"{r['ratio_b_over_b_paper']:10.3f} | "
              f"{r['rate_hz']['b']:7.0f} {r['rate_hz']['e']:7.0f} | {r['max_rel_tau_diff_reference']:10.1e} "
              f"{r['max_rel_tau_diff_numpy']:8.1e}{'' if good else '  FAIL'}")
    print()
    _print_subclasses(subclasses)
    print(f"\nsimulate (free-motion, panda/panda, dt = 1e-3, logging on): {thr['duration_s']:g} s simulated in "
          f"{thr['wall_s_median']:.3f} s (median of {len(thr['wall_s_all'])}): {thr['steps_per_s']:.0f} steps/s, "
          f"{thr['us_per_step']:.1f} us/step")
    print(f"fresh process: import {fresh['import_s']:.2f} s, construction {fresh['construct_s']:.2f} s, "
          f"first step {fresh['first_step_s']:.3f} s, second step {1e6 * fresh['second_step_s']:.0f} us "
          f"({fresh['backend']})")
    print("\ntargets, panda/panda:")
    for g in goals:
        print(f"  {g['what']:42s} {g['value']:5.2f}  target <= {g['target']:g}  {'met' if g['met'] else 'MISSED'}")
    if allocs:
        print("numba allocations per compiled step beyond the call's own (NUMBA_NRT_STATS): "
              + ", ".join(f"{a['task']} gamma={a['gamma']}: {a['allocations_per_step']:g}" for a in allocs))
    print("(a) Pinocchio floor, 5 calls per arm; (a3) the 3 calls (combined model) of the numpy backend's step; "
          "(a1) the 1 call of the compiled step; (b) step; (b_pp) step with observer='paper'; "
          "(b_np) step, numpy backend; (c) literal reference; "
          "(d) plant (forces + Euler step); (e) closed-loop step "
          "of simulate")

    path = args.out if args.out.suffix == ".json" else args.out / "control_rate.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    result = {"command": " ".join([Path(sys.executable).name, *sys.argv]), "rows": rows,
              "subclasses": subclasses, "simulate": thr, "fresh_process": fresh, "tolerance": TOL, "versions": versions(),
              "targets": goals, "allocations": allocs,
              "machine": {"processor": platform.processor(), "machine": platform.machine(),
                          "cpus": __import__("os").cpu_count()},
              "redteleop": redteleop.__version__}
    path.write_text(json.dumps(result, indent=1))
    print(f"wrote {path}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
