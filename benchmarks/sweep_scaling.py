"""How does a sweep scale? runs/s in one process, on 1 and on 2 local Dask workers.

    python benchmarks/sweep_scaling.py [--runs N] [--duration S] [--rounds R] [--out DIR]

The same Monte-Carlo sweep of N runs of the free-motion scenario (S s simulated each,
default 10 s at dt = 1e-3) runs, in R interleaved rounds (so the machine's load weighs
on every column alike):

- ``inprocess``: ``redteleop.sim.sweep.run_one`` called in a loop in this process (no
  Dask: the floor a worker cannot beat);
- ``workers_1``, ``workers_2``: ``redteleop.sweep`` on a LocalCluster of 1 / 2
  single-threaded worker processes, results written to a Parquet ``--out``. The cluster
  is started (and warmed up: each worker loads the compiled law once) before the clock
  starts; start-up is reported on its own.

Per column: runs/s = N / wall time of the sweep, the mean wall time of one run as the row
records it (build, simulate, metrics), and the per-run overhead = (workers x sweep wall
time - sum of the rows' wall times) / N: the time a worker spends per run on anything but
the run (scheduling, serialisation, writing the parts, idling at the end), also as a
fraction of the mean run; ``overhead_per_run_busiest_s``: the same for the worker that ran
longest, without the sweep's fixed cost (spec, manifest, plugin, reading back: a sweep of one
tiny run, measured on the same cluster) and without the other workers' idle tail, i.e. the
per-run cost of the machinery a long sweep pays. ``cpu_over_wall``: the rows' CPU time over their wall time (below 1
when the runs waited for a core: a machine busier than its workers). ``first_over_median``: the first run on each worker over the
median run: ~1 when the warm-up loaded the compiled code before the first run.

Writes a table to stdout and ``DIR/sweep_scaling.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from redteleop.sim import sweep as sw  # noqa: E402


def spec(runs: int, duration: float) -> dict:
    return {"scenario": "free-motion", "duration": duration, "dt": 1e-3,
            "random": {"samples": runs, "seed": 0, "operator.stiffness": {"uniform": [100.0, 300.0]}}}


def inprocess(s: sw.SweepSpec) -> tuple[float, list[dict]]:
    t0 = time.perf_counter()
    rows = [sw.run_one(s.base, r) for r in s.runs()]
    return time.perf_counter() - t0, rows


def on_cluster(s: sw.SweepSpec, workers: int) -> tuple[float, float, float, list[dict]]:
    from dask.distributed import Client

    from redteleop.sim._warmup import WarmUp

    t0 = time.perf_counter()
    cluster = sw.local_cluster(workers)
    client = Client(cluster)
    client.wait_for_workers(workers)
    client.register_plugin(WarmUp(s.base), name=WarmUp.name)
    startup = time.perf_counter() - t0
    try:
        sw.sweep(spec(1, 0.01), client=client, progress=False)  # this process imports pandas / pyarrow
        with tempfile.TemporaryDirectory() as tmp:  # what a sweep costs besides its runs
            t1 = time.perf_counter()
            tiny = sw.sweep(spec(1, 0.01), client=client, out=Path(tmp) / "out", progress=False)
            fixed = time.perf_counter() - t1 - float(tiny["wall_time"].sum())
        with tempfile.TemporaryDirectory() as tmp:
            t1 = time.perf_counter()
            df = sw.sweep(s, client=client, out=Path(tmp) / "out", progress=False)
            wall = time.perf_counter() - t1
    finally:
        client.close()
        cluster.close()
    return wall, startup, fixed, df.to_dict("records")


def column(name: str, wall: float, rows: list[dict], workers: int, startup: float | None = None,
           fixed: float = 0.0) -> dict:
    n = len(rows)
    times = [r["wall_time"] for r in rows]
    mean = statistics.fmean(times)
    overhead = (workers * wall - sum(times)) / n
    first = {}
    for r in rows:  # rows in completion order per worker: the lowest run index came first
        w = r.get("worker", "inprocess")
        if w not in first or r["run"] < first[w]["run"]:
            first[w] = r
    med = statistics.median(times)
    out = {"column": name, "workers": workers, "runs": n, "wall_s": wall, "runs_per_s": n / wall,
           "run_mean_s": mean, "run_median_s": med, "overhead_per_run_s": overhead,
           "overhead_fraction": overhead / mean,
           "first_over_median": statistics.fmean(r["wall_time"] for r in first.values()) / med,
           # < 1: the runs waited for a core (other processes on the machine)
           "cpu_over_wall": sum(r["cpu_time"] for r in rows) / sum(times),
           "statuses": sorted({r["status"] for r in rows})}
    # the busiest worker's idle time per run: the tail (other workers done, waiting for
    # the last run) and the fixed cost left out, what is left is the per-run machinery
    busy: dict = {}
    for r in rows:
        busy.setdefault(r.get("worker"), []).append(r["wall_time"])
    slowest = max(busy.values(), key=sum)
    out["overhead_per_run_busiest_s"] = (wall - fixed - sum(slowest)) / len(slowest)
    out["overhead_fraction_busiest"] = out["overhead_per_run_busiest_s"] / statistics.fmean(slowest)
    if startup is not None:
        out["startup_s"] = startup
        # the sweep's own fixed cost (spec, manifest, plugin, reading back) taken out
        out["fixed_s"] = fixed
        out["overhead_per_run_excl_fixed_s"] = (workers * (wall - fixed) - sum(times)) / n
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=8)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = p.parse_args(argv)
    s = sw.load_spec(spec(args.runs, args.duration))
    inprocess(sw.load_spec(spec(1, 0.01)))  # this process loads the compiled law before timing
    rounds = []
    for k in range(args.rounds):
        cols = []
        wall, rows = inprocess(s)
        cols.append(column("inprocess", wall, rows, 1))
        for w in (1, 2):
            wall, startup, fixed, rows = on_cluster(s, w)
            cols.append(column(f"workers_{w}", wall, rows, w, startup, fixed))
        rounds.append(cols)
        for c in cols:
            print(f"round {k}: {c['column']:10s} {c['runs_per_s']:6.3f} runs/s  run {c['run_mean_s']:.3f} s  "
                  f"overhead/run {c['overhead_per_run_s'] * 1e3:7.1f} ms ({100 * c['overhead_fraction']:5.1f} %)  "
                  f"first/median {c['first_over_median']:.2f}  cpu/wall {c['cpu_over_wall']:.2f}  "
                  f"start-up {c.get('startup_s', 0.0):.1f} s  "
                  f"fixed {c.get('fixed_s', 0.0):.2f} s", flush=True)
    names = [c["column"] for c in rounds[0]]
    med = {n: {key: statistics.median(r[i][key] for r in rounds) for key, v in rounds[0][i].items()
               if isinstance(v, float)} for i, n in enumerate(names)}
    ratios = {"workers_1_over_inprocess": med["workers_1"]["runs_per_s"] / med["inprocess"]["runs_per_s"],
              "workers_2_over_workers_1": med["workers_2"]["runs_per_s"] / med["workers_1"]["runs_per_s"]}
    print("median over rounds:")
    for n in names:
        m = med[n]
        excl = m.get("overhead_per_run_excl_fixed_s")
        busiest = (f"; busiest worker idle {m['overhead_per_run_busiest_s'] * 1e3:.1f} ms per run "
                   f"({100 * m['overhead_fraction_busiest']:.1f} %)")
        print(f"  {n:10s} {m['runs_per_s']:6.3f} runs/s  run {m['run_mean_s']:.3f} s  overhead/run "
              f"{m['overhead_per_run_s'] * 1e3:7.1f} ms ({100 * m['overhead_fraction']:5.1f} % of a run)"
              + (f", {excl * 1e3:.1f} ms without the sweep's fixed {m['fixed_s']:.2f} s" if excl is not None else "")
              + busiest)
    print("  ratios: " + ", ".join(f"{k} = {v:.2f}" for k, v in ratios.items()))
    result = {"spec": spec(args.runs, args.duration), "rounds": rounds, "median": med, "ratios": ratios,
              "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                          "loadavg_at_end": os.getloadavg()}}
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "sweep_scaling.json"
    path.write_text(json.dumps(result, indent=1))
    print(f"written {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
