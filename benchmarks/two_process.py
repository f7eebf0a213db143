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


def run_pair(folder: Path, key: Path, duration: float, extra: tuple[str, ...]) -> dict:
    """Run a slave and a master; the two logs and the merged one."""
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
    master = subprocess.run(_cli("site", "master", SCENARIO, "--connect", f"127.0.0.1:{port}", "--key", str(key),
                                 "--duration", str(duration), "--out", str(folder / "master.npz"), *extra),
                            capture_output=True, text=True)
    out_s, err_s = slave.communicate()
    if master.returncode or slave.returncode:
        raise SystemExit(f"a site failed: {master.stderr} {err_s}")
    print(master.stdout.strip().splitlines()[-1])
    print(out_s.strip().splitlines()[-1])
    merged = subprocess.run(_cli("merge", str(folder / "master.npz"), str(folder / "slave.npz"), "--out",
                                 str(folder / "run.npz")), capture_output=True, text=True)
    if merged.returncode:
        raise SystemExit(merged.stderr)
    return {"master": folder / "master.npz", "slave": folder / "slave.npz", "run": folder / "run.npz"}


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

    logs = {k: Log.load(v) for k, v in files.items()}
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", type=Path, default=RESULTS / "two_process.json")
    args = ap.parse_args(argv)
    result: dict = {"scenario": SCENARIO, "duration": args.duration, "uptime_before": uptime(), "cases": {}}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        key = folder / "site.key"
        subprocess.run(_cli("keygen", str(key)), check=True, capture_output=True)
        for name, extra in (("localhost", ()), ("emulated 50+-10 ms, 5 % loss", EMULATED)):
            case = folder / name.split()[0]
            case.mkdir()
            print(f"-- {name} ({uptime()})")
            files = run_pair(case, key, args.duration, extra)
            row = measure(files)
            row["uptime_after_run"] = uptime()
            row["simulated"] = simulated(row, args.duration)
            a, b = row["two_process"], row["simulated"]
            row["relative"] = {k: (a[k] - b[k]) / b[k] for k in ("e2_late_rms_mm", "force_ratio") if b[k]}
            result["cases"][name] = row
            for role in ("master", "slave"):
                r = row[role]
                print(f"   {role}: wire delay {r['wire_delay_ms']} ms; age {r['age_ms']} ms; lost {r['lost_total']}"
                      f" of {r['received'] + r['lost_total']}; late {r['lateness_us']} us; overruns {r['overruns']}")
            print(f"   two processes {a}; simulated {b}; relative {row['relative']}")
    result["uptime_after"] = uptime()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
