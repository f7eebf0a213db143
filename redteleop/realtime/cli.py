"""``redteleop teleop SCENARIO --input keyboard|widgets|spacemouse|gamepad [--record FILE]``:
a person drives the master of a scenario in real time.

The scenario's robots, task, environment, plant and gains; its scripted operator replaced
by the person's hand through a virtual coupling. The live view runs in a browser
(meshcat; the command prints its address), the status line in the terminal. The session
(the usual log, the hand target and the commands of every step, the timing) is saved
atomically to ``--record`` when the run ends: at quit (Esc), Ctrl-C (exit 130), SIGTERM
(143), a safe stop (an input that fails or stalls, too many overruns: exit 1, one line
saying why) or the duration. ``redteleop run --from FILE`` replays it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from ..errors import RedteleopError
from .devices import REGISTRY as _DEVICES

#: The input devices by name (``redteleop.realtime.devices.REGISTRY``).
INPUTS = _DEVICES.names()


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``teleop`` sub-command's arguments."""
    p = sub.add_parser("teleop", help="drive the master yourself in real time (keyboard, SpaceMouse, gamepad); "
                                      "the session is saved and replays as a scenario")
    p.add_argument("scenario", help="scenario name or FILE.toml (its operator is replaced by you)")
    # checked in teleop(), not by argparse: an unknown name is one line listing the known ones
    p.add_argument("--input", metavar="NAME", default="keyboard",
                   help=f"the input device: {', '.join(INPUTS)} (default keyboard; widgets: in Jupyter, see "
                        "notebooks/10)")
    p.add_argument("--record", type=Path, metavar="FILE.npz",
                   help="where the session is saved (default teleop-DATE-TIME.npz); replay: redteleop run --from FILE")
    p.add_argument("--duration", type=float, help="the longest session, s (default 600; quit with Esc before)")
    p.add_argument("--dt", type=float, help="control and integration step, s (the loop's period)")
    p.add_argument("--master", help="master robot")
    p.add_argument("--slave", help="slave robot")
    p.add_argument("--task", choices=["position", "pose"], help="task coordinates")
    p.add_argument("--backend", choices=["auto", "numba", "numpy"], default="auto", help="law backend")
    p.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                   help="set a scenario key, as for run (e.g. --set operator.stiffness=500)")
    p.add_argument("--speed", type=float, default=0.05, help="hand speed of a held key or a full stick, m/s")
    p.add_argument("--angular-speed", type=float, default=0.5, help="hand rotation speed, rad/s (pose task)")
    p.add_argument("--no-view", dest="view", action="store_false", help="no live view")
    p.add_argument("--open", action="store_true", help="open the live view in a browser tab")
    add_realtime_arguments(p, "session")
    return p


def add_realtime_arguments(p: argparse.ArgumentParser, what: str) -> None:
    """The real-time loop's flags, the same for ``teleop`` and ``site`` (``what`` the loop
    runs: "session", "site"): --priority, --spin, --max-overruns (:func:`realtime_options`)."""
    p.add_argument("--priority", type=int, metavar="N", default=50,
                   help="run the loop under SCHED_FIFO priority N (1-99; default 50, as ros2_control does; 0: "
                        "the normal scheduler); needs root or CAP_SYS_NICE on Linux, else the loop runs as usual")
    p.add_argument("--spin", type=float, metavar="S", default=None,
                   help="busy-wait this long before each deadline, s (default 2e-4): longer absorbs late wake-ups, "
                        "at the cost of CPU")
    p.add_argument("--max-overruns", type=int, default=None,
                   help=f"consecutive overruns that stop the {what} safely (default 200)")


def realtime_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ``RealtimeRunner`` keywords of :func:`add_realtime_arguments`'s flags."""
    from .runner import MAX_OVERRUNS, SPIN

    return {"max_overruns": args.max_overruns or MAX_OVERRUNS, "priority": args.priority or None,
            "spin": SPIN if args.spin is None else args.spin}


#: The exit status of a safe stop (an input that fails or stalls, too many overruns, a
#: site's peer gone): the run ended, saved, but not as asked.
SAFE_STOP = 1


def stop_status(log: Any, who: str, after: str) -> int:
    """The exit status of a real-time run's ``log``: 0 when it ended as asked (duration,
    quit); a safe stop prints one stderr line naming its cause (``who`` stopped, ``after``:
    what held and where the log is) and returns :data:`SAFE_STOP`."""
    stop = log.meta["stop"]
    if not stop["safe"]:
        return 0
    print(f"redteleop: {who} stopped safely at t = {stop['time']:.3f} s (step {stop['step']}): {stop['message']}; "
          f"{after}", file=sys.stderr)
    return SAFE_STOP


