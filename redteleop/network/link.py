"""One site of a teleoperator split across a real network: :class:`SiteLink`, the hooks
a real-time loop (``redteleop.realtime.RealtimeRunner``) runs around each controller
step, and :class:`SitePlant`, the site's own arm of the plant.

Each site runs its own copy of the controller (one model, built from the same scenario:
the handshake checked that), on its own arm's fresh state and the other arm's as last
received, and applies its own arm's rows of that copy's torque, as
:class:`~redteleop.network.sites.TwoSites` does in one process. What crosses, one packet
per period each way, is what crosses there (``redteleop.network.sites``), and each
sender's step time, laid out as ``redteleop.network.layouts`` declares
(:data:`~redteleop.network.layouts.MASTER_PACKET`,
:data:`~redteleop.network.layouts.SLAVE_PACKET`; the handshake compared both sites'):

- master -> slave: q_m, v_m, E_in,m, the clutch (engaged or not), the master's step time;
- slave -> master: q_s, v_s, E_in,s, f_hat_e (the slave's estimate of the environment
  force, which a master with k_f > 0 reflects, through the delay compensation), the step
  time of the master data the slave held when it computed f_hat_e, its own step time.

Before the step (:meth:`SiteLink.before_step`) the site drains its socket: every datagram
is checked (``redteleop.network.packets.decode``; then the sender's address, the session,
the sequence number, the payload's size and finiteness) and refused by cause, counted,
never raised; the newest valid packet's state is written into the other arm's rows of
the step's input. With an emulated channel (``channel``: a
:class:`~redteleop.network.channel.Channel`) the valid packets go through it first, in
the site's step time, so ``--delay 0.1`` on localhost is a 100 ms link.

The watchdog: when no valid packet has arrived for ``timeout`` s, the slave holds (the
clutch's release path: the reference ends where the slave stands and the slave
comes to rest there within a fifth of the clutch ramp) and the master stops reflecting (k_f
ramps to 0). When packets return the site re-synchronises (the other arm's state is the
new one before anything uses it) and re-engages along the clutch ramp: the slave's clutch
re-anchors on the master as it now stands (no jump of e_2), the master's k_f ramps back.
A restarted master (a new handshake, a new session) is taken on at its first valid
packet. Every hold and resume is an event of the log.

A peer gone (killed, interrupted, its machine or the network down): when no valid packet
has arrived for ``peer_timeout`` s (:data:`PEER_TIMEOUT`; at least :data:`STARTUP` before
the first), the site asks its loop for a safe stop (``on_gone("peer", message)``: the
runner's ``request_stop``) instead of running on alone; the slave holds until then, as it
does for any silence. Once its loop stops safely (:meth:`SiteLink.stopping`, whatever the
cause) the site holds for good: packets that return re-engage nothing.

After the step (:meth:`SiteLink.after_step`) the site sends its packet; its energy
observer (E_in, E_out of its own port, ``JointPorts``) runs as in ``TwoSites``.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np

from ..errors import RedteleopError
from ..plants.protocol import port_plant
from . import compensation as _compensation
from . import packets as pk
from .channel import MASTER_TO_SLAVE, SLAVE_TO_MASTER, Channel
from .clock import ClockFilter
from .handshake import Handshake, Responder
from .layouts import MASTER_PACKET, SLAVE_PACKET
from .sites import JointPorts
from .timeouts import PEER_TIMEOUT, STARTUP, TIMEOUT
from .transport import Transport

#: The most datagrams a site reads per step: a flood cannot hold the loop longer.
MAX_READS = 256
ROLES = ("master", "slave")

#: What a site logs per step (the plant's log keys; module docstring of the realtime site).
LINK_KEYS = ("link_delay", "link_age", "link_rtt", "link_offset", "link_hold", "link_rx", "link_lost",
             "link_rejected", "E_site")


class SiteLink:
    """The network side of site ``role`` ("master" or "slave") of ``controller``.

    ``transport`` and ``handshake`` (``redteleop.network.handshake``: the session, the
    peer, the clock); ``key``: the shared key; ``responder``: the slave's handshake
    responder (a restarted master is answered during the run); ``channel``: an emulated
    channel applied to the received stream (None: the network as it is); ``timeout``:
    the watchdog (s); ``compensation``: the master's delay compensation of the reflected
    force ("auto", or a name of ``redteleop.network.compensation.NAMES`` without a
    passivity controller); ``now_ns``: the site's clock (default ``time.perf_counter_ns``).
    ``peer_timeout``: the silence (s) after which the peer is gone (module docstring) and
    ``on_gone(kind, message)`` is called once (None: the site only holds).
    """

    def __init__(self, role: str, controller: Any, key: bytes, transport: Transport,
                 handshake: Handshake | None = None, *, responder: Responder | None = None,
                 channel: Channel | None = None, timeout: float = TIMEOUT, compensation: str = "auto",
                 now_ns: Callable[[], int] | None = None, peer_timeout: float = PEER_TIMEOUT,
                 on_gone: Callable[[str, str], None] | None = None) -> None:
        if role not in ROLES:
            raise RedteleopError(f"SiteLink: role must be 'master' or 'slave', got {role!r}")
        if not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
            raise RedteleopError(f"SiteLink: timeout must be a number of seconds > 0, got {timeout!r}")
        if not (isinstance(peer_timeout, (int, float)) and not math.isnan(peer_timeout) and peer_timeout >= timeout):
            raise RedteleopError(f"SiteLink: peer_timeout must be a number of seconds >= the watchdog's timeout "
                                 f"{timeout:g} s (the slave holds first), got {peer_timeout!r}")
        self.role, self.i = role, ROLES.index(role)
        self.now_ns = time.perf_counter_ns if now_ns is None else now_ns
        self.ctrl, self.key, self.transport = controller, key, transport
        self.tele = tele = controller.model.tele
        for arm in tele.arms:  # each site sends its arm's q and v as n values each
            arm.joints.require_euclidean("a site of a split teleoperator", arm.name)
        self.dt = float(controller.dt)
        self.session, self.clock = 0, ClockFilter()
        self.peer: Any = None
        self.responder = responder
        if handshake is not None:
            self.attach(handshake, responder)
        self.channel = channel
        self.timeout_ns = int(timeout * 1e9)
        self.timeout = float(timeout)
        self.peer_timeout = float(peer_timeout)
        # inf (never gone) as a limit no silence reaches
        self.peer_timeout_ns = int(peer_timeout * 1e9) if math.isfinite(peer_timeout) else 2 ** 62
        self.on_gone = on_gone
        n1, n2 = tele.n
        m = tele.m
        self.m = m
        self.own, self.other = (tele.slices if self.i == 0 else tele.slices[::-1])
        self.n_other = (n2, n1)[self.i]
        # the payloads (module docstring): this site's and the other's
        sent, got = MASTER_PACKET.at(n1, m), SLAVE_PACKET.at(n2, m)
        self.tx_format, self.rx_format = (sent, got) if self.i == 0 else (got, sent)
        self.tx_size, self.rx_size = self.tx_format.size, self.rx_format.size
        self.tx = self.tx_format.zeros()
        self.tx_fields = self.tx_format.refs(self.tx)
        self.buf = bytearray(pk.MAX_PACKET + 1)
        self.out = bytearray(pk.MAX_PACKET)
        self.direction = SLAVE_TO_MASTER if self.i == 0 else MASTER_TO_SLAVE   # what this site receives
        self.reflects = self.i == 0 and float(controller.reflection) > 0.0
        if compensation == "auto":
            compensation = _compensation.DEFAULT if self.reflects else "none"
        self.compensation = _compensation.make(compensation)
        if self.compensation.passivity is not None:
            raise RedteleopError(f"site: delay_compensation {compensation!r} has a passivity controller, which "
                                 "needs both sites' energies in one step; across processes use 'none' or "
                                 "'predictor'")
        self.ports = JointPorts(tele)
        self.rejected = dict.fromkeys(pk.CAUSES, 0)
        self.events: list[dict[str, Any]] = []
        self.values: dict[str, Any] = {key: np.float64(0.0) for key in LINK_KEYS}
        self.values["E_site"] = np.zeros(2)   # E_in, E_out of this site's port

    # -- set-up ------------------------------------------------------------------------------
    def attach(self, handshake: Handshake, responder: Responder | None = None) -> None:
        """The session, the peer and the clock a handshake agreed (``responder``: the
        slave's, which answers a restarted master during the run)."""
        self.session, self.peer, self.clock = handshake.session, handshake.peer, handshake.clock
        if responder is not None:
            self.responder = responder

    def prepare(self, q0: np.ndarray, v0: np.ndarray, t0: float) -> None:
        """Hold the other arm's start state (both sites know it: the handshake checked),
        reset the counters, the energies, the compensation and the emulated channel."""
        tele = self.tele
        q0, v0 = tele.check_state(q0, v0, "site: ")
        held = self.rx_format.zeros()
        h = self.held_fields = self.rx_format.refs(held)   # views of held: it is only ever written in place
        h.q[:], h.v[:] = q0[self.other], v0[self.other]
        if self.i == 0:
            h.stamp[0] = t0   # the master data behind the slave's first estimate
        else:
            h.clutch[0] = 1.0   # the master's clutch at start: engaged
        h.t[0] = t0
        self.held = held
        self.held_tx = 0            # the sender's clock of the held data (ns, 0: the start state)
        self.rx = np.zeros(self.rx_size + 1)   # a received payload and its t_tx, through the channel
        if self.channel is not None:
            init = np.concatenate([held, [0.0]])
            self.channel.reset(t0, self.dt, init, init)
            self._delivered = 0
        self.last_seq = -1
        self.received = self.lost = 0
        self.echo_t1 = self.echo_t2 = 0
        self.seq = 0
        self.E = np.zeros(2)
        self.holding = False
        self.started = False
        self.last_valid_ns = 0
        self.last_valid_t = float(t0)   # the step time of the newest valid packet
        #: Why the peer is gone (the message given to on_gone), or "".
        self.gone = ""
        self.stopped = False   # the loop stops safely: hold for good
        self.resume_pending = False
        self.k_f_hold = float(self.ctrl.reflection)
        self.reference_stamp = float(t0)
        self.delays: list[float] = []
        self._shim = SimpleNamespace(tele=tele, dt=self.dt, sites=(self.ctrl, self.ctrl))
        self.compensation.reset(self._shim, q0, v0, t0)
        for key, value in self.compensation.signals().items():
            self.values[key] = np.array(value, dtype=float)

    @property
    def log_keys(self) -> tuple[str, ...]:
        return tuple(self.values)

    # -- receiving ---------------------------------------------------------------------------
    def _refuse(self, cause: str) -> None:
        self.rejected[cause] += 1

    def _poll(self, t: float) -> bool:
        """Read what has arrived; True when a new valid data packet is held."""
        fresh = False
        buf, key = self.buf, self.key
        for _ in range(MAX_READS):
            got = self.transport.receive_into(buf)
            if got is None:
                break
            n, address = got
            now = self.now_ns()
            header, cause = pk.decode(buf, n, key)
            if header is None:
                self._refuse(cause)
                continue
            if header.kind != pk.DATA:
                self._handshake(header, address, now)
                continue
            if address != self.peer or header.session != self.session:
                if not self._new_session(header, address):
                    self._refuse("address" if address != self.peer else "session")
                    continue
            if header.seq <= self.last_seq:
                self._refuse("replay")
                continue
            if header.length != self.rx_format.nbytes:
                self._refuse("size")
                continue
            body = self.rx_format.array(pk.payload(buf, header))
            if not np.isfinite(body).all():
                self._refuse("nonfinite")
                continue
            if self.last_seq >= 0:
                self.lost += header.seq - self.last_seq - 1
            self.last_seq = header.seq
            self.received += 1
            if header.echo_t1 > 0:
                self.clock.add(header.echo_t1, header.echo_t2, header.t_tx, now)
            self.echo_t1, self.echo_t2 = header.t_tx, now
            if self.clock.samples:
                self.delays.append(self.clock.one_way(header.t_tx, now) * 1e-9)
                self.values["link_delay"] = np.float64(self.delays[-1])
            rx = self.rx
            rx[:self.rx_size] = body
            rx[self.rx_size] = header.t_tx
            if self.channel is not None:
                self.channel.send(self.direction, t, rx)
            else:
                self.held[:] = body
                self.held_tx = header.t_tx
                fresh = True
        if self.channel is not None:
            got_ch = self.channel.receive(self.direction, t)
            delivered = self.channel.counts(self.direction).delivered
            if delivered != self._delivered:
                self._delivered = delivered
                self.held[:] = got_ch.payload[:self.rx_size]
                self.held_tx = int(got_ch.payload[self.rx_size])
                fresh = True
        return fresh

    def _handshake(self, header: pk.Header, address: Any, now: int) -> None:
        """A handshake packet during the run: the slave answers (a restarted master), the
        master has nothing to answer."""
        if self.responder is None or header.kind in (pk.WELCOME, pk.REFUSE, pk.PONG, pk.STARTED):
            self._refuse("unexpected")
            return
        reply = self.responder.handle(header, pk.payload(self.buf, header), address, now)
        if self.responder.refused:
            self.events.append({"kind": "refused", "time_ns": now, "message": self.responder.refused,
                                "address": list(address)[:2]})
            self.responder.refused = ""
        if reply is not None:
            self.transport.send(reply, address)

    def _new_session(self, header: pk.Header, address: Any) -> bool:
        """A data packet of a master that handshook during the run: its session becomes
        the run's (the tag proved the key; the handshake's nonces, the session)."""
        if self.responder is None:
            return False
        known = self.responder.pending.get(address)
        if known is None or known[2] != header.session:
            return False
        self.session, self.peer = header.session, address
        self.last_seq = -1
        self.clock = ClockFilter()
        self.echo_t1 = self.echo_t2 = 0
        self.seq = 0
        self.events.append({"kind": "session", "time_ns": self.now_ns(), "address": list(address)[:2]})
        return True

    # -- the hooks ---------------------------------------------------------------------------
    def before_step(self, k: int, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """Receive, run the watchdog, put the other arm's held state into (q, v)."""
        now = self.now_ns()
        if k == 0 or self.last_valid_ns == 0:
            self.last_valid_ns = now   # the watchdog counts from the loop's start
        fresh = self._poll(t)
        if fresh:
            self.last_valid_ns = now
            self.last_valid_t = t
            self.started = True
        values = self.values
        startup = 0 if self.started else int(STARTUP * 1e9)
        silent = now - self.last_valid_ns
        if not self.gone and silent > max(self.peer_timeout_ns, startup):
            self._gone(t, silent)
        if self.stopped:
            fresh = False
        if not self.holding and (silent > max(self.timeout_ns, startup) or self.stopped):
            self.holding = True
            self.events.append({"kind": "hold", "step": k, "time": t, "time_ns": now,
                                "silent_s": (now - self.last_valid_ns) * 1e-9})
            if self.i == 1:
                self.ctrl.clutch(False)
            elif self.reflects:
                self.k_f_hold = float(self.ctrl.reflection)
                self.ctrl.set_reflection(0.0)
        elif self.holding and fresh:   # (never after a safe stop: fresh is False there)
            self.holding = False
            self.events.append({"kind": "resume", "step": k, "time": t, "time_ns": now})
            if self.i == 0 and self.reflects:
                self.ctrl.set_reflection(self.k_f_hold)
        held = self.held_fields
        q[self.other] = held.q
        v[self.other] = held.v
        if self.i == 1:   # the operator's clutch reaches the slave with the master's packet
            want = bool(held.clutch[0] > 0.5) and not self.holding
            if want != self.ctrl.engaged:
                self.ctrl.clutch(want)
            self.reference_stamp = float(held.t[0])
        elif self.reflects:
            s1 = self.own
            self.ctrl.reflect_force(self.compensation.reflect(self._shim, t, q[s1], v[s1], held.f_e, held.q,
                                                              held.v, float(held.stamp[0])))
            for key, value in self.compensation.signals().items():
                values[key] = value
        values["link_age"] = np.float64((now - self.clock.local(self.held_tx)) * 1e-9) if self.held_tx else \
            np.float64(t)
        values["link_rtt"] = np.float64(self.clock.best_rtt * 1e-9)
        values["link_offset"] = np.float64(self.clock.best_offset * 1e-9)
        values["link_hold"] = np.float64(1.0 if self.holding else 0.0)
        values["link_rx"] = np.float64(self.received)
        values["link_lost"] = np.float64(self.lost + (self.channel.counts(self.direction).lost
                                                      if self.channel is not None else 0))
        values["link_rejected"] = np.float64(sum(self.rejected.values()))

    def _gone(self, t: float, silent_ns: int) -> None:
        peer = ROLES[1 - self.i]
        where = (f"the {peer} stopped sending at t = {self.last_valid_t:.3f} s" if self.started
                 else f"no packet from the {peer} since the start")
        self.gone = (f"{where} (silent for {silent_ns * 1e-9:.2f} s, the limit --peer-timeout "
                     f"{self.peer_timeout:g} s)")
        self.events.append({"kind": "gone", "time": t, "time_ns": self.now_ns(), "silent_s": silent_ns * 1e-9})
        if self.on_gone is not None:
            self.on_gone("peer", self.gone)

    def stopping(self, stop: Any = None) -> None:
        """The loop stops safely (its ``on_stop``; ``stop`` the runner's Stop): the site
        holds from this step on (the slave's clutch stays released, the master reflects
        nothing), whatever arrives."""
        self.stopped = True

    def after_step(self, k: int, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> None:
        """Send this step's packet; integrate this site's port energies."""
        own, dt = self.own, self.dt
        P = float(self.ports.coupling(self.i, self.ctrl, q[own], v[own], tau[own]) @ v[own])
        self.E[0] += max(-P, 0.0) * dt
        self.E[1] += max(P, 0.0) * dt
        self.values["E_site"] = self.E.copy()
        tx = self.tx_fields
        tx.q[:] = q[own]
        tx.v[:] = v[own]
        tx.E_in[0] = self.E[0]
        if self.i == 0:
            tx.clutch[0] = 1.0 if self.ctrl.engaged else 0.0
        else:
            tx.f_e[:] = self._slave_force()
            tx.stamp[0] = self.reference_stamp
        tx.t[0] = t
        size = pk.encode_into(self.out, self.key, pk.DATA, self.session, self.seq, self.now_ns(),
                              self.echo_t1, self.echo_t2, memoryview(self.tx.data).cast("B"))
        self.seq += 1
        self.transport.send(memoryview(self.out)[:size], self.peer)

    def _slave_force(self) -> np.ndarray:
        """The slave site's estimate of the environment force at its tool point (f_hat's
        slave half)."""
        return np.asarray(self.ctrl.signals()["f_hat"], dtype=float)[self.m:]

    # -- the record --------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """What the log's ``meta["site"]`` records: role, peer, counts by cause, events,
        the clock, the emulated channel."""
        d = np.asarray(self.delays) * 1e6
        pct = {f"p{p:g}": float(np.percentile(d, p)) for p in (50, 99, 99.9)} if d.size else {}
        if d.size:
            pct["max"] = float(d.max())
        peer = [str(x) for x in list(self.peer)[:2]] if self.peer is not None else None
        return {"role": self.role, "peer": peer, "session": f"{self.session:016x}",
                "received": int(self.received), "lost": int(self.lost), "sent": int(self.seq),
                "rejected": {k: int(v) for k, v in self.rejected.items() if v},
                "rejected_total": int(sum(self.rejected.values())), "events": list(self.events),
                "timeout": self.timeout, "peer_timeout": self.peer_timeout, "gone": self.gone, "delay_us": pct,
                "clock": {"offset_s": self.clock.best_offset * 1e-9, "rtt_s": self.clock.best_rtt * 1e-9,
                          "samples": int(self.clock.samples)},
                "channel": self.channel.to_dict() if self.channel is not None else None,
                "delay_compensation": self.compensation.name}


class SitePlant:
    """The site's own arm of ``plant``: the other arm's rows of each step are what was
    received (the link writes them before the step), so the plant keeps them as they are
    and its forces there are zero (that arm's forces are the other site's). The link's
    per-step values are log keys of this plant."""

    def __init__(self, plant: Any, link: SiteLink) -> None:
        self.port = port_plant(plant, "SitePlant")
        self.plant, self.link = plant, link
        self.other = link.other
        self.log_keys = self.port.log_keys + link.log_keys

    def __getattr__(self, name: str) -> Any:
        link = self.__dict__.get("link")
        if link is not None and name in link.values:
            return link.values[name]
        return getattr(self.__dict__["plant"], name)

    def reset(self) -> None:
        self.port.reset()

    def force_into(self, t: float, q: np.ndarray, v: np.ndarray, out: np.ndarray) -> np.ndarray:
        self.plant.force_into(t, q, v, out)
        out[self.other] = 0.0
        return out

    def advance(self, q, v, tau, F, dt: float, v_max, tau_max, q_next, v_next) -> int:
        status = self.plant.advance(q, v, tau, F, dt, v_max, tau_max, q_next, v_next)
        other = self.other
        q_next[other] = q[other]
        v_next[other] = v[other]
        F[other] = 0.0
        return status
