"""What a compile says: a line before it (what compiles, that it happens once, where the
cache is, how long it takes), a progress line every HEARTBEAT s while it lasts (off a
terminal too), the time it took; a user's class inside the kernel is named as the whole
law compiling again."""

from __future__ import annotations

import time

from redteleop.backends import compile as comp
from tests.compiled import compiled


def test_the_compile_line_and_its_progress(monkeypatch, capsys):
    monkeypatch.setattr(comp, "HEARTBEAT", 0.05)
    done = comp._print_announcer("the control step for panda/panda, position task (about 1.5 min)")
    time.sleep(0.3)
    done(0.3)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("redteleop: compiling the control step for panda/panda, position task "
                               "(about 1.5 min) with numba, once: later runs load it from the cache in ")
    assert str(comp.cache_root()) in lines[0]
    progress = [line for line in lines[1:-1] if line.startswith("redteleop: still compiling, ")]
    assert len(progress) >= 2 and len(progress) == len(lines) - 2, lines   # off a terminal: whole lines
    assert lines[-1] == "redteleop: compiled the control step for panda/panda, position task (about 1.5 min) in 0 s"


@compiled
def test_a_users_class_is_announced_as_a_recompile(monkeypatch):
    """The README's Posture (jit_terms: inside the kernel) on the slave: the compile's
    description names it; the shipped joint-limit sub-task on the master is not named."""
    import redteleop as rt
    from redteleop.backends.step import numpy_step
    from redteleop.controllers import law_model
    from redteleop.subtasks import JointLimits

    from tests.user_classes import Posture

    said = []
    monkeypatch.setattr(law_model, "compiled_step",
                        lambda hooks, sizes, what, observer: said.append(what) or numpy_step(hooks, observer))
    tele = rt.Teleoperator("panda", "panda")
    rt.RedundantTeleopController(tele, 1e-3, subtask=(JointLimits(tele.master), Posture(tele.slave)), backend="numba")
    assert said == ["the control step for panda/panda, position task (n = 7, 7; m = 3), implicit observer with your "
                    "Posture inside it (the whole law compiles again for it)"]
    said.clear()
    rt.RedundantTeleopController(tele, 1e-3, backend="numba")
    assert said == ["the control step for panda/panda, position task (n = 7, 7; m = 3), implicit observer"]
