"""A scenario with a person in place of its scripted operator.

:func:`live_setup` builds a scenario (its robots, task, environment, plant and gains) with
the operator replaced by a :class:`~redteleop.forces.coupling.VirtualCoupling` whose target
the input device moves. What a session records and how it replays as a scenario is
``redteleop.sim.session`` (re-exported here).
"""

from __future__ import annotations

import copy
from typing import Any

from ..errors import ScenarioError
from ..forces.coupling import VirtualCoupling
from ..plants import Plant
from ..sim import scenario as scn
from ..sim.session import Session, SessionSchedule, coupling_options, recorded_scenario

__all__ = ["Session", "SessionSchedule", "coupling_options", "live_setup", "recorded_scenario"]


def live_setup(scenario: dict, backend: str = "auto") -> tuple[scn.Setup, VirtualCoupling, Any]:
    """(setup, coupling, plant) for a person teleoperating ``scenario``: the scenario built
    with its operator replaced by a live coupling on the master (target set by the loop).
    A scenario with a [channel] (two sites) is refused: this loop runs both in one process."""
    sc = copy.deepcopy(scenario)
    if sc.get("channel"):
        raise ScenarioError("teleop: a scenario with a [channel] (two sites) cannot be teleoperated in one "
                            "process; remove the [channel] table")
    op = sc.get("operator", {})
    sc["operator"] = {"type": "none"}
    setup = scn.build(sc, backend=backend)
    setup.scenario["operator"] = op   # what the person replaced, recorded as given
    tele = setup.tele
    coupling = VirtualCoupling(tele.master, pose=tele.task == "pose", **coupling_options(op))
    # the scenario's plant (MuJoCo: the same objects) with the coupling as its operator
    plant: Any = scn.scenario_plant(sc, tele, coupling, setup.environment, setup.scene)
    if plant is None:
        plant = Plant(tele, coupling, setup.environment)
    setup.operator = coupling
    setup.scene["hand"] = coupling
    return setup, coupling, plant
