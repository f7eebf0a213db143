"""The felt ripple of a run: the high-frequency content of a logged signal.

The sgn terms of the observers (37), (64), integrated explicitly (``Gains.observer =
"paper"``), switch at the sampling rate; what the operator's hand and the arms feel of
that is the part of a torque or force faster than the task's own content. It is measured as the RMS of the signal
minus its centred moving average over ``window`` (20 ms by default: it passes the
task's content, below about 10 Hz, nearly untouched, and keeps what is faster than about
50 Hz, the chatter at up to half the sampling rate), per column, over the rows from
``start`` on where the whole window lies within the signal (the moving average runs over
the whole signal, so a late window has no edge at its start; the last half window has
no centred average and is left out).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

from ..errors import RedteleopError

#: The moving average's length, s.
RIPPLE_WINDOW = 0.02


def ripple_rms(signal, dt: float, start: int = 0, window: float = RIPPLE_WINDOW) -> np.ndarray:
    """The high-frequency RMS of each column of ``signal`` (rows = samples dt apart): the
    RMS over rows ``start:`` of the signal minus its centred moving average over
    ``window`` s (an odd number n of samples, at least 3), the first and last n // 2 rows
    left out (their window is not within the signal)."""
    x = np.asarray(signal, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if not (np.isfinite(dt) and dt > 0.0):
        raise RedteleopError(f"ripple_rms: dt must be a positive number of seconds, got {dt!r}")
    n = max(int(round(window / dt)) | 1, 3)
    if len(x) < n:
        raise RedteleopError(f"ripple_rms: {len(x)} samples, fewer than the {n} of the {window:g} s window")
    half = n // 2
    hf = x - uniform_filter1d(x, size=n, axis=0, mode="nearest")
    tail = hf[max(int(start), half):len(x) - half]
    return np.sqrt(np.mean(np.square(tail), axis=0)) if len(tail) else np.full(x.shape[1], np.nan)


def ripple_metrics(log, tele, late: float = 0.25) -> dict[str, float]:
    """The felt ripple over the last ``late`` of a run's rows: the largest
    :func:`ripple_rms` over the master's joints of its torque (N m, what the operator's
    hand holds) and over the slave's, and over the axes of the reflected tool-point force
    f_hat_e (N: the force rows of the slave half of the logged ``f_hat``, the estimate
    force feedback sends to the master). Empty for a log without ``tau`` or with fewer
    rows than the window, and for rows logged more than a fifth of the window apart
    (``log_every`` > 1 at a coarse dt: the chatter is then aliased, not measured)."""
    if "tau" not in log or "t" not in log or len(log["t"]) < 2:
        return {}
    t = log["t"]
    dt = float(t[1] - t[0])
    steps = len(t)
    n1, m = tele.n[0], tele.m
    k0 = min(int((1.0 - late) * steps), steps - 1)
    window = int(round(RIPPLE_WINDOW / dt)) | 1
    if window < 5 or steps < window:
        return {}
    tau = log["tau"]
    out = {"tau_master_ripple": float(ripple_rms(tau[:, :n1], dt, k0).max()),
           "tau_slave_ripple": float(ripple_rms(tau[:, n1:], dt, k0).max())}
    if "f_hat" in log:
        out["f_hat_e_ripple"] = float(ripple_rms(log["f_hat"][:, m:m + 3], dt, k0).max())
    return out
