"""Closed-loop simulation: any controller (``reset``/``step``) against the plant, and the
``Log`` it returns."""

from __future__ import annotations

import json
import platform
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import pinocchio as pin

from ..controllers.paper import RedundantTeleopController
from ..errors import DivergenceError, RedteleopError, ShapeError
from ..plants.euler import Plant
from ..model import PREFIXES, Teleoperator
from ..law.coordinates import task_coordinates
from .._jit import compile_law
from . import logfile

#: Keys every log holds.
BASE_KEYS = ("t", "q", "v", "tau", "F", "x")
#: Keys computed from the logged state on first access (``x`` is logged by every run).
DERIVED_KEYS = ("F_T", "F_T_bar", "x", "xdot")
#: The keys ``Log._derive`` computes from (q, v, F).
_DERIVED = ("F_T", "F_T_bar", "xdot")


# the task Jacobian per logged row (Log._derive): the law's own function, compiled
_task_coordinates = compile_law(task_coordinates)


def versions() -> dict[str, str]:
    import pinocchio
    import scipy

    from .. import __version__

    out = {"redteleop": __version__, "pinocchio": pinocchio.__version__, "numpy": np.__version__,
           "scipy": scipy.__version__, "python": platform.python_version()}
    try:
        import numba

        out["numba"] = numba.__version__
    except ImportError:
        pass
    return out


class Log(Mapping):
    """Per-step arrays of one run (row k: state at t_k and the torque computed from it),
    plus ``meta`` (scenario, gains, robot files, versions, seeds).

    Keys: t, q, v, tau, F, x always; the controller's signals (F_hat, F_T_hat, xi_d,
    e_T, s_T, e_N_dot, g, y_a, sigma_min for the paper's controller); F_T = J_f F and
    F_T_bar = S J_f F (56), the truths the observers estimate, computed from the logged
    (q, F) when first read.
    """

    def __init__(self, arrays: dict[str, np.ndarray], meta: dict[str, Any] | None = None,
                 tele: Teleoperator | None = None):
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
            self.tele = Teleoperator(t["master"], t["slave"], task=t["task"], bases=t["bases"], delta=0.0)
        return self.tele

    def _derive(self, start: int = 0) -> dict[str, np.ndarray]:
        """F_T = J_f F = J M^-1 F and F_T_bar = S F_T (56), x_dot = J v, from the logged
        (q, v, F), for the rows from ``start`` on (stored in the log when that is all of
        them). Per row, Pinocchio on the combined model (both arms in one call) gives M
        and the frame Jacobians; the solves and products then run batched over blocks of
        rows (bounded memory, numpy's loops instead of Python's)."""
        tele = self._teleoperator()
        q, v, F = (self._arrays[k][start:] for k in ("q", "v", "F"))
        K, nv, m = len(q), tele.nv, tele.m
        model = tele.model
        data = model.createData()
        fids = [model.getFrameId(prefix + arm.frame) for prefix, arm in zip(PREFIXES, tele.arms)]
        zeros6 = np.zeros((6, nv))
        pose = tele.task == "pose"
        F_T, xdot = np.empty((K, 2 * m)), np.empty((K, 2 * m))
        block = 4096
        M = np.empty((block, nv, nv))
        J = np.zeros((block, 2 * m, nv))
        for k0 in range(0, K, block):
            rows = range(k0, min(k0 + block, K))
            for b, k in enumerate(rows):
                qk = q[k]
                pin.computeJointJacobians(model, data, qk)  # also the placements (forward kinematics)
                M[b] = pin.crba(model, data, qk)
                for i, (fid, s, ts) in enumerate(zip(fids, tele.slices, tele.task_slices)):
                    oMf = pin.updateFramePlacement(model, data, fid)
                    J6 = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
                    J[b, ts, s] = _task_coordinates(pose, oMf.translation, oMf.rotation, J6[:, s], zeros6[:, s],
                                                    v[k, s], tele._home_p[i], tele._home_R[i])[1]
            n = len(rows)
            Mb = np.triu(M[:n]) + np.swapaxes(np.triu(M[:n], 1), 1, 2)  # crba fills the upper triangle
            Minv_F = np.linalg.solve(Mb, F[k0:k0 + n, :, None])
            F_T[k0:k0 + n] = (J[:n] @ Minv_F)[..., 0]
            xdot[k0:k0 + n] = (J[:n] @ v[k0:k0 + n, :, None])[..., 0]
        # S with motion scaling and the clutch (redteleop.law.feedback): the lower half is
        # kappa K_p F_T,1 - F_T,2; K_p = I and kappa = 1 give the paper's S F_T exactly
        kp = np.ones(m)
        kp[:3] = float(self.meta.get("motion_scale", 1.0))
        kappa = self._arrays["kappa"][start:] if "kappa" in self._arrays else np.ones(K)
        F_T_bar = np.concatenate([F_T[:, :m], (kappa[:, None] * kp[None, :]) * F_T[:, :m] - F_T[:, m:]], axis=1)
        out = {"F_T": F_T, "F_T_bar": F_T_bar, "xdot": xdot}
        if start == 0:
            self._arrays.update(out)
        return out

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


