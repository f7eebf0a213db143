"""The plant: both arms' rigid-body dynamics (1), (2) under the hidden forces, driven by
semi-implicit (symplectic) Euler on ``pinocchio.aba``.

The plant alone owns the operator and environment models; a controller gets (t, q, v)
and nothing else.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..backends.compile import compile_law
from ..law.algebra import all_finite, all_within, axpy_into
from ..law.jit import jitable
from ..errors import ForceModelError, RedteleopError, ShapeError
from ..forces import FreeSpace
from ..model import Teleoperator


def semi_implicit_euler(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                        tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step: a = aba(q, v, tau); v <- v + dt a; q <- q (+) dt v. Returns (q, v, a)."""
    a = pin.aba(model, data, q, v, tau)
    v_next = v + dt * a
    return pin.integrate(model, q, dt * v_next), v_next, a


#: What :meth:`Plant.advance` returns: the step was taken; a torque is non-finite or above
#: its bound (nothing integrated); the new state is non-finite or a joint speed is above its
#: bound.
STEP_OK, TORQUE_EXCEEDED, STATE_EXCEEDED = 0, 1, 2


@jitable
def euler_update(q, v, a, tau, tau_max, dt, v_max, q_next, v_next):
    """The arithmetic of :func:`semi_implicit_euler` for both arms at once, for arms whose
    joints are all Euclidean (revolute, prismatic: Pinocchio's integrate is then q + dt v,
    the same sum), and the simulation's checks around it. First the torque: if some
    |tau_j| > tau_max_j (or NaN) return TORQUE_EXCEEDED and integrate nothing; then
    v_next = v + dt a, q_next = q + dt v_next in place, and return STATE_EXCEEDED if the new
    state is not finite or some |v_next_j| > v_max_j, else STEP_OK."""
    if not all_within(tau, tau_max):
        return TORQUE_EXCEEDED
    axpy_into(v_next, v, dt, a)
    axpy_into(q_next, q, dt, v_next)
    if not (all_within(v_next, v_max) and all_finite(q_next)):
        return STATE_EXCEEDED
    return STEP_OK


_euler_update = compile_law(euler_update, ("law", "plants"))


def _euclidean(model: pin.Model) -> bool:
    """Every joint's configuration is its coordinates (nq = nv, no unbounded revolute, no
    free-flyer): q (+) dv = q + dv."""
    return model.nq == model.nv and all(j.nq == j.nv for j in model.joints)


class Plant:
    """Master and slave under T + F, with F = [F_H; F_E] from the force models."""

    #: The Euler plant logs nothing of its own (PlantLike.log_keys).
    log_keys: tuple[str, ...] = ()

    def __init__(self, tele: Teleoperator, operator=None, environment=None):
        self.tele = tele
        self.forces = (operator or FreeSpace(tele.master), environment or FreeSpace(tele.slave))
        self._data = tuple(a.create_data() for a in tele.arms)  # per arm, for analysis (Log.x)
        # The dynamics run on the combined model: one aba does both arms.
        self._model = tele.model
        self._mdata = tele.model.createData()
        # The models that exert a force (FreeSpace is zero: never called), each with the
        # fast entry point of the shipped models (``_into``: the force written in place).
        # (q rows and v rows differ for arms with continuous joints)
        self._active = tuple((f, getattr(f, "_into", None), sq, s, arm.n)
                             for f, sq, s, arm in zip(self.forces, tele.q_slices, tele.slices, tele.arms)
                             if type(f) is not FreeSpace)
        # Euclidean arms: one compiled update reading the accelerations from the Data's
        # ddq (an eigenpy view, refreshed in place by aba). With continuous joints q has
        # more entries than v, and q (+) dt v is pinocchio.integrate (semi_implicit_euler).
        self._fast = _euclidean(tele.model)
        self._ddq = self._mdata.ddq
        self._inf = np.full(tele.nv, np.inf)

    def reset(self) -> None:
        """Nothing to reset: the plant's state is the (q, v) it is given (PlantLike.reset)."""

    def force_into(self, t: float, q: np.ndarray, v: np.ndarray, out: np.ndarray) -> np.ndarray:
        """F = [F_H; F_E] at (t, q, v) (14) written into ``out``; the rows of force-free
        arms (FreeSpace) are left as they are (zero, for a zeroed ``out``)."""
        for f, into, sq, s, n in self._active:
            if into is not None:
                into(t, q[sq], v[s], out[s])
                continue
            try:
                Fi = f(t, q[sq], v[s])
            except RedteleopError:
                raise
            except Exception as err:  # a user's callable: name it (simulate adds where)
                raise ForceModelError(f"force model {self._name(f, s)} raised {type(err).__name__}: {err}") from err
            if not (type(Fi) is np.ndarray and Fi.shape == (n,)):
                try:
                    Fi = np.asarray(Fi, dtype=float)
                except (TypeError, ValueError) as err:
                    raise ForceModelError(f"force model {self._name(f, s)} returned {Fi!r}, not {n} numbers") from err
                if Fi.shape != (n,):
                    raise ShapeError(f"force model {self._name(f, s)} returned shape {Fi.shape}, expected ({n},)")
            if not np.isfinite(Fi).all():
                raise ForceModelError(f"force model {self._name(f, s)} returned a non-finite force "
                                      f"{np.array2string(Fi, precision=3)}", quantity="F")
            out[s] = Fi
        return out

    def _name(self, f, s: slice) -> str:
        """The force model and the arm it acts on, for an error message."""
        arm = self.tele.arms[0 if s.start == 0 else 1]
        return f"{getattr(f, '__qualname__', None) or repr(f)} on {arm.name}"

    def force(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """F = [F_H; F_E] at (t, q, v) (14)."""
        return self.force_into(t, q, v, np.zeros(self.tele.nv))

    def step(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, F: np.ndarray, dt: float):
        """Advance (q, v) by dt under T = tau and the force F (already evaluated)."""
        q_next, v_next = np.empty_like(q), np.empty_like(v)
        self.advance(q, v, tau, F, dt, self._inf, self._inf, q_next, v_next)
        return q_next, v_next

    def advance(self, q, v, tau, F, dt: float, v_max, tau_max, q_next, v_next) -> int:
        """:meth:`step` into (q_next, v_next) with the simulation's checks: STEP_OK, or
        TORQUE_EXCEEDED (a torque non-finite or above ``tau_max``: nothing integrated), or
        STATE_EXCEEDED (the new state non-finite or a joint speed above ``v_max``)."""
        u = tau + F
        if self._fast:
            pin.aba(self._model, self._mdata, q, v, u)
            return _euler_update(q, v, self._ddq, tau, tau_max, dt, v_max, q_next, v_next)
        if not np.all(np.abs(tau) <= tau_max):
            return TORQUE_EXCEEDED
        q_next[:], v_next[:], _ = semi_implicit_euler(self._model, self._mdata, q, v, u, dt)
        return STEP_OK if np.isfinite(q_next).all() and np.all(np.abs(v_next) <= v_max) else STATE_EXCEEDED
