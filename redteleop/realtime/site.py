"""``redteleop site slave|master``: one site of a teleoperator split across a real network,
in its own process (on its own machine).

Each site builds the scenario (its robots, task, gains, sub-task and start: the handshake
checks that both agree), keeps its own arm's part of the plant (the master: the
operator; the slave: the environment), and runs the real-time loop
(:class:`~redteleop.realtime.RealtimeRunner`) with the network hooks of
:class:`~redteleop.network.link.SiteLink`. The master's operator is the scenario's own
(scripted, or a recorded session: ``operator.type = "recorded"``) or, with ``--input``, a
person (as ``redteleop teleop``). The log of each site is saved atomically to ``--out``
(default ``master.npz`` / ``slave.npz``) when the run ends, is interrupted (Ctrl-C: exit
130, SIGTERM: 143) or fails; ``redteleop merge`` joins the two.

A site's loop runs as ``redteleop teleop``'s (the same flags and defaults: SCHED_FIFO 50
where permitted, the spin, the overrun limit; warmed up before the start is agreed, its
arrays committed ahead). A safe stop (too many consecutive overruns, a failed input, the
other site silent for ``--peer-timeout`` s: killed, interrupted, or its network gone) is
one line on stderr naming the cause and exit 1, at either site; the duration's end, exit
0. Before the start, a site that hears nothing from the other within ``--wait`` s says so
in one line, exit 2.

Per step a site's log holds, besides the usual keys of its copy of the law (both arms'
rows: its own arm's as it moved, the other's as received): ``link_delay`` the one-way
delay of the newest packet received in that step (s, measured on the handshake's clock:
``redteleop.network.clock``), ``link_age`` how old the held data of the other arm is
(network, emulated channel and hold together), ``link_rtt`` and ``link_offset`` the clock
estimates, ``link_hold`` 1 while the watchdog holds, ``link_rx`` / ``link_lost`` /
``link_rejected`` the packets received, lost (sequence gaps and the emulated channel's
losses) and refused so far, ``E_site`` (E_in, E_out) of the site's port; ``meta["site"]``
the counts of refused packets by cause and the watchdog's events.
"""

from __future__ import annotations

import copy
import ipaddress
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import HandshakeTimeout, RedteleopError, ScenarioError
from ..network import handshake as hs
from ..network.channel import Channel
from ..network.keys import load_key
from ..network.link import SitePlant, SiteLink
from ..network.transport import UdpTransport, parse_address
from ..plants import Plant
from ..sim import scenario as scn
from .cli import open_device, realtime_options, stop_status
from .runner import RealtimeRunner, run_keeping_partial
from .session import live_setup
from .status import StatusLine

#: The slave's default address: this machine only, unless told otherwise.
DEFAULT_LISTEN = "127.0.0.1:47000"


def _split_channel(sc: dict) -> tuple[dict, dict]:
    """The scenario without its [channel] table, and that table (the emulation here)."""
    sc = copy.deepcopy(sc)
    return sc, dict(sc.pop("channel", {}) or {})


def emulated_channel(table: dict, delay: float | None, jitter: float | None, loss: float | None,
                     seed: int) -> tuple[Channel | None, str]:
    """The emulated channel of the received stream (the scenario's [channel] table, the
    command line's values over it; None when it emulates nothing) and the compensation."""
    table = dict(table)
    if table.pop("passivity", False):
        raise ScenarioError("site: [channel] passivity needs both sites' energies in one step; across processes "
                            "the delay compensation 'predictor' (the default with k_f > 0) or 'none' applies")
    compensation = str(table.pop("compensation", "auto"))
    for key, value in (("delay", delay), ("jitter", jitter), ("loss", loss)):
        if value is not None:
            table[key] = value
    table.setdefault("seed", seed)
    channel = Channel(**table)
    return (None if channel.ideal else channel), compensation


def _bind_for(peer_host: str) -> str:
    try:
        loopback = ipaddress.ip_address(peer_host).is_loopback
    except ValueError:
        loopback = peer_host == "localhost"
    return "127.0.0.1" if loopback else "0.0.0.0"


def build_site(role: str, scenario: dict, *, backend: str = "auto", person: bool = False) -> dict[str, Any]:
    """The live objects of site ``role`` of ``scenario`` (without its [channel] table):
    setup, controller, plant (the site's arm's forces only), coupling (a person's)."""
    coupling = None
    if role == "master" and person:
        setup, coupling, plant = live_setup(scenario, backend=backend)
    else:
        setup = scn.build(scenario, backend=backend)
        if setup.plant is not None:
            plant = setup.plant
        elif role == "master":
            plant = Plant(setup.tele, setup.operator, None)
        else:
            plant = Plant(setup.tele, None, setup.environment)
    return {"setup": setup, "plant": plant, "coupling": coupling}


def site_extra(setup: Any) -> dict[str, Any]:
    """The scenario tables the two sites must agree on besides the declared parameters."""
    sc = setup.scenario
    return {"subtask": sc.get("subtask", {"type": "joint-limits"}), "assist": sc.get("assist", {"type": "none"}),
            "xi_d0": sc.get("initial", {}).get("xi_d0")}


