"""A log's series as the panels draw them: thinned to the rows a panel can show, and the
running statistics taken over every step before thinning."""

from __future__ import annotations

from typing import Mapping

import numpy as np

#: Rows a time-series panel draws at most: a panel is ~700 px wide, and legend placement
#: and rendering cost grows with the vertices.
MAX_POINTS = 3000


class Thinned(Mapping):
    """Every ``stride``-th row of a log (the last one kept), sliced on access."""

    def __init__(self, log: Mapping, max_points: int = MAX_POINTS):
        self._log = log
        self.meta = getattr(log, "meta", {}) or {}
        K = len(np.asarray(log["t"]))
        stride = max(int(np.ceil(K / max_points)), 1)
        self._rows = np.unique(np.r_[np.arange(0, K, stride), K - 1]) if K else np.arange(0)

    @property
    def full(self) -> Mapping:
        return self._log

    @property
    def rows(self) -> np.ndarray:
        return self._rows

    def __getitem__(self, key):
        return np.asarray(self._log[key])[self._rows]

    def __iter__(self):
        return iter(self._log)

    def __len__(self) -> int:
        return len(self._log)

    def __contains__(self, key) -> bool:
        return key in self._log


def running_rms(y: np.ndarray, width: int) -> np.ndarray:
    """Trailing root mean square over ``width`` samples (NaN until there are ``width``)."""
    if width <= 1 or len(y) < width:
        return y
    c = np.cumsum(np.concatenate([[0.0], y * y]))
    out = np.sqrt(np.maximum(c[width:] - c[:-width], 0.0) / width)
    return np.concatenate([np.full(width - 1, np.nan), out])


def running_mean(y: np.ndarray, width: int) -> np.ndarray:
    """Trailing mean over ``width`` rows along axis 0 (the first rows: over what there is)."""
    if width <= 1 or len(y) < 2:
        return y
    c = np.cumsum(np.concatenate([np.zeros((1,) + y.shape[1:]), y]), axis=0)
    k = np.arange(1, len(y) + 1)
    lo = np.maximum(k - width, 0)
    return (c[k] - c[lo]) / (k - lo).reshape((-1,) + (1,) * (y.ndim - 1))


def on_intervals(t: np.ndarray, on: np.ndarray, gap: float) -> list[tuple[float, float]]:
    """The [start, end] times where ``on`` holds, intervals closer than ``gap`` merged."""
    if not on.any():
        return []
    edges = np.flatnonzero(np.diff(np.r_[0, on.astype(np.int8), 0]))
    out: list[list[float]] = []
    for a, b in zip(edges[::2], edges[1::2]):
        t0, t1 = float(t[a]), float(t[min(b, len(t) - 1)])
        if out and t0 - out[-1][1] <= gap:
            out[-1][1] = t1
        else:
            out.append([t0, t1])
    return [(a, b) for a, b in out]
