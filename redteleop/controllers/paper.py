"""The paper's controller: ``RedundantTeleopController`` and its ``Gains``.

The controller sees only (t, q, v) and its own state; it has no way to reach the user or
environment forces (those live in ``redteleop.plants.euler.Plant``). ``step`` computes the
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

import numbers

from dataclasses import asdict, dataclass, fields
from typing import Sequence

import numpy as np
import pinocchio as pin

from .._checks import as_array
from .._jit import HAVE_NUMBA, compile_law, numba_disabled
from ..fields import CircleField, VelocityField
from ..errors import GainError, NonFiniteError, RedteleopError, ShapeError, SingularityError
from ..law.coordinates import frame_jacobians
from ..law.kernel import (BAD_INPUT, INPUT_LAYOUT, N_SCALAR_GAINS, ROTATION, SINGULAR, output_size, pack_arm,
                  pack_constants, state_size, step_kernel)
from ..model import Teleoperator
from ..law.coordinates import ROTATION_ANGLE_LIMIT
from ..subtasks import JointLimits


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

    def __post_init__(self) -> None:
        # types here (a gain given as "8" or True is a mistake, numpy scalars are numbers);
        # ranges, which depend on dt and m, in check_gains
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("bool",):
                if not isinstance(value, (bool, np.bool_)):
                    raise GainError(f"gain {f.name} must be True or False, got {value!r}")
                setattr(self, f.name, bool(value))
            elif f.name in ("B_T", "C_T", "k"):
                items = [value] if _real(value) and f.name != "k" else value
                if isinstance(value, (str, bytes)) or not (isinstance(items, (list, tuple, np.ndarray))
                                                           and all(_real(x) for x in np.ravel(items))):
                    what = "two numbers (k_1, k_2)" if f.name == "k" else "a number or a list of numbers"
                    raise GainError(f"gain {f.name} must be {what}, got {value!r}")
            elif not _real(value):
                raise GainError(f"gain {f.name} must be a number, got {value!r}")
            elif not isinstance(value, (int, float)):  # a numpy scalar: the plain float
                setattr(self, f.name, float(value))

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
        """The flat gains vector of ``redteleop.law.kernel.control_step``."""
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


def _real(value) -> bool:
    """A real number (numpy scalars included), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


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
            plus = " + 1" if name != "K_N" else ""
            bound = 2.0 / dt - (1.0 if plus else 0.0)
            raise GainError(f"explicit integration is unstable: ({name}{plus}) * dt = "
                            f"{rate * dt:.3g} >= 2 (dt = {dt:g}); lower {name} below {bound:.4g} or dt")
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
    :class:`~redteleop.subtasks.SubTask` (master, slave), or a callable ``arm -> SubTask``.
    ``assist``: None (gamma = 0) or a velocity field (gamma = 1), e.g.
    :class:`~redteleop.fields.CircleField`.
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
        self._law = _compiled_law() if use_numba else step_kernel
        self.state = ControllerState(tele.n[0], tele.n[1], tele.m)
        self._flat = None  # the last step's output vector (tau, then the signals)
        self._last: dict | None = {}
        self._ready = False
        # Everything redteleop.law.kernel.step_kernel reads, made once: the constants packed into
        # one vector, the output buffer, and views of each arm's Pinocchio data (eigenpy
        # maps the Data's own memory, so the compute calls refresh them in place and a step
        # passes them on without a copy).
        m = tele.m
        # One Data of the combined model: one call of each Pinocchio algorithm does both arms.
        self._data = data = tele.model.createData()
        blocks, rots, in_kernel, subs = [], [], [], []
        for arm, jid, home, st in zip(tele.arms, tele.joint_ids, tele.home_placements, self.subtasks):
            model = arm.model
            frame = model.frames[arm.frame_id]
            support = np.zeros(arm.n)  # the columns getFrameJacobian keeps
            for j in model.supports[frame.parentJoint]:
                if j > 0:
                    support[model.joints[j].idx_v:model.joints[j].idx_v + model.joints[j].nv] = 1.0
            jl = type(st) is JointLimits  # evaluated in the kernel, by the same function
            in_kernel.append(jl)
            blocks.append(pack_arm(frame.placement.rotation, frame.placement.translation, home.translation,
                                   home.rotation, support,
                                   (st.lower, st.upper, st._scale, st._diag) if jl else None))
            oMi = data.oMi[jid]
            subs.append(np.zeros(2 * arm.n + 1))
            rots.append((oMi.rotation, oMi.translation))
        # the combined M, C, g, J, dJ, then per arm the joint placement and sub-task buffer
        views = (data.M, data.C, data.g, data.J, data.dJ, *rots[0], subs[0], *rots[1], subs[1])
        a = self.assist
        if a is None:
            mode, circle = 0, None
        elif type(a) is CircleField and a.m == m:  # the field evaluated in the kernel
            mode = 1
            circle = np.concatenate([a.center, a.normal, [a.radius, a.speed, a.gain, a.length, a._eps]])
        else:
            mode, circle = 2, None
        self._assist_mode = mode
        self._consts = pack_constants(self.dt, tele.task == "pose", tele.delta, ROTATION_ANGLE_LIMIT,
                                      self._gains_vec, blocks, in_kernel, mode, tele.n, circle)
        # the sub-tasks evaluated in Python, their slice and buffer
        self._subs = tuple((st, s, buf) for jl, st, s, buf in zip(in_kernel, self.subtasks, tele.slices, subs) if not jl)
        self._phi = (np.zeros(m), np.zeros((m, m)))
        n1, n2 = tele.n
        N, K = n1 + n2, 2 * m
        self._out_size = output_size(n1, n2, m)
        layout, o = [], N
        for name, size in (("F_hat", N), ("F_T_hat", K), ("e_T", K), ("s_T", K), ("e_N_dot", N),
                           ("g", N), ("y_a", 0), ("sigma_min", 0), ("x", K), ("xi_d", K)):
            layout.append((name, o if size == 0 else slice(o, o + size)))
            o += max(size, 1)
        self._layout = tuple(layout)
        self._i_sigma = dict(layout)["sigma_min"]
        self._i_angle = o
        self._N = N
        self._pin = (pin.computeCoriolisMatrix, pin.crba, pin.computeGeneralizedGravity, tele.model, data)
        # Each arm's blocks of the combined arrays, as numpy views (the numpy backend's
        # inputs; the compiled kernel takes the same blocks of the same memory).
        M, C, g, J, dJ = views[:5]
        per_arm = tuple((M[s, s], C[s, s], g[s], J[:, s], dJ[:, s], *rots[i], subs[i])
                        for i, s in enumerate(tele.slices))
        # The views must be live (refreshed by the compute calls): check them once against
        # Pinocchio's own frame Jacobians on a fresh Data of each arm.
        q, v = tele.q_home, np.linspace(0.1, 0.3, tele.nv)
        self._inputs(q, v)
        for arm, vw, blk, s in zip(tele.arms, per_arm, blocks, tele.slices):
            ref = arm.create_data()
            pin.computeCoriolisMatrix(arm.model, ref, q[s], v[s])
            J6 = pin.getFrameJacobian(arm.model, ref, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
            Rf, pf = blk[:9].reshape(3, 3), blk[9:12]
            mine = frame_jacobians(vw[5], vw[6], Rf, pf, vw[3], vw[4], blk[24:24 + arm.n], v[s])[2]
            if not (np.allclose(vw[0], pin.crba(arm.model, ref, q[s]), atol=1e-12) and np.allclose(mine, J6, atol=1e-12)):
                raise RedteleopError("this Pinocchio build does not expose its Data as live numpy views; "
                                     "the controller needs them (pinocchio >= 3 with eigenpy >= 3)")
        if use_numba:  # the compiled kernel reads the inputs in place, at these addresses
            arrays = (*views, *self._phi)
            for arr, column_major in zip(arrays, INPUT_LAYOUT):
                if not (arr.flags.f_contiguous if column_major else arr.flags.c_contiguous) or arr.dtype != np.float64:
                    raise RedteleopError("unexpected memory layout of a Pinocchio view")
            self._kargs = (np.array([arr.ctypes.data for arr in arrays], dtype=np.int64),)
            self._keep = arrays  # the memory those addresses point to
        else:
            self._kargs = (*per_arm[0], *per_arm[1], *self._phi)

    # ------------------------------------------------------------------------------
    def reset(self, q0, v0=None, t0: float = 0.0, xi_d0=None) -> None:
        """Initial conditions: theta_f_hat(t0) = theta_f(t0) (so theta_f_tilde(t0) = 0),
        xi_d(t0) = xi_d0 (default 0, the target system's rest point: the home poses;
        "current" starts xi_1 at the master's task coordinates and xi_2 at 0, so that
        e_1(t0) = 0 and the target system then relaxes toward its rest point),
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
        if isinstance(xi_d0, str):
            if xi_d0 != "current":
                raise RedteleopError(f"reset: xi_d0 must be an array of {2 * tele.m} values or 'current', got {xi_d0!r}")
            st.xi_d[:] = 0.0
            st.xi_d[:tele.m] = snap.x[:tele.m]
        else:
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

    def _inputs(self, q: np.ndarray, v: np.ndarray) -> None:
        """Refresh the kernel's inputs at (q, v): the three Pinocchio calls the law needs, on
        the combined model, so each does both arms (computeCoriolisMatrix also fills the
        placements and the joint Jacobians and their time variation, so nothing else is
        called); the sub-tasks the kernel does not evaluate itself, and a velocity field it
        does not evaluate itself."""
        coriolis, crba, gravity, model, data = self._pin
        coriolis(model, data, q, v)
        crba(model, data, q)
        gravity(model, data, q)
        for st, s, buf in self._subs:
            n = (len(buf) - 1) // 2
            rho, grad, hess_v = st.evaluate(q[s], v[s])
            buf[0] = rho
            buf[1:n + 1] = grad
            buf[n + 1:] = hess_v
        if self._assist_mode == 2:
            phi, dphi = self.assist(self.state.xi_d[:self.tele.m].copy())
            self._phi[0][:] = phi
            self._phi[1][:] = dphi

    def step(self, t: float, q, v) -> np.ndarray:
        """Torque (30) at (t, q, v); advances the controller's state by dt."""
        # a fresh output vector every step: a kept signals() dict stays valid
        return self.step_into(t, q, v, np.empty(self._out_size))

    def step_into(self, t: float, q, v, out: np.ndarray) -> np.ndarray:
        """:meth:`step` writing the torque and every signal of the step into ``out`` (a
        float64 vector of :attr:`output_size` values, e.g. the log's row in ``simulate``),
        which :meth:`signals` then reads; returns the torque, ``out[:nv]``."""
        if not self._ready:
            raise RedteleopError("call reset(q0, v0, t0) before step()")
        nv = self._N
        if not (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (nv,) and q.flags.c_contiguous
                and type(v) is np.ndarray and v.dtype == np.float64 and v.shape == (nv,) and v.flags.c_contiguous):
            q, v = self.tele.check_state(q, v, "step: ")
            q, v = np.ascontiguousarray(q), np.ascontiguousarray(v)
        if not (type(out) is np.ndarray and out.dtype == np.float64 and out.shape == (self._out_size,)
                and out.flags.c_contiguous):
            raise ShapeError(f"step_into: out must be a contiguous float64 vector of {self._out_size} values")
        t = float(t)
        self._inputs(q, v)
        status = self._law(t, q, v, self._consts, self.state.vector, out, *self._kargs)
        if status == BAD_INPUT:
            self.tele.check_state(q, v, "step: ")  # raises NonFiniteError naming the index
            raise NonFiniteError(f"t = {t:.4f} s: non-finite state")
        self._flat = out
        self._last = None  # `last` is built from out when first read
        if status:
            if status == SINGULAR:
                sigma, delta = float(out[self._i_sigma]), self.tele.delta
                raise SingularityError(f"t = {t:.4f} s: sigma_min(J_f) = {sigma:.3g} is below delta = "
                                       f"{delta:.3g} (Remark 2)", sigma, delta)
            if status == ROTATION:
                raise SingularityError(f"t = {t:.4f} s: end-effector rotated {out[self._i_angle]:.3f} rad from "
                                       "home, the pose coordinate is singular at pi")
            raise NonFiniteError(f"t = {t:.4f} s: the control law produced a non-finite torque")
        return out[:nv]

    @property
    def output_size(self) -> int:
        """Length of the vector :meth:`step_into` fills: the torque, then the signals
        (``redteleop.law.kernel.output_size``)."""
        return self._out_size

    @property
    def last(self) -> dict:
        """The signals of the last step (SIGNALS), as arrays of their own."""
        if self._last is None:
            self._last = {name: self._flat[where] for name, where in self._layout}
        return self._last

    @last.setter
    def last(self, value: dict) -> None:
        self._last = value

    def signals(self) -> dict:
        """The paper's signals of the last step (for the log)."""
        return self.last


_COMPILED = None


def _compiled_law():
    """The step kernel compiled by numba, once per process (and cached on disk)."""
    global _COMPILED
    if _COMPILED is None:
        from ..law.kernel import step_kernel_at

        _COMPILED = compile_law(step_kernel_at)
    return _COMPILED
