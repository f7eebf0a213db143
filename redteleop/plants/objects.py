"""Rigid objects for the MuJoCo plant (boxes, planes, spheres), checked on construction.
No MuJoCo needed here: the scenario validation shares these definitions."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._checks import as_array, positive
from ..errors import ScenarioError

#: MuJoCo's defaults for a contact's solref (time constant s, damping ratio) and solimp.
DEFAULT_SOLREF = (0.02, 1.0)
DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
DEFAULT_FRICTION = 1.0       # sliding friction coefficient (MuJoCo's default)
#: The object types and how many ``size`` values each takes (box: 3 edge lengths,
#: sphere: its radius, plane: none).
OBJECT_SIZES = {"box": 3, "plane": 0, "sphere": 1}


def solimp_ok(values) -> bool:
    """MuJoCo's solimp (d0, d_width, width[, midpoint, power]): 3 to 5 finite numbers with
    0 < d0, d_width, midpoint < 1, width > 0, power >= 1."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        return False
    if arr.ndim != 1 or not 3 <= len(arr) <= 5 or not np.isfinite(arr).all():
        return False
    d0, dw, width, mid, power = np.concatenate([arr, DEFAULT_SOLIMP[len(arr):]])
    return bool(0 < d0 < 1 and 0 < dw < 1 and width > 0 and 0 < mid < 1 and power >= 1)


def _vector(value, n: int, name: str) -> np.ndarray:
    try:
        return as_array(value, (n,), name)
    except Exception as err:  # ShapeError / NonFiniteError: an object declaration's problem
        raise ScenarioError(str(err)) from None


class ContactObject(NamedTuple):
    """A rigid object the slave's tool can touch (world frame). ``kind``: ``"box"``
    (``size`` = the full edge lengths, axis-aligned, centred at ``position``),
    ``"sphere"`` (``size`` = [radius]) or ``"plane"`` (the half-space below the plane
    through ``position`` with the given ``normal``; no size). ``friction`` the sliding
    friction coefficient, ``solref``/``solimp`` MuJoCo's contact softness (solimp padded
    to its 5 values with MuJoCo's defaults)."""

    kind: str
    position: np.ndarray
    size: np.ndarray
    normal: np.ndarray
    friction: float
    solref: tuple[float, float]
    solimp: tuple[float, ...]

    @classmethod
    def make(cls, kind: str, position, size=None, normal=(0.0, 0.0, 1.0), friction: float = DEFAULT_FRICTION,
             solref=DEFAULT_SOLREF, solimp=DEFAULT_SOLIMP) -> "ContactObject":
        """A checked object; every problem is a ScenarioError naming the field."""
        if kind not in OBJECT_SIZES:
            raise ScenarioError(f"object type: expected one of {sorted(OBJECT_SIZES)}, got {kind!r}")
        position = _vector(position, 3, f"{kind} position")
        need = OBJECT_SIZES[kind]
        if need:
            if size is None:
                raise ScenarioError(f"{kind} size: required ({'3 edge lengths' if need == 3 else 'the radius'}, m)")
            size = _vector(np.atleast_1d(np.asarray(size, dtype=object)).tolist(), need, f"{kind} size")
            if np.any(size <= 0):
                raise ScenarioError(f"{kind} size: expected positive lengths, got {size.tolist()}")
        elif size is not None:
            raise ScenarioError(f"{kind} size: a plane has no size, got {size!r}")
        else:
            size = np.zeros(0)
        normal = _vector(normal, 3, f"{kind} normal")
        if np.linalg.norm(normal) < 1e-9:
            raise ScenarioError(f"{kind} normal: must be non-zero")
        friction = float(friction)
        if not np.isfinite(friction) or friction < 0:
            raise ScenarioError(f"{kind} friction: expected a number >= 0, got {friction!r}")
        solref = tuple(positive(x, f"{kind} solref", ScenarioError) for x in _vector(solref, 2, f"{kind} solref"))
        if not solimp_ok(solimp):
            raise ScenarioError(f"{kind} solimp: expected 3 to 5 numbers (d0, d_width, width, midpoint, power) with "
                                f"0 < d0, d_width, midpoint < 1, width > 0, power >= 1, got {solimp!r}")
        solimp = tuple(float(x) for x in solimp) + DEFAULT_SOLIMP[len(solimp):]
        return cls(kind, position, size, normal / np.linalg.norm(normal), friction, solref, solimp)
