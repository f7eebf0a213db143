"""Command line: ``redteleop run``, ``summary``, ``plot``, ``tune``, ``sweep``, ``view``, ``list``, ``robot``, ``teleop``,
``site``, ``keygen``, ``merge``.

Bad input (any RedteleopError) gets one line on stderr and exit status 2; a bug (any
other exception) keeps its traceback.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import threading
import warnings
from pathlib import Path
from typing import Any

from .errors import ArmWarning, CacheWarning, RedteleopError, ReproducibilityWarning, RobotConfigError, ScenarioWarning
from .realtime import cli as teleop_cli
from .realtime import site_cli


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="redteleop")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scenario and print its summary table")
    r.add_argument("scenario", nargs="?", help="scenario name or FILE.toml (default free-motion)")
    r.add_argument("--duration", type=float, help="simulated time, s")
    r.add_argument("--dt", type=float, help="control and integration step, s")
    r.add_argument("--master", help="master robot (name from robots/ or TOML path)")
    r.add_argument("--slave", help="slave robot")
    r.add_argument("--task", choices=["position", "pose"], help="task coordinates")
    r.add_argument("--sign-epsilon", type=float,
                   help="the paper's explicit observer (gains.observer=paper) with its sgn smoothed: tanh(e/eps) "
                        "(0 = exact sgn)")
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
    r.add_argument("--out", type=Path, help="write the log (npz; atomically, and the partial log if the run "
                                            "stops or is interrupted)")
    r.add_argument("--log-every", type=int, metavar="K",
                   help="log every K-th step only (long runs: the log's memory and size divided by K; "
                        "default 1, with --from the log's)")
    r.add_argument("--compress", action="store_true", help="write the log compressed (smaller, slower)")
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
    v.add_argument("log", type=Path, help="a log written by run --out")
    v.add_argument("--html", type=Path, metavar="FILE.html",
                   help="write a standalone HTML animation (works offline) instead of opening a viewer")
    v.add_argument("--speed", type=float, default=1.0,
                   help="playback speed, x real time (default 1; 0.5 = half speed)")
    v.add_argument("--meshes", choices=["visual", "collision"], default="visual",
                   help="visual meshes (~30 MB HTML for 8 s of two Pandas) or the lighter collision ones")
    su = sub.add_parser("summary", help="print the summary table of a saved log (no rerun)")
    su.add_argument("log", type=Path, help="a log written by run --out")
    pl = sub.add_parser("plot", help="write the multi-panel figure of a saved log (no rerun)")
    pl.add_argument("log", type=Path, help="a log written by run --out")
    pl.add_argument("--out", type=Path, required=True, help="the figure file (png, pdf, svg)")
    ls = sub.add_parser("list", help="list the shipped scenarios and robots (NAME: one scenario's full description)")
    ls.add_argument("name", nargs="?", metavar="NAME", help="a scenario: print its full description and settings")
    ls.add_argument("--long", action="store_true", help="every scenario's full description")
    rb = sub.add_parser("robot", help="your own arm: check a robot TOML's home pose, or write a robot TOML for a URDF")
    rsub = rb.add_subparsers(dest="robot_command", required=True, help="check or new")
    rc = rsub.add_parser("check", help="print the pre-flight report of a robot's home pose (exit 2 if refused)")
    rc.add_argument("robot", help="robot name (robots/) or ROBOT.toml")
    rc.add_argument("--task", choices=["position", "pose"], default="position", help="task rows (default position)")
    rn = rsub.add_parser("new", help="write a robot TOML for a URDF, with a home chosen for you")
    rn.add_argument("urdf", metavar="URDF_OR_NAME", help="a URDF file or an example-robot-data robot name")
    rn.add_argument("--frame", required=True, help="the end-effector frame (a link of the URDF)")
    rn.add_argument("--lock", action="append", default=[], metavar="JOINTS",
                    help="joints to lock (comma or space separated, or --lock once per joint; e.g. a gripper's), "
                         "at 0 or the nearest limit")
    rn.add_argument("--out", type=Path, required=True, help="the robot TOML to write")
    rn.add_argument("--name", help="the robot's name (default: the --out file's stem)")
    rn.add_argument("--task", choices=["position", "pose"], default="position",
                    help="the task the home is chosen for (default position)")
    w = sub.add_parser("sweep", help="run a sweep spec (grid x Monte-Carlo) on every core or on a Dask cluster")
    w.add_argument("spec", type=Path, help="sweep spec (TOML): scenario, overrides, [grid], [random]")
    w.add_argument("--out", type=Path, required=True,
                   help="results folder (Parquet parts + manifest); rerun with the same --out to finish a sweep")
    w.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    w.add_argument("--scheduler", metavar="ADDRESS", help="run on an existing Dask cluster, e.g. tcp://host:8786")
    teleop_cli.add_parser(sub)   # its arguments and body: redteleop/realtime/cli.py
    site_cli.add_parsers(sub)    # site, keygen, merge: redteleop/realtime/site_cli.py
    # Read from what is registered, so a new verb cannot be left out of the first text a person reads.
    p.description = f"Command line: {', '.join(sub.choices)}. One command's options: redteleop COMMAND --help."
    return p


def _save(log, path: Path, compress: bool = False) -> None:
    try:
        log.save(path, compress=compress)
    except OSError as err:  # a path the user gave: bad input, not a bug
        raise RedteleopError(f"cannot write the log to {path}: {err.strerror or err}") from err


def _save_partial(err: BaseException, args) -> None:
    """Keep the run up to the step that stopped it (an error or an interrupt): never
    thrown away when the user asked for the log. Sets ``err.saved`` for the message."""
    partial = getattr(err, "log", None)
    if args.out is None or partial is None or "t" not in partial or not partial.steps:
        return
    try:
        _save(partial, args.out, args.compress)
    except RedteleopError as save_err:  # report both, the run's error first
        err.saved = f"the partial log was not saved: {save_err}"  # type: ignore[attr-defined]
        return
    if isinstance(err, KeyboardInterrupt):
        err.saved = f"partial log saved to {args.out}"  # type: ignore[attr-defined]
    else:
        saved = f"partial log ({partial.steps} steps, up to t = {partial['t'][-1]:.4f} s) saved to {args.out}"
        err.saved = saved  # type: ignore[attr-defined]


def _settings(args, scn) -> list[tuple[str, Any, str]]:
    """The run's settings as (dotted key, value, the flag that gave it): the flags first, so
    a --set that depends on them (2m gains for --task pose) is validated against them."""
    out = [(key, value, f"{flag} {value}") for key, value, flag in (
        ("master", args.master, "--master"), ("slave", args.slave, "--slave"), ("task", args.task, "--task"),
        ("dt", args.dt, "--dt"), ("duration", args.duration, "--duration"),
        ("gains.sign_epsilon", args.sign_epsilon, "--sign-epsilon")) if value is not None]
    if args.sign_epsilon is not None:  # the tanh option is the explicit observer's
        out.append(("gains.observer", "paper", f"--sign-epsilon {args.sign_epsilon}"))
    for text in args.settings:
        key, value = scn.parse_setting(text)
        out.append((key, value, f"--set {text}"))
    out += [(f"channel.{key}", value, f"--{key} {value}") for key, value in (
        ("delay", args.delay), ("jitter", args.jitter), ("loss", args.loss)) if value is not None]
    if args.passivity:
        out.append(("channel.passivity", True, "--passivity"))
    return out


def _apply(scn, scenario: dict, settings: list[tuple[str, Any, str]]) -> dict:
    """The scenario with the settings applied; a bad one is an error that names its flag
    (the first flag whose addition makes the scenario invalid)."""
    try:
        return scn.apply_settings(scenario, [(k, v) for k, v, _ in settings])
    except RedteleopError as err:
        for i in range(len(settings)):
            try:
                scn.apply_settings(scenario, [(k, v) for k, v, _ in settings[: i + 1]])
            except RedteleopError:
                raise type(err)(f"{settings[i][2]}: {err}") from None
        raise


def _check_out_path(path: Path | None, what: str) -> None:
    """Refuse up front (before a run) a file whose folder does not exist, or a folder."""
    if path is None:
        return
    if path.is_dir():
        raise RedteleopError(f"cannot write {what} to {path}: a folder; give a file in it")
    if not path.parent.is_dir():
        raise RedteleopError(f"cannot write {what} to {path}: the folder {path.parent} does not exist "
                             "(create it first)")


def _check_robots(scenario: dict) -> None:
    """The robot names of a scenario exist (the light check before the build loads them)."""
    from .robot_files import find_robot_file

    for role in ("master", "slave"):
        try:
            find_robot_file(scenario.get(role, "panda"))
        except RobotConfigError as err:
            raise RobotConfigError(f"scenario key {role}: {err}") from None


def _run(args) -> int:
    from .sim import schema

    if args.log_every is not None and args.log_every < 1:
        raise RedteleopError(f"--log-every must be an integer >= 1, got {args.log_every}")
    log_every = args.log_every or 1
    if args.plot is not None:
        _check_figure_path(args.plot)
    _check_out_path(args.out, "the log")
    _check_out_path(args.plot, "the figure")
    # every input error before the heavy imports (Pinocchio, numba): the schema is light
    settings = _settings(args, schema)
    if args.from_log is not None:
        from .sim import logfile

        if args.scenario is not None:
            raise RedteleopError(f"give a scenario ({args.scenario!r}) or --from LOG, not both")
        # the metadata alone: the recorded arrays are not needed to rerun
        meta = logfile.read_meta(args.from_log)
        recorded = meta.get("scenario")
        if isinstance(recorded, dict):
            _apply(schema, recorded, settings)
        from .sim import scenario as scn
        from .sim.simulation import Log

        setup = scn.from_log(Log({}, meta), backend=args.backend, settings=[(k, v) for k, v, _ in settings])
        log_every = args.log_every or meta.get("log_every", 1)
    else:
        scenario = _apply(schema, schema.load_scenario(args.scenario or "free-motion"), settings)
        _check_robots(scenario)
        from .sim import scenario as scn

        setup = scn.build(scenario, backend=args.backend or "auto")
    monitor = None
    if args.live:
        from .viz import LiveView

        monitor = LiveView(setup.tele, scene=setup.scene, controller=setup.controller, open=True, wait=True)
    try:
        # a progress bar only on a terminal: piped stderr stays one line per error
        log = scn.run(setup, progress=None if sys.stderr.isatty() else False, monitor=monitor,
                      log_every=log_every)
    except (RedteleopError, KeyboardInterrupt) as err:
        _save_partial(err, args)
        raise
    finally:
        if monitor is not None:
            monitor.close()
    # the files first: a closed stdout (``| head``) must not cost the log
    if args.out is not None:
        _save(log, args.out, args.compress)
    written = _write_figure(log, setup.tele, args.plot) if args.plot is not None else []
    title = _title(setup.scenario.get("name"), setup.tele, setup.dt, setup.duration,
                   setup.controller.gains.sign_epsilon, setup.controller.backend, setup.controller.gains.observer)
    _print_summary(log, setup.tele, title, setup.controller.gains)
    if args.out is not None:
        print(f"log saved to {args.out}")
    for path in written:
        print(f"figure saved to {path}")
    return 0


def _tune(args) -> int:
    from .sim import scenario as scn
    from .analysis.conditions import format_conditions
    from .studies.tune import DEFAULT_MARGIN, format_advice, tune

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


def _title(name, tele, dt: float, duration: float, eps, backend, observer="paper") -> str:
    """The summary table's title line."""
    sgn = f", sgn={'tanh eps=' + str(eps) if eps else 'exact'}" if observer == "paper" else ""
    return (f"scenario {name}: {tele.master.name}/{tele.slave.name}, task={tele.task}, "
            f"dt={dt:g} s, {duration:g} s, observer={observer}{sgn}, backend={backend}")


