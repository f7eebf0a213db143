"""The runs whose torques ``paper_torques.npz`` stores: the paper's law on the numpy backend
(bit for bit the released law), panda/xarm7 in both tasks with and without the assist
field under the sgn gains the package shipped before its retune, and today's defaults on
panda/panda and panda/ur5 in both tasks, every option at its default (the safety limits
on, inactive here), against a spring operator and a soft wall.

    REDTELEOP_NUMBA=0 python tests/golden/paper_law.py OUT.npz

The stored file was written by this script with the package at 79d01bd (before the
parameters were declared once and the controller split into model and data, when the
explicit observer was the only one: today ``Gains(observer="paper")``);
``tests/law/test_kernel.py`` runs it again and compares every array to rounding (1e-12 of
its scale: the file was written on another machine). Never rewrite
the stored file to make that test pass: a difference is a change of the law.
"""

import sys

import numpy as np

import redteleop as rt
from redteleop.fields import CircleField
from redteleop.forces import SoftWall, SpringOperator


#: The paper's observer, integrated explicitly as written (the default is the implicit one).
PAPER = "paper"


def main(out: str) -> None:
    arrays = {}
    for task in ("position", "pose"):
        for assist in (False, True):
            tele = rt.Teleoperator("panda", "xarm7", task=task)
            gains = rt.Gains(beta1=2.0, beta2=0.5, beta3=2.0, beta4=0.5, observer=PAPER)
            c = rt.RedundantTeleopController(tele, 1e-3, gains, assist=CircleField(m=tele.m) if assist else None,
                                             backend="numpy")
            home = tele.home_placements[1].translation
            log = rt.simulate(tele, c, tele.q_home + 0.03, duration=0.3, dt=1e-3,
                              operator=SpringOperator(tele.master),
                              environment=SoftWall(tele.slave, home + [0.01, 0, 0], [-1, 0, 0], stiffness=2000.0))
            arrays[f"legacy-{task}-{assist}"] = log["tau"]
    for slave in ("panda", "ur5"):
        for task in ("position", "pose"):
            tele = rt.Teleoperator("panda", slave, task=task)
            c = rt.RedundantTeleopController(tele, 1e-3, rt.Gains(observer=PAPER), backend="numpy")
            home = tele.home_placements[1].translation
            log = rt.simulate(tele, c, tele.q_home + 0.03, duration=0.3, dt=1e-3,
                              operator=SpringOperator(tele.master),
                              environment=SoftWall(tele.slave, home + [0.01, 0, 0], [-1, 0, 0], stiffness=2000.0))
            assert log["frozen"].sum() == 0  # the limits stayed inactive: the paper's law
            arrays[f"default-{slave}-{task}-tau"] = log["tau"]
            arrays[f"default-{slave}-{task}-state"] = c.state.vector.copy()
    np.savez_compressed(out, **arrays)


if __name__ == "__main__":
    main(sys.argv[1])