def _flat_signals(controller) -> bool:
    """Whether ``controller`` is the paper's controller, whose step writes the torque and
    all its signals into one vector (laid out by its public ``outputs``): the log's row itself."""
    cls = type(controller)
    return (isinstance(controller, RedundantTeleopController) and cls.step is RedundantTeleopController.step
            and cls.step_into is RedundantTeleopController.step_into
            and cls.signals is RedundantTeleopController.signals)


#: Rows of the paper's controller's output the run buffers before copying them into the
#: log's per-signal arrays (small: the buffer is the only second copy of a row).
_CHUNK = 1024


def _log_bytes(rows: int, tele: Teleoperator, controller, flat: bool) -> int:
    """Bytes the log of ``rows`` rows preallocates (t, q, v, F, tau and the signals)."""
    width = 1 + 3 * tele.nv + (controller.output_size if flat else tele.nv + 2 * tele.m)
    return 8 * rows * width


def simulate(tele: Teleoperator, controller, q0, v0=None, duration: float = 5.0,
             dt: float | None = None, operator=None, environment=None, *, t0: float = 0.0,
             progress: bool | None = None, velocity_factor: float = 3.0, torque_factor: float = 5.0,
             monitor: Callable[[int, float, np.ndarray], None] | None = None,
             meta: dict | None = None, plant=None, channel=None, log_every: int = 1,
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
    ``channel``: a :class:`redteleop.Channel`; the controller then runs split into a
    master site and a slave site joined by it (:class:`redteleop.network.TwoSites`
    around ``controller``; pass a ``TwoSites`` yourself for the passivity controller).
    ``log_every``: log every K-th step only (rows at t0, t0 + K dt, ...; the run itself
    still steps every dt). ``max_log_bytes``: refuse a log larger than this up front
    (default :func:`redteleop.sim.logfile.max_log_bytes`, 2 GiB).
    ``progress``: a progress bar (default: runs of 5000 steps or more, on a terminal).
    """
    if channel is not None:
        from ..network.sites import TwoSites

        if isinstance(controller, TwoSites):
            raise RedteleopError("simulate: the TwoSites controller has its own channel; do not pass channel=")
        controller = TwoSites.around(tele, controller, channel)
    if dt is None:
        dt = getattr(controller, "dt", None)
        if dt is None:
            raise RedteleopError("simulate: give dt (the controller has no dt attribute)")
    try:
        dt = float(dt)
        duration = float(duration)
    except (TypeError, ValueError) as err:
        raise RedteleopError(f"simulate: dt and duration must be numbers ({err})") from err
    if not np.isfinite(dt) or dt <= 0:
        raise RedteleopError(f"simulate: dt must be > 0, got {dt}")
    if not np.isfinite(duration) or duration <= 0:
        raise RedteleopError(f"simulate: duration must be > 0, got {duration}")
    if isinstance(log_every, bool) or not isinstance(log_every, (int, np.integer)) or log_every < 1:
        raise RedteleopError(f"simulate: log_every must be an integer >= 1, got {log_every!r}")
    every = int(log_every)
    cdt = getattr(controller, "dt", None)
    if cdt is not None and abs(cdt - dt) > 1e-15:
        raise RedteleopError(f"simulate: dt = {dt:g} differs from the controller's dt = {cdt:g}; "
                             "the controller integrates its state with its own dt")
    if v0 is None:
        v0 = np.zeros(tele.nv)
    q, v = tele.check_state(q0, v0, "q0/v0: ")
    if plant is None:
        plant = Plant(tele, operator, environment)
    elif operator is not None or environment is not None:
        raise RedteleopError("simulate: give the force models to the plant, not to simulate, when passing plant=")
    elif not (callable(getattr(plant, "force_into", None)) and callable(getattr(plant, "advance", None))):
        raise RedteleopError(f"simulate: plant {plant!r} has no force_into(t, q, v, out) and advance(...) "
                             "(redteleop.plants.PlantLike)")
    steps = int(round(duration / dt))
    n_rows = -(-steps // every)  # rows at steps 0, K, 2K, ...
    flat = _flat_signals(controller)
    bound = logfile.max_log_bytes() if max_log_bytes is None else max_log_bytes
    need = _log_bytes(n_rows, tele, controller, flat)
    if need > bound:
        k_min = -(-need * every // bound)
        raise RedteleopError(
            f"simulate: the log of {n_rows:,} rows would take {need / 1e9:.2f} GB, over the {bound / 1e9:.2f} GB "
            f"bound; log every K-th step (log_every={k_min} or more; redteleop run --log-every {k_min}), "
            "or raise the bound (max_log_bytes, REDTELEOP_MAX_LOG_BYTES)")
    controller.reset(q.copy(), v.copy(), t0)
    signals = getattr(controller, "signals", None)

    nv = tele.nv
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
    # force row, and the paper's controller writes its torque and all its signals into a
    # row of a small buffer (step_into), copied into the per-signal arrays every _CHUNK
    # rows: each signal is one contiguous array and the log is never copied whole.
    scratch = n_rows  # the extra last row of T/FF/TAU: where unlogged steps write
    if every == 1:
        Qs, Vs = np.empty((steps + 1, nv)), np.empty((steps + 1, nv))
        state = None
    else:
        Qs, Vs = np.empty((n_rows, nv)), np.empty((n_rows, nv))
        state = (np.empty((2, nv)), np.empty((2, nv)))
        state[0][0], state[1][0] = q, v
    Qs[0], Vs[0] = q, v
    T, FF = np.empty(n_rows), np.zeros((n_rows + 1, nv))
    rows: dict[str, np.ndarray] = {"t": T, "q": Qs[:n_rows], "v": Vs[:n_rows], "F": FF}
    TAU = SIG = None
    columns: tuple = ()
    if flat:
        SIG = np.empty((min(_CHUNK, n_rows) + 1, controller.output_size))
        sig_scratch = len(SIG) - 1
        columns = tuple(controller.outputs.items())   # the torque and every signal
        for key, where in columns:
            rows[key] = np.empty((n_rows,) + SIG[0, where].shape)
    else:
        rows["tau"] = TAU = np.empty((n_rows + 1, nv))
    flushed = 0  # flat: rows [0, flushed) copied out of SIG

    def flush(upto: int) -> None:
        nonlocal flushed
        if flat and upto > flushed:
            for key, where in columns:
                rows[key][flushed:upto] = SIG[:upto - flushed, where]
            flushed = upto

    # a plant's own per-step signals (MujocoPlant: the contact force at the slave's tool):
    # ``plant.log_keys`` names attributes that hold the values of the last advance
    if callable(getattr(plant, "reset", None)):
        plant.reset()  # a plant with state of its own (MuJoCo's MjData) starts each run afresh
    plant_keys = tuple(getattr(plant, "log_keys", ()))
    clash = sorted(set(plant_keys) & (set(rows) | set(BASE_KEYS) | set(DERIVED_KEYS)))
    if clash:
        raise RedteleopError(f"simulate: the plant's log_keys {clash} are already log keys")
    plant_rows = tuple((key, rows.setdefault(key, np.zeros((n_rows + 1,) + np.shape(getattr(plant, key)))))
                       for key in plant_keys)

    sig_keys: tuple = ()
    need_x = not flat
    arm_data = tuple(a.create_data() for a in tele.arms) if need_x else ()
    step, force_into, advance = controller.step, plant.force_into, plant.advance
    step_into = controller.step_into if flat else None  # flat: the log's rows are its output

    def log_so_far(k: int) -> Log:
        """The rows of the steps before step k (views: no copy)."""
        done = -(-k // every)
        flush(done)
        return Log({key: arr[:done] for key, arr in rows.items()}, _meta(), tele)

    def _meta() -> dict:
        out = {"dt": dt, "duration": duration, "t0": t0, "steps": steps, "log_every": every,
               "controller": type(controller).__name__, "versions": versions(),
               "teleoperator": {"master": str(tele.master.spec.file), "slave": str(tele.slave.spec.file),
                                "task": tele.task,
                                "bases": [b.homogeneous.tolist() for b in (tele.master.base, tele.slave.base)]},
               "robot_files": {a.spec.name: a.spec.file.read_text() for a in tele.arms}}
        if hasattr(controller, "backend"):
            out["backend"] = controller.backend
        if hasattr(controller, "gains"):
            g = controller.gains
            out["gains"] = g.to_dict() if hasattr(g, "to_dict") else str(g)
        for key in ("reflection", "motion_scale", "clutch_ramp"):
            if hasattr(controller, key):
                out[key] = getattr(controller, key)
        if getattr(controller, "limits", None) is not None and hasattr(controller.limits, "to_dict"):
            out["safety"] = controller.limits.to_dict()
        run_meta = getattr(controller, "run_meta", None)   # e.g. the channel's packet counts
        if callable(run_meta):
            out.update(run_meta())
        out.update(meta or {})
        return out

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
            else:
                j = scratch
            if flat:
                tau = step_into(t, q, v, SIG[j - flushed if logged else sig_scratch])  # into the log
            else:
                tau = step(t, q, v)
                if not (type(tau) is np.ndarray and tau.dtype == np.float64 and tau.shape == (nv,)):
                    tau = np.asarray(tau, dtype=float)
                    if tau.shape != (nv,):
                        raise ShapeError(f"controller.step returned shape {tau.shape}, expected ({nv},)")
            F = force_into(t, q, v, FF[j])
            if not flat:
                if k == 0:
                    sig0 = signals() if signals is not None else {}
                    for key, val in sig0.items():
                        rows[key] = np.empty((n_rows + 1,) + np.shape(val))
                    if "x" not in rows:
                        rows["x"] = np.empty((n_rows + 1, 2 * tele.m))
                    sig_keys = tuple(sig0)
                    need_x = "x" not in sig_keys
                if logged:
                    TAU[j] = tau
                    if sig_keys:
                        sig = signals()
                        for key in sig_keys:
                            rows[key][j] = sig[key]
                    if need_x:
                        rows["x"][j] = np.concatenate([tele.arm_terms(i, arm_data[i], q[s], v[s]).x
                                                       for i, s in enumerate(tele.slices)])
            if state is None:
                q_next, v_next = Qs[k + 1], Vs[k + 1]
            else:
                q_next, v_next = state[0][(k + 1) & 1], state[1][(k + 1) & 1]
            status = advance(q, v, tau, F, dt, vmax, tmax, q_next, v_next)
            for key, row in plant_rows:
                row[j] = getattr(plant, key)
            if status == 1:
                if not np.isfinite(tau).all():
                    raise DivergenceError(f"t = {t:.4f} s (step {k}): non-finite torque", step=k, time=t,
                                          quantity="tau")
                i = int(np.flatnonzero(np.abs(tau) > tmax)[0])
                raise DivergenceError(
                    f"t = {t:.4f} s (step {k}): |tau[{i}]| = {abs(tau[i]):.3g} N m exceeds {torque_factor:g} x "
                    f"the effort limit {tele.effort_limit[i]:.3g}", step=k, time=t, quantity=f"tau[{i}]")
            q, v = q_next, v_next
            if status:
                if not (np.isfinite(q).all() and np.isfinite(v).all()):
                    raise DivergenceError(f"t = {t + dt:.4f} s (step {k + 1}): non-finite state", step=k + 1,
                                          time=t + dt, quantity="q/v")
                i = int(np.flatnonzero(np.abs(v) > vmax)[0])
                raise DivergenceError(
                    f"t = {t + dt:.4f} s (step {k + 1}): |v[{i}]| = {abs(v[i]):.3g} rad/s exceeds "
                    f"{velocity_factor:g} x the velocity limit {tele.velocity_limit[i]:.3g}",
                    step=k + 1, time=t + dt, quantity=f"v[{i}]")
            if flat and logged and j + 1 - flushed == sig_scratch:
                flush(j + 1)
            if monitor is not None:
                monitor(k, t + dt, q)
            if bar is not None and (k + 1) % chunk == 0:
                bar.update(chunk)
    except (RedteleopError, KeyboardInterrupt) as err:
        # keep every complete row (rows before the failing step, plus that step's row if
        # it was written: the state at the failure is what a user wants to see); an
        # interrupt can land anywhere in a step, so its row is dropped
        done = k + 1 if isinstance(err, DivergenceError) and err.quantity.startswith(("tau", "q", "v")) else k
        err.log = log_so_far(done)
        if getattr(err, "step", -1) < 0:
            err.step = k
            err.time = t
        raise
    finally:
        if bar is not None:
            bar.close()
    flush(n_rows)
    rows["F"] = FF[:n_rows]
    for key in ("tau", *sig_keys, "x") if not flat else ():
        rows[key] = rows[key][:n_rows]
    for key, _ in plant_rows:
        rows[key] = rows[key][:n_rows]
    return Log(rows, _meta(), tele)