def _load_with_tele(path: Path):
    """A saved log and the teleoperator its metadata records (LogError without one)."""
    from .errors import LogError
    from .sim.simulation import Log

    log = Log.load(path)
    if "teleoperator" not in log.meta:
        raise LogError(f"{path}: records no teleoperator (master, slave, task) to evaluate it on")
    return log, log.teleoperator()


def _summary(args) -> int:

    log, tele = _load_with_tele(args.log)
    meta = log.meta
    eps = (meta.get("gains") or {}).get("sign_epsilon")
    every = meta.get("log_every", 1)
    title = _title((meta.get("scenario") or {}).get("name", args.log.stem), tele, meta.get("dt", float("nan")),
                   meta.get("duration", float("nan")), eps, meta.get("backend", "?"),
                   (meta.get("gains") or {}).get("observer", "paper"))  # older logs: the explicit law
    if every > 1:
        title += f", logged every {every} steps"
    if log.steps * every < meta.get("steps", 0):  # a run that stopped: say how far it got
        title += f", partial: up to t = {log['t'][-1]:.4f} s"
    _print_summary(log, tele, title)
    return 0


def _print_summary(log, tele, title: str, gains=None) -> None:
    """The summary table and the condition report (offline: from the plant's logged
    forces), as ``run`` and ``summary`` print them; ``gains`` None: the log's own."""
    from .analysis.conditions import condition_report, format_conditions
    from .analysis.metrics import format_summary, summary

    print(format_summary(summary(log, tele), title))
    print(_arms_lines(tele, log.meta.get("urdf", {})))
    print()
    try:
        # a saved log (gains None): its own gains and Remark 2's delta from its metadata
        print(format_conditions(condition_report(log, tele if gains is not None else None, gains)))
    except RedteleopError as err:  # e.g. a run shorter than the derivative window: the log is still saved
        print(f"conditions: not evaluated: {err}")


