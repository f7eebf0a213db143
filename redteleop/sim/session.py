"""Recorded sessions of a person at the master, replayed as scenarios.

``redteleop teleop`` (``redteleop.realtime``) saves a session: the usual log plus, per
step, the hand target (``hand``) and the commands in effect (``command``: clutch engaged,
k_f, k_p); its metadata records the scenario with ``[operator] type = "recorded"``,
``file = <the log>`` (:func:`recorded_scenario`). Such a scenario replays the session in
``simulate`` (``redteleop run --from SESSION.npz``, or any scenario with ``--set
operator.type=recorded --set operator.file=SESSION.npz``): the operator is the person's
virtual coupling reading the recorded target of each step (:func:`recorded_operator`, the
``recorded`` builder of ``redteleop.sim.scenario.OPERATORS``), and
:class:`SessionSchedule` applies the recorded commands at the same steps, so the replay's
torques are the session's bit for bit (same scenario, same backend). Swept over gains,
delay or robots, it is a recorded human demonstration driving other controllers.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import LogError, ScenarioError
from ..forces.coupling import VirtualCoupling
from ..model import Teleoperator
from .schema import check_operator_keys  # noqa: F401  (re-exported: the session keys' rule)
from .simulation import Log

#: The [operator] keys a coupling takes, and their defaults.
COUPLING_KEYS = {"stiffness": 300.0, "damping": 20.0, "rotational_stiffness": 2.0, "rotational_damping": 0.2}
#: The [operator] keys only a recorded operator has.


def coupling_options(op: dict) -> dict:
    """The coupling's keywords from an [operator] table (the hand spring's stiffness and
    damping carry over from a scripted operator: the same hand)."""
    return {key: float(op.get(key, default)) for key, default in COUPLING_KEYS.items()}


def recorded_scenario(scenario: dict, path: str | Path, duration: float) -> dict:
    """``scenario`` with its operator replaced by the session recorded in ``path``, of
    ``duration`` s (a replay runs min(duration, the session's length))."""
    sc = copy.deepcopy(scenario)
    sc["duration"] = float(duration)
    op = sc.get("operator", {})
    sc["operator"] = {"type": "recorded", "file": str(Path(path).resolve()), **coupling_options(op)}
    clutch = sc.get("clutch")
    if clutch is not None:   # the person's own clutch presses replace a scheduled one
        clutch.pop("declutched", None)
        if not clutch:
            del sc["clutch"]
    return sc


class Session:
    """A recorded session: per step the hand target (K x 3, or K x 6 in the pose task) and
    the commands (K x 3: engaged, k_f, k_p), at ``dt`` from ``t0``."""

    def __init__(self, hand: np.ndarray, command: np.ndarray, dt: float, t0: float, task: str,
                 path: Path | None = None) -> None:
        self.hand, self.command, self.dt, self.t0, self.task, self.path = hand, command, dt, t0, task, path

    @property
    def steps(self) -> int:
        return len(self.hand)

    @classmethod
    def load(cls, path: str | Path) -> "Session":
        """The session in a saved log; a missing file, a log without a session or a
        malformed one is a ScenarioError naming the [operator] file."""
        path = Path(path)
        if not path.is_file():
            raise ScenarioError(f"scenario key [operator] file: no session file {path}")
        try:
            log = Log.load(path)
        except LogError as err:
            raise ScenarioError(f"scenario key [operator] file: {err}") from None
        for key in ("hand", "command", "t"):
            if key not in log:
                raise ScenarioError(f"scenario key [operator] file: {path} holds no recorded session "
                                    f"(no '{key}' array; record one with redteleop teleop --record)")
        hand, command = np.asarray(log["hand"], dtype=float), np.asarray(log["command"], dtype=float)
        if hand.ndim != 2 or command.shape != (len(hand), 3) or not len(hand):
            raise ScenarioError(f"scenario key [operator] file: {path}: malformed session (hand {hand.shape}, "
                                f"command {command.shape})")
        task = (log.meta.get("teleoperator") or {}).get("task", "position")
        return cls(hand, command, float(log.meta.get("dt", np.nan)), float(log.meta.get("t0", 0.0)), task, path)

    def check_dt(self, dt: float) -> None:
        """The scenario's step must be the session's (its targets are one per step)."""
        if abs(self.dt - dt) > 1e-15:
            raise ScenarioError(f"scenario key [operator] file: the session was recorded at dt = {self.dt:g} s, "
                                f"the scenario's dt is {dt:g} s")


class RecordedCoupling(VirtualCoupling):
    """The virtual coupling of a recorded session: the recorded hand target of each step
    (``session``: the :class:`Session` whose commands the scenario's run applies)."""

    def __init__(self, tele: Teleoperator, session: Session, options: dict) -> None:
        super().__init__(tele.master, pose=tele.task == "pose", targets=session.hand, dt=session.dt,
                         t0=session.t0, **options)
        self.session = session


def recorded_operator(tele: Teleoperator, table: dict, scene: dict) -> RecordedCoupling:
    """The ``[operator] type = "recorded"`` builder: the session's file loaded, checked
    against the scenario's task, and its hand as the master's force model."""
    file = table.get("file")
    if not file:
        raise ScenarioError("scenario key [operator] file: required for type = \"recorded\" (a session recorded "
                            "by redteleop teleop --record)")
    session = Session.load(file)
    size = 6 if tele.task == "pose" else 3
    if session.hand.shape[1] != size or session.task != tele.task:
        raise ScenarioError(f"scenario key [operator] file: the session was recorded in the {session.task} task, "
                            f"the scenario's task is {tele.task!r}")
    operator = RecordedCoupling(tele, session, coupling_options(table))
    scene["hand"] = operator
    return operator


class SessionSchedule:
    """Applies a session's commands to a controller as a ``simulate`` monitor: after step k
    the commands of row k + 1 (in effect for step k + 1, as in the live loop, which acts
    on an input before the controller step). Row 0 is what the session started with: a
    controller configured otherwise is set to it here, before its reset. A session that
    changes the clutch, k_f or k_p needs a controller that changes them live (``clutch``,
    ``set_reflection``, ``set_motion_scale``): one that cannot is refused up front."""

    #: The command columns: (what, the controller's attribute, its setter).
    COLUMNS = (("the clutch", "engaged", "clutch"), ("k_f", "reflection", "set_reflection"),
               ("k_p", "motion_scale", "set_motion_scale"))

    def __init__(self, controller: Any, command: np.ndarray, then: Callable | None = None) -> None:
        self.controller = controller
        self.command = np.asarray(command, dtype=float)
        self.then = then
        self._last = tuple(self.command[0]) if len(self.command) else (1.0, 0.0, 1.0)
        for column, (what, attr, method) in enumerate(self.COLUMNS):
            if not len(self.command):
                break
            first, setter = self.command[0, column], getattr(controller, method, None)
            if np.any(self.command[:, column] != first) and not callable(setter):
                raise ScenarioError(f"scenario key [operator] file: the session changes {what} live, and the "
                                    f"controller {type(controller).__name__} has no {method}()")
            now = getattr(controller, attr, None)
            if callable(setter) and now is not None and float(now) != first:
                setter(bool(first) if column == 0 else float(first))

    def __call__(self, k: int, t: float, q: np.ndarray) -> None:
        nxt = k + 1
        if nxt < len(self.command):
            row = self.command[nxt]
            engaged, k_f, k_p = row[0], row[1], row[2]
            last = self._last
            if engaged != last[0]:
                self.controller.clutch(bool(engaged))
            if k_f != last[1]:
                self.controller.set_reflection(float(k_f))
            if k_p != last[2]:
                self.controller.set_motion_scale(float(k_p))
            self._last = (engaged, k_f, k_p)
        if self.then is not None:
            self.then(k, t, q)

    def close(self) -> None:
        if self.then is not None and hasattr(self.then, "close"):
            self.then.close()
