"""The law split into a master site and a slave site joined by a :class:`Channel`:
:class:`TwoSites`, and the passivity observer and controller of the network between them.

What crosses the channel, and why
---------------------------------
Each site runs its own copy of the controller on its own arm's fresh state and the other
arm's state as last received, and applies its own arm's rows of that copy's torque:

- master -> slave: θ_1 = q_m and θ̇_1 = v_m (the master's joint state), E_in,m, the
  energy the master has put into the network so far (for the passivity controller), and
  the operator's clutch (engaged or not), which the slave site applies on arrival;
- slave -> master: θ_2 = q_s, θ̇_2 = v_s, E_in,s, and f̂_e, the slave site's own estimate
  of the environment force at its tool point (``redteleop.law.feedback``): a master site
  with force reflection (k_f > 0) reflects that one, not its own copy's (below); and the
  stamp of the master packet the slave site held when it computed f̂_e (the round trip
  that force has made: ``redteleop.network.compensation``). The slave site steps first,
  so with no delay the master reflects this very step's estimate.

Both payloads are declared once, in ``redteleop.network.layouts`` (:data:`MASTER_STATE`,
:data:`SLAVE_STATE`; a site on a real network sends the same fields and its step time).

Nothing else crosses: every other signal of the paper (x, J_f, θ_f = M θ̇, e_T, s_T, F̂,
F̂_T, ξ_d, η_d, y_a, g) is a function of (θ, θ̇) and of integrals of them, which each site
computes itself from what it has. Joint states are the smallest complete description of
an arm (the other arm's task coordinates, its inertia and its sub-task value all follow
from them through the shared robot model), and a received joint state is a consistent
snapshot of one instant, so each copy sees a physically possible (if old) other arm. With
a zero-delay lossless channel both copies see exactly the centralised law's inputs and
give its torques (``tests/network/test_network.py``).

The two copies of the integrals. Each copy owns every integral of the paper: both
observers (37), the target system (51)-(53) and the task observer (64). The integrals of
the site's own arm are integrated on fresh data; those of the other arm on delayed data
and on the torque this copy *would* apply to the other arm, not the one the other site
applied. Under delay they are therefore two different estimates:

- the slave site's copy of the target system ξ_d and of F̂_T's upper half (the
  master's task force) is driven by the master's received, delayed state: at the slave
  site the master is the delayed master, and e_2 = x_s - x_m(t - T) (48) is coordination
  with where the master was, as any delayed position-position scheme does;
- the master site's copy of the slave's observer sees the slave's delayed state but
  integrates the slave torque the master copy computes from the *fresh* master, which
  differs from the one the slave site applied (from the master of t - 2T) by the delay:
  its F̂ of the slave is wrong by that difference. With k_f = 0 the master's torque does
  not use it (the master's rows of (30) depend on the slave only through y_a (78)); a
  force reflection k_f > 0 therefore reflects the *slave site's* own f̂_e, sent over the
  channel, not the master copy's.

Passivity: observer and controller
----------------------------------
In a position-position architecture the channel carries positions, which are not power
variables; the two-port whose passivity matters is the channel together with the coupling
it closes (Artigas et al., "Time domain passivity control for position-position
teleoperation architectures", Presence 2010). Its ports are the two arms: the power the
network delivers to arm i is P_i = τ_c,i · θ̇_i, τ_c,i the coupling torque site i applies
(:class:`CouplingPorts`: the impedance baseline's J^T f_c; :class:`JointPorts`, any other
controller: its torque minus gravity compensation, which is conservative and bounded).

The passivity observer (Ryu & Hannaford 2002), in the energy-exchange form of Ryu & Preusche
(2007) for a delayed channel. sai-primitives' POPCBilateralTeleoperation runs one observer over
both ports in one process (no delay: power in from the haptic device minus the power out at
both ends, corrected by the dissipated energy, optionally over a 30-sample window), damps on
the haptic side only with α = -(PO + E_stored) / (dt |v_h|²), a velocity floor and a cap on α,
and sets its stored-energy term to zero. Across a delayed channel no site sees both ports, so
here each site observes its own: site i
integrates E_in,i = Σ max(-P_i, 0) dt (energy its arm put in) and E_out,i = Σ max(P_i, 0) dt
(energy the network gave its arm), and sends E_in,i to the other site. The network is
passive when each site has given out no more than the other site has put in,
E_out,i(t) <= E_in,j(t - T_ji). The passivity controller (``passivity=True``) keeps it so
at each site: when E_out,i - E_pc,i exceeds the received E_in,j, a damper τ_pc = -α θ̇_i
dissipates the excess in that step (α capped per joint at M_jj / dt, the largest damping an
explicit step holds; what the cap leaves is dissipated in the following steps).
``initial_energy`` E_0 (J) is what the network stores at t0 and may give back (e.g. the
coupling spring's ½ K |x_m - x_s|² of an initial offset): half of it is credited to each
site's budget, E_out,i <= E_in,j + E_0 / 2; with E_0 = 0 (default) the passivity controller
also dissipates the energy of an initial offset. (Measured in ``benchmarks/delay_study.py``:
crediting the ~7 J of the free-motion offsets lets the 100 ms bilateral impedance spend them
on a sustained oscillation; with E_0 = 0 it settles.) A lost or
late packet only makes the received E_in,j older, hence smaller: the controller errs on the
dissipative side.

On the paper's law the damper is added outside the law, so the RISE observer (37) of that
site sees it as one more external force (θ̇_f = u + τ_pc + F while (32) integrates u + F̂)
and the law compensates it: the controllers fight, and the passivity controller dissipates
far more than the channel generated (``benchmarks/delay_study.py``). A passivity controller
for the paper's law belongs inside (32): d/dt θ̂_f = u + τ_pc + F̂, which
``delay_compensation="observed-passivity"`` does (``redteleop.network.compensation``).

Delay compensation (``delay_compensation``, ``redteleop.network.compensation``): what the
master site reflects ("predictor": the received force advanced over its round trip) and
the observed passivity controller. "auto" (default) is
``redteleop.network.compensation.DEFAULT`` for a master site that reflects (k_f > 0)
across a channel that is not ideal, without ``passivity=True``; "none" otherwise, so the
zero-delay lossless split stays the centralised law exactly and ``passivity=True`` is the
passivity controller as before.

Logged per step (keys): ``E_channel`` the energy the network two-port has generated so far,
Σ (P_m + P_s) dt including the passivity controller's damping (J; <= 0 for a network that
only dissipates); ``E_in``, ``E_out`` (2: master, slave) the observers' energies; ``E_pc``
(2) the energy each passivity controller has dissipated; ``alpha_pc`` (2) its damping;
``q_recv``, ``v_recv`` (2n: the master's rows as the slave site holds them, the slave's
rows as the master site holds them); ``age`` (2) how old that data is at each site (s);
``lost`` (2) packets lost so far per direction (master -> slave, slave -> master); and the
compensation's own (:data:`COMPENSATION_SIGNALS`): ``f_reflected`` (m) the force the
master site reflected, ``w_contact`` its contact weight, ``round_trip`` (s) how old the
master data behind that force was; with the observed passivity controller ``tau_pc``
(2n) the damping torque each site gave its law.
"""