def _arms_lines(tele, urdfs: dict) -> str:
    """Which URDF each arm was loaded from and its pre-flight line (``run`` and ``summary``)."""
    lines = []
    for role, arm, rep in zip(("master", "slave"), tele.arms, tele.preflight):
        lines.append(f"{role} {arm.name}: URDF {urdfs.get(role, arm.spec.urdf)}")
        lines.append(f"  pre-flight: {rep.line()}")
    return "\n".join(lines)


def _plot(args) -> int:
    log, tele = _load_with_tele(args.log)
    for path in _write_figure(log, tele, args.out):
        print(f"figure saved to {path}")
    return 0


#: Figure formats matplotlib writes (``--plot``, ``plot --out``).
_FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def _check_figure_path(path: Path) -> None:
    if path.suffix.lower() not in _FIGURE_SUFFIXES:
        raise RedteleopError(f"cannot write a figure to {path}: give a file ending in "
                             f"{', '.join(_FIGURE_SUFFIXES)}")


def _write_figure(log, tele, path: Path) -> list[Path]:
    """The figures of a run, from its log alone: ``run --plot`` and ``plot`` draw the same."""
    from .plots import figures

    _check_figure_path(path)
    try:
        return figures(log, tele, path)
    except OSError as err:
        raise RedteleopError(f"cannot write the figure to {err.filename or path}: {err.strerror or err}") from err


