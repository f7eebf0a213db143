"""Two sites as two processes on localhost (``redteleop site slave|master``): 30 s at 1 kHz
of wall-contact-feedback (the soft wall, reflection k_f = 1, the scenario's scripted
operator), on the bare loopback and with an emulated channel of 50 +- 10 ms one way and
5 % loss at each site's received stream (``--delay 0.04 --jitter 0.02 --loss 0.05``).

Per case: the one-way delay of the packets on the wire (NTP's clock, per direction) and
the age of the data each site used (wire and emulation), the packets lost and refused,
the loop lateness at both sites (p50, p99, max, overruns), and on the merged log the late
RMS of ||e2|| and the late operator/contact force ratio F_H/F_E (as
``benchmarks/delay_study.py`` computes them). Then the same scenario in one process,
``simulate`` of ``TwoSites`` with a ``Channel`` at the measured delays (per direction
the least measured age as the delay, the spread to its p99 as the jitter, the measured
loss), compared with the two processes. Writes ``benchmarks/results/two_process.json``.

    python benchmarks/two_process.py                  # 30 s per case
    python benchmarks/two_process.py --duration 10

A third case floods the slave from a third process during a localhost run: 10^4 datagrams
per second for ``--duration`` s (at 30 s, 3 x 10^5) of random bytes, truncated packets and
packets under another key, from another address (made before, so the attacking process
only sends); the slave must count each under its
cause, move as in the clean run, and keep its loop's lateness.

Timing depends on the machine's load (the script records ``uptime`` before and after):
compare runs made side by side.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
SCENARIO = "wall-contact-feedback"
EMULATED = ("--delay", "0.04", "--jitter", "0.02", "--loss", "0.05")
LATE = 0.25   # the last quarter of the run, as the delay study


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "redteleop.cli", *args]


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


ATTACKER = r"""
import json, sys, time
import numpy as np
from redteleop.network import packets as pk
from redteleop.network.transport import UdpTransport
port, end, rate = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
me = UdpTransport(("127.0.0.1", 0))
peer = me.resolve("127.0.0.1", port)
rng = np.random.default_rng(7)
wrong = bytes(32)
pool = []   # made before the flood: sending is then all the loop does
for i in range(1000):
    forged = pk.encode(wrong, pk.DATA, int(rng.integers(0, 2**63)), i, time.perf_counter_ns(), 0, 0,
                       memoryview(rng.standard_normal(17).data).cast("B"))
    pool.append(("magic", rng.bytes(int(rng.integers(80, 600)))))
    pool.append(("length", forged[:-int(rng.integers(1, 60))]))
    pool.append(("tag", forged))
    pool.append(("short", rng.bytes(int(rng.integers(0, 79)))))
sent = dict.fromkeys(("magic", "length", "tag", "short"), 0)
start = time.perf_counter()
i = 0
while time.time() < end:
    due = start + i / rate
    while time.perf_counter() < due:
        pass
    cause, data = pool[i % len(pool)]
    me.send(data, peer)
    sent[cause] += 1
    i += 1