from __future__ import annotations

import copy
from typing import Any, Callable

import numpy as np
import pinocchio as pin

from ..controllers.impedance import CartesianImpedance
from ..controllers.paper import RedundantTeleopController
from ..controllers.protocol import Clutched, reflects
from ..errors import ChannelError, RedteleopError
from ..law.layouts import OUTPUT
from ..model import Teleoperator
from . import compensation as _compensation
from .channel import MASTER_TO_SLAVE, SLAVE_TO_MASTER, Channel
from .compensation import DelayCompensation
from .layouts import MASTER_STATE, SLAVE_STATE

#: Signals the two sites add to the controller's (see the module docstring).
CHANNEL_SIGNALS = ("E_channel", "E_in", "E_out", "E_pc", "alpha_pc", "q_recv", "v_recv", "age", "lost")
#: Signals a reflection compensation (the "predictor") adds.
COMPENSATION_SIGNALS = ("f_reflected", "w_contact", "round_trip")


class JointPorts:
    """Port powers of a controller that exposes no coupling: the site's torque minus its
    gravity compensation g_i(θ_i), times θ̇_i."""

    def __init__(self, tele: Teleoperator) -> None:
        self.tele = tele
        self._data = tuple(a.create_data() for a in tele.arms)

    def coupling(self, i: int, site, q_i: np.ndarray, v_i: np.ndarray, tau_i: np.ndarray) -> np.ndarray:
        arm = self.tele.arms[i]
        return tau_i - pin.computeGeneralizedGravity(arm.model, self._data[i], q_i)


