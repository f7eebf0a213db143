"""Closed-loop simulation: any controller against the plant, and the ``Log`` it returns.

``simulate`` is one loop over a ported controller (``redteleop.sim.ports``): at every step
the controller writes its torque and signals into the log's row, the plant's force models
write the hidden force into its row, and the plant advances the state into the next row.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import pinocchio as pin

from ..backends.compile import compile_law
from ..errors import RedteleopError
from ..analysis.knots import KNOT_SPACING, knot_rows, spline_apply
from ..law._layouts import coordinates_size, unpack_coordinates
from ..law.jit import jitable
from ..law.coordinates import task_coordinates_into
from ..law.task_space import apply_S_into
from ..model import Teleoperator
from ..network.sites import TwoSites
from ..plants.euler import STEP_OK, Plant
from ..plants.protocol import port_plant
from . import logfile
from .ports import Adapter, ported
from .recording import (BASE_KEYS, DERIVED_KEYS, PlantRecorder, divergence_error, keep_partial, log_bytes, rows_kept,
                        run_meta, versions)

__all__ = ["BASE_KEYS", "DERIVED_KEYS", "Log", "simulate", "versions"]
_DERIVED = DERIVED_KEYS


@jitable
def task_jacobians_into(J, pose, P, R, J6, p_home, R_home, coordinates):
    """Per row k, the task Jacobian J[k] (m x n) of one arm from its frame placement
    (P[k], R[k]) and LOCAL_WORLD_ALIGNED Jacobian J6[k] (6 x n): the law's own
    ``task_coordinates_into``, over ``coordinates``, a ``COORDINATES`` vector the caller owns."""
    n = J6.shape[2]
    m = J.shape[1]
    c = unpack_coordinates(coordinates, n, m)
    v = np.zeros(n)  # J does not depend on v (only J_dot, not used here)
    for k in range(J.shape[0]):
        for i in range(3):
            c.p[i] = P[k, i]
            for j in range(3):
                c.R[i, j] = R[k, i, j]
        for i in range(6):
            for j in range(n):
                c.J6[i, j] = J6[k, i, j]
                c.J6_dot[i, j] = 0.0
        Jk, _, _ = task_coordinates_into(c, pose, v, p_home, R_home)
        for i in range(m):
            for j in range(n):
                J[k, i, j] = Jk[i, j]


@jitable
def apply_S_rows_into(out, y, kp, kappa):
    """Per row k, out[k] = S y[k] with K_p = kappa[k] diag(kp[k]) (the clutch's coupling and
    the motion scale of that step): the law's ``apply_S_into`` over every row of a log."""
    kpk = np.empty(kp.shape[1])
    for k in range(y.shape[0]):
        for i in range(kp.shape[1]):
            kpk[i] = kappa[k] * kp[k, i]
        apply_S_into(out[k], y[k], kpk)


# the pose task's compiles the law's coordinates: a wait worth a line, said
_task_jacobians_into = compile_law(task_jacobians_into, ("law", "sim"), what="the log's pose-task Jacobians",
                                   expected="up to about 70 s on busy cores")
_apply_S_rows_into = compile_law(apply_S_rows_into, ("law", "sim"))


def _jacobians_at(tele: Teleoperator, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """J (2m x nv, both arms' task Jacobians, block diagonal) and J M^-1 at each
    configuration of ``q`` (rows x nq): Pinocchio on the combined model, the task Jacobians
    from the law's own functions, the solves batched over blocks of rows."""
    K, nv, m = len(q), tele.nv, tele.m
    model = tele.model
    data = model.createData()
    fids = [tele.frame_id(i) for i in range(2)]
    pose = tele.task == "pose"
    J_all, JMinv = np.zeros((K, 2 * m, nv)), np.empty((K, 2 * m, nv))
    block = 4096
    M = np.empty((block, nv, nv))
    frames = [(np.empty((block, 3)), np.empty((block, 3, 3)), np.empty((block, 6, arm.n)),
               np.empty((block, m, arm.n)), np.zeros(coordinates_size(arm.n, m))) for arm in tele.arms]
    for k0 in range(0, K, block):
        n = min(block, K - k0)
        J = J_all[k0:k0 + n]
        for b in range(n):
            qk = q[k0 + b]
            pin.computeJointJacobians(model, data, qk)  # also the placements (forward kinematics)
            M[b] = pin.crba(model, data, qk)
            for i, (fid, s) in enumerate(zip(fids, tele.slices)):
                P, R, J6, _, _ = frames[i]
                oMf = pin.updateFramePlacement(model, data, fid)
                P[b], R[b] = oMf.translation, oMf.rotation
                J6[b] = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:, s]
        for i, (s, ts) in enumerate(zip(tele.slices, tele.task_slices)):
            P, R, J6, Jt, coords = frames[i]
            if pose:
                _task_jacobians_into(Jt[:n], True, P[:n], R[:n], J6[:n], tele.home_p[i], tele.home_R[i], coords)
                J[:, ts, s] = Jt[:n]
            else:  # the position task's Jacobian is the frame Jacobian's linear rows
                J[:, ts, s] = J6[:n, :3]
        Mb = np.triu(M[:n]) + np.swapaxes(np.triu(M[:n], 1), 1, 2)  # crba fills the upper triangle
        # J M^-1 = (M^-1 J^T)^T, M symmetric
        JMinv[k0:k0 + n] = np.swapaxes(np.linalg.solve(Mb, np.swapaxes(J, 1, 2)), 1, 2)
    return J_all, JMinv


