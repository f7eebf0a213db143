"""The real-time loop on this machine: 60 s at 1 kHz of rigid-contact-feedback (MuJoCo
table, reflection k_f = 1), driven by a recorded hand through the threaded input, with
the live view streaming and then without it, in both tasks.

Per run: the lateness of the steps (start - deadline) and the compute time of the whole
step and of the controller step alone (p50, p99, p99.9, max), the overruns (steps that
ended after the next deadline), the CPU used (the loop's process and thread, the viewer
process, the meshcat server). Then the latency from a key press to the master moving (the
first step whose hand target changed after the press), a terminal keyboard read through a
pseudo-terminal, and the replay check: the session of the first run replayed by
``simulate`` from its own scenario, compared bit for bit. Writes
``benchmarks/results/realtime.json`` and the histogram figure ``realtime.png``.

    python benchmarks/realtime.py                      # 60 s runs, the loop at normal priority
    python benchmarks/realtime.py --priority 50        # the loop thread under SCHED_FIFO 50 (root)
    python benchmarks/realtime.py --duration 10 --tasks position

Timing depends on the machine's load: the script records ``uptime`` before and after;
compare runs made side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import pty
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
SCENARIO = "rigid-contact-feedback"


def person(duration: float, dt: float, pose: bool):
    """A person's session, made up: the hand presses the master 6 cm down over 3 s (the
    slave onto the table, 3 cm below), sways 3 cm sideways at 0.2 Hz (and, in the pose
    task, turns +-0.2 rad about z at 0.15 Hz); the clutch is released for 5 s from 20 s
    on, the reflection switched off from 35 s to 40 s, the motion scale one step up at
    45 s. Returns (targets, commands) per step."""
    K = int(round(duration / dt))
    t = np.arange(K) * dt
    ramp = np.clip(t / 3.0, 0.0, 1.0)
    s = ramp * ramp * (3 - 2 * ramp)
    targets = np.zeros((K, 6 if pose else 3))
    targets[:, 2] = -0.06 * s
    targets[:, 1] = 0.03 * s * np.sin(2 * np.pi * 0.2 * t)
    if pose:
        targets[:, 5] = 0.2 * s * np.sin(2 * np.pi * 0.15 * t)
    cmd = np.ones((K, 3))
    f = duration / 60.0
    cmd[(t >= 20 * f) & (t < 25 * f), 0] = 0.0
    cmd[(t >= 35 * f) & (t < 40 * f), 1] = 0.0
    cmd[t >= 45 * f, 2] = 1.25
    return targets, cmd


def _children_cpu(pids) -> float:
    import psutil

    total = 0.0
    for pid in pids:
        try:
            c = psutil.Process(pid).cpu_times()
            total += c.user + c.system
        except psutil.Error:
            pass
    return total


def run_one(task: str, view_on: bool, duration: float, priority, session_path=None) -> dict:
    from redteleop.realtime import RealtimeRunner, live_setup, recorded_scenario
    from redteleop.realtime.inputs import RecordedInput
    from redteleop.realtime.view import LiveProcess
    from redteleop.sim import scenario as scn

    sc = scn.apply_settings(scn.load_scenario(SCENARIO), {"task": task})
    setup, coupling, plant = live_setup(sc)
    targets, cmd = person(duration, setup.dt, task == "pose")
    device = RecordedInput(targets, cmd, setup.dt)
    view = LiveProcess(setup.tele, setup.scene) if view_on else None
    runner = RealtimeRunner(setup.tele, setup.controller, plant, setup.q0, setup.dt, input=device, coupling=coupling,
                            duration=duration, view=view, priority=priority)
    server = view.viewer.window.server_proc.pid if view is not None else None
    cpu_server0 = _children_cpu([server]) if server else 0.0
    log = runner.run()
    tm = log.meta["timing"]
    server_cpu = (_children_cpu([server]) - cpu_server0) / tm["wall_s"] if server else 0.0
    if view is not None:
        view.close()
    out = {"task": task, "view": view_on, "timing": tm, "stop": log.meta["stop"], "server_cpu": server_cpu}
    if session_path is not None:
        log.meta["scenario"] = recorded_scenario(setup.scenario, session_path, log.steps * setup.dt)
        log.save(session_path)
    out["_late"] = log["late"] * 1e6
    out["_compute"] = log["compute"] * 1e6
    out["_control"] = log["control"] * 1e6
    return out


def viewer_cpu_probe(task: str, duration: float) -> float:
    """The viewer process's CPU share, s per s: measured on a run of its own (psutil, while
    it draws)."""
    import psutil

    from redteleop.realtime import RealtimeRunner, live_setup
    from redteleop.realtime.inputs import RecordedInput
    from redteleop.realtime.view import LiveProcess
    from redteleop.sim import scenario as scn

    sc = scn.apply_settings(scn.load_scenario(SCENARIO), {"task": task})
    setup, coupling, plant = live_setup(sc)
    targets, cmd = person(duration, setup.dt, task == "pose")
    view = LiveProcess(setup.tele, setup.scene)
    runner = RealtimeRunner(setup.tele, setup.controller, plant, setup.q0, setup.dt,
                            input=RecordedInput(targets, cmd, setup.dt), coupling=coupling, duration=duration, view=view)
    runner.start()
    while runner.latest < 0:
        time.sleep(0.05)
    proc = psutil.Process(view._proc.pid)
    c0, w0 = sum(proc.cpu_times()[:2]), time.perf_counter()
    time.sleep(duration * 0.8)
    share = (sum(proc.cpu_times()[:2]) - c0) / (time.perf_counter() - w0)
    runner.join()
    view.close()
    return share


def key_latency(presses: int = 20, gap: float = 1.5) -> dict:
    """Key press to the master moving: a KeyboardInput on a pseudo-terminal, one isolated
    press of W every ``gap`` s (the target at rest before each), the press time taken just
    before the byte is written; the latency is the time to the start of the first step
    whose hand target changed, in periods."""
    import threading

    from redteleop.realtime import RealtimeRunner, live_setup
    from redteleop.realtime.inputs import KeyboardInput
    from redteleop.sim import scenario as scn

    setup, coupling, plant = live_setup(scn.load_scenario(SCENARIO))
    master, slave = pty.openpty()
    device = KeyboardInput(fd=slave)
    duration = presses * gap + 2.0
    runner = RealtimeRunner(setup.tele, setup.controller, plant, setup.q0, setup.dt, input=device, coupling=coupling,
                            duration=duration)
    stamps = []

    def typist():
        while runner.latest < 0:
            time.sleep(0.01)
        time.sleep(1.0)
        for _ in range(presses):
            stamps.append(time.perf_counter_ns())
            os.write(master, b"w")
            time.sleep(gap)
    th = threading.Thread(target=typist, daemon=True)
    th.start()
    log = runner.run()
    th.join()
    os.close(master)
    os.close(slave)
    dt_ns = setup.dt * 1e9
    begin = runner.start_ns + np.arange(log.steps) * dt_ns + log["late"] * 1e9
    moving = np.flatnonzero(np.any(np.diff(log["hand"], axis=0) != 0, axis=1)) + 1
    lat = []
    for p in stamps:
        after = moving[begin[moving] >= p]
        if len(after):
            lat.append((begin[after[0]] - p) / dt_ns)
    lat = np.array(lat)
    return {"presses": len(stamps), "matched": int(len(lat)), "periods_median": float(np.median(lat)),
            "periods_max": float(lat.max()), "periods": lat.round(3).tolist()}


def replay_check(session_path) -> dict:
    import redteleop as rt
    from redteleop.sim import scenario as scn

    live = rt.Log.load(session_path)
    t0 = time.perf_counter()
    replay = scn.run(scn.from_log(live))
    return {"steps": live.steps, "tau_equal": bool(np.array_equal(live["tau"], replay["tau"])),
            "q_equal": bool(np.array_equal(live["q"], replay["q"])),
            "max_tau_difference": float(np.abs(live["tau"] - replay["tau"]).max()),
            "replay_s": time.perf_counter() - t0}


def figure(runs, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    bins = np.logspace(-1, 5, 121)
    for r in runs:
        label = f"{r['task']}, view {'on' if r['view'] else 'off'}"
        for ax, key in zip(axes, ("_late", "_compute", "_control")):
            x = np.maximum(r[key], 0.1)
            ax.hist(x, bins=bins, histtype="step", label=label, linewidth=1.4)
    titles = ("lateness (start - deadline)", "compute: the whole step", "compute: the controller step")
    for ax, title in zip(axes, titles):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("us")
        ax.set_title(title)
        ax.axvline(1000.0, color="k", linestyle=":", linewidth=1)
        ax.grid(True, which="major", alpha=0.3)
    axes[0].axvline(200.0, color="r", linestyle="--", linewidth=1, label="target p99 200 us")
    axes[2].axvline(100.0, color="r", linestyle="--", linewidth=1, label="target p99 100 us")
    axes[0].set_ylabel("steps")
    axes[0].legend(fontsize=8)
    axes[2].legend(fontsize=8)
    fig.suptitle(f"{SCENARIO}, 1 kHz, {runs[0]['timing']['steps'] / 1000:.0f} s per run "
                 f"(dotted: the period; load before {runs[0]['timing']['load_before'][0]:.1f})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(result: dict) -> str:
    """The README's table of one result."""
    rows = ["| task, view | lateness p50 / p99 / p99.9 / max | step compute p50 / p99 | controller compute p50 / p99 "
            "| overruns (longest run) | CPU: loop thread, process |", "|---|---|---|---|---|---|"]
    for r in result["runs"]:
        t = r["timing"]
        la, co, ct = t["lateness"], t["compute"], t["control"]
        rows.append(f"| {r['task']}, {'on' if r['view'] else 'off'} | {la['p50']:.0f} / {la['p99']:.0f} / "
                    f"{la['p99.9']:.0f} / {la['max']:.0f} | {co['p50']:.0f} / {co['p99']:.0f} | {ct['p50']:.0f} / "
                    f"{ct['p99']:.0f} | {t['overruns']} ({t['max_consecutive_overruns']}) | "
                    f"{100 * t['cpu_loop_thread']:.0f} %, {100 * t['cpu_process']:.0f} % |")
    k = result["key_latency"]
    rows.append("")
    rows.append(f"Key press to the hand target moving: median {k['periods_median']:.2f}, max {k['periods_max']:.2f} "
                f"periods ({k['matched']} presses); viewer process {100 * result['viewer_cpu']:.0f} % of a core, "
                f"meshcat server {100 * result['runs'][0]['server_cpu']:.0f} %; replay of the first session: torques "
                f"bit for bit {result['replay']['tau_equal']} ({result['replay']['steps']} steps).")
    return "\n".join(rows)


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--tasks", nargs="+", default=["position", "pose"])
    p.add_argument("--priority", type=int, default=None, help="SCHED_FIFO priority of the loop thread")
    p.add_argument("--presses", type=int, default=20)
    p.add_argument("--out", type=Path, default=RESULTS / "realtime.json")
    args = p.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    before = uptime()
    print("before:", before, flush=True)
    runs = []
    session = args.out.with_name("realtime_session.npz")
    for task in args.tasks:
        for view_on in (True, False):
            r = run_one(task, view_on, args.duration, args.priority,
                        session if (task == args.tasks[0] and view_on) else None)
            tm = r["timing"]
            print(f"{task:8s} view {'on ' if view_on else 'off'}: late p50 {tm['lateness']['p50']:.0f} "
                  f"p99 {tm['lateness']['p99']:.0f} p99.9 {tm['lateness']['p99.9']:.0f} max {tm['lateness']['max']:.0f} us; "
                  f"compute p99 {tm['compute']['p99']:.0f} us, control p99 {tm['control']['p99']:.0f} us; "
                  f"overruns {tm['overruns']} (longest run {tm['max_consecutive_overruns']}); stop {r['stop']['kind']}; "
                  f"cpu loop thread {100 * tm['cpu_loop_thread']:.0f} %, process {100 * tm['cpu_process']:.0f} %, "
                  f"meshcat server {100 * r['server_cpu']:.0f} %", flush=True)
            runs.append(r)
    viewer = viewer_cpu_probe(args.tasks[0], min(args.duration, 10.0))
    print(f"viewer process: {100 * viewer:.0f} % of a core", flush=True)
    keys = key_latency(args.presses)
    print(f"key press -> hand target moving: median {keys['periods_median']:.2f}, max {keys['periods_max']:.2f} "
          f"periods ({keys['matched']} of {keys['presses']} presses)", flush=True)
    replay = replay_check(session)
    print(f"replay of the {args.tasks[0]} session with the view: tau bit for bit {replay['tau_equal']}, "
          f"q {replay['q_equal']} ({replay['steps']} steps)", flush=True)
    after = uptime()
    print("after:", after, flush=True)
    figure(runs, args.out.with_suffix(".png"))
    result = {"scenario": SCENARIO, "duration": args.duration, "priority": args.priority, "uptime_before": before,
              "uptime_after": after, "viewer_cpu": viewer, "key_latency": keys, "replay": replay,
              "runs": [{k: v for k, v in r.items() if not k.startswith("_")} for r in runs]}
    args.out.write_text(json.dumps(result, indent=1, default=float))
    print(table(result))
    session.unlink(missing_ok=True)
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