class CouplingPorts:
    """Port powers of :class:`~redteleop.controllers.impedance.CartesianImpedance`: the
    coupling spring-damper's torque, J_s^T f_c on the slave and -k_f J_m^T f_c on the master
    (f_c of that site's copy: built from the other arm as received)."""

    def __init__(self, tele: Teleoperator) -> None:
        self.tele = tele
        self._data = tuple(a.create_data() for a in tele.arms)

    def coupling(self, i: int, site, q_i: np.ndarray, v_i: np.ndarray, tau_i: np.ndarray) -> np.ndarray:
        arm = self.tele.arms[i]
        f = site.last["f_c"]
        J = pin.computeFrameJacobian(arm.model, self._data[i], q_i, arm.frame_id,
                                     pin.LOCAL_WORLD_ALIGNED)[site._rows]
        if i == 1:
            return J.T @ f
        if site.pose:   # the master's rotation rows see the slave's torque in its own frame
            (_, Rhm), (_, Rhs) = site._home
            f = np.concatenate([f[:3], (Rhs @ Rhm.T).T @ f[3:]])
        return -site.feedback * (J.T @ f)


def default_ports(tele: Teleoperator, controller) -> JointPorts | CouplingPorts:
    """:class:`CouplingPorts` for the impedance baseline, :class:`JointPorts` otherwise."""
    return CouplingPorts(tele) if isinstance(controller, CartesianImpedance) else JointPorts(tele)


def copy_controller(controller: Any) -> Any:
    """A second, independent copy of ``controller`` (its own state and buffers): the paper's
    controller's ``copy()`` (a second data of the same model: every option is the model's,
    so the copy cannot differ from it in any of them), ``clone()`` when a controller has
    one (first), anything else deep-copied."""
    clone = getattr(controller, "clone", None)
    if callable(clone):
        return clone()
    if isinstance(controller, RedundantTeleopController):
        return controller.copy()
    return copy.deepcopy(controller)


#: How the two sites' outputs merge, per field of the paper's ``OUTPUT`` layout: a
#: joint-space field ("N") takes each arm's rows from that arm's site, a task-space one
#: ("K") the master's half from the master site and the slave's from the slave site.
_OUTPUT_KINDS = {f.name: f.shape[0] if len(f.shape) == 1 and f.shape[0] in ("N", "K") else "" for f in OUTPUT.fields}


