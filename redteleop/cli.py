"""Command line: ``redteleop run``, ``redteleop view``, ``redteleop list``.

Bad input (any RedteleopError) gets one line on stderr and exit status 2; a bug (any
other exception) keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .errors import DivergenceError, RedteleopError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="redteleop", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scenario and print its summary table")
    r.add_argument("scenario", nargs="?", default="free-motion", help="scenario name or FILE.toml")
    r.add_argument("--duration", type=float, help="simulated time, s")
    r.add_argument("--dt", type=float, help="control and integration step, s")
    r.add_argument("--master", help="master robot (name from robots/ or TOML path)")
    r.add_argument("--slave", help="slave robot")
    r.add_argument("--task", choices=["position", "pose"], help="task coordinates")
    r.add_argument("--sign-epsilon", type=float, help="smooth sgn: tanh(e/eps) (0 = exact sgn, the paper)")
    r.add_argument("--backend", choices=["auto", "numba", "numpy"], default="auto")
    r.add_argument("--out", type=Path, help="write the log (npz)")
    r.add_argument("--plot", type=Path, help="write a multi-panel figure (png)")
    r.add_argument("--from", dest="from_log", type=Path, help="rerun the scenario recorded in a log")
    r.add_argument("--live", action="store_true", help="show the run in a meshcat viewer while it runs")
    v = sub.add_parser("view", help="replay a log in meshcat, or write a self-contained HTML replay")
    v.add_argument("log", type=Path)
    v.add_argument("--html", type=Path, help="write a standalone HTML animation instead of opening a viewer")
    v.add_argument("--speed", type=float, default=1.0)
    sub.add_parser("list", help="list the shipped scenarios and robots")
    return p


def _run(args) -> int:
    from . import scenario as scn
    from .metrics import format_summary, summary
    from .simulation import Log

    if args.from_log is not None:
        log0 = Log.load(args.from_log)
        sc = log0.meta.get("scenario")
        if not sc:
            raise RedteleopError(f"{args.from_log}: the log records no scenario")
        scenario = scn.validate(sc)
    else:
        scenario = scn.load_scenario(args.scenario)
    gains = {"sign_epsilon": args.sign_epsilon} if args.sign_epsilon is not None else None
    setup = scn.build(scenario, master=args.master, slave=args.slave, task=args.task, dt=args.dt,
                      duration=args.duration, gains=gains, backend=args.backend)
    monitor = None
    if args.live:
        from .viz import LiveView

        monitor = LiveView(setup.tele, scene=setup.scene)
    try:
        log = scn.run(setup, monitor=monitor)
    except RedteleopError as err:
        if args.out is not None and getattr(err, "log", None) is not None and err.log.steps:
            err.log.save(args.out)
            print(f"partial log ({err.log.steps} steps) saved to {args.out}", file=sys.stderr)
        raise
    finally:
        if monitor is not None:
            monitor.close()
    s = summary(log, setup.tele)
    sc = setup.scenario
    title = (f"scenario {sc.get('name')}: {setup.tele.master.name}/{setup.tele.slave.name}, task={setup.tele.task}, "
             f"dt={setup.dt:g} s, {setup.duration:g} s, sgn={'tanh eps=' + str(setup.controller.gains.sign_epsilon) if setup.controller.gains.sign_epsilon else 'exact'}, "
             f"backend={setup.controller.backend}")
    print(format_summary(s, title))
    if args.out is not None:
        log.save(args.out)
        print(f"log saved to {args.out}")
    if args.plot is not None:
        from .plots import plot_run

        plot_run(log, setup.tele, args.plot, scene=setup.scene)
        print(f"figure saved to {args.plot}")
    return 0


def _view(args) -> int:
    from .simulation import Log
    from . import viz

    log = Log.load(args.log)
    if args.html is not None:
        viz.write_html_replay(log, args.html)
        print(f"replay written to {args.html}")
        return 0
    viz.replay(log, speed=args.speed)
    return 0


def _list(args) -> int:
    from .robot import available_robots
    from .scenario import available_scenarios, load_scenario

    print("scenarios:")
    for name in available_scenarios():
        print(f"  {name:16s} {load_scenario(name).get('description', '')[:90]}")
    print("robots:", ", ".join(available_robots()))
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return {"run": _run, "view": _view, "list": _list}[args.command](args)
    except RedteleopError as err:
        kind = type(err).__name__
        print(f"redteleop: {kind}: {err}".splitlines()[0], file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
