"""Input checks that turn bad arrays into errors that name the problem."""

from __future__ import annotations

import numpy as np

from .errors import GainError, NonFiniteError, ShapeError


def as_array(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``value`` as a float64 array of exactly ``shape``, finite, or a clear error."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ShapeError(f"{name}: expected a numeric array of shape {shape}, got {type(value).__name__}") from err
    if arr.shape != tuple(shape):
        raise ShapeError(f"{name}: expected shape {tuple(shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr.ravel()))
        raise NonFiniteError(f"{name}: non-finite value (NaN or inf) at index {bad[:5].tolist()}")
    return arr


def positive(value: float, name: str, error: type[Exception] = GainError) -> float:
    """``value`` as a finite float > 0, or ``error`` naming it."""
    try:
        f = float(value)
    except (TypeError, ValueError) as err:
        raise error(f"{name}: expected a positive number, got {value!r}") from err
    if not np.isfinite(f) or f <= 0.0:
        raise error(f"{name}: expected a positive number, got {value!r}")
    return f


def unit(value, name: str, error: type[Exception] = GainError) -> np.ndarray:
    """``value`` as a unit 3-vector (normalised), or ``error`` naming it when it is not 3
    finite numbers or is zero."""
    v = as_array(value, (3,), name)
    norm = float(np.linalg.norm(v))
    if norm < 1e-9:
        raise error(f"{name} must be a non-zero vector")
    return v / norm
