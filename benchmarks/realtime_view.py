"""A screenshot of the live view: 8 s of the made-up person of ``benchmarks/realtime.py``
(hand pressing the master down, the slave on the table) with the view streaming, then
meshcat's static HTML of the scene as it stood, with the session's last status line laid
over it, rendered by headless Chromium. Writes ``benchmarks/results/realtime_view.png``
(the HTML, ~30 MB, goes to a temporary folder).

    python benchmarks/realtime_view.py [--task pose] [--duration 8]
"""

from __future__ import annotations

import argparse
import html
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def main(argv=None) -> int:
    from benchmarks.realtime import SCENARIO, person
    from redteleop.realtime import RealtimeRunner, StatusLine, live_setup
    from redteleop.realtime.inputs import RecordedInput
    from redteleop.realtime.status import status_text
    from redteleop.realtime.view import LiveProcess
    from redteleop.sim import scenario as scn

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="position", choices=["position", "pose"])
    p.add_argument("--duration", type=float, default=8.0)
    p.add_argument("--out", type=Path, default=HERE / "results" / "realtime_view.png")
    args = p.parse_args(argv)
    setup, coupling, plant = live_setup(scn.apply_settings(scn.load_scenario(SCENARIO), {"task": args.task}))
    targets, cmd = person(60.0, setup.dt, args.task == "pose")
    view = LiveProcess(setup.tele, setup.scene)
    runner = RealtimeRunner(setup.tele, setup.controller, plant, setup.q0, setup.dt,
                            input=RecordedInput(targets, cmd, setup.dt), coupling=coupling, duration=args.duration,
                            view=view, status=StatusLine(), priority=50)
    runner.run()
    import time

    time.sleep(1.0)   # (the stopped view process drew its last frame)
    line = status_text(runner)
    page = view.static_html()
    view.close()
    overlay = ("<div style='position:fixed;left:0;right:0;bottom:0;padding:6px 10px;background:rgba(0,0,0,0.72);"
               "color:#fff;font:13px monospace;z-index:10'>" + html.escape(line) + "</div>")
    page = page.replace("</body>", overlay + "</body>")
    import tempfile

    out_html = Path(tempfile.mkdtemp()) / "live_view.html"
    out_html.write_text(page)
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        print(f"no chromium: wrote {out_html} only (apt-get install chromium)")
        return 1
    subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
                    "--enable-unsafe-swiftshader", "--virtual-time-budget=10000", "--window-size=1400,860",
                    f"--screenshot={args.out}", out_html.as_uri()], check=True, capture_output=True, timeout=300)
    print(f"status: {line}\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