print(json.dumps(sent))
"""


def run_pair(folder: Path, key: Path, duration: float, extra: tuple[str, ...], flood: float = 0.0) -> dict:
    """Run a slave and a master (and, with ``flood`` > 0, an attacker sending that many
    datagrams per second to the slave); the two logs and the merged one."""
    slave = subprocess.Popen(_cli("site", "slave", SCENARIO, "--listen", "127.0.0.1:0", "--key", str(key),
                                  "--duration", str(duration), "--out", str(folder / "slave.npz"), *extra),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert slave.stdout is not None
    port = None
    while port is None:
        line = slave.stdout.readline()
        if not line:
            raise SystemExit(f"the slave stopped: {slave.stderr.read() if slave.stderr else ''}")
        found = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
        port = int(found.group(1)) if found else None
    master = subprocess.Popen(_cli("site", "master", SCENARIO, "--connect", f"127.0.0.1:{port}", "--key",
                                   str(key), "--duration", str(duration), "--out", str(folder / "master.npz"),
                                   *extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    attacker = None
    if flood:
        assert master.stdout is not None
        while "running" not in master.stdout.readline():   # the loops start a second later
            pass
        # the loops start a second after the line; the flood ends a second before they do
        end = time.time() + duration
        attacker = subprocess.Popen([sys.executable, "-c", ATTACKER, str(port), str(end), str(flood)],
                                    stdout=subprocess.PIPE, text=True)
    out_m, err_m = master.communicate()
    out_s, err_s = slave.communicate()
    sent = json.loads(attacker.communicate()[0]) if attacker is not None else None
    if master.returncode or slave.returncode:
        raise SystemExit(f"a site failed: {err_m} {err_s}")
    print(out_m.strip().splitlines()[-1])
    print(out_s.strip().splitlines()[-1])
    merged = subprocess.run(_cli("merge", str(folder / "master.npz"), str(folder / "slave.npz"), "--out",
                                 str(folder / "run.npz")), capture_output=True, text=True)
    if merged.returncode:
        raise SystemExit(merged.stderr)
    return {"master": folder / "master.npz", "slave": folder / "slave.npz", "run": folder / "run.npz",
            "flood_sent": sent}


def quality(log, tele) -> dict:
    """Late RMS ||e2|| and late F_H/F_E (``benchmarks/delay_study.py``)."""
    from redteleop.analysis.contact import endpoint_forces
    from redteleop.analysis.metrics import error_norms

    m = tele.m
    e2 = error_norms(log, m)[1]
    k0 = int((1.0 - LATE) * log.steps)
    f_h = endpoint_forces(tele, 0, log["q"], log["F"], 5)
    f_e = endpoint_forces(tele, 1, log["q"], log["F"], 5)
    late = max(len(f_e) // 4, 1)
    return {"e2_late_rms_mm": float(np.sqrt(np.mean(e2[k0:] ** 2))) * 1e3,
            "force_ratio": float(np.mean(f_h[-late:]) / np.mean(f_e[-late:])),
            "contact_force_late": float(np.mean(f_e[-late:]))}


def pct(x: np.ndarray, scale: float = 1e3) -> dict:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if not x.size:
        return {}
    p = np.percentile(x, [1, 50, 99, 99.9]) * scale
    return {"p1": float(p[0]), "p50": float(p[1]), "p99": float(p[2]), "p99.9": float(p[3]),
            "max": float(x.max() * scale)}


def measure(files: dict) -> dict:
    from redteleop.sim.simulation import Log

    logs = {k: Log.load(v) for k, v in files.items() if k != "flood_sent"}
    run = logs["run"]
    tele = run.teleoperator()
    row: dict = {"steps": run.steps}
    for role in ("master", "slave"):
        log = logs[role]
        site, timing = log.meta["site"], log.meta["timing"]
        delay = np.asarray(log["link_delay"])
        fresh = np.flatnonzero(np.diff(np.asarray(log["link_rx"]), prepend=0.0) > 0)
        row[role] = {"received": site["received"], "sent": site["sent"], "lost_wire": site["lost"],
                     "lost_total": int(np.asarray(log["link_lost"])[-1]), "rejected": site["rejected_total"],
                     "holds": sum(1 for e in site["events"] if e["kind"] == "hold"),
                     "wire_delay_ms": pct(delay[fresh]), "age_ms": pct(np.asarray(log["link_age"])[100:]),
                     "lateness_us": timing["lateness"], "overruns": timing["overruns"],
                     "compute_us": timing["compute"], "control_us": timing["control"]}
    row["two_process"] = quality(run, tele)
    if files.get("flood_sent"):
        counted = logs["slave"].meta["site"]["rejected"]
        row["flood"] = {"sent": files["flood_sent"], "counted": counted,
                        "all_counted": all(counted.get(k, 0) == v for k, v in files["flood_sent"].items())}
    return row


def simulated(row: dict, duration: float, delay_steps: int = 0) -> dict:
    """``simulate`` of ``TwoSites`` at the measured delays (module docstring)."""
    import redteleop as rt
    from redteleop.network import Channel, TwoSites
    from redteleop.sim import scenario as scn

    setup = scn.build(scn.load_scenario(SCENARIO), duration=duration)
    # the age a site's data had when used, per direction: master -> slave is the slave's
    ages = (row["slave"]["age_ms"], row["master"]["age_ms"])
    delay = tuple(max(a["p1"] * 1e-3, 0.0) for a in ages)
    jitter = max(max(a["p99"] * 1e-3 - d, 0.0) for a, d in zip(ages, delay))
    sent = row["master"]["sent"] + row["slave"]["sent"]
    lost = row["master"]["lost_total"] + row["slave"]["lost_total"]
    channel = Channel(delay=delay, jitter=jitter, loss=min(lost / max(sent, 1), 0.99))
    sites = TwoSites.around(setup.tele, setup.controller, channel)
    log = rt.simulate(setup.tele, sites, setup.q0, None, setup.duration, setup.dt, progress=False,
                      **setup.plant_args())
    return {"channel": channel.to_dict(), **quality(log, setup.tele)}


def watchdog(folder: Path, key: Path, loop: tuple[str, ...], figure: Path) -> dict:
    """Kill the master (SIGKILL) 3 s into a free-motion run (the scenario's operator, its
    7.9 cm/s circle), restart it 1 s later: the slave tool's displacement from the hold
    on, when it comes to rest, ||e2|| at the kill, and the largest step-to-step torque
    change of the slave after the resume against the steady run's. The figure plots the
    displacement."""
    import signal

    from redteleop.sim.simulation import Log

    def start(role: str, out: str, *extra: str) -> subprocess.Popen:
        return subprocess.Popen(_cli("site", role, "free-motion", "--key", str(key), "--out", str(folder / out),
                                     "--duration", "120", *loop, *extra),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def line(p: subprocess.Popen, word: str) -> str:
        assert p.stdout is not None
        while True:
            text = p.stdout.readline()
            if not text or word in text:
                return text

    # the slave waits out the restart (a new process builds and handshakes: seconds) rather
    # than stopping as if the master were gone for good
    slave = start("slave", "slave.npz", "--listen", "127.0.0.1:0", "--peer-timeout", "60")
    port = int(re.search(r":(\d+);?$", line(slave, "listening").strip().split()[-1]).group(1))
    first = start("master", "m1.npz", "--connect", f"127.0.0.1:{port}")
    line(first, "running")
    time.sleep(4.0)          # the loop starts a second after the line: the kill is ~3 s into the run
    first.send_signal(signal.SIGKILL)
    first.wait()
    time.sleep(1.0)
    second = start("master", "m2.npz", "--connect", f"127.0.0.1:{port}", "--duration", "3")
    second.communicate()
    time.sleep(0.5)
    slave.send_signal(signal.SIGTERM)
    slave.communicate()
    log = Log.load(folder / "slave.npz")
    tele = log.teleoperator()
    m, dt = tele.m, log.meta["dt"]
    events = log.meta["site"]["events"]
    hold = next(e for e in events if e["kind"] == "hold")
    resume = next((e for e in events if e["kind"] == "resume"), None)
    kh = hold["step"]
    kr = resume["step"] if resume else log.steps
    x = np.asarray(log["x"])[:, m:m + 3]
    moved = np.linalg.norm(x[kh:kr] - x[kh], axis=1)
    window = int(round(0.1 / dt))
    speed = np.linalg.norm(x[kh + window:kr] - x[kh:kr - window], axis=1) / (window * dt)
    rest = next((i for i in range(len(speed)) if speed[i:].max() < 1e-3), None)
    s2 = tele.slices[1]
    dtau = np.abs(np.diff(np.asarray(log["tau"])[:, s2], axis=0)).max(axis=1)
    out = {"silent_s": hold["silent_s"], "e2_at_hold_mm": float(np.linalg.norm(log["e_T"][kh, m:m + 3])) * 1e3,
           "moved_max_mm": float(moved.max()) * 1e3,
           "moved_at_0.5s_mm": float(moved[min(int(0.5 / dt), len(moved) - 1)]) * 1e3,
           "speed_0.5s_after_mm_s": float(speed[int(0.5 / dt):int(0.6 / dt)].mean()) * 1e3,
           "rest_below_1mm_s_after_s": None if rest is None else rest * dt,
           "steady_dtau_max": float(dtau[500:kh - 100].max()),
           "resumed": resume is not None,
           "resume_dtau_max": float(dtau[kr:kr + int(1.0 / dt)].max()) if resume else None,
           "events": [e["kind"] for e in events]}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    t = (np.arange(len(moved))) * dt
    ax.plot(t, moved * 1e3, label="slave tool displacement from the hold")
    ax.axhline(5.0, color="r", ls="--", lw=0.8, label="5 mm target")
    ax.axhline(out["e2_at_hold_mm"], color="gray", ls=":", lw=0.8, label="||e2|| at the hold")
    ax.axvline(0.5, color="k", ls=":", lw=0.8)
    ax.set_xlabel("time since the hold (s)  [master killed; hold after %.0f ms of silence]" % (hold["silent_s"] * 1e3))
    ax.set_ylabel("mm")
    ax.set_title("watchdog: slave after kill -9 of the master (free-motion, 1 kHz, localhost)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(figure, dpi=110)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", type=Path, default=RESULTS / "two_process.json")
    ap.add_argument("--cases", nargs="*", help="localhost, emulated, flood, watchdog (default all)")
    ap.add_argument("--priority", type=int, default=0, help="both loops under SCHED_FIFO at this priority (root)")
    ap.add_argument("--max-overruns", type=int, default=None,
                    help="consecutive overruns that stop a site (default the runner's 200)")
    args = ap.parse_args(argv)
    loop: tuple[str, ...] = ("--priority", str(args.priority))
    if args.max_overruns:
        loop += ("--max-overruns", str(args.max_overruns))
    result: dict = {"scenario": SCENARIO, "duration": args.duration, "uptime_before": uptime(), "cases": {},
                    "priority": args.priority, "max_overruns": args.max_overruns}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        key = folder / "site.key"
        subprocess.run(_cli("keygen", str(key)), check=True, capture_output=True)
        cases = (("localhost", "localhost", (), 0.0), ("emulated", "emulated 50+-10 ms, 5 % loss", EMULATED, 0.0),
                 ("flood", "localhost, flood 1e4/s", (), 1e4))
        for short, name, extra, flood in cases:
            if args.cases and short not in args.cases:
                continue
            extra = (*extra, *loop)
            case = folder / f"case{len(result['cases'])}"
            case.mkdir()
            print(f"-- {name} ({uptime()})")
            files = run_pair(case, key, args.duration, extra, flood)
            row = measure(files)
            row["uptime_after_run"] = uptime()
            row["simulated"] = simulated(row, args.duration)
            a, b = row["two_process"], row["simulated"]
            row["relative"] = {k: (a[k] - b[k]) / b[k] for k in ("e2_late_rms_mm", "force_ratio") if b[k]}
            if "flood" in row:
                print(f"   flood: {row['flood']}")
            result["cases"][name] = row
            for role in ("master", "slave"):
                r = row[role]
                print(f"   {role}: wire delay {r['wire_delay_ms']} ms; age {r['age_ms']} ms; lost {r['lost_total']}"
                      f" of {r['received'] + r['lost_total']}; late {r['lateness_us']} us; overruns {r['overruns']}")
            print(f"   two processes {a}; simulated {b}; relative {row['relative']}")
        if not args.cases or "watchdog" in args.cases:
            (folder / "watchdog").mkdir()
            print(f"-- watchdog ({uptime()})")
            result["watchdog"] = watchdog(folder / "watchdog", key, loop, args.out.with_name("two_process_watchdog.png"))
            print(f"   {result['watchdog']}")
    result["uptime_after"] = uptime()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
