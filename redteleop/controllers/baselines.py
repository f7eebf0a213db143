"""Peers of the paper's controller, run in the same simulation on the same hidden forces.

- :class:`CartesianImpedance`: what practitioners run today on torque-controlled arms, in
  the style of Franka's ``cartesian_impedance_example_controller`` (franka_ros): the
  master gravity- and Coriolis-compensated and lightly damped, so the operator moves it;
  the slave pulled toward the master's end-effector by a task-space spring-damper
  (position-position coupling, x_s -> x_m in the same home-relative coordinates as the
  paper's e_2 = x_s - x_m (48)); a null-space joint PD toward a posture on both arms,
  projected with the dynamically consistent projector. No force estimate.
- Ablations of the paper's law (:func:`observers_off`, :func:`subtask_off`,
  :func:`no_jphi_term`): one term of the law switched off, everything else as shipped.
- :data:`CONTROLLERS`: ``name -> (Setup -> controller)``, what ``benchmarks/compare.py``
  runs: "paper", "impedance" (unilateral, Franka's posture = the initial configuration),
  "impedance-bilateral" (the coupling force also pushes back on the master),
  "impedance-home" (posture = home, a practitioner's way to get joint-limit recovery),
  "observers-off", "subtask-off", "no-jphi"; :func:`compare`, :func:`format_table` and :func:`plot_comparison` are its engine,
  also used by ``notebooks/06_baselines.ipynb``.

Every controller here gets (t, q, v) and nothing else (:mod:`redteleop.controllers.protocol`).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from typing import Callable, Iterable, Sequence

import numpy as np
import pinocchio as pin

from .paper import Gains, RedundantTeleopController
from ..errors import NonFiniteError, RedteleopError, ShapeError
from ..forces import FreeSpace
from ..sim.contact import contact_metrics, force_at
from ..sim.metrics import joint_margins, error_norms
from ..model import Teleoperator

# ---------------------------------------------------------------------------------------
# The classic baseline
# ---------------------------------------------------------------------------------------


def _effective_mass(arm, rows: slice) -> float:
    """Mean eigenvalue of the task-space inertia (J M^-1 J^T)^-1 at the home pose."""
    data = arm.create_data()
    q = arm.q_home
    pin.computeJointJacobians(arm.model, data, q)
    J = pin.getFrameJacobian(arm.model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[rows]
    M = pin.crba(arm.model, data, q)
    Lam = np.linalg.inv(J @ np.linalg.solve(M, J.T))
    return float(np.trace(Lam) / Lam.shape[0])


@dataclasses.dataclass(frozen=True)
class ImpedanceGains:
    """The resolved gains of a :class:`CartesianImpedance` (SI units)."""

    stiffness: float
    damping: float
    rot_stiffness: float
    rot_damping: float
    null_stiffness: float
    null_damping: float
    master_damping: float
    feedback: float
    projector: str

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class CartesianImpedance:
    """Position-position Cartesian impedance teleoperation with null-space posture control.

    Slave (arm 2), with e = x_m - x_s (home-relative task coordinates) and
    N^T = I - J^T Lambda J M^-1, Lambda = (J M^-1 J^T)^-1 (Khatib's dynamically consistent
    null-space projector; ``projector="kinematic"`` uses Franka's I - J^T (J^T)^+)::

        tau_s = g_s + C_s v_s + J_s^T (K e + D e_dot) + N_s^T (K_n (q_post - q_s) - D_n v_s)

    Master (arm 1)::

        tau_m = g_m + C_m v_m - d_m v_m + N_m^T (K_n (q_post - q_m) - D_n v_m) - k_f J_m^T (K e + D e_dot)

    ``feedback`` k_f = 0 (default) is unilateral coupling: like the paper's law, nothing of
    the slave's contact is reflected to the operator; k_f = 1 is the symmetric bilateral
    position-position scheme.

    Pose task: the orientation part couples the slave's rotation relative to its home to
    the master's (the paper's pose coordinate, log3(R_home^T R)): R_d = R_hs R_hm^T R_m,
    e_R = log3(R_d R_s^T) (world frame), with its own stiffness and damping on the
    angular-rate error R_hs R_hm^T omega_m - omega_s.

    Defaults and where they come from:

    - ``stiffness`` 400 N/m: the top of the range of Franka's example (compliance_param.cfg,
      0-400, default 200); softer lets the slave lag the master further.
    - ``rot_stiffness`` 20 N m/rad: Franka's default (range 0-100).
    - ``damping`` / ``rot_damping`` None: critical for the slave's mean task-space inertia at
      home, 2 sqrt(K m_eff) (m_eff = mean eigenvalue, ~4 kg on the Panda and the xArm7 with
      armature; the eigenvalues span 2.5-7 kg). Franka's example
      uses 2 sqrt(K), critical for a unit mass, which is under-damped (zeta ~ 0.5) here.
    - ``null_stiffness`` 10 N m/rad, ``null_damping`` None = 2 sqrt(K_n) (Franka's rule);
      Franka's default K_n is 0, which leaves the self-motion of a 7-DOF arm undamped.
    - ``posture`` "initial": the configuration at ``reset``, as Franka's example does
      (q_d_nullspace_ = q_initial); None: each arm's home configuration; or an array (2n,).
      A posture far from the start (joint-limit scenario with ``posture=None``: 3.5 rad on
      the wrist) makes K_n (q_post - q) exceed the wrist's effort limit: saturate it if
      you use one.
    - ``master_damping`` 1 N m s/rad per joint: a light viscous feel on the master.

    Franka also rate-limits the torque (1 N m/ms); the simulation has no torque sensor to
    rate-limit against, so it is left out.
    """

    def __init__(self, tele: Teleoperator, dt: float, stiffness: float = 400.0,
                 damping: float | None = None, rot_stiffness: float = 20.0,
                 rot_damping: float | None = None, null_stiffness: float = 10.0,
                 null_damping: float | None = None, master_damping: float = 1.0,
                 feedback: float = 0.0, posture="initial", projector: str = "dynamic"):
        self.tele = tele
        self.dt = float(dt)
        if projector not in ("dynamic", "kinematic"):
            raise RedteleopError(f"projector must be 'dynamic' or 'kinematic', got {projector!r}")
        for name, value in (("stiffness", stiffness), ("rot_stiffness", rot_stiffness),
                            ("null_stiffness", null_stiffness), ("master_damping", master_damping),
                            ("feedback", feedback)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise RedteleopError(f"CartesianImpedance: {name} must be a number >= 0, got {value!r}")
        self.projector = projector
        self.pose = tele.task == "pose"
        slave = tele.slave
        m_eff = _effective_mass(slave, slice(0, 3))
        i_eff = _effective_mass(slave, slice(3, 6))
        self.stiffness = float(stiffness)
        self.damping = 2.0 * math.sqrt(self.stiffness * m_eff) if damping is None else float(damping)
        self.rot_stiffness = float(rot_stiffness)
        self.rot_damping = 2.0 * math.sqrt(self.rot_stiffness * i_eff) if rot_damping is None else float(rot_damping)
        self.null_stiffness = float(null_stiffness)
        self.null_damping = 2.0 * math.sqrt(self.null_stiffness) if null_damping is None else float(null_damping)
        self.master_damping = float(master_damping)
        self.feedback = float(feedback)
        if isinstance(posture, str) and posture != "initial":
            raise RedteleopError(f"posture: None, 'initial' or an array of {tele.nv}, got {posture!r}")
        if posture is None:
            self._posture_spec = tele.q_home.copy()
        elif isinstance(posture, str):
            self._posture_spec = "initial"
        else:
            arr = np.asarray(posture, dtype=float)
            if arr.shape != (tele.nv,):
                raise ShapeError(f"posture: expected shape ({tele.nv},), got {arr.shape}")
            self._posture_spec = arr.copy()
        self.posture = None if isinstance(self._posture_spec, str) else self._posture_spec
        self._data = tuple(a.create_data() for a in tele.arms)
        self._home = tuple((np.array(h.translation), np.array(h.rotation)) for h in tele.home_placements)
        self._rows = slice(0, 6) if self.pose else slice(0, 3)
        self.last: dict = {}
        self._ready = False

    @property
    def gains(self) -> "ImpedanceGains":
        """The gains in use, defaults resolved (``simulate`` records them in ``log.meta``)."""
        return ImpedanceGains(**{f.name: getattr(self, f.name) for f in dataclasses.fields(ImpedanceGains)})

    def reset(self, q0, v0=None, t0: float = 0.0) -> None:
        if v0 is None:
            v0 = np.zeros(self.tele.nv)
        q0, _ = self.tele.check_state(q0, v0, "reset: ")
        if isinstance(self._posture_spec, str):
            self.posture = q0.copy()
        self._ready = True

    def _arm(self, i: int, q: np.ndarray, v: np.ndarray):
        """M^-1, C v + g, J (task rows), task velocity, position, rotation of arm i."""
        arm = self.tele.arms[i]
        model, data = arm.model, self._data[i]
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, arm.frame_id)
        oMf = data.oMf[arm.frame_id]
        p, R = oMf.translation.copy(), oMf.rotation.copy()
        J = pin.getFrameJacobian(model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[self._rows].copy()
        Minv = pin.computeMinverse(model, data, q).copy()
        nle = pin.nonLinearEffects(model, data, q, v)   # C(q, v) v + g(q), as Franka's coriolis + gravity
        return Minv, nle, J, J @ v, p, R

    def _null(self, Minv: np.ndarray, J: np.ndarray, tau0: np.ndarray) -> np.ndarray:
        """N^T tau0 = tau0 - J^T Lambda J M^-1 tau0: the part of tau0 that causes no
        task-space acceleration (J M^-1 N^T = 0)."""
        if self.projector == "dynamic":
            JMinv = J @ Minv
            return tau0 - J.T @ np.linalg.solve(JMinv @ J.T, JMinv @ tau0)
        return tau0 - J.T @ np.linalg.solve(J @ J.T, J @ tau0)

    def step(self, t: float, q, v) -> np.ndarray:
        if not self._ready:
            raise RedteleopError("call reset(q0, v0, t0) before step()")
        tele = self.tele
        if not (isinstance(q, np.ndarray) and q.dtype == np.float64 and q.shape == (tele.nv,)
                and isinstance(v, np.ndarray) and v.dtype == np.float64 and v.shape == (tele.nv,)
                and np.isfinite(q).all() and np.isfinite(v).all()):
            q, v = tele.check_state(q, v, "step: ")   # raises, naming the problem
        s1, s2 = tele.slices
        Mim, nm, Jm, xdm, pm, Rm = self._arm(0, q[s1], v[s1])
        Mis, ns, Js, xds, ps, Rs = self._arm(1, q[s2], v[s2])
        (phm, Rhm), (phs, Rhs) = self._home
        xm, xs = pm - phm, ps - phs
        f = self.stiffness * (xm - xs) + self.damping * (xdm[:3] - xds[:3])
        f_m = f
        if self.pose:
            # the slave's rotation relative to its home follows the master's relative to its
            # own (the paper's pose coordinate log3(R_home^T R)): R_d = R_hs R_hm^T R_m
            A = Rhs @ Rhm.T
            e_R = pin.log3(A @ Rm @ Rs.T)
            w = self.rot_stiffness * e_R + self.rot_damping * (A @ xdm[3:] - xds[3:])
            f = np.concatenate([f, w])
            f_m = np.concatenate([f_m, A.T @ w])
            xm = np.concatenate([xm, pin.log3(Rhm.T @ Rm)])
            xs = np.concatenate([xs, pin.log3(Rhs.T @ Rs)])
        post = self.posture
        tau_s = ns + Js.T @ f + self._null(Mis, Js, self.null_stiffness * (post[s2] - q[s2]) - self.null_damping * v[s2])
        tau_m = (nm - self.master_damping * v[s1] - self.feedback * (Jm.T @ f_m)
                 + self._null(Mim, Jm, self.null_stiffness * (post[s1] - q[s1]) - self.null_damping * v[s1]))
        tau = np.concatenate([tau_m, tau_s])
        if not np.isfinite(tau).all():
            raise NonFiniteError(f"t = {t:.4f} s: the impedance law produced a non-finite torque "
                                 "(singular task Jacobian?)")
        self.last = {"f_c": f, "x": np.concatenate([xm, xs])}
        return tau

    def signals(self) -> dict:
        """``f_c``: the coupling force (and torque, pose task) on the slave, world frame;
        ``x``: the task coordinates (the paper's convention, so the plant need not
        recompute them)."""
        return self.last


# ---------------------------------------------------------------------------------------
# Ablations of the paper's law
# ---------------------------------------------------------------------------------------


def _with(gains: Gains | None, **changes) -> Gains:
    return dataclasses.replace(copy.deepcopy(gains) if gains is not None else Gains(), **changes)


def paper_controller(tele: Teleoperator, dt: float, **kw) -> RedundantTeleopController:
    """The paper's law as shipped (``kw``: gains, subtask, assist, backend)."""
    return RedundantTeleopController(tele, dt, **kw)


def observers_off(tele: Teleoperator, dt: float, gains: Gains | None = None, **kw) -> RedundantTeleopController:
    """The RISE observers (37), (64) switched off: their (K + 1) and (beta + beta) gains
    are multiplied by 0, so F_hat = F_T_hat = 0 and the law runs without force estimates."""
    return RedundantTeleopController(tele, dt, _with(gains, observers=False), **kw)


def subtask_off(tele: Teleoperator, dt: float, gains: Gains | None = None, **kw) -> RedundantTeleopController:
    """No sub-task: K_g = 0 in (83), so g = 0 and the null space is only damped (75)."""
    return RedundantTeleopController(tele, dt, _with(gains, K_g=0.0), **kw)


def no_jphi_term(tele: Teleoperator, dt: float, gains: Gains | None = None, **kw) -> RedundantTeleopController:
    """(75) without its -J_phi (g - theta_f) term."""
    return RedundantTeleopController(tele, dt, _with(gains, jphi_term=False), **kw)


def _paper_kwargs(setup, **changes) -> dict:
    """The scenario's own configuration of the paper's law (gains, sub-task, assist, force
    feedback, motion scale, limits), with ``changes``."""
    c = setup.controller
    kw = {"gains": copy.deepcopy(c.gains), "subtask": c.subtasks, "assist": c.assist, "backend": c.backend,
          "reflection": c.reflection, "motion_scale": c.motion_scale, "limits": c.limits,
          "clutch_ramp": c.clutch_ramp}
    kw.update(changes)
    return kw


#: name -> (Setup -> controller): every controller compared, on the scenario's own setup.
CONTROLLERS: dict[str, Callable] = {
    "paper": lambda s: paper_controller(s.tele, s.dt, **_paper_kwargs(s)),
    "paper-kf0": lambda s: paper_controller(s.tele, s.dt, **_paper_kwargs(s, reflection=0.0)),
    "paper-kf1": lambda s: paper_controller(s.tele, s.dt, **_paper_kwargs(s, reflection=1.0)),
    "paper-kf0.5": lambda s: paper_controller(s.tele, s.dt, **_paper_kwargs(s, reflection=0.5)),
    "paper-kf0-nolimit": lambda s: paper_controller(s.tele, s.dt, **_paper_kwargs(s, reflection=0.0, limits=None)),
    "impedance": lambda s: CartesianImpedance(s.tele, s.dt),
    "impedance-bilateral": lambda s: CartesianImpedance(s.tele, s.dt, feedback=1.0),
    "impedance-home": lambda s: CartesianImpedance(s.tele, s.dt, posture=None),
    "observers-off": lambda s: observers_off(s.tele, s.dt, **_paper_kwargs(s)),
    "subtask-off": lambda s: subtask_off(s.tele, s.dt, **_paper_kwargs(s)),
    "no-jphi": lambda s: no_jphi_term(s.tele, s.dt, **_paper_kwargs(s)),
}

# ---------------------------------------------------------------------------------------
# The comparison
# ---------------------------------------------------------------------------------------

#: Robot pairs (master, slave) of the comparison.
PAIRS: tuple[tuple[str, str], ...] = (("panda", "panda"), ("panda", "xarm7"))
#: Fraction of the run used for the late RMS figures (as redteleop.sim.metrics.summary).
LATE = 0.25


def _rms(a: np.ndarray) -> float:
    a = np.asarray(a)
    return float(np.sqrt(np.mean(np.square(a)))) if a.size and np.all(np.isfinite(a)) else float("nan")


def _endpoint_forces(tele: Teleoperator, i: int, q: np.ndarray, F: np.ndarray, stride: int = 1) -> np.ndarray:
    """|f| of the end-effector force behind the joint force F_i = J_i^T f (least squares;
    exact for the shipped point-force models, which act at the end-effector frame)."""
    arm, s = tele.arms[i], tele.slices[i]
    data = arm.create_data()
    out = []
    for k in range(0, len(q), stride):
        pin.computeJointJacobians(arm.model, data, q[k, s])
        J = pin.getFrameJacobian(arm.model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        f, *_ = np.linalg.lstsq(J.T, F[k, s], rcond=None)
        out.append(np.linalg.norm(f))
    return np.asarray(out)


def run_metrics(log, tele: Teleoperator, operator=None, environment=None) -> dict:
    """The comparison's figures of merit of one (possibly partial) log."""
    m = tele.m
    K = log.steps
    k0 = min(int((1.0 - LATE) * K), K - 1)
    e1, e2 = error_norms(log, m)
    q, v, tau = log["q"], log["v"], log["tau"]
    n1 = tele.n[0]
    stride = max(K // 2000, 1)   # the force magnitudes are smooth: 2000 samples are plenty
    out = {
        "e1_late_rms": _rms(e1[k0:]), "e2_late_rms": _rms(e2[k0:]),
        "e1_initial": float(e1[0]), "e2_initial": float(e2[0]), "e2_max": float(np.max(e2)),
        "tau_over_limit_max": float(np.max(np.abs(tau) / tele.effort_limit)),
        "v_over_limit_max": float(np.max(np.abs(v) / tele.velocity_limit)),
        "joint_margin_min": float(np.min(joint_margins(q, tele))),
        "joint_margin_final": float(np.min(joint_margins(q[-1:], tele))),
        "wrist_speed_master": float(np.max(np.abs(v[:, n1 - 1]))),
        "wrist_speed_slave": float(np.max(np.abs(v[:, tele.nv - 1]))),
        "wrist_speed_max": float(max(np.max(np.abs(v[:, n1 - 1])), np.max(np.abs(v[:, tele.nv - 1])))),
        "operator_force_rms": float("nan"), "contact_force_max": float("nan"), "e_N_dot_late_rms": float("nan"),
    }
    if "e_N_dot" in log:
        out["e_N_dot_late_rms"] = _rms(np.linalg.norm(log["e_N_dot"][k0:], axis=1))
    if operator is not None and not isinstance(operator, FreeSpace):
        out["operator_force_rms"] = _rms(_endpoint_forces(tele, 0, q, log["F"], stride))
    if environment is not None and not isinstance(environment, FreeSpace):
        out["contact_force_max"] = float(np.max(_endpoint_forces(tele, 1, q, log["F"], stride)))
    contact = contact_metrics(log, tele, LATE)
    if contact:
        out.update(contact)
        t_end = log["t"][-1] + (log["t"][-1] - log["t"][-2])  # the time the last step reaches
        times = [t for t in (8.0, 20.0) if t <= t_end + 1e-9]
        for t, f in zip(times, force_at(log, tele, times)):
            out[f"contact_force_{t:g}s"] = float(f)
    if "contact_force" in log:  # a MuJoCo plant's contact at the slave's tool (F also holds it)
        out["contact_force_max"] = float(np.max(np.linalg.norm(log["contact_force"], axis=1)))
    return out


def _warm_up(setup) -> None:
    """Compile the paper's law once (numba) so no run's wall time includes it."""
    ctrl = paper_controller(setup.tele, setup.dt, **_paper_kwargs(setup))
    ctrl.reset(setup.q0)
    ctrl.step(0.0, setup.q0, np.zeros(setup.tele.nv))


def measure(setup, name: str, controller) -> dict:
    """Run ``controller`` on ``setup`` (its tele, forces, q0, dt, duration, limits) and
    return one row of the table; a RedteleopError (divergence, singularity) is recorded
    as a failure with its message and the metrics of the run up to it."""
    from ..sim.simulation import simulate

    reset = controller.reset
    xi0 = setup.scenario.get("initial", {}).get("xi_d0")
    if xi0 is not None and isinstance(controller, RedundantTeleopController):
        controller.reset = lambda q0, v0=None, t0=0.0: reset(q0, v0, t0, xi_d0=xi0)
    row = {"scenario": setup.scenario.get("name", "?"), "master": setup.tele.master.name,
           "slave": setup.tele.slave.name, "controller": name, "duration": setup.duration,
           "dt": setup.dt, "status": "ok", "error": "", "failed_at": None}
    gains = getattr(controller, "gains", None)
    if hasattr(gains, "to_dict"):
        row["gains"] = gains.to_dict()
    start = time.perf_counter()
    try:
        log = simulate(setup.tele, controller, setup.q0, None, setup.duration, setup.dt, **setup.plant_args(),
                       progress=False, velocity_factor=setup.velocity_factor, torque_factor=setup.torque_factor)
    except RedteleopError as err:
        log = getattr(err, "log", None)
        row.update(status="failed", error=str(err),
                   failed_at=float(getattr(err, "time", float("nan"))))
    row["wall_time"] = time.perf_counter() - start
    if log is not None and log.steps >= 2:
        row["steps"] = log.steps
        row["us_per_step"] = 1e6 * row["wall_time"] / log.steps
        row.update(run_metrics(log, setup.tele, setup.operator, setup.environment))
    return row


def compare(scenarios: Iterable[str] | None = None, pairs: Sequence[tuple[str, str]] = PAIRS,
            controllers: dict[str, Callable] | Iterable[str] | None = None,
            duration: float | None = None, progress: Callable[[dict], None] | None = None) -> list[dict]:
    """Every controller on every scenario and robot pair, on the same hidden forces.

    ``controllers``: names of :data:`CONTROLLERS`, or a dict ``name -> (Setup -> controller)``
    (a user's own controllers join the table this way). ``duration`` shortens every run.
    ``progress(row)`` is called after each run.
    """
    from ..sim import scenario as scn

    if controllers is None:
        controllers = dict(CONTROLLERS)
    elif not isinstance(controllers, dict):
        names = list(controllers)
        unknown = [c for c in names if c not in CONTROLLERS]
        if unknown:
            raise RedteleopError(f"unknown controller(s) {unknown}; known: {sorted(CONTROLLERS)}")
        controllers = {c: CONTROLLERS[c] for c in names}
    rows = []
    warmed = False
    for name in (scn.available_scenarios() if scenarios is None else scenarios):
        sc = scn.load_scenario(name)
        for master, slave in pairs:
            setup = scn.build(sc, master=master, slave=slave, duration=duration)
            if not warmed:
                _warm_up(setup)
                warmed = True
            for cname, factory in controllers.items():
                row = measure(setup, cname, factory(setup))
                rows.append(row)
                if progress is not None:
                    progress(row)
    return rows


# Table columns: (header, key, scale, format)
COLUMNS = (
    ("e1 late (mm)", "e1_late_rms", 1e3, "{:.3g}"),
    ("e2 late (mm)", "e2_late_rms", 1e3, "{:.3g}"),
    ("e2 max (mm)", "e2_max", 1e3, "{:.3g}"),
    ("e_N' late", "e_N_dot_late_rms", 1.0, "{:.2g}"),
    ("|tau|/lim", "tau_over_limit_max", 1.0, "{:.2f}"),
    ("|v|/lim", "v_over_limit_max", 1.0, "{:.2f}"),
    ("margin min", "joint_margin_min", 1.0, "{:.3f}"),
    ("margin end", "joint_margin_final", 1.0, "{:.3f}"),
    ("wrist m (rad/s)", "wrist_speed_master", 1.0, "{:.2f}"),
    ("wrist s (rad/s)", "wrist_speed_slave", 1.0, "{:.2f}"),
    ("F_H rms (N)", "operator_force_rms", 1.0, "{:.2f}"),
    ("F_E max (N)", "contact_force_max", 1.0, "{:.2f}"),
    ("F_E 8s (N)", "contact_force_8s", 1.0, "{:.2f}"),
    ("F_E 20s (N)", "contact_force_20s", 1.0, "{:.2f}"),
    ("|fE|/|fH|", "force_ratio_late", 1.0, "{:.3f}"),
    ("e2 contact (mm)", "e2_contact_late", 1e3, "{:.3g}"),
    ("us/step", "us_per_step", 1.0, "{:.0f}"),
)


def _cell(row: dict, key: str, scale: float, fmt: str) -> str:
    value = row.get(key)
    if value is None or not np.isfinite(value):
        return "n/a"
    return fmt.format(value * scale)


def format_table(rows: Sequence[dict], markdown: bool = False) -> str:
    """The rows as a plain-text (or Markdown) table; a failed run shows its metrics up to
    the failure and a note below the table."""
    head = ["scenario", "pair", "controller"] + [c[0] for c in COLUMNS] + ["status"]
    body = []
    notes = []
    for r in rows:
        status = r["status"]
        if status != "ok":
            notes.append(f"[{len(notes) + 1}] {r['scenario']} {r['master']}/{r['slave']} {r['controller']}: {r['error']}")
            at = r.get("failed_at")
            at = f" t={at:.2f}s" if isinstance(at, (int, float)) and np.isfinite(at) else ""
            status = f"FAILED{at} [{len(notes)}]"
        body.append([r["scenario"], f"{r['master']}/{r['slave']}", r["controller"]]
                    + [_cell(r, k, s, f) for _, k, s, f in COLUMNS] + [status])
    if markdown:
        head = [h.replace("|", "\\|") for h in head]
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
        lines += ["| " + " | ".join(b) + " |" for b in body]
    else:
        width = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
        fmt = "  ".join(f"{{:{'<' if i < 3 else '>'}{w}s}}" for i, w in enumerate(width))
        lines = [fmt.format(*head), "  ".join("-" * w for w in width)]
        lines += [fmt.format(*b) for b in body]
    if notes:
        lines += [""] + notes
    return "\n".join(lines)


#: The panels of :func:`plot_comparison`: (title, key, scale, log axis, key drawn as dots).
PANELS = (
    ("late RMS ||e2|| coordination (mm)", "e2_late_rms", 1e3, True, None),
    ("late RMS ||e1|| tracking (mm)", "e1_late_rms", 1e3, True, None),
    ("peak |tau| / effort limit", "tau_over_limit_max", 1.0, False, None),
    ("joint-limit margin, fraction of range (bars: smallest over the run, dots: at the end)",
     "joint_margin_min", 1.0, False, "joint_margin_final"),
    ("peak wrist speed, either arm (rad/s)", "wrist_speed_max", 1.0, False, None),
    ("RMS operator force (N)", "operator_force_rms", 1.0, False, None),
)


def plot_comparison(rows: Sequence[dict], path=None):
    """Grouped bar charts (one group per scenario and pair, one bar per controller); a
    failed run is hatched and marked x. Returns the figure; saved to ``path`` if given."""
    import matplotlib

    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    groups = list(dict.fromkeys((r["scenario"], f"{r['master']}/{r['slave']}") for r in rows))
    names = list(dict.fromkeys(r["controller"] for r in rows))
    by = {(r["scenario"], f"{r['master']}/{r['slave']}", r["controller"]): r for r in rows}
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(max(8.0, 1.3 * len(groups) + 3), 2.6 * len(PANELS)),
                             sharex=True, constrained_layout=True)
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(groups))
    def values(name: str, key: str, scale: float) -> list[float]:
        out = []
        for g in groups:
            r = by.get((*g, name))
            val = r.get(key) if r is not None else None
            out.append(val * scale if val is not None and np.isfinite(val) else np.nan)
        return out

    for ax, (title, key, scale, logy, dots) in zip(np.atleast_1d(axes), PANELS):
        for j, name in enumerate(names):
            vals = values(name, key, scale)
            failed = [by.get((*g, name), {}).get("status", "ok") != "ok" for g in groups]
            pos = x - 0.4 + width * (j + 0.5)
            bars = ax.bar(pos, vals, width, label=name, color=colors[j % len(colors)])
            if dots is not None:
                ax.plot(pos, values(name, dots, scale), "k.", markersize=4)
            for bar, bad, val in zip(bars, failed, vals):
                if not np.isfinite(val):
                    ax.annotate("n/a", (bar.get_x() + bar.get_width() / 2, 0.0), xycoords=("data", "axes fraction"),
                                ha="center", va="bottom", fontsize=6, rotation=90)
                if bad:
                    bar.set_hatch("//")
                    bar.set_alpha(0.5)
                    ax.plot(bar.get_x() + bar.get_width() / 2, val if np.isfinite(val) else 0.0, "kx")
        if logy:
            ax.set_yscale("log")
        ax.set_title(title, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    last = np.atleast_1d(axes)[-1]
    last.set_xticks(x, [f"{s}\n{p}" for s, p in groups], fontsize=8)
    np.atleast_1d(axes)[0].legend(ncol=min(len(names), 6), fontsize=8, loc="lower left",
                                  bbox_to_anchor=(0.0, 1.15))
    fig.suptitle("Same scenarios, same hidden forces (hatched x: the run failed; bars show it up to the failure)",
                 fontsize=10)
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
