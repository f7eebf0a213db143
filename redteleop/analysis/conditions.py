"""Offline diagnostic: the sufficient conditions of Theorems 1 and 2 and Remark 2 on a run.

This reads the TRUE forces the plant logged (``log["F"]``, and F_T_bar = S J M^-1 F,
``log["F_T_bar"]``, the truth the task observer (64) estimates). The controller never sees
them: this module is for checking gains after a run (``redteleop run`` prints it, and
``redteleop.tune`` proposes gains from it), never part of the control law.

What is checked, component by component as the RISE proofs use them (the sgn acts on each
component, so each component's bound must be beaten by its own gain):

- Theorem 1 (41): beta_1 > sup|F_dot_j| + sup|F_ddot_j| for every joint j of each arm; also
  for beta_1 + beta_2, the sgn gain (37) applies.
- Theorem 2 (70): beta_3,i > sup|d/dt F_T_bar,i| + sup|d2/dt2 F_T_bar,i| for every row i of
  F_T_bar, per block of rows (e_1, e_2; position, orientation); also for beta_3 + beta_4.
- Remark 2: min over the run of sigma_min(J_f) > delta.
- The explicit-Euler limits ``check_gains`` enforces, with their margins.
- The observers' discretisation (``Gains.observer``; the report records which ran).
  "paper", explicit Euler: 2 > (K_s + 1) dt, 2 > (K_T + 1) dt (above). "implicit",
  backward Euler of the same law (``redteleop.law.observers``): its linear part of (37)
  is stable at any dt (no K_s row; ``check_gains`` still refuses (K_s + 1) dt >= 2 for
  either observer), (64)'s stays explicit (the K_T row); the estimate stays on the
  discrete sliding set (F_hat_k = F_k-1, the sgn term's equivalent value inside (-1, 1),
  nothing switching) while the force changes by less than dt beta per step:
  beta_1 + beta_2 > max|F_j,k - F_j,k-1| / dt per joint, and beta_3 + beta_4 >
  max|F_bar_T,i,k - F_bar_T,i,k-1| / dt per row, on the raw logged truth (one step is
  what the scheme sees, no smoothing). For smooth forces this is implied by Theorems 1
  and 2's conditions (the rate per step is at most sup|F_dot|); a force that jumps (an
  impact) leaves the set for a few steps, and the multiplier, saturated, brings the
  estimate back at rate beta.

The theorems are asymptotic: bounds that hold from some t_1 on give convergence from t_1
(the proofs restarted at t_1; the run shows every signal bounded before it), so the bounds
are measured on the run's last ``tail`` fraction (default half), after the initial
transient, whose rates (an arm released off its pose into a 150 N/m hand) are tens of
times the persistent ones and over by then.

The derivatives are Savitzky-Golay derivatives (cubic, window ``smoothing`` s) of the
logged truth, taken on block means of the rows (about :data:`WINDOW_SAMPLES` blocks per window,
so the cost is one pass over the log whatever the dt: a window of 0.2 s is 20,001 rows at
dt = 1e-5); a block of h s has its response zeros at multiples of 1 / h, exactly the
frequencies that would alias to near 0 Hz, and a gain of 1 - (pi f h)^2 / 6 below 6 Hz
(1 - 4e-5 at 1 Hz for h = 5 ms). They which keep what is slower than about 1.25 / window Hz (6 Hz for the default
0.2 s): the forces' own content (the shipped hands move at <= 0.3 Hz, ramps last >= 1 s).
What they remove is the chatter of the sgn terms (measured at 10-300 Hz on wall-contact):
the forces depend on the arm's velocity (the hand's and the wall's damping), so the
closed loop's chatter shows in F, with second derivatives that grow with beta and with a
shorter window (wall-contact's slave: 70 with a 50 ms window against 0.3 with 0.2 s); it
is a discretisation artefact that the continuous-time bounds (40), (67) do not describe.

Not evaluated: the proofs' other gain conditions are positivity of K_s, K_T, K_N, B_T, C_T,
which ``check_gains`` already enforces; Theorem 4's K_g > 1 / delta_bar has a bound
delta_bar on J_bar_s P J_bar_s^T that vanishes where the sub-task's gradient does (at its
optimum), so it has no finite offline value.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ..law.params import Gains, task_rows
from ..errors import RedteleopError
from ..model import DEFAULT_DELTA

#: Savitzky-Golay window of the force derivatives, s (see the module docstring).
DEFAULT_SMOOTHING = 0.2
#: Fraction of the run (its end) over which the bounds are measured.
DEFAULT_TAIL = 0.5
#: Samples per derivative window after the block means (the rows are averaged in blocks
#: of ``window // WINDOW_SAMPLES``): 41 samples fit a cubic over 0.2 s at 5 ms spacing.
WINDOW_SAMPLES = 41
#: A soft wall stiffer than this (N/m) has impact force rates beyond the defaults' bound
#: (shipped: wall-contact 400 N/m holds, stiff-contact 20,000 N/m does not).
STIFF_WALL = 5000.0


class Condition(NamedTuple):
    """One sufficient condition ``lhs > rhs`` evaluated on a run; ``margin = lhs - rhs``
    (in the condition's units), ``where`` names the binding component."""

    name: str
    theorem: str
    lhs: float
    rhs: float
    margin: float
    held: bool
    where: str
    #: Why a violated condition is expected on this run (an assumption of the theorem the
    #: run does not meet, :func:`explain`); "" when the run gives no reason.
    cause: str = ""


class Bounds(NamedTuple):
    """Measured sup|x_dot| + sup|x_ddot| per component of the joint forces F (2n) and of
    F_T_bar (2m), the smallest sigma_min(J_f) of the run, and the largest raw rate per
    step max|x_k - x_k-1| / dt of F and F_T_bar (the implicit observer's condition)."""

    F: np.ndarray
    F_T_bar: np.ndarray
    sigma_min: float
    F_step: np.ndarray | None = None
    F_T_bar_step: np.ndarray | None = None


class Report(list):
    """The conditions (a list of :class:`Condition`) and the observer's discretisation
    they were evaluated for (``Gains.observer``)."""

    def __init__(self, rows: Any = (), observer: str = "paper"):
        super().__init__(rows)
        self.observer = observer


#: How each observer discretisation is named in the report.
OBSERVER_LABELS = {"paper": "paper: explicit Euler of (37), (64), the law as written",
                   "implicit": "implicit: backward Euler of (37), (64), the sgn solved at each sample"}


def recorded_gains(record: dict[str, Any]) -> Gains:
    """The :class:`Gains` a log's metadata records (``log.meta["gains"]``). A record without
    ``observer`` was made before that option existed, by the explicit law: "paper"."""
    return Gains.from_dict({"observer": "paper", **record})


def _condition(name, theorem, lhs, rhs, where="") -> Condition:
    lhs, rhs = float(lhs), float(rhs)
    return Condition(name, theorem, lhs, rhs, lhs - rhs, bool(lhs > rhs), where)


def rate_bound(signal: np.ndarray, dt: float, smoothing: float = DEFAULT_SMOOTHING, start: int = 0) -> np.ndarray:
    """sup|x_dot| + sup|x_ddot| per column of ``signal`` (rows = samples at dt) over rows
    ``start:``, from Savitzky-Golay derivatives over a window of ``smoothing`` s (cubic),
    taken on block means of the rows (module docstring: the cost is one pass over the rows)."""
    signal = np.asarray(signal, dtype=float)
    window = int(round(smoothing / dt)) | 1  # odd
    if window < 5:
        raise RedteleopError(f"smoothing = {smoothing:g} s is under 5 steps of dt = {dt:g} s")
    if len(signal) < window:
        raise RedteleopError(f"the run has {len(signal)} steps, fewer than the {window} of the "
                             f"derivative window ({smoothing:g} s); run longer or lower smoothing")
    factor = max(1, window // WINDOW_SAMPLES)
    if factor > 1:
        # blocks aligned on the last row (the tail's end is the run's end); the first
        # len % factor rows, before the tail, are left out
        skip = len(signal) % factor
        signal = signal[skip:].reshape(-1, factor, *signal.shape[1:]).mean(axis=1)
        start = max(0, start - skip) // factor
        dt *= factor
        # the odd window in blocks, never more blocks than there are (a run just longer than
        # the window has fewer blocks than round(smoothing / dt) | 1)
        window = min(int(round(smoothing / dt)) | 1, len(signal) - 1 + len(signal) % 2)
    d1, d2 = savgol_derivatives(signal, window, dt)
    return np.max(np.abs(d1[start:]), axis=0) + np.max(np.abs(d2[start:]), axis=0)


def step_rate(signal: np.ndarray, dt: float, start: int = 0) -> np.ndarray:
    """max |x_k - x_k-1| / dt per column of ``signal`` over rows ``start:`` (raw: the rate
    per step the implicit observer sees)."""
    x = np.asarray(signal, dtype=float)[start:]
    if len(x) < 2:
        raise RedteleopError("step_rate: fewer than 2 rows")
    return np.max(np.abs(np.diff(x, axis=0)), axis=0) / dt


def savgol_derivatives(signal: np.ndarray, window: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """First and second Savitzky-Golay derivatives (cubic, odd ``window`` rows, rows dt
    apart) of each column of ``signal``: the least-squares cubic of the window centred on
    each row, and at the ends the first and last windows' cubics evaluated at those rows
    (as ``scipy.signal.savgol_filter(..., mode="interp")``, which ``tests/analysis/test_conditions.py``
    compares it with; scipy.signal is not imported for it: it takes seconds, scipy.stats
    with it, on every ``run`` and ``summary``)."""
    y = np.asarray(signal, dtype=float)
    y2 = y.reshape(len(y), -1)
    half = window // 2
    x = np.arange(-half, half + 1) * dt
    fit = np.linalg.pinv(np.vander(x, 4, increasing=True))   # window samples -> c0 + c1 x + c2 x^2 + c3 x^3
    coef = np.lib.stride_tricks.sliding_window_view(y2, window, axis=0) @ fit.T  # (rows - 2 half, columns, 4)
    d1, d2 = np.empty_like(y2), np.empty_like(y2)
    d1[half:len(y2) - half], d2[half:len(y2) - half] = coef[..., 1], 2.0 * coef[..., 2]
    for rows, c, at in ((slice(0, half), coef[0], x[:half]), (slice(len(y2) - half, len(y2)), coef[-1], x[half + 1:])):
        at = at[:, None]
        d1[rows] = c[:, 1] + 2.0 * c[:, 2] * at + 3.0 * c[:, 3] * at * at
        d2[rows] = 2.0 * c[:, 2] + 6.0 * c[:, 3] * at
    return d1.reshape(y.shape), d2.reshape(y.shape)


def measure_bounds(log, smoothing: float = DEFAULT_SMOOTHING, tail: float = DEFAULT_TAIL) -> Bounds:
    """The bounds (40), (67) measured on the last ``tail`` fraction of a run's logged truth
    (offline; see the module). sigma_min is the run's smallest, start included."""
    if not 0.0 < tail <= 1.0:
        raise RedteleopError(f"tail must be a fraction of the run in (0, 1], got {tail!r}")
    for key in ("t", "F", "F_T_bar"):
        if key not in log:
            raise RedteleopError(f"the log has no {key!r}: the condition report needs the logged forces")
    t = log["t"]
    if len(t) < 2:
        raise RedteleopError("the log has fewer than 2 steps")
    dt = float(t[1] - t[0])  # the rows' spacing: the control step times log_every
    sigma = float(np.min(log["sigma_min"])) if "sigma_min" in log else float("nan")
    # the derivatives over the whole run (no edge effects at the tail's start), then the tail
    k0 = min(int(round((1.0 - tail) * len(t))), len(t) - 2)
    F, F_T_bar = log["F"], log["F_T_bar"]
    return Bounds(rate_bound(F, dt, smoothing, k0), rate_bound(F_T_bar, dt, smoothing, k0), sigma,
                  step_rate(F, dt, k0), step_rate(F_T_bar, dt, k0))


def row_labels(m: int) -> list[str]:
    """Names of the 2m rows of s_T and F_T_bar, e.g. "e2 orientation y"."""
    axes = "xyz"
    return [f"{'e1' if i < m else 'e2'} {kind} {axes[(i % m) % 3]}" for i, kind in enumerate(task_rows(m))]


def row_blocks(m: int):
    """(label, row indices) of the blocks of s_T: e_1 / e_2, position / orientation."""
    kinds = task_rows(m)
    for half, rows in (("e1", range(m)), ("e2", range(m, 2 * m))):
        for kind in dict.fromkeys(kinds):
            idx = [i for i in rows if kinds[i] == kind]
            if idx:
                yield f"{half} {kind}", np.array(idx)


def conditions(gains: Gains, bounds: Bounds, n: tuple[int, int], m: int, dt: float,
               delta: float) -> Report:
    """Every condition for ``gains`` against measured ``bounds`` (arms of n joints, task
    dimension m, step dt, Remark 2's delta), for the observer ``gains.observer``."""
    implicit = gains.observer == "implicit"
    out = Report(observer=gains.observer)
    # Theorem 1 (41), per joint; the worst joint of each arm is the binding one.
    for arm, s in (("master", slice(0, n[0])), ("slave", slice(n[0], n[0] + n[1]))):
        b = bounds.F[s]
        j = int(np.argmax(b))
        for label, lhs in (("beta1", gains.beta1), ("beta1 + beta2", gains.beta1 + gains.beta2)):
            out.append(_condition(f"{label} > sup|F_dot| + sup|F_ddot| ({arm} joints)",
                                  "Theorem 1 (41)" if label == "beta1" else "Theorem 1, sgn gain of (37)",
                                  lhs, b[j], f"{arm} joint {j + 1}"))
    # Theorem 2 (70), per row of F_T_bar; per block, the row with the least margin.
    beta3, beta4 = gains.diagonal("beta3", m), gains.diagonal("beta4", m)
    labels = row_labels(m)
    for block, idx in row_blocks(m):
        for label, beta in (("beta3", beta3), ("beta3 + beta4", beta3 + beta4)):
            i = idx[int(np.argmin(beta[idx] - bounds.F_T_bar[idx]))]
            out.append(_condition(f"{label} > sup|dF_T_bar| + sup|d2F_T_bar| ({block})",
                                  "Theorem 2 (70)" if label == "beta3" else "Theorem 2, sgn gain of (64)",
                                  beta[i], bounds.F_T_bar[i], labels[i]))
    if implicit and bounds.F_step is not None:
        out.extend(_sliding_set_conditions(gains, bounds, n, m))
    if np.isfinite(bounds.sigma_min):
        out.append(_condition("min sigma_min(J_f) > delta", "Remark 2", bounds.sigma_min, delta))
    # Explicit Euler at dt: the margin to the limit check_gains enforces (the implicit joint
    # observer's linear part is backward Euler, stable at any dt).
    for name, rate in (("Ks", gains.Ks + 1.0), ("K_T", gains.K_T + 1.0), ("K_N", gains.K_N)):
        if implicit and name == "Ks":
            continue
        plus = " + 1" if name != "K_N" else ""
        out.append(_condition(f"2 > ({name}{plus}) dt", "explicit Euler", 2.0, rate * dt))
    B, C = gains.diagonal("B_T", m), gains.diagonal("C_T", m)
    worst = max(float(np.max(np.abs(1.0 + dt * np.roots([1.0, b, c])))) for b, c in zip(B, C))
    out.append(_condition("1 > |1 + dt lambda(B_T, C_T)|", "explicit Euler", 1.0, worst))
    return out


def _sliding_set_conditions(gains: Gains, bounds: Bounds, n: tuple[int, int], m: int) -> list[Condition]:
    """The implicit observers' discrete sliding set (module docstring), on the raw rates
    per step: per arm, the worst joint; per block of rows, the row with the least margin."""
    assert bounds.F_step is not None and bounds.F_T_bar_step is not None
    out = []
    for arm, s in (("master", slice(0, n[0])), ("slave", slice(n[0], n[0] + n[1]))):
        b = bounds.F_step[s]
        j = int(np.argmax(b))
        out.append(_condition(f"beta1 + beta2 > max|F_k - F_k-1| / dt ({arm} joints)",
                              "implicit (37), sliding set", gains.beta1 + gains.beta2, b[j], f"{arm} joint {j + 1}"))
    beta = gains.diagonal("beta3", m) + gains.diagonal("beta4", m)
    labels = row_labels(m)
    for block, idx in row_blocks(m):
        i = idx[int(np.argmin(beta[idx] - bounds.F_T_bar_step[idx]))]
        out.append(_condition(f"beta3 + beta4 > max|dF_T_bar per step| / dt ({block})",
                              "implicit (64), sliding set", beta[i], bounds.F_T_bar_step[i], labels[i]))
    return out


def condition_report(log: Any, tele: Any = None, gains: Gains | None = None, smoothing: float = DEFAULT_SMOOTHING,
                     delta: float | None = None, tail: float = DEFAULT_TAIL) -> Report:
    """The conditions of Theorems 1 and 2, Remark 2 and explicit Euler on a run's log.

    OFFLINE DIAGNOSTIC: it reads the true forces the plant logged, which the controller
    never sees. ``gains`` default to the ones the log records (``log.meta["gains"]``);
    ``tele`` to the log's teleoperator; ``delta`` to the guard the run recorded
    (``log.meta["teleoperator"]["delta"]``), for older logs the scenario's ``limits.delta``
    or the teleoperator's (the default delta for a loaded log without a scenario)."""
    if gains is None:
        recorded = log.meta.get("gains")
        if not isinstance(recorded, dict):
            raise RedteleopError("the log records no paper gains; pass gains=")
        gains = recorded_gains(recorded)
    if delta is None:  # the guard the run used (absolute or relative to the homes), as it recorded it
        delta = log.meta.get("teleoperator", {}).get("delta")
    if delta is None:  # an older log (a teleoperator rebuilt from it has delta 0): the scenario's
        delta = log.meta.get("scenario", {}).get("limits", {}).get(
            "delta", DEFAULT_DELTA if tele is None else tele.delta)
    if tele is None:
        tele = log.teleoperator()
    bounds = measure_bounds(log, smoothing, tail)
    report = conditions(gains, bounds, tuple(tele.n), tele.m, control_dt(log), float(delta))
    return explain(report, log, tail)


def control_dt(log: Any) -> float:
    """The control step a run used: the ``dt`` its metadata records (not the rows' spacing,
    which is ``log_every`` steps), else the rows' spacing over the recorded ``log_every``."""
    meta = getattr(log, "meta", {})
    if "dt" in meta:
        return float(meta["dt"])
    return float(log["t"][1] - log["t"][0]) / int(meta.get("log_every", 1))


#: The conditions that bound the forces' rates (Assumption 2 with Theorems 1 and 2).
_FORCE_RATE = ("Theorem 1", "Theorem 2", "implicit (37)", "implicit (64)")


def known_causes(log: Any, tail: float = DEFAULT_TAIL) -> list[str]:
    """What in this run breaks an assumption of Theorems 1 and 2, read from its metadata:
    contact that is not a smooth force (Assumption 2: bounded F_dot, F_ddot), an input the
    law does not model (a network's delay, loss and passivity damper), a measured window
    that includes the operator's ramp or a clutch change. Empty when the theory applies."""
    meta = getattr(log, "meta", {})
    sc = meta.get("scenario") or {}
    causes = []
    if sc.get("plant") == "mujoco" and sc.get("objects"):
        causes.append("rigid contact is not a smooth force (Assumption 2)")
    env = sc.get("environment") or {}
    if env.get("type") == "wall" and float(env.get("stiffness", 0.0)) > STIFF_WALL:
        causes.append(f"a stiff wall ({float(env['stiffness']):g} N/m): its impact's force rates are beyond "
                      "Assumption 2's bounds the defaults are sized for")
    channel = meta.get("channel") or sc.get("channel")
    if channel:
        if (channel.get("passivity") if isinstance(channel, dict) else False) or sc.get("channel", {}).get("passivity"):
            causes.append("the passivity damper is an input the law does not model")
        else:
            causes.append("the network's delay and loss are not in the law's model")
    t = log["t"]
    start = float(t[min(int(round((1.0 - tail) * len(t))), len(t) - 1)])
    op = sc.get("operator") or {}
    ramp = float(op.get("ramp", 1.0)) if op.get("type", "spring") == "spring" else 0.0
    if start < ramp:
        causes.append(f"the measured window (t >= {start:.3g} s) includes the operator's {ramp:g} s ramp: "
                      f"run {ramp / (1.0 - tail):g} s or longer")
    clutch = sc.get("clutch") or {}
    if any(b > start - float(clutch.get("ramp", 1.0)) for _, b in clutch.get("declutched", [])):
        causes.append("the measured window includes a clutch change")
    return causes


def explain(report: Report, log: Any, tail: float = DEFAULT_TAIL) -> Report:
    """``report`` with each violated force-rate condition's :attr:`Condition.cause` set
    from :func:`known_causes` (the other conditions do not depend on the forces)."""
    causes = "; ".join(known_causes(log, tail))
    return Report([c._replace(cause=causes) if not c.held and c.theorem.startswith(_FORCE_RATE) and causes else c
                   for c in report], observer=report.observer)


def all_held(report: list[Condition]) -> bool:
    return all(c.held for c in report)


def format_conditions(report: list[Condition], title: str = "conditions (offline diagnostic: "
                      "reads the logged true forces, which the controller never sees)") -> str:
    """The report as a plain-text table: one line per condition, held or VIOLATED."""
    lines = [title] if title else []
    observer = getattr(report, "observer", None)
    if observer is not None:
        lines.append(f"observer {OBSERVER_LABELS.get(observer, observer)}")
    lines.append(f"{'':9s} {'condition':58s} {'lhs':>10s} {'rhs':>10s} {'margin':>10s}  {'theorem':30s} where")
    for c in report:
        flag = "held" if c.held else "VIOLATED"
        line = f"{flag:9s} {c.name:58s} {c.lhs:10.4g} {c.rhs:10.4g} {c.margin:10.3g}  {c.theorem:30s} {c.where}"
        lines.append(line + (f"  (expected: {c.cause})" if not c.held and c.cause else ""))
    bad = sum(not c.held for c in report)
    known = sum(not c.held and bool(c.cause) for c in report)
    tail = f", {bad} violated" if bad else ""
    if known:
        tail += f" ({known} with a stated cause: the theorems' assumptions do not hold on this run)"
    lines.append(f"{len(report) - bad} of {len(report)} held"
                 + (f" (observer {observer})" if observer is not None else "") + tail)
    return "\n".join(lines)
