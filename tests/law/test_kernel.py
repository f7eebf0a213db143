"""The compiled and numpy steps of the paper's law (``redteleop.law.kernel`` through
``redteleop.backends``): the paper's torques bit for bit against a stored golden file (the
paper's observer, ``Gains(observer="paper")``), the default implicit observer against the
literal reference in lock-step, and the compiled step's views only ever over memory a
controller data owns."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import redteleop as rt
from redteleop.forces import SoftWall, SpringOperator

from benchmarks.reference import ReferenceController
from tests.compiled import compiled
from tests.paths import GOLDEN, ROOT



#: The stored golden's tolerance, relative to each array's largest magnitude. The file was
#: written on another machine, whose BLAS kernels (OPENBLAS_CORETYPE differs between these
#: machines) sum the same products in another order: each step's few hundred double
#: operations then differ by ~n u (u = 1.1e-16, n <= 14) relative, and over the golden's 300
#: closed-loop steps such differences add at most linearly, ~3e-13. 1e-12 bounds that worst
#: case; a change of the law (a gain, a sign, a term) moves the torques by 1e-6 or more.
GOLDEN_RTOL = 1e-12


def test_the_paper_law_is_the_stored_golden_to_rounding(tmp_path):
    """The numpy step at default options (and with the sgn gains shipped before their retune)
    gives the torques, and the final state, that the package gave before its core was
    reorganised: ``tests/golden/paper_law.py`` run again, every array equal to
    ``tests/golden/paper_torques.npz`` to rounding (``GOLDEN_RTOL``: the stored file comes
    from another machine, so bit for bit is not what the platform promises; any checkout
    has the file; the numpy path is the one the released law was written as, the force
    models too, so the run is in a process of its own with REDTELEOP_NUMBA=0). The state
    vector has grown since at its end (new entries go after the stored ones: the live k_p
    and k_f ramps), so a stored state is compared with the first entries of today's."""
    out = tmp_path / "now.npz"
    env = {**os.environ, "REDTELEOP_NUMBA": "0"}
    subprocess.run([sys.executable, str(GOLDEN / "paper_law.py"), str(out)], check=True, env=env,
                   cwd=ROOT, capture_output=True, timeout=600)
    stored, now = np.load(GOLDEN / "paper_torques.npz"), np.load(out)
    assert sorted(stored.files) == sorted(now.files) and len(stored.files) == 12
    for key in stored.files:
        want, got = stored[key], now[key]
        if key.endswith("-state"):
            assert got.size > want.size, key
            got = got[:want.size]
        assert got.shape == want.shape and np.all(np.isfinite(got)), key
        scale = float(np.max(np.abs(want)))
        assert scale > 0.0, key
        worst = float(np.max(np.abs(got - want)))
        assert worst <= GOLDEN_RTOL * scale, (key, worst, scale)


@pytest.mark.parametrize("task", ["position", "pose"])
def test_the_implicit_observer_is_the_reference_in_lock_step(task):
    """The default observer (``Gains.observer = "implicit"``) on the golden file's default
    runs (panda/ur5, spring operator, soft wall), numpy step: from the same state at every
    step, the literal reference (``benchmarks/reference.py``, which solves the implicit
    sgn by its cases) gives the same torque to 1e-9 N m and, after the step, the same
    stored state to 1e-12 relative (rounding): every integral, the last s_T and F_T_hat."""
    assert rt.Gains().observer == "implicit"
    tele = rt.Teleoperator("panda", "ur5", task=task)
    home = tele.home_placements[1].translation
    lead = rt.RedundantTeleopController(tele, 1e-3, backend="numpy")
    log = rt.simulate(tele, lead, tele.q_home + 0.03, duration=0.3, dt=1e-3, operator=SpringOperator(tele.master),
                      environment=SoftWall(tele.slave, home + [0.01, 0, 0], [-1, 0, 0], stiffness=2000.0))
    assert log["frozen"].sum() == 0  # the limits stayed inactive: the reference has none
    ctrl, ref = rt.RedundantTeleopController(tele, 1e-3, backend="numpy"), ReferenceController(tele, 1e-3)
    T, Q, V = log["t"], log["q"], log["v"]
    ctrl.reset(Q[0], V[0], T[0])
    worst_tau = worst_state = 0.0
    for k in range(len(T)):
        ref.load_state(ctrl.state)
        tau = ctrl.step(T[k], Q[k], V[k])
        worst_tau = max(worst_tau, float(np.max(np.abs(ref.step(T[k], Q[k], V[k]) - tau))))
        for name, value in ref.state_dict().items():
            mine = getattr(ctrl.state, name)
            worst_state = max(worst_state, float(np.max(np.abs(value - mine))) / (1.0 + float(np.max(np.abs(mine)))))
    assert worst_tau < 1e-9 and worst_state < 1e-12, (worst_tau, worst_state)