def run_site(role: str, args: Any) -> int:
    """The ``site`` command (module docstring); returns the exit status."""
    key = load_key(args.key)
    settings = [(k, v) for k, v in (("master", args.master), ("slave", args.slave), ("task", args.task),
                                    ("dt", args.dt)) if v is not None]
    settings += [scn.parse_setting(text) for text in args.settings]
    if args.duration is not None and not args.duration > 0:
        raise RedteleopError(f"--duration must be > 0, got {args.duration}")
    if not args.timeout > 0:
        raise RedteleopError(f"--timeout must be > 0 s, got {args.timeout}")
    if not args.peer_timeout >= args.timeout:
        raise RedteleopError(f"--peer-timeout must be at least --timeout ({args.timeout:g} s: the slave holds "
                             f"first), got {args.peer_timeout}")
    if not args.wait > 0:
        raise RedteleopError(f"--wait must be > 0 s (inf: forever), got {args.wait}")
    out = args.out or Path(f"{role}.npz")
    if out.is_dir():
        raise RedteleopError(f"--out {out}: a folder; give a file, e.g. {out / (role + '.npz')}")
    scenario, table = _split_channel(scn.apply_settings(scn.load_scenario(args.scenario), settings))
    person = role == "master" and getattr(args, "input", None) is not None
    device = None
    if person:
        if args.input == "widgets":
            raise RedteleopError("--input widgets runs in Jupyter; in a terminal use --input keyboard")
        device = open_device(args)
    parts = build_site(role, scenario, backend=args.backend, person=person)
    setup = parts["setup"]
    channel, compensation = emulated_channel(table, args.delay, args.jitter, args.loss,
                                             int(setup.scenario.get("seed", 0)))
    ctrl, tele = setup.controller, setup.tele
    info = hs.site_info(ctrl, setup.q0, site_extra(setup))
    if role == "slave":
        host, port = parse_address(args.listen, "--listen")
        transport = UdpTransport((host, port))
    else:
        host, port = parse_address(args.connect, "--connect")
        transport = UdpTransport((_bind_for(host), 0))
    try:
        # the runner is built below: the link asks it for a safe stop when the peer is gone
        link = SiteLink(role, ctrl, key, transport, channel=channel, timeout=args.timeout, compensation=compensation,
                        peer_timeout=args.peer_timeout, on_gone=lambda kind, message: runner.request_stop(kind, message))
        link.prepare(setup.q0, np.zeros(tele.nv), 0.0)
        duration = args.duration if args.duration is not None else setup.duration
        xi0 = setup.scenario.get("initial", {}).get("xi_d0")
        status = None
        if person:
            status = StatusLine()
        runner = RealtimeRunner(tele, ctrl, SitePlant(parts["plant"], link), setup.q0, setup.dt, input=device,
                                coupling=parts["coupling"], duration=duration, status=status, xi_d0=xi0,
                                before_step=link.before_step, after_step=link.after_step, on_stop=link.stopping,
                                **realtime_options(args), velocity_factor=setup.velocity_factor,
                                torque_factor=setup.torque_factor)
        # everything the loop calls is compiled or loaded before the start is agreed: on a
        # loaded machine that takes longer than the handshake's lead
        runner.warm_up()
        rejected: dict[str, int] = {}
        if role == "slave":
            print(f"slave {setup.scenario.get('name', args.scenario)}: {tele.master.name}/{tele.slave.name}, "
                  f"{tele.task} task, dt = {setup.dt:g} s; listening on {host}:{transport.address[1]}", flush=True)
        try:
            if role == "slave":
                handshake, responder = hs.listen(transport, key, info, args.wait, rejected)
                link.attach(handshake, responder)
            else:
                handshake = hs.connect(transport, key, info, transport.resolve(host, port), args.wait)
                link.attach(handshake)
        except HandshakeTimeout as err:
            raise HandshakeTimeout(f"{err} (--wait S waits longer)") from None
        for cause, count in rejected.items():
            link.rejected[cause] += count
        runner.start_at_ns = handshake.start_ns
        rtt = (f"round trip {handshake.clock.best_rtt * 1e-3:.0f} us" if handshake.clock.samples
               else "the master measures the clock")
        print(f"{role}: connected to {handshake.peer[0]}:{handshake.peer[1]} ({rtt}); running {duration:g} s",
              flush=True)

        def finish(log: Any) -> None:
            log.meta["site"] = link.summary()
            log.meta["scenario"] = setup.scenario
            log.meta["scene"] = {k: v for k, v in setup.scene.items() if k != "hand"}
            log.meta["seed"] = setup.scenario.get("seed", 0)
            try:
                log.save(out)
            except OSError as err:
                raise RedteleopError(f"cannot write the log to {out}: {err.strerror or err}") from err

        log = run_keeping_partial(runner, finish, f"partial log saved to {out}")
    finally:
        transport.close()
    finish(log)
    site, timing = log.meta["site"], log.meta["timing"]
    late, delay = timing["lateness"], site["delay_us"]
    holds = sum(1 for e in site["events"] if e["kind"] == "hold")
    print(f"{role}: {log.steps * setup.dt:.2f} s; {site['received']} packets received, {site['lost']} lost, "
          f"{site['rejected_total']} refused {site['rejected'] or ''}; one-way delay p50 {delay.get('p50', float('nan')):.0f} "
          f"us p99 {delay.get('p99', float('nan')):.0f} us; late p99 {late['p99']:.0f} us; {holds} holds; "
          f"log saved to {out}", flush=True)
    held = "the clutch released" if role == "master" else "the slave held"
    return stop_status(log, role, f"{held}; log saved to {out}")