class Log(Mapping):
    """Per-step arrays of one run (row k: state at t_k and the torque computed from it),
    plus ``meta`` (scenario, gains, robot files, versions, seeds).

    Keys: t, q, v, tau, F, x always; the controller's signals (F_hat, F_T_hat, xi_d,
    e_T, s_T, e_N_dot, g, y_a, sigma_min for the paper's controller); F_T = J_f F and
    F_T_bar = S J_f F (56), the truths the observers estimate, and xdot = J v, computed
    from the logged (q, v, F) when first read.
    """

    def __init__(self, arrays: dict[str, np.ndarray], meta: dict[str, Any] | None = None,
                 tele: Teleoperator | None = None) -> None:
        self._arrays = dict(arrays)
        self.meta = dict(meta or {})
        self.tele = tele

    # Mapping
    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._arrays and key in _DERIVED and "q" in self._arrays:
            self._derive()
        return self._arrays[key]

    def __iter__(self) -> Iterator[str]:
        keys = list(self._arrays)
        keys += [k for k in _DERIVED if k not in self._arrays and "F" in self._arrays]
        return iter(keys)

    def __len__(self) -> int:
        return len(list(iter(self)))

    def __contains__(self, key) -> bool:
        return key in self._arrays or (key in _DERIVED and "F" in self._arrays)

    @property
    def arrays(self) -> Mapping[str, np.ndarray]:
        """The arrays the log holds now (recorded, loaded or already derived), by key: what
        iterating it would not compute first (a merge of two sites' logs reads these)."""
        return self._arrays

    @property
    def steps(self) -> int:
        return len(self._arrays["t"])

    def teleoperator(self) -> Teleoperator:
        """The run's teleoperator: the one it ran on, or for a loaded log the one its
        metadata records (robot files, task, bases)."""
        return self._teleoperator()

    def _teleoperator(self) -> Teleoperator:
        if self.tele is None:
            t = self.meta.get("teleoperator")
            if not t:
                raise RedteleopError("this log has no teleoperator description to derive F_T from")
            self.tele = Teleoperator(t["master"], t["slave"], task=t["task"], bases=t["bases"], delta=0.0,
                                     delta_relative=0.0, preflight=False)
        return self.tele

    def _derive(self, start: int = 0, spacing: float | None = None) -> dict[str, np.ndarray]:
        """F_T = J_f F = J M^-1 F and F_T_bar = S F_T (56), x_dot = J v, from the logged
        (q, v, F), for the rows from ``start`` on (stored in the log when that is all of
        them). J(q) and J(q) M(q)^-1 depend on the configuration only, which moves slowly
        against the rows: Pinocchio (on the combined model, both arms in one call) and the
        law's own task Jacobians evaluate them at knot rows ``spacing`` s apart (default
        :data:`KNOT_SPACING`; 0: every row), a cubic spline through the knots gives every
        row's, applied to that row's own F and v (``tests/sim/test_log.py`` bounds the
        difference to every row evaluated)."""
        tele = self._teleoperator()
        q, v, F = (self._arrays[k][start:] for k in ("q", "v", "F"))
        K, m = len(q), tele.m
        t = self._arrays["t"]
        row_dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
        spacing = KNOT_SPACING if spacing is None else spacing
        knots = knot_rows(K, max(1, int(round(spacing / row_dt))) if spacing > 0 else 1)
        if len(knots) < 4:  # too few for a spline: every row
            knots = np.arange(K)
        J, JMinv = _jacobians_at(tele, q[knots])
        F_T, xdot = np.empty((K, 2 * m)), np.empty((K, 2 * m))
        if len(knots) == K:  # every row evaluated
            np.einsum("kij,kj->ki", JMinv, F, out=F_T)
            np.einsum("kij,kj->ki", J, v, out=xdot)
        else:
            from scipy.interpolate import CubicSpline  # scipy is slow to import: only here

            spline_apply(CubicSpline(knots, JMinv, axis=0), knots, F, F_T)
            spline_apply(CubicSpline(knots, J, axis=0), knots, v, xdot)
        # S with motion scaling and the clutch (redteleop.law.feedback): the lower half is
        # kappa K_p F_T,1 - F_T,2; K_p = I and kappa = 1 give the paper's S F_T exactly
        kp = np.ones((K, m))
        kp[:, :3] = float(self.meta.get("motion_scale", 1.0))
        if "k_p" in self._arrays:  # k_p of each step: it may have changed during the run
            kp[:, :3] = self._arrays["k_p"][start:, None]
        kappa = np.ascontiguousarray(self._arrays["kappa"][start:]) if "kappa" in self._arrays else np.ones(K)
        F_T_bar = np.empty_like(F_T)
        _apply_S_rows_into(F_T_bar, F_T, kp, kappa)
        out = {"F_T": F_T, "F_T_bar": F_T_bar, "xdot": xdot}
        if start == 0:
            self._arrays.update(out)
        return out

    def angles(self) -> np.ndarray:
        """The joint angles of every row (rows x nv): ``q`` itself for arms without
        continuous joints; a continuous joint's (cos, sin) pair of ``q`` as its angle."""
        return self._teleoperator().angles(self._arrays["q"])

    def tail(self, key: str, start: int) -> np.ndarray:
        """``log[key][start:]``; a derived key not yet computed is derived for those rows
        only (the summary's late window costs a quarter of deriving the whole run)."""
        if key in _DERIVED and key not in self._arrays and "F" in self._arrays:
            return self._derive(start)[key]
        return self[key][start:]

    # Files
    def save(self, path: str | Path, compress: bool = False) -> Path:
        """Write an npz with every array (derived ones when already computed: a loaded
        log derives them again from its teleoperator metadata) and the metadata,
        atomically (``redteleop.sim.logfile.write``); ``compress``: deflate the members
        (smaller, slower to write and read)."""
        arrays = {k: np.asarray(v) for k, v in self._arrays.items()}
        # the layout goes into the metadata: load checks each member's header against it
        layout = {k: [list(a.shape), a.dtype.str] for k, a in arrays.items()}
        meta = json.dumps({**self.meta, "arrays": layout}, default=_json_default, sort_keys=True)
        return logfile.write(path, arrays, meta, compress)

    @classmethod
    def load(cls, path: str | Path, max_bytes: int | None = None) -> "Log":
        """Read a log saved by :meth:`save`; every member's header is checked against the
        metadata before anything is inflated (``redteleop.sim.logfile``). Any fault is a
        :class:`~redteleop.errors.LogError` naming the file. ``max_bytes``: the bound on
        the arrays' size (default :func:`~redteleop.sim.logfile.max_log_bytes`)."""
        arrays, meta = logfile.read(path, max_bytes)
        return cls(arrays, meta)

    @staticmethod
    def load_meta(path: str | Path) -> dict[str, Any]:
        """The metadata of a saved log, without reading its arrays."""
        return logfile.read_meta(path)

    def __repr__(self) -> str:
        return f"Log({self.steps} steps, keys={sorted(self._arrays)})"


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")




