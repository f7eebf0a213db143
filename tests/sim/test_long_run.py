"""A long run in bounded memory: 200 s simulated with log_every = 100 grows the process's
peak RSS by a small fraction of what the unthinned log would take (a real subprocess,
measured with ``resource``)."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.compiled import compiled

CODE = """
import json, resource
from redteleop.sim import scenario as scn
from redteleop.sim.recording import log_bytes

def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

warm = scn.build(scn.load_scenario("free-motion"), duration=0.2)
scn.run(warm, progress=False)  # compiled code, models, imports: all loaded before measuring
before = peak_mb()
setup = scn.build(scn.load_scenario("free-motion"), duration=200.0)
log = scn.run(setup, progress=False, log_every=100)
steps = int(round(200.0 / setup.dt))
full_mb = log_bytes(steps, setup.tele, setup.controller.output_size) / 2**20
print(json.dumps({"growth": peak_mb() - before, "full_mb": full_mb, "rows": log.steps,
                  "t_last": float(log["t"][-1])}))
"""


@compiled
def test_200_s_thinned_run_in_bounded_memory():
    """Unthinned, the log of 200,000 steps takes ~200 MB; thinned by 100, 2 MB. The peak
    RSS may grow by the thinned log, the controller's 1024-row buffer and allocator
    slack, but by less than a tenth of the full log."""
    proc = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    assert r["rows"] == 2000 and abs(r["t_last"] - 199.9) < 1e-6
    assert r["full_mb"] > 150
    assert r["growth"] < 0.1 * r["full_mb"], r
