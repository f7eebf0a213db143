"""``redteleop site slave|master``, ``redteleop keygen`` and ``redteleop merge``: the two
sites of a teleoperator as two processes on a real network (``redteleop.realtime.site``).

On the slave's machine, then on the master's (the same key file on both, copied by a
secure channel)::

    redteleop keygen site.key
    redteleop site slave wall-contact-feedback --listen 0.0.0.0:47000 --key site.key --out slave.npz
    redteleop site master wall-contact-feedback --connect SLAVE-HOST:47000 --key site.key --out master.npz
    redteleop merge master.npz slave.npz --out run.npz
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Callable

from ..errors import RedteleopError
from ..network.timeouts import PEER_TIMEOUT, TIMEOUT
from .cli import INPUTS, add_realtime_arguments

#: The longest wait (s) for the other site at the start, by role: the slave is started
#: first and waits for a person to start the master; the master finds a waiting slave.
WAIT = {"slave": 300.0, "master": 10.0}


def add_parsers(sub: Any) -> None:
    """The ``site``, ``keygen`` and ``merge`` sub-commands."""
    s = sub.add_parser("site", help="run one site (master or slave) of a teleoperator split across a network")
    roles = s.add_subparsers(dest="role", required=True, help="slave (listens) or master (connects)")
    for role in ("slave", "master"):
        p = roles.add_parser(role, help=f"the {role} site")
        p.add_argument("scenario", help="scenario name or FILE.toml (the same on both sites)")
        if role == "slave":
            p.add_argument("--listen", default="127.0.0.1:47000", metavar="HOST:PORT",
                           help="where to wait for the master (default 127.0.0.1:47000, this machine only; "
                                "0.0.0.0:PORT for every interface)")
        else:
            p.add_argument("--connect", required=True, metavar="HOST:PORT", help="the slave's address")
            p.add_argument("--input", choices=[i for i in INPUTS if i != "widgets"],
                           help="a person drives the master (as redteleop teleop); default: the scenario's operator")
            p.add_argument("--speed", type=float, default=0.05, help="hand speed of a held key, m/s")
            p.add_argument("--angular-speed", type=float, default=0.5, help="hand rotation speed, rad/s")
        p.add_argument("--key", type=Path, required=True, help="the shared key file (redteleop keygen FILE)")
        p.add_argument("--duration", type=float, help="run time, s (default the scenario's)")
        p.add_argument("--out", type=Path, help=f"this site's log (default {role}.npz; atomic, also when stopped)")
        p.add_argument("--dt", type=float, help="control period, s (must agree with the other site)")
        p.add_argument("--master", help="master robot")
        p.add_argument("--slave", help="slave robot")
        p.add_argument("--task", choices=["position", "pose"], help="task coordinates")
        p.add_argument("--backend", choices=["auto", "numba", "numpy"], default="auto", help="law backend")
        p.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                       help="set a scenario key, as for run")
        p.add_argument("--delay", type=float, metavar="S",
                       help="emulated one-way delay added to the received stream, s (the existing Channel)")
        p.add_argument("--jitter", type=float, metavar="S", help="emulated jitter of the received stream, s")
        p.add_argument("--loss", type=float, metavar="P", help="emulated loss probability of the received stream")
        p.add_argument("--timeout", type=float, default=TIMEOUT, metavar="S",
                       help=f"watchdog: hold after this long without a valid packet, s (default {TIMEOUT:g})")
        p.add_argument("--peer-timeout", type=float, default=PEER_TIMEOUT, metavar="S",
                       help=f"the other site is gone after this long without a valid packet, s (default "
                            f"{PEER_TIMEOUT:g}; at least --timeout): this site stops safely, exit 1")
        wait = WAIT[role]
        p.add_argument("--wait", type=float, default=wait, metavar="S",
                       help=f"the longest wait for the other site at the start, s (default {wait:g}; inf: forever); "
                            "then one line, exit 2")
        add_realtime_arguments(p, "site")
    k = sub.add_parser("keygen", help="write a new shared key for two sites (mode 0600)")
    k.add_argument("file", type=Path, help="the key file to write")
    k.add_argument("--force", action="store_true", help="replace an existing file")
    g = sub.add_parser("merge", help="join a master site's and a slave site's logs into one two-arm log")
    g.add_argument("master_log", type=Path, help="the master site's log")
    g.add_argument("slave_log", type=Path, help="the slave site's log")
    g.add_argument("--out", type=Path, required=True, help="the merged log (npz)")


def _site(args: argparse.Namespace) -> int:
    from .site import run_site

    return run_site(args.role, args)


def _keygen(args: argparse.Namespace) -> int:
    from ..network.keys import keygen

    path = keygen(args.file, force=args.force)
    print(f"key written to {path} (mode 0600); copy it to the other site by a secure channel")
    return 0


def _merge(args: argparse.Namespace) -> int:
    from ..sim.simulation import Log
    from .merge import merge

    logs = [Log.load(path) for path in (args.master_log, args.slave_log)]
    merged = merge(logs[0], logs[1], (str(args.master_log), str(args.slave_log)))
    try:
        merged.save(args.out)
    except OSError as err:
        raise RedteleopError(f"cannot write the log to {args.out}: {err.strerror or err}") from err
    info = merged.meta["merge"]
    print(f"merged {merged.steps} steps ({merged.steps * merged.meta['dt']:.2f} s; clock offset "
          f"{info['offset_s'] * 1e6:.1f} us, slave shifted {info['shift_steps']} steps) to {args.out}")
    return 0


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {"site": _site, "keygen": _keygen, "merge": _merge}
