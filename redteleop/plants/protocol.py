"""What a run loop needs of a plant (:class:`PlantLike`), and the plant as the loops drive
it (:class:`PlantPort`): one place that checks a plant and fills in what it may leave out."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..errors import RedteleopError


@runtime_checkable
class PlantLike(Protocol):
    """What ``simulate`` and the real-time loop use of a plant.

    ``force_into`` and ``advance`` are required. ``reset`` (a plant with a state of its own,
    e.g. MuJoCo's MjData, starts each run afresh) and ``log_keys`` (names of attributes that
    hold per-step signals of the last ``advance``, recorded in the log) are optional:
    :func:`port_plant` gives a plant without them a no-op reset and no keys."""

    def force_into(self, t: float, q: np.ndarray, v: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The hidden forces F = [F_H; F_E] (joint space, both arms) at (t, q, v), written
        into ``out`` (the log's row) and returned. A plant whose environment force comes
        out of its own step (contact) may add it to ``out`` in :meth:`advance`."""

    def advance(self, q, v, tau, F, dt: float, v_max, tau_max, q_next, v_next) -> int:
        """Advance (q, v) by dt under the torque tau and F into (q_next, v_next): STEP_OK;
        TORQUE_EXCEEDED, a torque is non-finite or above ``tau_max`` (nothing integrated);
        STATE_EXCEEDED, the new state is non-finite or a joint speed is above ``v_max``."""

    def reset(self) -> None:
        """Start a run afresh (optional)."""

    log_keys: tuple[str, ...]


def _no_reset() -> None:
    return None


class PlantPort(NamedTuple):
    """A plant as the run loops drive it: its two step methods, its reset and its log keys,
    each present (:func:`port_plant`)."""

    plant: Any
    force_into: Callable[..., np.ndarray]
    advance: Callable[..., int]
    reset: Callable[[], None]
    log_keys: tuple[str, ...]

    def value(self, key: str) -> Any:
        """The plant's current value of one of its log keys."""
        return getattr(self.plant, key)


def port_plant(plant: Any, who: str = "simulate") -> PlantPort:
    """``plant`` checked (``force_into`` and ``advance`` callable; ``reset`` callable and
    ``log_keys`` a sequence of names, where given), with the optional members filled in; a
    RedteleopError that names what is wrong otherwise. The only place that looks for the
    optional members."""
    if isinstance(plant, PlantPort):
        return plant
    missing = [name for name in ("force_into", "advance") if not callable(getattr(plant, name, None))]
    if missing:
        raise RedteleopError(f"{who}: plant {plant!r} has no force_into(t, q, v, out) and advance(...) "
                             "(redteleop.plants.PlantLike)")
    reset = getattr(plant, "reset", None)
    if reset is not None and not callable(reset):
        raise RedteleopError(f"{who}: the plant's reset must be a method, got {reset!r}")
    keys = getattr(plant, "log_keys", ())
    if isinstance(keys, str) or not all(isinstance(k, str) for k in keys):
        raise RedteleopError(f"{who}: the plant's log_keys must be a tuple of attribute names, got {keys!r}")
    return PlantPort(plant, plant.force_into, plant.advance, reset or _no_reset, tuple(keys))