class TwoSites:
    """A controller split into a master site and a slave site joined by ``channel``.

    ``make()`` builds one copy of the controller (called twice: one per site), e.g.
    ``lambda: RedundantTeleopController(tele, dt, **controller_kwargs)``; or use
    :meth:`around` / :meth:`paper`. ``passivity``: the time-domain passivity controller at
    both sites (module docstring). ``ports``: how a site's coupling torque is read
    (default :func:`default_ports`). ``delay_compensation``: "auto", a name of
    ``redteleop.network.compensation.NAMES`` or a
    :class:`~redteleop.network.compensation.DelayCompensation` (module docstring). The
    result is a controller (``reset``/``step``/``signals``) for :func:`redteleop.simulate`.
    """

    def __init__(self, tele: Teleoperator, make: Callable[[], Any], channel: Channel | None = None,
                 passivity: bool = False, ports: Any = None, initial_energy: float = 0.0,
                 delay_compensation: str | DelayCompensation = "auto") -> None:
        if channel is None:
            channel = Channel()
        if not isinstance(channel, Channel):
            raise ChannelError(f"TwoSites: channel must be a redteleop.Channel, got {type(channel).__name__}")
        if not isinstance(passivity, bool):
            raise RedteleopError(f"TwoSites: passivity must be True or False, got {passivity!r}")
        if not (isinstance(initial_energy, (int, float)) and np.isfinite(initial_energy) and initial_energy >= 0):
            raise RedteleopError(f"TwoSites: initial_energy must be a number of joules >= 0, got {initial_energy!r}")
        self.initial_energy = float(initial_energy)
        for arm in tele.arms:  # each site sends its arm's q and v as n values each
            arm.joints.require_euclidean("TwoSites (a run split across a network)", arm.name)
        self.tele = tele
        self.channel = channel
        self.passivity = passivity
        self.sites: tuple[Any, Any] = (make(), make())
        if self.sites[0] is self.sites[1]:
            raise RedteleopError("TwoSites: make() must build a new controller per site, it returned the same one")
        self.dt: float | None = getattr(self.sites[0], "dt", None)
        self.ports = default_ports(tele, self.sites[0]) if ports is None else ports
        self._m = tele.m
        self._s1, self._s2 = tele.slices
        #: what each site sends (the module docstring), at its arm's joints
        self._payloads = (MASTER_STATE.at(tele.n[0], tele.m), SLAVE_STATE.at(tele.n[1], tele.m))
        self._cap: np.ndarray | None = None
        self._signals: dict = {}
        self._ready = False
        self._clutchable = all(isinstance(c, Clutched) for c in self.sites)
        self._engaged = True
        self.compensation = self._compensation(delay_compensation)

    def _compensation(self, choice: Any) -> DelayCompensation:
        """The compensation ``choice`` names ("auto": module docstring)."""
        if isinstance(choice, DelayCompensation):
            compensation = choice
        elif isinstance(choice, str) and choice == "auto":
            auto = reflects(self.sites[0]) and not self.channel.ideal and not self.passivity
            compensation = _compensation.make(_compensation.DEFAULT if auto else "none")
        elif isinstance(choice, str):
            compensation = _compensation.make(choice)
        else:
            raise RedteleopError(f"TwoSites: delay_compensation must be 'auto', one of "
                                 f"{list(_compensation.NAMES)} or a DelayCompensation, got {choice!r}")
        if compensation.passivity is not None and self.passivity:
            raise RedteleopError(f"TwoSites: delay_compensation={compensation.name!r} has its own passivity "
                                 "controller; passivity=True adds another: choose one")
        return compensation

    def clutch(self, engaged: bool) -> None:
        """The operator's clutch, pressed at the master site: the master's copy applies it
        at once, the slave's when the master's packet that carries it arrives (delay, loss
        and all)."""
        if not self._clutchable:
            raise RedteleopError(f"TwoSites: the site controller {type(self.sites[0]).__name__} has no clutch")
        self.sites[0].clutch(engaged)
        self._engaged = bool(engaged)

    @property
    def engaged(self) -> bool:
        return self._engaged

    @classmethod
    def around(cls, tele: Teleoperator, controller, channel: Channel | None = None, passivity: bool = False,
               ports=None, initial_energy: float = 0.0,
               delay_compensation: str | DelayCompensation = "auto") -> "TwoSites":
        """The two sites of an existing controller: it runs at the master site, a copy
        (:func:`copy_controller`) at the slave site."""
        copies = iter((controller, copy_controller(controller)))
        return cls(tele, lambda: next(copies), channel, passivity, ports, initial_energy, delay_compensation)

    @classmethod
    def paper(cls, tele: Teleoperator, dt: float, channel: Channel | None = None, passivity: bool = False,
              delay_compensation: str | DelayCompensation = "auto", **controller_kwargs) -> "TwoSites":
        """The paper's law at both sites: ``RedundantTeleopController(tele, dt,
        **controller_kwargs)`` at the master site and a second data of its model at the
        slave site (gains, subtask, assist, backend, reflection...)."""
        master = RedundantTeleopController(tele, dt, **controller_kwargs)
        return cls.around(tele, master, channel, passivity, delay_compensation=delay_compensation)

    # the controller attributes simulate records
    @property
    def gains(self):
        return getattr(self.sites[0], "gains", None)

    @property
    def backend(self) -> str:
        return getattr(self.sites[0], "backend", "numpy")

    def log_meta(self) -> dict[str, Any]:
        """What ``simulate`` records in ``log.meta``: the site controller's own record and
        the channel (with its packet counts)."""
        site = self.sites[0]
        own = site.log_meta() if callable(getattr(site, "log_meta", None)) else {}
        return {**own, "controller": type(self).__name__, "channel": self.channel.to_dict(),
                "passivity": self.passivity, "initial_energy": self.initial_energy,
                "site_controller": type(site).__name__, "delay_compensation": self.compensation.name}

    def reset(self, q0: Any, v0: Any = None, t0: float = 0.0, **kwargs: Any) -> None:
        """Both copies start at (q0, v0) (``kwargs``, e.g. ``xi_d0``, passed to both); the
        channel starts empty, each site holding the other's initial state."""
        tele = self.tele
        if v0 is None:
            v0 = np.zeros(tele.nv)
        q0, v0 = tele.check_state(q0, v0, "reset: ")
        for site in self.sites:
            site.reset(q0.copy(), v0.copy(), t0, **kwargs)
        if self.dt is None:
            raise RedteleopError("TwoSites: the site controller has no dt (the channel's clock needs it)")
        s1, s2 = self._s1, self._s2
        # each site holds the other's start state until its first packet arrives
        master, slave = self._payloads
        self.channel.reset(t0, self.dt, master.pack(q=q0[s1], v=v0[s1], E_in=0.0, clutch=float(self._engaged)),
                           slave.pack(q=q0[s2], v=v0[s2], E_in=0.0, f_e=np.zeros(self._m), stamp=t0))
        self._reflects = reflects(self.sites[0])
        self._E_in = np.zeros(2)
        self._E_out = np.zeros(2)
        self._E_pc = np.zeros(2)
        self._E_channel = 0.0
        # the passivity controller's damping cap: M_jj / dt at q0 (explicit-step bound)
        data = tele.model.createData()
        self._cap = np.diag(pin.crba(tele.model, data, q0)).copy() / self.dt
        self.compensation.reset(self, q0, v0, t0)
        self._observed = self.compensation.passivity
        self._tau_pc = np.zeros(tele.nv)
        if self._observed is not None:
            self._observed.reset(self)
            for site in self.sites:
                site.add_torque(None)
        self._ready = True

    def _slave_force(self) -> np.ndarray:
        """The slave site's estimate of the environment force at its tool point (the slave
        half of the paper controller's ``f_hat``; zeros for controllers without it)."""
        f = self.sites[1].signals().get("f_hat") if hasattr(self.sites[1], "signals") else None
        return np.zeros(self._m) if f is None else np.asarray(f, dtype=float)[self._m:]

    def _site_step(self, i: int, t: float, q: np.ndarray, v: np.ndarray, held: Any):
        """Site i's copy on (own fresh state, the other's held state, ``held``: the
        fields of the other site's payload): its arm's rows."""
        own = (self._s1, self._s2)[i]
        other = (self._s2, self._s1)[i]
        q_site, v_site = q.copy(), v.copy()
        q_site[other] = held.q
        v_site[other] = held.v
        return np.asarray(self.sites[i].step(t, q_site, v_site), dtype=float)[own], q_site, v_site

    def step(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        if not self._ready:
            raise RedteleopError("call reset(q0, v0, t0) before step()")
        ch, s1, s2 = self.channel, self._s1, self._s2
        master, slave = self._payloads
        dt, cap = self.dt, self._cap
        assert dt is not None and cap is not None  # reset() refuses a site without dt
        observed = self._observed
        # each site sends its fresh state (and the energy its arm has put in so far), then
        # reads what has arrived: with no delay, the packet of this very step
        # (the slave site steps first, so its packet carries this step's estimate of the
        # environment force)
        ch.send(MASTER_TO_SLAVE, t, master.pack(q=q[s1], v=v[s1], E_in=self._E_in[0], clutch=float(self._engaged)))
        at_slave = ch.receive(MASTER_TO_SLAVE, t)
        from_master = master.unpack(at_slave.payload)
        if self._clutchable:  # the operator's clutch reaches the slave site with the master's packet
            engaged = bool(from_master.clutch)
            if engaged != self.sites[1].engaged:
                self.sites[1].clutch(engaged)
        received_E = [0.0, from_master.E_in]   # E_in of the other site
        alpha = np.zeros(2)
        damping: list[Any] = [None, None]
        if observed is not None:   # the slave site's damping, given to its law before its step
            damping[1] = self._observed_damping(1, v, received_E[1], self._slave_force(), alpha)
        tau_s, qs_site, vs_site = self._site_step(1, t, q, v, from_master)
        ch.send(SLAVE_TO_MASTER, t, slave.pack(q=q[s2], v=v[s2], E_in=self._E_in[1], f_e=self._slave_force(),
                                               stamp=at_slave.stamp))
        at_master = ch.receive(SLAVE_TO_MASTER, t)
        from_slave = slave.unpack(at_master.payload)
        received_E[0] = from_slave.E_in
        if self._reflects:
            self.sites[0].reflect_force(self.compensation.reflect(self, t, q[s1], v[s1], from_slave.f_e, from_slave.q,
                                                                  from_slave.v, from_slave.stamp))
        if observed is not None:
            damping[0] = self._observed_damping(0, v, received_E[0], from_slave.f_e, alpha)
        tau_m, qm_site, vm_site = self._site_step(0, t, q, v, from_slave)
        taus = (tau_m, tau_s)
        power = 0.0
        for i, (s, tau_i) in enumerate(zip((s1, s2), taus)):
            vi = v[s]
            if observed is not None:
                # the site's torque holds its damping: the ports see the law's torque, the
                # damping's dissipation is E_pc
                dissipated = -float(damping[i] @ vi) * dt
                P = float(self.ports.coupling(i, self.sites[i], q[s], vi, tau_i - damping[i]) @ vi)
                w = observed.w[i]
                self._E_in[i] += w * max(-P, 0.0) * dt
                self._E_out[i] += w * max(P, 0.0) * dt
                self._E_pc[i] += dissipated
                power += P - dissipated / dt
                continue
            P = float(self.ports.coupling(i, self.sites[i], q[s], vi, tau_i) @ vi)
            self._E_in[i] += max(-P, 0.0) * dt
            self._E_out[i] += max(P, 0.0) * dt
            if self.passivity:
                excess = self._E_out[i] - self._E_pc[i] - received_E[i] - 0.5 * self.initial_energy
                vv = float(vi @ vi)
                if excess > 0.0 and vv > 1e-12:
                    a = excess / (dt * vv)
                    damp = np.minimum(a, cap[s])    # per joint
                    tau_i -= damp * vi
                    dissipated = float(damp @ (vi * vi)) * dt
                    self._E_pc[i] += dissipated
                    alpha[i] = float(np.max(damp))
                    P -= dissipated / dt
            power += P
        self._E_channel += power * dt
        tau = np.concatenate(taus)
        self._record(t, tau, at_master, at_slave, alpha, qm_site, vm_site, qs_site, vs_site)
        return tau

    def _observed_damping(self, i: int, v: np.ndarray, received_E: float, f: np.ndarray,
                          alpha: np.ndarray) -> np.ndarray:
        """The observed passivity controller's damping of site i for this step, given to
        that site's law (``add_torque``) before it steps: the excess of the energies up to
        the last step (E_out,i - E_pc,i over the received E_in,j and the credited E_0 / 2)
        dissipated by -alpha v_i, alpha capped per joint at M_jj / dt as for
        ``passivity=True``; nothing while the site's contact weight is 0
        (``contact_only``). Returns the damping torque of arm i (n_i values)."""
        s = (self._s1, self._s2)[i]
        dt, cap, observed = self.dt, self._cap, self._observed
        assert dt is not None and cap is not None and observed is not None
        vi = v[s]
        tau_pc = np.zeros(vi.shape[0])
        w = observed.weight(i, f, dt)
        excess = self._E_out[i] - self._E_pc[i] - received_E - 0.5 * self.initial_energy
        vv = float(vi @ vi)
        if w > 0.0 and excess > 0.0 and vv > 1e-12:
            damp = np.minimum(excess / (dt * vv), cap[s])
            tau_pc = -damp * vi
            alpha[i] = float(np.max(damp))
        full = np.zeros(self.tele.nv)
        full[s] = tau_pc
        self.sites[i].add_torque(full)
        self._tau_pc[s] = tau_pc
        return tau_pc

    def _record(self, t, tau, at_master, at_slave, alpha, qm_site, vm_site, qs_site, vs_site) -> None:
        """The signals of the step: each row block from the site that owns it (module
        docstring), and the channel's."""
        s1, s2, m = self._s1, self._s2, self._m
        nv, K = self.tele.nv, 2 * m
        a, b = self.sites[0].signals(), self.sites[1].signals()
        out: dict[str, Any] = {}
        paper = isinstance(self.sites[0], RedundantTeleopController)
        for key, va in a.items():
            va = np.asarray(va)
            vb = np.asarray(b[key])
            # the paper's layout says which fields are joint- and task-space; another
            # controller's signals by their shape (joint space first, as it always was)
            kind = _OUTPUT_KINDS.get(key, "") if paper else "N" if va.shape == (nv,) else "K" if va.shape == (K,) else ""
            if kind == "N":     # joint space: each arm's rows from its own site
                merged = np.concatenate([va[s1], vb[s2]])
            elif kind == "K":   # task space: the master's half, the slave's half
                merged = np.concatenate([va[:m], vb[m:]])
            else:
                merged = vb.copy()   # the slave site's (where the task happens)
            out[key] = merged
        q_recv = np.concatenate([qs_site[s1], qm_site[s2]])
        v_recv = np.concatenate([vs_site[s1], vm_site[s2]])
        ch = self.channel
        out.update(E_channel=np.asarray(self._E_channel), E_in=self._E_in.copy(), E_out=self._E_out.copy(),
                   E_pc=self._E_pc.copy(), alpha_pc=alpha, q_recv=q_recv, v_recv=v_recv,
                   age=np.array([t - at_slave.stamp, t - at_master.stamp]),
                   lost=np.array([ch.counts(MASTER_TO_SLAVE).lost, ch.counts(SLAVE_TO_MASTER).lost], dtype=float))
        out.update(self.compensation.signals())
        if self._observed is not None:
            out["tau_pc"] = self._tau_pc.copy()
        self._signals = out

    def signals(self) -> dict:
        """The merged signals of the last step (module docstring)."""
        return self._signals
