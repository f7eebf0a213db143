"""Cost of one live-view frame (both arms), alone and during a run, and of the monitor
call on the control loop's side.

    python benchmarks/live_view.py [--browser]   # --browser: a headless chromium connected
"""
import argparse
import subprocess
import time
import numpy as np
from redteleop import viz
from redteleop.sim import scenario as scn

_p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
_p.add_argument("--browser", action="store_true", help="connect a headless chromium to the viewer")
args = _p.parse_args()  # before any work: --help only prints
setup = scn.build(scn.load_scenario("wall-contact"), duration=3.0)
tele = setup.tele
view = viz.Viewer(tele, scene=setup.scene)
browser = None
if args.browser:
    browser = subprocess.Popen(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
                                "--enable-unsafe-swiftshader", "--remote-debugging-port=0",
                                "--disable-background-networking", view.url()],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    view.viewer.wait()
    time.sleep(3.0)
try:
    q = tele.q_home
    for _ in range(10):
        view.display(q)
    N = 300
    costs = []
    for i in range(N):
        t0 = time.perf_counter()
        view.display(q + 0.01 * np.sin(i), 0.01 * i)
        costs.append(time.perf_counter() - t0)
    costs = np.array(costs) * 1e3
    print(f"display of both arms alone: mean {costs.mean():.2f} ms, median {np.median(costs):.2f} ms, "
          f"p95 {np.percentile(costs, 95):.2f} ms ({N} frames)")
    scn.run(setup)
    t0 = time.perf_counter()
    scn.run(setup)
    base = time.perf_counter() - t0
    live = viz.LiveView(tele, viewer=view, fps=30, controller=setup.controller)
    t0 = time.perf_counter()
    scn.run(setup, monitor=live)
    withlive = time.perf_counter() - t0
    live.close()
    print(f"3 s run: {base:.2f} s wall without a monitor, {withlive:.2f} s with LiveView; {live.frames} frames "
          f"({live.frames / withlive:.1f} per s), {1e3 * live.frame_cost:.1f} ms per frame during the run")
    t0 = time.perf_counter()
    for k in range(100000):
        live(k, 0.0, q)
    print(f"monitor call (the control loop's side): {(time.perf_counter() - t0) / 100000 * 1e6:.2f} us")
finally:
    view.close()
    if browser is not None:
        browser.kill()
        browser.wait()