def _view(args) -> int:
    from .sim.simulation import Log
    from . import viz

    if args.html is not None and args.html.is_dir():
        raise RedteleopError(f"cannot write the replay to {args.html}: a folder; give a file, e.g. "
                             f"{args.html / 'replay.html'}")
    if not (args.speed > 0 and args.speed < float("inf")):
        raise RedteleopError(f"--speed must be a positive number, got {args.speed}")
    log = Log.load(args.log)
    if args.html is not None:
        try:
            viz.write_html_replay(log, args.html, meshes=args.meshes)
        except OSError as err:
            raise RedteleopError(f"cannot write the replay to {args.html}: {err.strerror or err}") from err
        print(f"replay written to {args.html}")
        return 0
    viz.replay(log, speed=args.speed)
    return 0


def _list(args) -> int:
    import textwrap

    from .robot_files import available_robots
    from .sim.schema import available_scenarios, load_scenario

    if args.name is not None:  # one scenario in full: its description and its TOML
        scenario = load_scenario(args.name)
        print(f"{scenario['name']}:")
        print(textwrap.fill(scenario.get("description", ""), width=100, initial_indent="  ",
                            subsequent_indent="  "))
        keys = {k: v for k, v in scenario.items() if k not in ("name", "description")}
        for key, value in keys.items():
            print(f"  {key} = {value!r}")
        return 0
    print("scenarios:" + ("" if args.long else " (redteleop list NAME or --long: the full descriptions)"))
    names = available_scenarios()
    width = max(map(len, names), default=0)
    for name in names:
        text = load_scenario(name).get("description", "")
        if args.long:
            print(textwrap.fill(text, width=100, initial_indent=f"  {name:{width}s} ",
                                subsequent_indent=" " * (width + 3)))
        else:  # whole words only: the first sentence, shortened at a word boundary
            print(f"  {name:{width}s} {textwrap.shorten(text.split('. ')[0], width=90, placeholder=' ...')}")
    print("robots:", ", ".join(available_robots()))
    return 0


def _robot(args) -> int:
    from .newrobot import write_robot
    from .preflight import check_home
    from .robot import Arm

    if args.robot_command == "check":
        arm = Arm(args.robot)
        rep = check_home(arm, args.task)
        print(f"robot {arm.name}: {arm.spec.file}, URDF {arm.spec.urdf}, n = {arm.n}"
              + (f" (nq = {arm.nq}: continuous {arm.joints.continuous})" if arm.nq != arm.n else ""))
        print(rep.format())
        if rep.refusals:
            raise RobotConfigError(f"{arm.spec.file}: {rep.refusals[0]}")
        return 0
    # every --lock counts (argparse keeps only the last of a plain option)
    locked = [j for given in args.lock for j in re.split(r"[,\s]+", given) if j]
    result = write_robot(args.urdf, args.frame, args.out, locked=locked, name=args.name, task=args.task)
    alias = result.alias_line()
    if alias:
        print(alias)
    print(f"robot file written to {args.out}: home {result.home_text()}")
    print(result.report.format())
    return 0


