"""Command line: ``redteleop run``, ``redteleop tune``, ``redteleop view``, ``redteleop list``, ``redteleop sweep``.

Bad input (any RedteleopError) gets one line on stderr and exit status 2; a bug (any
other exception) keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from .errors import RedteleopError, ReproducibilityWarning


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="redteleop", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scenario and print its summary table")
    r.add_argument("scenario", nargs="?", help="scenario name or FILE.toml (default free-motion)")
    r.add_argument("--duration", type=float, help="simulated time, s")
    r.add_argument("--dt", type=float, help="control and integration step, s")
    r.add_argument("--master", help="master robot (name from robots/ or TOML path)")
    r.add_argument("--slave", help="slave robot")
    r.add_argument("--task", choices=["position", "pose"], help="task coordinates")
    r.add_argument("--sign-epsilon", type=float, help="smooth sgn: tanh(e/eps) (0 = exact sgn, the paper)")
    r.add_argument("--backend", choices=["auto", "numba", "numpy"],
                   help="law backend (default auto; with --from, the one the log records)")
    r.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                   help="set a scenario key by its dotted path, e.g. --set gains.Ks=80 --set operator.stiffness=300 "
                        "(repeatable; validated like the TOML)")
    r.add_argument("--delay", type=float, metavar="S",
                   help="one-way network delay, s: the law runs split at a master and a slave site ([channel] delay)")
    r.add_argument("--jitter", type=float, metavar="S", help="extra random delay per packet, uniform in [0, S] s")
    r.add_argument("--loss", type=float, metavar="P", help="packet loss probability in [0, 1) (hold last value)")
    r.add_argument("--passivity", action="store_true",
                   help="time-domain passivity controller at both sites ([channel] passivity)")
    r.add_argument("--out", type=Path, help="write the log (npz)")
    r.add_argument("--plot", type=Path, help="write a multi-panel figure (png)")
    r.add_argument("--from", dest="from_log", type=Path,
                   help="rerun the scenario a log records (its overrides and backend included)")
    r.add_argument("--live", action="store_true", help="show the run in a meshcat viewer while it runs")
    t = sub.add_parser("tune", help="run a scenario, measure the force bounds, propose sgn gains that meet "
                                    "Theorems 1 and 2 (offline diagnostic) and print the --set flags")
    t.add_argument("scenario", help="scenario name or FILE.toml")
    for flag, kw in (("--task", dict(choices=["position", "pose"], help="task coordinates")),
                     ("--master", dict(help="master robot")), ("--slave", dict(help="slave robot")),
                     ("--dt", dict(type=float, help="control and integration step, s")),
                     ("--duration", dict(type=float, help="simulated time, s"))):
        t.add_argument(flag, **kw)
    t.add_argument("--margin", type=float, default=None, help="safety factor over the measured bounds (default 1.5)")
    t.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                   help="set a scenario key before tuning (as for run)")
    v = sub.add_parser("view", help="replay a log in meshcat, or write a self-contained HTML replay")
    v.add_argument("log", type=Path)
    v.add_argument("--html", type=Path, help="write a standalone HTML animation instead of opening a viewer")
    v.add_argument("--speed", type=float, default=1.0)
    v.add_argument("--meshes", choices=["visual", "collision"], default="visual",
                   help="visual meshes (~30 MB HTML for 8 s of two Pandas) or the lighter collision ones")
    sub.add_parser("list", help="list the shipped scenarios and robots")
    w = sub.add_parser("sweep", help="run a sweep spec (grid x Monte-Carlo) on every core or on a Dask cluster")
    w.add_argument("spec", type=Path, help="sweep spec (TOML): scenario, overrides, [grid], [random]")
    w.add_argument("--out", type=Path, required=True,
                   help="results folder (Parquet parts + manifest); rerun with the same --out to finish a sweep")
    w.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    w.add_argument("--scheduler", metavar="ADDRESS", help="run on an existing Dask cluster, e.g. tcp://host:8786")
    return p


def _save(log, path: Path) -> None:
    try:
        log.save(path)
    except OSError as err:  # a path the user gave: bad input, not a bug
        raise RedteleopError(f"cannot write the log to {path}: {err.strerror or err}") from err


def _run(args) -> int:
    from .sim import scenario as scn
    from .sim.conditions import condition_report, format_conditions
    from .sim.metrics import format_summary, summary
    from .sim.simulation import Log

    gains = {"sign_epsilon": args.sign_epsilon} if args.sign_epsilon is not None else None
    overrides = dict(master=args.master, slave=args.slave, task=args.task, dt=args.dt,
                     duration=args.duration, gains=gains)
    settings = [scn.parse_setting(text) for text in args.settings]
    settings += [(f"channel.{key}", value) for key, value in (("delay", args.delay), ("jitter", args.jitter),
                                                              ("loss", args.loss)) if value is not None]
    if args.passivity:
        settings.append(("channel.passivity", True))
    if args.from_log is not None:
        if args.scenario is not None:
            raise RedteleopError(f"give a scenario ({args.scenario!r}) or --from LOG, not both")
        setup = scn.from_log(Log.load(args.from_log), backend=args.backend, settings=settings, **overrides)
    else:
        scenario = scn.apply_settings(scn.load_scenario(args.scenario or "free-motion"), settings)
        setup = scn.build(scenario, backend=args.backend or "auto", **overrides)
    monitor = None
    if args.live:
        from .viz import LiveView

        monitor = LiveView(setup.tele, scene=setup.scene, controller=setup.controller, open=True, wait=True)
    try:
        # a progress bar only on a terminal: piped stderr stays one line per error
        log = scn.run(setup, progress=None if sys.stderr.isatty() else False, monitor=monitor)
    except RedteleopError as err:
        partial = getattr(err, "log", None)
        if args.out is not None and partial is not None and "t" in partial and partial.steps:
            try:  # keep the run up to the failing step (never thrown away)
                _save(partial, args.out)
                err.saved = (f"partial log ({partial.steps} steps, up to t = {partial['t'][-1]:.4f} s) "
                             f"saved to {args.out}")
            except RedteleopError as save_err:  # report both, the run's error first
                err.saved = f"the partial log was not saved: {save_err}"
        raise
    finally:
        if monitor is not None:
            monitor.close()
    s = summary(log, setup.tele)
    sc = setup.scenario
    eps = setup.controller.gains.sign_epsilon
    title = (f"scenario {sc.get('name')}: {setup.tele.master.name}/{setup.tele.slave.name}, task={setup.tele.task}, "
             f"dt={setup.dt:g} s, {setup.duration:g} s, sgn={'tanh eps=' + str(eps) if eps else 'exact'}, "
             f"backend={setup.controller.backend}")
    print(format_summary(s, title))
    print()
    try:
        print(format_conditions(condition_report(log, setup.tele, setup.controller.gains)))
    except RedteleopError as err:  # e.g. a run shorter than the derivative window: the log is still saved
        print(f"conditions: not evaluated: {err}")
    if args.out is not None:
        _save(log, args.out)
        print(f"log saved to {args.out}")
    if args.plot is not None:
        from .plots import plot_run

        try:
            plot_run(log, setup.tele, args.plot, scene=setup.scene)
        except OSError as err:
            raise RedteleopError(f"cannot write the figure to {args.plot}: {err.strerror or err}") from err
        print(f"figure saved to {args.plot}")
        if "E_channel" in log:   # split at two sites: the channel's own figure next to it
            from .plots import plot_network

            net = args.plot.with_name(f"{args.plot.stem}_network{args.plot.suffix}")
            try:
                plot_network(log, setup.tele, net)
            except OSError as err:
                raise RedteleopError(f"cannot write the figure to {net}: {err.strerror or err}") from err
            print(f"figure saved to {net}")
    return 0


def _tune(args) -> int:
    from .sim import scenario as scn
    from .sim.conditions import format_conditions
    from .sim.tune import DEFAULT_MARGIN, format_advice, tune

    overrides = {k: getattr(args, k) for k in ("master", "slave", "task", "dt", "duration")
                 if getattr(args, k) is not None}
    settings = [scn.parse_setting(text) for text in args.settings]
    margin = DEFAULT_MARGIN if args.margin is None else args.margin
    advice = tune(args.scenario, margin=margin, settings=settings, **overrides)
    print(format_conditions(advice.report, title="conditions on the run with the advised gains "
                                                 "(offline diagnostic: reads the logged true forces)"))
    print()
    command = " ".join(["redteleop run", args.scenario] + [f"--set '{s}'" for s in args.settings])
    print(format_advice(advice, command))
    return 0


def _view(args) -> int:
    from .sim.simulation import Log
    from . import viz

    log = Log.load(args.log)
    if args.html is not None:
        viz.write_html_replay(log, args.html, meshes=args.meshes)
        print(f"replay written to {args.html}")
        return 0
    viz.replay(log, speed=args.speed)
    return 0


def _list(args) -> int:
    from .robot import available_robots
    from .sim.scenario import available_scenarios, load_scenario

    print("scenarios:")
    for name in available_scenarios():
        print(f"  {name:16s} {load_scenario(name).get('description', '')[:90]}")
    print("robots:", ", ".join(available_robots()))
    return 0


def _sweep(args) -> int:
    from .sim.sweep import sweep

    if args.workers is not None and args.scheduler is not None:
        raise RedteleopError("give --workers (a local cluster) or --scheduler (an existing one), not both")
    try:
        df = sweep(args.spec, client=args.scheduler, out=args.out, workers=args.workers)
    except KeyboardInterrupt:
        from .sim.sweep import Store

        done = len(Store(args.out).done())
        print(f"redteleop: interrupted; {done} finished runs are in {args.out}, rerun the same command to "
              "run the rest", file=sys.stderr)
        return 130
    counts = df["status"].value_counts()
    print(f"{len(df)} runs: " + ", ".join(f"{counts.get(k, 0)} {k}" for k in ("ok", "diverged", "error"))
          + f"; results in {args.out} (redteleop.sim.sweep.load_results)")
    return 0


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Our own warnings (a rerun that may not reproduce its log) as one stderr line."""
    if issubclass(category, ReproducibilityWarning):
        print(f"redteleop: warning: {message}", file=sys.stderr)
    else:
        _show_warning(message, category, filename, lineno, file, line)


_show_warning = warnings.showwarning


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 for bad input)."""
    args = _parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            return {"run": _run, "tune": _tune, "view": _view, "list": _list, "sweep": _sweep}[args.command](args)
    except RedteleopError as err:
        line = f"redteleop: {type(err).__name__}: {err}".splitlines()[0]
        if getattr(err, "saved", None):
            line += f"; {err.saved}"
        print(line, file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
