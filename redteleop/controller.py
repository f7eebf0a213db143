"""The paper's controller: ``RedundantTeleopController`` and its ``Gains``.

The controller sees only (t, q, v) and its own state; it has no way to reach the user or
environment forces (those live in ``redteleop.integrator.Plant``). ``step`` computes the
torque (30) from them and advances the state (every integral of the paper) by dt.

Tuning notes:
- e_T converges at the fixed rate 1/s set by (44), (45), whatever the gains (pitfall 5):
  the gains set how fast the observers converge, not the tracking rate.
- Explicit integration of the observer integrals needs (K + 1) dt < 2 (pitfall 4);
  :func:`check_gains` refuses gains and dt that violate it, and the same for K_N and the
  target system (B_T, C_T).
- The sgn terms chatter in discrete time (pitfall 3). ``sign_epsilon = 0`` is the paper's
  exact sgn; ``sign_epsilon > 0`` replaces it with tanh(e / eps).
- The sub-task enters through a C2 ramp of length ``subtask_ramp`` (pitfall 2).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Sequence

import numpy as np
import pinocchio as pin

from ._checks import as_array
from ._jit import HAVE_NUMBA, compile_law, numba_disabled
from .assist import VelocityField
from .errors import GainError, NonFiniteError, RedteleopError, ShapeError, SingularityError
from .law import N_SCALAR_GAINS, control_step, state_size
from .model import Teleoperator
from .coordinates import ROTATION_ANGLE_LIMIT
from .subtask import JointLimits, SubTask


@dataclass
class Gains:
    """Gains of (37), (52), (64), (75), (77), (83). Defaults work on two Pandas at
    dt = 1e-3 (and smaller)."""

    Ks: float = 50.0        # (37) proportional-integral gain
    beta1: float = 2.0      # (37) sgn gain, Theorem 1 wants beta1 > bound on |F_dot| + |F_ddot|
    beta2: float = 0.5      # (37)
    K_T: float = 50.0       # (64)
    beta3: float = 2.0      # (64), Theorem 2 wants beta3 > bound on the task-force rates
    beta4: float = 0.5      # (64)
    B_T: float | Sequence[float] = 8.0    # (52) target damping, 1/s (scalar or 2m diagonal)
    C_T: float | Sequence[float] = 16.0   # (52) target stiffness, 1/s^2
    K_N: float = 10.0       # (75) null-space gain, 1/s
    K_g: float = 1.0        # (83) sub-task gain; 0 switches the sub-task off
    k: tuple[float, float] = (1.0, 1.0)   # (77) k_1, k_2
    sign_epsilon: float = 0.0     # 0: exact sgn (the paper); > 0: tanh(e / eps)
    subtask_ramp: float = 1.0     # s, C2 ramp-in of g (pitfall 2); 0 = none
    observers: bool = True        # False: ablation with F_hat = F_T_hat = 0
    jphi_term: bool = True        # False: ablation without -J_phi (g - theta_f) in (75)

    def to_dict(self) -> dict:
        d = asdict(self)
        for key in ("B_T", "C_T", "k"):
            d[key] = np.asarray(d[key], dtype=float).tolist()
        return d

    @classmethod
    def from_dict(cls, data: dict) -> "Gains":
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise GainError(f"unknown gain(s) {unknown}; known: {sorted(names)}")
        kwargs = dict(data)
        if "k" in kwargs:
            kwargs["k"] = tuple(kwargs["k"])
        return cls(**kwargs)

    def diagonal(self, key: str, m: int) -> np.ndarray:
        value = np.asarray(getattr(self, key), dtype=float)
        if value.ndim == 0:
            return np.full(2 * m, float(value))
        if value.shape != (2 * m,):
            raise GainError(f"{key}: expected a scalar or {2 * m} diagonal entries, got shape {value.shape}")
        return value.copy()

    def vector(self, m: int, gamma: float) -> np.ndarray:
        """The flat gains vector of ``redteleop.law.control_step``."""
        on = 1.0 if self.observers else 0.0
        k = np.asarray(self.k, dtype=float)
        if k.shape != (2,):
            raise GainError(f"k: expected (k_1, k_2), got {self.k!r}")
        scalars = [on * (self.Ks + 1.0), on * (self.beta1 + self.beta2),
                   on * (self.K_T + 1.0), on * (self.beta3 + self.beta4),
                   self.K_N, self.K_g, k[0], k[1], self.sign_epsilon, float(gamma),
                   self.subtask_ramp, 1.0 if self.jphi_term else 0.0]
        assert len(scalars) == N_SCALAR_GAINS
        return np.concatenate([scalars, self.diagonal("B_T", m), self.diagonal("C_T", m)])


def check_gains(gains: Gains, dt: float, m: int) -> None:
    """Refuse gains that are not positive, and gains that explicit Euler at dt cannot hold."""
    try:
        dt = float(dt)
    except (TypeError, ValueError) as err:
        raise GainError(f"dt must be a positive number of seconds, got {dt!r}") from err
    if not np.isfinite(dt) or dt <= 0.0:
        raise GainError(f"dt must be a positive number of seconds, got {dt!r}")
    for name in ("Ks", "beta1", "beta2", "K_T", "beta3", "beta4", "K_N"):
        value = getattr(gains, name)
        if not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
            raise GainError(f"gain {name} must be a positive number, got {value!r}")
    for name in ("K_g", "sign_epsilon", "subtask_ramp"):
        value = getattr(gains, name)
        if not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
            raise GainError(f"gain {name} must be a number >= 0, got {value!r}")
    for name in ("B_T", "C_T"):
        diag = gains.diagonal(name, m)
        if not np.all(np.isfinite(diag)) or np.any(diag <= 0):
            raise GainError(f"gain {name} must be positive (diagonal of a positive definite matrix), got {diag.tolist()}")
    k = np.asarray(gains.k, dtype=float)
    if k.shape != (2,) or np.any(~np.isfinite(k)) or np.any(k <= 0):
        raise GainError(f"gain k must be two positive numbers (k_1, k_2), got {gains.k!r}")
    # Discrete-time stability of the explicitly integrated parts (pitfall 4).
    for name, rate in (("Ks", gains.Ks + 1.0), ("K_T", gains.K_T + 1.0), ("K_N", gains.K_N)):
        if rate * dt >= 2.0:
            raise GainError(f"explicit integration is unstable: ({name}{' + 1' if name != 'K_N' else ''}) * dt = "
                            f"{rate * dt:.3g} >= 2 (dt = {dt:g}); lower {name} below {2.0 / dt - (1.0 if name != 'K_N' else 0.0):.4g} or dt")
    B = gains.diagonal("B_T", m)
    C = gains.diagonal("C_T", m)
    for b, c in zip(B, C):
        lam = np.roots([1.0, b, c])
        worst = float(np.max(np.abs(1.0 + dt * lam)))
        if worst >= 1.0:
            raise GainError(f"explicit integration of the target system is unstable at dt = {dt:g} "
                            f"with B_T = {b:g}, C_T = {c:g} (|1 + dt lambda| = {worst:.4f} >= 1)")


class ControllerState:
    """The controller's integrals, named views into one flat vector (``.vector``)."""

    def __init__(self, n1: int, n2: int, m: int):
        self.sizes = (n1, n2, m)
        self.vector = np.zeros(state_size(n1, n2, m))
        N, K = n1 + n2, 2 * m
        o = 0
        self._slices = {}
        for name, size in (("theta_f_hat", N), ("int_theta_f_tilde", N), ("int_sgn_theta_f_tilde", N),
                           ("theta_f_tilde0", N), ("xi_d", K), ("eta_d", K), ("Phi", m),
                           ("int_s_T", K), ("int_sgn_s_T", K), ("s_T0", K), ("t0", 1)):
            self._slices[name] = slice(o, o + size)
            o += size

    def __getattr__(self, name):
        slices = self.__dict__.get("_slices", {})
        if name in slices:
            return self.vector[slices[name]]
        raise AttributeError(name)

    def names(self) -> list[str]:
        return list(self._slices)

    def copy(self) -> "ControllerState":
        new = ControllerState(*self.sizes)
        new.vector[:] = self.vector
        return new