#: Rows of a controller's output the run buffers before copying them into the log's
#: per-signal arrays (small: the buffer is the only second copy of a row).
_CHUNK = 1024


def _check_number(name: str, value: Any) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError) as err:
        raise RedteleopError(f"simulate: {name} must be a number, got {value!r}") from err
    if not np.isfinite(value) or value <= 0:
        raise RedteleopError(f"simulate: {name} must be > 0, got {value}")
    return value


def simulate(tele: Teleoperator, controller: Any, q0: Any, v0: Any = None, duration: float = 5.0,
             dt: float | None = None, operator: Any = None, environment: Any = None, *, t0: float = 0.0,
             progress: bool | None = None, velocity_factor: float = 3.0, torque_factor: float = 5.0,
             monitor: Callable[[int, float, np.ndarray], None] | None = None,
             meta: dict[str, Any] | None = None, plant: Any = None, channel: Any = None, log_every: int = 1,
             max_log_bytes: int | None = None) -> Log:
    """Run ``controller`` (any object with ``reset(q0, v0, t0)`` and ``step(t, q, v)``)
    against the plant for ``duration`` seconds with the semi-implicit Euler step ``dt``.

    The plant evaluates ``operator`` / ``environment`` (``(t, q_i, v_i) -> F_i``); the
    controller never sees them. The run stops with a :class:`DivergenceError` on a
    non-finite state, a joint speed above ``velocity_factor`` x the velocity limit or a
    torque above ``torque_factor`` x the effort limit, and with a :class:`ForceModelError`
    when a force callable raises or returns NaN; any RedteleopError raised during the run
    (e.g. SingularityError), and a KeyboardInterrupt, carries the log up to that step as
    ``err.log`` (and ``err.step``, ``err.time``).
    ``monitor(k, t, q)`` is called after every step (a live viewer hooks in here).
    ``plant``: a plant of one's own (``redteleop.plants.PlantLike``, e.g. a MuJoCo plant
    with contact) that owns the forces; then ``operator`` and ``environment`` are its
    business and must not be given here.
    ``channel``: a :class:`redteleop.Channel`: the same as passing
    ``TwoSites.around(tele, controller, channel)`` (pass a ``TwoSites`` yourself for the
    passivity controller).
    ``log_every``: log every K-th step only (rows at t0, t0 + K dt, ...; the run itself
    still steps every dt). ``max_log_bytes``: refuse a log larger than this up front
    (default :func:`redteleop.sim.logfile.max_log_bytes`, 2 GiB).
    ``progress``: a progress bar (default: runs of 5000 steps or more, on a terminal).
    """
    if channel is not None:
        if isinstance(controller, TwoSites):
            raise RedteleopError("simulate: the TwoSites controller has its own channel; do not pass channel=")
        controller = TwoSites.around(tele, controller, channel)
    ctrl = ported(controller, tele)
    if dt is None:
        dt = getattr(ctrl, "dt", None)
        if dt is None:
            raise RedteleopError("simulate: give dt (the controller has no dt attribute)")
    dt = _check_number("dt", dt)
    duration = _check_number("duration", duration)
    if isinstance(log_every, bool) or not isinstance(log_every, (int, np.integer)) or log_every < 1:
        raise RedteleopError(f"simulate: log_every must be an integer >= 1, got {log_every!r}")
    every = int(log_every)
    cdt = getattr(ctrl, "dt", None)
    if cdt is not None and abs(cdt - dt) > 1e-15:
        raise RedteleopError(f"simulate: dt = {dt:g} differs from the controller's dt = {cdt:g}; "
                             "the controller integrates its state with its own dt")
    q, v = tele.check_state(q0, np.zeros(tele.nv) if v0 is None else v0, "q0/v0: ")
    if plant is None:
        plant = Plant(tele, operator, environment)
    elif operator is not None or environment is not None:
        raise RedteleopError("simulate: give the force models to the plant, not to simulate, when passing plant=")
    port = port_plant(plant, "simulate")
    steps = int(round(duration / dt))
    n_rows = -(-steps // every)  # rows at steps 0, K, 2K, ...
    nv, nq = tele.nv, tele.nq
    bound = logfile.max_log_bytes() if max_log_bytes is None else max_log_bytes

    def check_size(width: int) -> None:
        need = log_bytes(n_rows, tele, width)
        if need > bound:
            k_min = -(-need * every // bound)
            raise RedteleopError(
                f"simulate: the log of {n_rows:,} rows would take {need / 1e9:.2f} GB, over the {bound / 1e9:.2f} GB "
                f"bound; log every K-th step (log_every={k_min} or more; redteleop run --log-every {k_min}), "
                "or raise the bound (max_log_bytes, REDTELEOP_MAX_LOG_BYTES)")

    spec = ctrl.output_spec
    if spec is not None:
        check_size(spec.size)
    ctrl.reset(q.copy(), v.copy(), t0)
    first = None
    if spec is None:  # an adapted controller: its first step fixes the row's layout
        assert isinstance(ctrl, Adapter)
        first = ctrl.first_step(t0, q.copy(), v.copy())
        spec = ctrl.output_spec
        assert spec is not None
        check_size(spec.size)

    vmax = velocity_factor * tele.velocity_limit
    tmax = torque_factor * tele.effort_limit
    if progress is None:  # a bar only where someone watches it
        progress = steps >= 5000 and sys.stderr.isatty()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=steps, unit="step", desc="simulate", leave=False)
    chunk = max(steps // 100, 1)

    # The log: one row per logged step (row j: the state at t_{jK} and what was computed
    # from it); steps between logged ones write into scratch rows. With K = 1 the plant
    # writes each new state straight into the next row; with K > 1 into two alternating
    # buffers, copied into the row of each logged step. The force models write into the
    # force row, and the controller writes its torque and all its signals into a row of a
    # small buffer (step_into), copied into the per-signal arrays every _CHUNK rows: each
    # signal is one contiguous array and the log is never copied whole.
    scratch = n_rows  # the extra last row of FF: where unlogged steps write
    if every == 1:
        Qs, Vs = np.empty((steps + 1, nq)), np.empty((steps + 1, nv))
        state = None
    else:
        Qs, Vs = np.empty((n_rows, nq)), np.empty((n_rows, nv))
        state = (np.empty((2, nq)), np.empty((2, nv)))
        state[0][0], state[1][0] = q, v
    Qs[0], Vs[0] = q, v
    T, FF = np.empty(n_rows), np.zeros((n_rows + 1, nv))
    rows: dict[str, np.ndarray] = {"t": T, "q": Qs[:n_rows], "v": Vs[:n_rows], "F": FF}
    SIG = np.empty((min(_CHUNK, n_rows) + 1, spec.size))
    sig_scratch = len(SIG) - 1
    columns = tuple(spec.fields.items())   # the torque and every signal
    for key, where in columns:
        rows[key] = np.empty((n_rows,) + SIG[0, where].shape)
    flushed = 0  # rows [0, flushed) copied out of SIG

    def flush(upto: int) -> None:
        nonlocal flushed
        if upto > flushed:
            for key, where in columns:
                rows[key][flushed:upto] = SIG[:upto - flushed, where]
            flushed = upto

    port.reset()  # a plant with state of its own (MuJoCo's MjData) starts each run afresh
    try:
        plant_rec = PlantRecorder(port, n_rows, rows)
    except RedteleopError as err:
        raise RedteleopError(f"simulate: {err}") from None
    rows.update(plant_rec.arrays)
    step_into, force_into, advance, record_plant = ctrl.step_into, port.force_into, port.advance, plant_rec.record
    plant_signals = bool(plant_rec.arrays)   # most plants log nothing of their own: no call per step

    def meta_now() -> dict[str, Any]:
        return run_meta(tele, ctrl.log_meta(), dt=dt, duration=duration, t0=t0, steps=steps, log_every=every,
                        extra=meta)

    def log_so_far(k: int) -> Log:
        """The rows of the steps before step k (views: no copy)."""
        done = -(-k // every)
        flush(done)
        return Log({key: arr[:done] for key, arr in rows.items()}, meta_now(), tele)

    t = t0
    k = 0
    q, v = Qs[0], Vs[0]
    try:
        for k in range(steps):
            t = t0 + k * dt
            logged = k % every == 0
            if logged:
                j = k // every
                T[j] = t
                if every > 1:
                    Qs[j], Vs[j] = q, v
                row = SIG[j - flushed]
            else:
                j = scratch
                row = SIG[sig_scratch]
            if first is not None:
                row[:] = first
                tau = row[:nv]
                first = None
            else:
                tau = step_into(t, q, v, row)  # into the log
            F = force_into(t, q, v, FF[j])
            if state is None:
                q_next, v_next = Qs[k + 1], Vs[k + 1]
            else:
                q_next, v_next = state[0][(k + 1) & 1], state[1][(k + 1) & 1]
            status = advance(q, v, tau, F, dt, vmax, tmax, q_next, v_next)
            if plant_signals:
                record_plant(j)
            if status != STEP_OK:
                raise divergence_error(status, k, t, dt, tau, q_next, v_next, vmax, tmax, tele, velocity_factor,
                                       torque_factor)
            q, v = q_next, v_next
            if logged and j + 1 - flushed == sig_scratch:
                flush(j + 1)
            if monitor is not None:
                monitor(k, t + dt, q)
            if bar is not None and (k + 1) % chunk == 0:
                bar.update(chunk)
    except (RedteleopError, KeyboardInterrupt) as err:
        keep_partial(err, log_so_far(rows_kept(err, k)), k, t)
        raise
    finally:
        if bar is not None:
            bar.close()
    flush(n_rows)
    rows["F"] = FF[:n_rows]
    rows.update(plant_rec.upto(n_rows))
    return Log(rows, meta_now(), tele)