def _contact_run(ctrl, tele, steps=200):
    home = tele.home_placements[1].translation
    return rt.simulate(tele, ctrl, tele.q_home + 0.03, duration=steps * 1e-3, dt=1e-3,
                       operator=SpringOperator(tele.master),
                       environment=SoftWall(tele.slave, home + [0.01, 0, 0], [-1, 0, 0], stiffness=2000.0))


def _storm(sizes, value=7.0, rounds=4):
    """Allocate and free arrays of the given sizes, filled with ``value``: memory a view
    without an owner pointed at would now read 7s."""
    for _ in range(rounds):
        junk = [np.full(n, value) for n in sizes for _ in range(8)]
        del junk


@compiled
@pytest.mark.parametrize("task", ["position", "pose"])
def test_the_compiled_step_reads_only_memory_its_data_owns(task):
    """Every address the compiled step reads is an array the data holds (its state, work,
    commands, sub-task and field buffers, its Pinocchio Data's matrices) or its model's
    constants; and provoking the allocator to reuse freed memory of every such size after
    each step changes nothing: a controller stepped between allocation storms gives, bit
    for bit, what its twin gives without them."""
    tele = rt.Teleoperator("panda", "panda", task=task)
    a = rt.RedundantTeleopController(tele, 1e-3, reflection=0.5)
    b = rt.RedundantTeleopController(tele, 1e-3, reflection=0.5)
    assert a.backend == b.backend == "numba"
    owned = [a.data.state_vector, a.data.work, a.data.commands, a.model.consts, *a.data.subs, *a.data.phi]
    for arr, address in zip(a.data.inputs, a.data.args):
        assert arr.ctypes.data == address
    assert all(any(x is o for x in a.data.inputs) for o in owned)
    sizes = sorted({arr.size for arr in a.data.inputs})
    q, v = tele.q_home + 0.02, np.full(tele.nv, 0.05)
    out_a, out_b = np.empty(a.output_size), np.empty(b.output_size)
    for c in (a, b):
        c.reset(q, v)
    for k in range(50):
        a.step_into(k * 1e-3, q, v, out_a)
        _storm(sizes)
        b.step_into(k * 1e-3, q, v, out_b)
        assert np.array_equal(out_a, out_b), k
    assert np.array_equal(a.state.vector, b.state.vector)


@compiled
def test_the_logs_derived_signals_survive_allocator_reuse():
    """The log derives F_T, F_T_bar and xdot with the law's compiled functions over buffers
    it owns: deriving again after an allocation storm gives the same numbers."""
    tele = rt.Teleoperator("panda", "panda", task="pose")
    log = _contact_run(rt.RedundantTeleopController(tele, 1e-3), tele, steps=50)
    first = {k: log[k].copy() for k in ("F_T", "F_T_bar", "xdot")}
    _storm([3, 9, 42, 49, 64, 100, 200, 6 * 7])
    again = log._derive()
    for key, value in first.items():
        assert np.array_equal(value, again[key]), key