def _check_input(name: str) -> None:
    """An input a terminal session can open (one line otherwise: an unknown name lists the
    known ones)."""
    if name not in _DEVICES:
        raise _DEVICES.unknown(name, "--input: ")
    if name == "widgets":
        raise RedteleopError("--input widgets runs in Jupyter (notebooks/10_teleoperate.ipynb: "
                             "redteleop.realtime.inputs.WidgetsInput); in a terminal use --input keyboard")


def open_device(args: argparse.Namespace) -> Any:
    """The input device ``--input`` names, with ``--speed`` and ``--angular-speed`` (a site's
    person opens it the same way)."""
    from .devices import make_input

    # the name is checked before anything is loaded: teleop() checks it, a site's parser has its choices
    return make_input(args.input, speed=args.speed, angular_speed=args.angular_speed)


def _save(log: Any, path: Path) -> None:
    try:
        log.save(path)
    except OSError as err:
        raise RedteleopError(f"cannot write the session to {path}: {err.strerror or err}") from err


def _bindings(task: str) -> str:
    rot = ", Z/X T/G C/V rotate" if task == "pose" else ""
    return (f"keys: W/S A/D Q/E move the hand (x, y, z){rot}; space clutch; F reflection; +/- motion scale; "
            "H home; Esc quit")


def teleop(args: argparse.Namespace) -> int:
    """The ``teleop`` command (module docstring); returns the exit status."""
    _check_input(args.input)   # before anything is loaded
    # imported here, as the other commands do theirs: the parser is built on every command
    from ..sim import scenario as scn
    from ..sim.session import recorded_scenario
    from .runner import RealtimeRunner, run_keeping_partial
    from .session import live_setup
    from .status import StatusLine

    settings = [(key, value) for key, value in (("master", args.master), ("slave", args.slave),
                                                 ("task", args.task), ("dt", args.dt)) if value is not None]
    settings += [scn.parse_setting(text) for text in args.settings]
    if args.duration is not None and not args.duration > 0:
        raise RedteleopError(f"--duration must be > 0, got {args.duration}")
    record = args.record or Path(time.strftime("teleop-%Y%m%d-%H%M%S.npz"))
    if record.is_dir():
        raise RedteleopError(f"--record {record}: a folder; give a file, e.g. {record / 'session.npz'}")
    scenario = scn.apply_settings(scn.load_scenario(args.scenario), settings)
    if scenario.get("operator", {}).get("type") == "recorded":
        raise RedteleopError("teleop: the scenario's operator is a recorded session; replay it with redteleop run")
    device = open_device(args)
    setup, coupling, plant = live_setup(scenario, backend=args.backend)
    view = None
    if args.view:
        from .view import LiveProcess

        view = LiveProcess(setup.tele, setup.scene, open=args.open)
        print(f"live view: {view.url()}", flush=True)
    xi0 = setup.scenario.get("initial", {}).get("xi_d0")
    runner = RealtimeRunner(setup.tele, setup.controller, plant, setup.q0, setup.dt, input=device, coupling=coupling,
                            duration=args.duration, view=view, status=StatusLine(), xi_d0=xi0,
                            **realtime_options(args), velocity_factor=setup.velocity_factor, torque_factor=setup.torque_factor)
    name = setup.scenario.get("name", args.scenario)
    print(f"teleop {name}: {setup.tele.master.name}/{setup.tele.slave.name}, {setup.tele.task} task, "
          f"dt = {setup.dt:g} s, input {args.input}; {_bindings(setup.tele.task) if args.input == 'keyboard' else ''}",
          flush=True)

    def finish(log: Any) -> None:
        log.meta["scenario"] = recorded_scenario(setup.scenario, record, log.steps * setup.dt)
        log.meta["scene"] = {k: v for k, v in setup.scene.items() if k != "hand"}
        log.meta["seed"] = setup.scenario.get("seed", 0)
        _save(log, record)

    try:
        log = run_keeping_partial(runner, finish, f"session saved to {record}")
    finally:
        if view is not None:
            view.close()
    finish(log)
    stop, timing = log.meta["stop"], log.meta["timing"]
    late = timing["lateness"]
    print(f"session saved to {record}: {log.steps * setup.dt:.2f} s, {stop['message']}; late p50 {late['p50']:.0f} us "
          f"p99 {late['p99']:.0f} us max {late['max']:.0f} us, {timing['overruns']} overruns; "
          f"replay: redteleop run --from {record}")
    return stop_status(log, "teleop", f"the clutch released, the slave held; session saved to {record}")