#: The metrics the sweep's closing table shows beside each row's parameters.
_SWEEP_COLUMNS = ("status", "e1_late_rms", "e2_late_rms", "F_hat_rel_err_late", "t_end", "wall_time")
#: Rows of the closing table printed in full (the rest: redteleop.sim.sweep.load_results).
_SWEEP_ROWS = 20


def _sweep_table(df, params: list[str]) -> str:
    """The closing table: each run's parameters and headline metrics."""
    columns = ["run", *params, *(c for c in _SWEEP_COLUMNS if c in df.columns)]
    shown = df[columns].head(_SWEEP_ROWS)
    text = shown.to_string(index=False, float_format=lambda x: f"{x:.4g}")
    if len(df) > _SWEEP_ROWS:
        text += f"\n... {len(df) - _SWEEP_ROWS} more rows (redteleop.sim.sweep.load_results)"
    return text


def _sweep(args) -> int:
    from .sim.sweep import Store, load_spec, sweep, worker_count

    if args.workers is not None and args.scheduler is not None:
        raise RedteleopError("give --workers (a local cluster) or --scheduler (an existing one), not both")
    if args.scheduler is None:
        worker_count(args.workers)  # a bad count is refused before the sweep's first line
    spec = load_spec(args.spec)
    total = len(spec)
    already = len(Store(args.out).done() & {r.index for r in spec.runs()}) if args.out.is_dir() else 0
    what = f"{already} of {total} runs already done in {args.out}, running {total - already}" if already \
        else f"{total} runs into {args.out}"
    print(f"redteleop: sweep of {spec.base.get('name', 'the scenario')}: {what}", file=sys.stderr, flush=True)
    try:
        df = sweep(spec, client=args.scheduler, out=args.out, workers=args.workers)
    except KeyboardInterrupt:
        done = len(Store(args.out).done())
        print(f"redteleop: interrupted; {done} of {total} runs are in {args.out} ({total - done} left), rerun the "
              "same command to run the rest", file=sys.stderr)
        return 130
    counts = df["status"].value_counts()
    print(_sweep_table(df, spec.params))
    print(f"{len(df)} runs: " + ", ".join(f"{counts.get(k, 0)} {k}" for k in ("ok", "diverged", "error"))
          + f"; results in {args.out} (redteleop.sim.sweep.load_results)")
    return 0


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Our own warnings (a rerun that may not reproduce its log, a repaired compiled
    cache, a home pose that will work poorly, a scenario value replaced for an arm) as one
    stderr line."""
    if issubclass(category, (ReproducibilityWarning, CacheWarning, ArmWarning, ScenarioWarning)):
        print(f"redteleop: warning: {message}", file=sys.stderr)
    else:
        _show_warning(message, category, filename, lineno, file, line)


_show_warning = warnings.showwarning


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread as Ctrl-C raises KeyboardInterrupt: the run
    stops the same way (partial log saved), with exit status 143 instead of 130."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated()


def _interrupted_line(err: KeyboardInterrupt) -> str:
    line = "redteleop: interrupted"
    if getattr(err, "step", -1) >= 0:
        where: Any = err  # simulate set step and time on it
        line += f" at t = {where.time:.4f} s (step {where.step})"
    saved = getattr(err, "saved", None)
    return f"{line}; {saved}" if saved else line


def _silence_stdout() -> None:
    """After a BrokenPipeError: point stdout at /dev/null so the interpreter's final
    flush does not raise again (the Python docs' recipe for SIGPIPE)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # no real stdout (an embedding, a test)
        pass


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 for bad input, 130 for Ctrl-C,
    143 for SIGTERM)."""
    in_main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _on_sigterm) if in_main else None
    try:
        args = _parser().parse_args(argv)
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            status = {"run": _run, "tune": _tune, "sweep": _sweep, "view": _view, "list": _list,
                      "summary": _summary, "plot": _plot, "robot": _robot,
                      "teleop": teleop_cli.teleop, **site_cli.COMMANDS}[args.command](args)
            sys.stdout.flush()  # a closed stdout shows here, not in the interpreter's exit
            return status
    except RedteleopError as err:
        line = f"redteleop: {type(err).__name__}: {err}".splitlines()[0]
        saved = getattr(err, "saved", None)
        if saved:
            line += f"; {saved}"
        print(line, file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        print(_interrupted_line(err), file=sys.stderr)
        return 143 if isinstance(err, Terminated) else 130
    except BrokenPipeError:  # ``redteleop run ... | head``: the files are already written
        _silence_stdout()
        return 0
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
