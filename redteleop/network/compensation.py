"""Delay compensation of the two sites (:class:`~redteleop.network.sites.TwoSites`
``delay_compensation=``): what makes the paper's law with force reflection (k_f > 0)
stable under delay without giving up what reflection is for.

Why the raw reflection breaks
-----------------------------
The master reflects the slave site's estimate f_hat_e (``redteleop.law.feedback``, (52')),
which left the slave T_sm ago and answered the master's position of T_ms before that: the
loop master -> slave -> environment -> master closes through the round trip
tau = T_ms + T_sm. Its gain is the slave servo's stiffness seen from the master (the
environment is stiffer and in series, so the servo sets it) over the master's target
system: with the paper's gains about 550 N/m against 86 + 30 N/m (target spring and the
light grip), so the loop oscillates as soon as tau is a fraction of its period
(``benchmarks/delay_study.py``: the 2e4 N/m wall from 100 ms one way).

The slave servo's stiffness is known: against a still slave the task observer (64) with
(61) makes the slave's task force answer a displacement e of its reference like
(K_T + 1) A_2^-1 (e_dot + 2 e + int e) (``redteleop.law.task_space``: s_T = e_dot + e,
s_T_dot = F_hat_T - F_bar_T, and F_hat_T integrates s_T with gain K_T + 1), A_2 =
J_2 M_2^-1 J_2^T the slave's task-space mobility. Its stiffness K_s = 2 (K_T + 1) A_2^-1
(about 550 N/m on the Panda near home) is what :class:`Predictor` uses.

Candidates (the study's rows; the names are the keyword's values)
----------------------------------------------------------------
- ``"none"``: the received f_hat_e as it is (the paper's reflection split at two sites).
- ``"predictor"`` (:class:`Predictor`): a Smith predictor of the reflected force. The
  received force answered the master's position x_m(t - tau); the master site keeps its
  own history, so it advances the force to its current position with the servo stiffness,
  along the contact direction n:
  f = f_hat_e + n [w K_s n.(x_m(t - tau) - x_m(t)) - w c K_s tau n.x_m_dot], the normal
  component never below 0. The first term takes the stale part of the force out of the
  loop (what the master did in the last round trip is answered at once, locally), so the
  delayed path only carries the model's error; the second is the damping c K_s tau, the
  first-order remainder of the delay operator (x(t - tau) = x(t) - tau x_dot(t) + ...).
  Both vanish with tau (the zero-delay split is the paper's law bit for bit) and with the
  master at rest (the static force is the received one: F_H / F_E is the 0 ms ratio). w in
  [0, 1] is a contact weight from the received force low-passed over tau_w (free motion:
  the estimate's chatter, RMS 0.2 N, averages to about 0.01 N; w = 0 below f_on[0]), so
  free motion is the paper's law. What no theorem covers: the loop's stability is
  measured, not proved (the servo model is linear, contact is one-sided). What the
  observers' theorems still say: nothing changes for them; the predicted force enters
  (52') like the received one (a bounded input of the target system, Theorem 2 as in
  ``redteleop.law.feedback``).
- ``"observed-passivity"`` (:class:`ObservedPassivity`): the time-domain passivity
  controller of :class:`TwoSites` (``passivity=True``: Ryu & Preusche's energy exchange,
  joint ports) with its damping given to each site's law as a known torque
  (``RedundantTeleopController.add_torque``): the observer (32) integrates u + tau_pc,
  so F_hat stays an estimate of the external forces (Theorem 1 unchanged: tau_pc is a
  known input like u) instead of taking the damper for an external force and cancelling
  it (what ``passivity=True`` does on the paper's law). The network is passive as in
  ``passivity=True``: each site gives out at most what the other has put in (E_out,i <=
  E_in,j received), up to the one-step lag of the observer (the damping of step k answers
  the energies up to step k - 1). ``contact_only=True`` observes and damps only while
  the site's force estimate reports contact (weight w as above): free motion is then the
  paper's law.
- ``"predictor+passivity"``: both, the passivity controller in contact only: the
  predictor keeps the force transparent, the passivity controller bounds what the
  network can generate while in contact whatever the predictor's model error.

What the study found (``benchmarks/delay_study.py``; its figures, per delay and channel, in
``benchmarks/results/delay_study.json`` and ``benchmarks/results/measurements.md``): the
predictor (the default, :data:`DEFAULT`) is stable at every delay studied and keeps the
stiff wall's force ratio near its undelayed value up to 200 ms, free motion being the
paper's law; it does not settle a rigid MuJoCo box from 100 ms, whose equilibrium contact
force is the size of the estimate's chatter. The observed passivity controller bounds the
channel's energy everywhere and keeps the stiff wall nearly transparent, but in free
motion it damps the law's own work. The candidates the study measured and does not ship
(energy-bounded and wave-variable reflection) are defined there, with why not.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import pinocchio as pin

from ..controllers.protocol import TorqueAdding
from ..errors import RedteleopError
from ..law.coordinates import task_coordinates_into
from ..law.layouts import COORDINATES
from .names import COMPENSATIONS, REGISTRY

#: The names ``TwoSites(delay_compensation=...)`` accepts, besides "auto" and an instance
#: (declared in ``names``: the scenario schema reads them without loading this module).
NAMES = COMPENSATIONS
#: What "auto" picks for a site with reflection (k_f > 0) across a channel that is not
#: ideal, without ``passivity=True``; anything else gets "none".
DEFAULT = "predictor"


def _smooth(s: float) -> float:
    """C1 ramp 0 -> 1 over s in [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


class ContactWeight:
    """w in [0, 1]: 0 while the force f, low-passed over ``tau`` s, is below f_on[0] N, 1
    above f_on[1] N (C1 in between), and the low-passed force's direction."""

    def __init__(self, tau: float = 0.1, f_on: tuple[float, float] = (0.2, 0.5)) -> None:
        if not (np.isfinite(tau) and tau > 0):
            raise RedteleopError(f"ContactWeight: tau must be a positive number of seconds, got {tau!r}")
        lo, hi = (float(x) for x in f_on)
        if not (0.0 <= lo < hi):
            raise RedteleopError(f"ContactWeight: f_on must be two forces 0 <= low < high (N), got {f_on!r}")
        self.tau, self.f_on = float(tau), (lo, hi)
        self.f = np.zeros(0)

    def reset(self, m: int) -> None:
        self.f = np.zeros(m)

    def update(self, f: np.ndarray, dt: float) -> tuple[float, np.ndarray | None]:
        """Advance the low-pass by one step of ``dt`` on the force f (its position rows);
        returns (w, unit direction or None)."""
        self.f += (dt / (self.tau + dt)) * (np.asarray(f, dtype=float)[:self.f.shape[0]] - self.f)
        norm = float(np.linalg.norm(self.f))
        lo, hi = self.f_on
        w = _smooth((norm - lo) / (hi - lo))
        return w, (self.f / norm if norm > 0.0 else None)


class _Kinematics:
    """Position rows of an arm's task coordinates and their rate (the law's x, J of
    ``redteleop.law.coordinates``), and its task-space mobility A = J M^-1 J^T."""

    def __init__(self, tele: Any) -> None:
        self.tele = tele
        self.data = tuple(a.create_data() for a in tele.arms)
        # one buffer of the law's coordinates per arm, made once: building its views per
        # call cost 15 ms a step, too slow for a master site's real-time loop
        self._coords = tuple(COORDINATES.views(COORDINATES.zeros(a.n, 3), a.n, 3) for a in tele.arms)

    def position(self, i: int, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        arm, d, c = self.tele.arms[i], self.data[i], self._coords[i]
        J6 = pin.computeFrameJacobian(arm.model, d, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        pin.updateFramePlacement(arm.model, d, arm.frame_id)
        oMf = d.oMf[arm.frame_id]
        c.p[:], c.R[:], c.J6[:], c.J6_dot[:] = oMf.translation, oMf.rotation, J6, 0.0
        home = self.tele.home_placements[i]
        J, _, _ = task_coordinates_into(c, False, v, home.translation, home.rotation)
        return c.x.copy(), J @ v

    def mobility(self, i: int, q: np.ndarray) -> np.ndarray:
        arm, d = self.tele.arms[i], self.data[i]
        J = pin.computeFrameJacobian(arm.model, d, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        M = pin.crba(arm.model, d, q)
        return np.asarray(J @ np.linalg.solve(M, J.T))


class DelayCompensation:
    """What a compensation does at the two sites (the base: nothing, ``"none"``).

    :meth:`reflect` gives the force the master site reflects from the one received;
    ``passivity`` is None or an :class:`ObservedPassivity` whose damping the two sites
    apply; :meth:`signals` adds keys to the log. ``sites`` is the
    :class:`~redteleop.network.sites.TwoSites` running it."""

    name: str = "none"
    passivity: ObservedPassivity | None = None
    dt: float = 0.0

    def reset(self, sites: Any, q0: np.ndarray, v0: np.ndarray, t0: float) -> None:
        self.dt = float(sites.dt)

    def reflect(self, sites: Any, t: float, q_m: np.ndarray, v_m: np.ndarray, f: np.ndarray, q_s: np.ndarray,
                v_s: np.ndarray, reference_stamp: float) -> np.ndarray:
        """The force the master site reflects at ``t`` (m values, N), from the received
        slave estimate ``f``; (q_m, v_m) the master's fresh joint state, (q_s, v_s) the
        slave's received with ``f``, and ``reference_stamp`` the stamp of the master packet
        the slave site held when it computed ``f``."""
        return f

    def signals(self) -> dict[str, Any]:
        return {}


class Predictor(DelayCompensation):
    """The Smith predictor of the reflected force (module docstring).

    ``stiffness``: K_s in N/m, or None (default) for the slave servo's,
    2 (K_T + 1) n.A_2^-1 n at the received slave configuration; ``damping``: c, the
    damping is c K_s tau (N s/m; 0.5: measured, the study's 0.25 and 1 are within its
    spread); ``contact``: the :class:`ContactWeight`. Position rows only: the rotation
    rows of the pose task are reflected as received."""

    name = "predictor"

    def __init__(self, stiffness: float | None = None, damping: float = 0.5,
                 contact: ContactWeight | None = None) -> None:
        if stiffness is not None and not (np.isfinite(stiffness) and stiffness > 0):
            raise RedteleopError(f"Predictor: stiffness must be a positive number of N/m or None, got {stiffness!r}")
        if not (np.isfinite(damping) and damping >= 0):
            raise RedteleopError(f"Predictor: damping must be a number >= 0, got {damping!r}")
        self.stiffness = None if stiffness is None else float(stiffness)
        self.damping = float(damping)
        self.contact = ContactWeight() if contact is None else contact

    def reset(self, sites: Any, q0: np.ndarray, v0: np.ndarray, t0: float) -> None:
        super().reset(sites, q0, v0, t0)
        self._kin = _Kinematics(sites.tele)
        self._gain: float | None = sites.sites[0].gains.K_T + 1.0 if self.stiffness is None else None
        self.contact.reset(3)
        self._history: deque[tuple[float, np.ndarray]] = deque()   # (stamp, x_m) of the master's own steps
        self._out = {"f_reflected": np.zeros(sites.tele.m), "w_contact": np.float64(0.0),
                     "round_trip": np.float64(0.0)}

    def reflect(self, sites: Any, t: float, q_m: np.ndarray, v_m: np.ndarray, f: np.ndarray, q_s: np.ndarray,
                v_s: np.ndarray, reference_stamp: float) -> np.ndarray:
        x, xdot = self._kin.position(0, q_m, v_m)
        history = self._history
        history.append((t, x))
        # stamps arrive in order: what is older than the reference is never asked again
        while len(history) > 1 and history[1][0] <= reference_stamp + 1e-9 * self.dt:
            history.popleft()
        tau = t - reference_stamp
        w, n = self.contact.update(f, self.dt)
        out = f
        if w > 0.0 and n is not None and tau > 0.0:
            if self._gain is not None:
                K = 2.0 * self._gain * float(n @ np.linalg.solve(self._kin.mobility(1, q_s), n))
            else:
                assert self.stiffness is not None
                K = self.stiffness
            f_n = float(n @ f[:3])
            advance = w * K * float(n @ (history[0][1] - x))
            # the stale force is taken out down to zero, never reversed (contact is one-sided)
            change = max(advance, -max(f_n, 0.0)) - w * self.damping * K * tau * float(n @ xdot)
            out = f.copy()
            out[:3] += change * n
        self._out = {"f_reflected": np.array(out, dtype=float), "w_contact": np.float64(w),
                     "round_trip": np.float64(tau)}
        return out

    def signals(self) -> dict[str, Any]:
        return self._out


class ObservedPassivity:
    """The passivity controller with its damping known to the observers (module
    docstring). ``contact_only``: observe and damp only while the site's force estimate
    reports contact (``contact``: the :class:`ContactWeight` of each site)."""

    def __init__(self, contact_only: bool = False, contact: ContactWeight | None = None) -> None:
        self.contact_only = bool(contact_only)
        self._contact = contact
        self.w = np.ones(2)

    def reset(self, sites: Any) -> None:
        for site in sites.sites:
            if not isinstance(site, TorqueAdding):
                raise RedteleopError(f"TwoSites: the observed passivity controller needs site controllers with "
                                     f"add_torque (the paper's law), got {type(site).__name__}")
        base = self._contact if self._contact is not None else ContactWeight()
        self.weights = (ContactWeight(base.tau, base.f_on), ContactWeight(base.tau, base.f_on))
        for cw in self.weights:
            cw.reset(3)
        self.w = np.ones(2)

    def weight(self, i: int, f: np.ndarray, dt: float) -> float:
        """Site i's weight of this step (1 unless ``contact_only``), from its force estimate."""
        if self.contact_only:
            self.w[i] = self.weights[i].update(f, dt)[0]
        return float(self.w[i])


class Combined(DelayCompensation):
    """A reflection compensation and an :class:`ObservedPassivity` together."""

    def __init__(self, name: str, reflection: DelayCompensation | None, passivity: ObservedPassivity) -> None:
        self.name = name
        self.reflection = reflection
        self.passivity = passivity

    def reset(self, sites: Any, q0: np.ndarray, v0: np.ndarray, t0: float) -> None:
        super().reset(sites, q0, v0, t0)
        if self.reflection is not None:
            self.reflection.reset(sites, q0, v0, t0)

    def reflect(self, sites: Any, t: float, q_m: np.ndarray, v_m: np.ndarray, f: np.ndarray, q_s: np.ndarray,
                v_s: np.ndarray, reference_stamp: float) -> np.ndarray:
        if self.reflection is None:
            return f
        return self.reflection.reflect(sites, t, q_m, v_m, f, q_s, v_s, reference_stamp)

    def signals(self) -> dict[str, Any]:
        return {} if self.reflection is None else self.reflection.signals()


def observed_passivity() -> DelayCompensation:
    """"observed-passivity": the observed passivity controller alone, reflection as received."""
    return Combined("observed-passivity", None, ObservedPassivity())


def predictor_and_passivity() -> DelayCompensation:
    """"predictor+passivity": the predictor, and the passivity controller in contact only."""
    return Combined("predictor+passivity", Predictor(), ObservedPassivity(contact_only=True))


def make(name: str) -> DelayCompensation:
    """The compensation called ``name`` (:data:`NAMES`, registered in
    ``redteleop.network.names.REGISTRY``), with its default parameters."""
    if not isinstance(name, str) or name not in REGISTRY:
        raise RedteleopError(f"TwoSites: delay_compensation must be 'auto', one of {list(REGISTRY.names())} or a "
                             f"DelayCompensation, got {name!r}")
    compensation = REGISTRY.make(name)
    if not isinstance(compensation, DelayCompensation):
        raise RedteleopError(f"the delay compensation {name!r} made {compensation!r}, not a DelayCompensation")
    return compensation