SIGNALS = ("F_hat", "F_T_hat", "e_T", "s_T", "e_N_dot", "g", "y_a", "sigma_min", "x", "xi_d")


class RedundantTeleopController:
    """The controller of the paper on a :class:`~redteleop.model.Teleoperator`.

    ``subtask``: None (joint-limit avoidance on both arms), a pair of
    :class:`~redteleop.subtask.SubTask` (master, slave), or a callable ``arm -> SubTask``.
    ``assist``: None (gamma = 0) or a velocity field (gamma = 1), e.g.
    :class:`~redteleop.assist.CircleField`.
    ``backend``: "auto" (numba when installed), "numba" or "numpy": the same law either way.
    """

    def __init__(self, tele: Teleoperator, dt: float, gains: Gains | None = None,
                 subtask=None, assist: VelocityField | None = None, backend: str = "auto"):
        self.tele = tele
        self.dt = float(dt) if isinstance(dt, (int, float)) else dt
        self.gains = Gains() if gains is None else gains
        if not isinstance(self.gains, Gains):
            raise GainError(f"gains must be a redteleop.Gains, got {type(self.gains).__name__}")
        check_gains(self.gains, self.dt, tele.m)
        self.dt = float(self.dt)
        if subtask is None:
            subtask = JointLimits
        if callable(subtask) and not isinstance(subtask, (tuple, list)):
            subtask = tuple(subtask(arm) for arm in tele.arms)
        if len(subtask) != 2:
            raise RedteleopError("subtask: expected one sub-task per arm (master, slave)")
        for st, arm in zip(subtask, tele.arms):
            if not hasattr(st, "evaluate"):
                raise RedteleopError(f"subtask for {arm.name}: {st!r} has no evaluate(q, v)")
        self.subtasks = tuple(subtask)
        if assist is not None and not callable(assist):
            raise RedteleopError("assist must be a velocity field: a callable xi_1 -> (phi, dphi)")
        self.assist = assist
        self.gamma = 0.0 if assist is None else 1.0
        self._gains_vec = self.gains.vector(tele.m, self.gamma)
        if backend not in ("auto", "numba", "numpy"):
            raise RedteleopError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        if backend == "numba" and not HAVE_NUMBA:
            raise RedteleopError("backend='numba' needs numba (pip install 'redteleop[fast]')")
        use_numba = HAVE_NUMBA and backend != "numpy" and not (backend == "auto" and numba_disabled())
        self.backend = "numba" if use_numba else "numpy"
        self._law = _compiled_law() if use_numba else control_step
        self._data = tuple(a.create_data() for a in tele.arms)
        self._frames = tuple((a.model.frames[a.frame_id].parentJoint, a.model.frames[a.frame_id].placement)
                             for a in tele.arms)
        self._home = tuple((np.array(h.translation), np.array(h.rotation)) for h in tele.home_placements)
        self._zero_phi = (np.zeros(tele.m), np.zeros((tele.m, tele.m)))
        self.state = ControllerState(tele.n[0], tele.n[1], tele.m)
        self.last: dict = {}
        self._ready = False

    # ------------------------------------------------------------------------------
    def reset(self, q0, v0=None, t0: float = 0.0, xi_d0=None) -> None:
        """Initial conditions: theta_f_hat(t0) = theta_f(t0) (so theta_f_tilde(t0) = 0),
        xi_d(t0) = xi_d0 (default 0, the target system's rest point: the home poses),
        eta_d = 0, every integral 0, and s_T(t0) so that F_T_hat(t0) = 0 (64)."""
        tele = self.tele
        if v0 is None:
            v0 = np.zeros(tele.nv)
        q0, v0 = tele.check_state(q0, v0, "reset: ")
        outside = np.flatnonzero((q0 < tele.lower) | (q0 > tele.upper))
        if outside.size:
            j = int(outside[0])
            raise RedteleopError(f"reset: q0[{j}] = {q0[j]:.4f} is outside the joint limits "
                                 f"[{tele.lower[j]:.4f}, {tele.upper[j]:.4f}]")
        snap = tele.compute(q0, v0)
        st = self.state
        st.vector[:] = 0.0
        st.theta_f_hat[:] = snap.theta_f
        st.xi_d[:] = 0.0 if xi_d0 is None else as_array(xi_d0, (2 * tele.m,), "xi_d0")
        m = tele.m
        xi_dot = st.eta_d.copy()
        if self.assist is not None:
            st.xi_d  # noqa: B018 - documented: phi enters xi_dot through (51)
            phi, _ = self.assist(st.xi_d[:m])
            xi_dot[:m] += phi
        e = np.concatenate([st.xi_d[:m] - snap.x[:m], snap.x[m:] - snap.x[:m]])
        e_dot = np.concatenate([xi_dot[:m] - snap.xdot[:m], snap.xdot[m:] - snap.xdot[:m]])
        st.s_T0[:] = e_dot + e
        st.t0[0] = float(t0)
        self._ready = True

    def _inputs(self, i: int, q: np.ndarray, v: np.ndarray):
        """Pinocchio's quantities and the sub-task values for arm i (the law's inputs)."""
        arm = self.tele.arms[i]
        model, data = arm.model, self._data[i]
        C = pin.computeCoriolisMatrix(model, data, q, v)
        M = pin.crba(model, data, q)
        g = pin.computeGeneralizedGravity(model, data, q)
        J6 = pin.getFrameJacobian(model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        J6d = pin.getFrameJacobianTimeVariation(model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        joint, placement = self._frames[i]
        oMf = data.oMi[joint] * placement
        rho, grad, hess_v = self.subtasks[i].evaluate(q, v)
        ph, Rh = self._home[i]
        return (v, M, C, g, J6, J6d, oMf.translation, oMf.rotation, ph, Rh, float(rho), grad, hess_v)

    def step(self, t: float, q, v) -> np.ndarray:
        """Torque (30) at (t, q, v); advances the controller's state by dt."""
        if not self._ready:
            raise RedteleopError("call reset(q0, v0, t0) before step()")
        tele = self.tele
        if not (isinstance(q, np.ndarray) and q.dtype == np.float64 and q.shape == (tele.nv,)
                and isinstance(v, np.ndarray) and v.dtype == np.float64 and v.shape == (tele.nv,)):
            q, v = tele.check_state(q, v, "step: ")
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            tele.check_state(q, v, "step: ")  # raises NonFiniteError naming the index
        s1, s2 = tele.slices
        a1 = self._inputs(0, q[s1], v[s1])
        a2 = self._inputs(1, q[s2], v[s2])
        m = tele.m
        if self.assist is None:
            phi, dphi = self._zero_phi
        else:
            phi, dphi = self.assist(self.state.vector[self.state._slices["xi_d"]][:m].copy())
        out = self._law(float(t), self.dt, tele.task == "pose", self._gains_vec, self.state.vector,
                        *a1, *a2, phi, dphi)
        tau = out[0]
        self.last = dict(zip(SIGNALS, out[1:11]))
        sigma = out[8]
        if sigma < tele.delta:
            raise SingularityError(f"t = {t:.4f} s: sigma_min(J_f) = {sigma:.3g} is below delta = "
                                   f"{tele.delta:.3g} (Remark 2)", sigma, tele.delta)
        if out[11] > ROTATION_ANGLE_LIMIT:
            raise SingularityError(f"t = {t:.4f} s: end-effector rotated {out[11]:.3f} rad from home, "
                                   f"the pose coordinate is singular at pi")
        if not np.isfinite(tau).all():
            raise NonFiniteError(f"t = {t:.4f} s: the control law produced a non-finite torque")
        return tau

    def signals(self) -> dict:
        """The paper's signals of the last step (for the log)."""
        return self.last


_COMPILED = None


def _compiled_law():
    global _COMPILED
    if _COMPILED is None:
        _COMPILED = compile_law(control_step)
    return _COMPILED
