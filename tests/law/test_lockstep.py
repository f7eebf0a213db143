"""The law against its literal reference (``benchmarks/reference.py``) in lock-step, on the
stored state: at every step of a closed-loop run with everything on, the reference starts
from the library's state, both take the same step, and then the torque, the signals and
EVERY entry of the library's state after the step (the observers' integrals, the target
system, the clutch's hold, anchor and coupling ramp, the live k_f and k_p ramps, the
implicit observers' last step) must equal the reference's. A mistake that changes only
what a step stores (an integral frozen when it should advance, an anchor moved by the wrong
amount) shows up at the step it is made, not only once it has reached the torque.

"Everything on": both tasks, the numpy path; a start off home and moving (v0 != 0, xi_d0
given, t0 != 0, so s_T(t0) != 0); the velocity field; reflection and motion scaling; a
torque limit low enough to clip and a task-force limit low enough to freeze the task
observer (anti-windup) against a stiff wall; a known added torque and a given reflected
force for a while; the clutch released and engaged (also mid-ramp), with live k_f and k_p
changes made inside the clutch's ramps and inside each other's."""

from __future__ import annotations

import numpy as np
import pytest

import redteleop as rt
from benchmarks.reference import ReferenceController
from redteleop.fields import CircleField
from redteleop.forces import SoftWall, SpringOperator
from redteleop.plants.euler import Plant

DT = 1e-3
RAMP = 0.1            # clutch_ramp (s): 100 steps to engage, 20 to release
TORQUE_SCALE = 0.5    # of the effort limits: the contact push clips some joints
F_MAX = 3.0           # N: the task-force limit, below the contact force
STEPS = 420
#: step -> what both controllers are told before that step (method, argument). The k_p and
#: k_f changes fall inside a clutch ramp (release at 30 for 20 steps, engage at 80 for
#: 100) and inside the previous change's own ramp; the clutch is released during an
#: engagement (150) and engaged during that release (160).
EVENTS = {
    30: [("clutch", False)],
    38: [("set_motion_scale", 0.5)],
    44: [("set_reflection", 0.3)],
    80: [("clutch", True)],
    110: [("set_motion_scale", 1.4)],
    125: [("set_reflection", 1.0)],
    150: [("clutch", False)],
    160: [("clutch", True)],
    175: [("set_motion_scale", 0.9)],
    200: [("add_torque", "known")],
    230: [("reflect_force", "given")],
    260: [("add_torque", None)],
    290: [("reflect_force", None)],
}
#: Tolerances: the two implementations differ in the order of their floating-point
#: operations only (stacked 2n x 2n inverses against per-arm solves), i.e. by rounding
#: amplified by the conditioning of M^-1 and A^-1 (< 1e4 here): 1e-12 relative on the
#: stored state, 1e-9 on the torque (N m) and the signals. Any of the mistakes this file
#: guards against moves a stored value by dt times a gain or more (>= 1e-6).
STATE_TOL = 1e-12
SIGNAL_TOL = 1e-9
SIGNALS = ("F_hat", "F_T_hat", "e_T", "s_T", "e_N_dot", "g", "y_a", "x", "xi_d", "f_hat", "kappa", "k_f", "k_p")


def _rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b))) / (1.0 + float(np.max(np.abs(b))))


def _start(tele):
    """Off home and moving: both arms displaced (the master and slave apart), joint speeds
    of 0.1-0.2 rad/s, and the target system started away from its rest point."""
    q0 = tele.q_home.copy()
    q0[tele.slices[0]][[1, 3]] += (0.06, 0.05)
    q0[tele.slices[1]][[1, 3]] += (-0.05, 0.07)
    v0 = 0.1 * np.sin(np.arange(tele.nv) + 1.0) + 0.05
    xi0 = 0.01 * np.cos(np.arange(2 * tele.m))
    return q0, v0, 0.25, xi0


def _lockstep(task: str, observer: str):
    """The closed-loop run, the library's numpy step leading; the reference loaded with the
    library's state before each step. Returns the worst differences and what the run
    covered."""
    tele = rt.Teleoperator("panda", "panda", task=task)
    m = tele.m
    # the paper's observer with the smooth sgn: with the exact sgn a component at rounding
    # level (theta_f_tilde at the first step, v0 != 0) takes its sign from the last bit
    gains = rt.Gains(observer=observer, sign_epsilon=0.0 if observer == "implicit" else 0.02, subtask_ramp=0.15,
                     B_T=np.linspace(6.0, 9.0, 2 * m), C_T=np.linspace(12.0, 20.0, 2 * m), k=(0.7, 1.6))
    field = CircleField(center=(0.0, 0.05, 0.0), m=m)
    common = dict(gains=gains, assist=field, reflection=0.8, motion_scale=0.7)
    limits = rt.SafetyLimits(torque="effort", torque_scale=TORQUE_SCALE, task_force=F_MAX)
    lib = rt.RedundantTeleopController(tele, DT, limits=limits, clutch_ramp=RAMP, backend="numpy", **common)
    tau_max = TORQUE_SCALE * np.asarray(tele.effort_limit, dtype=float)
    ref = ReferenceController(tele, DT, tau_max=tau_max, f_max=F_MAX, ramp=RAMP, **common)
    home = tele.home_placements[1].translation
    plant = Plant(tele, SpringOperator(tele.master, stiffness=300.0, offset=(0.0, 0.02, -0.06),
                                       amplitude=(0.0, 0.03, 0.0), frequency=(0.0, 2.0, 0.0), ramp=0.05),
                  SoftWall(tele.slave, home + [0.0, 0.0, 0.02], [0.0, 0.0, 1.0], stiffness=2e4, eps=0.001))
    q, v, t0, xi0 = _start(tele)
    for c in (lib, ref):
        c.reset(q, v, t0, xi_d0=xi0)
    s_T0 = ref.s_T0.copy()
    known = 0.3 * np.cos(np.arange(tele.nv))
    given = np.array([1.5, -0.5, 4.0, 0.2, -0.1, 0.3][:m])
    names = lib.state.names()
    assert set(ref.state_dict(full=True)) == set(names)   # every stored entry is compared
    worst = {"tau": 0.0, "signals": 0.0, "state": 0.0}
    where = {}
    cover = {"frozen": 0, "frozen_rows_advancing": 0, "frozen_rows_held": 0, "clipped": 0, "kappa_mid": 0,
             "changes_in_clutch_ramp": 0}
    for k in range(STEPS):
        t = t0 + k * DT
        for method, arg in EVENTS.get(k, ()):
            value = {"known": known, "given": given}.get(arg, arg) if isinstance(arg, str) else arg
            if method.startswith("set_") and 0.0 < lib.signals()["kappa"] < 1.0:
                cover["changes_in_clutch_ramp"] += 1
            for c in (lib, ref):
                getattr(c, method)(value)
        ref.load_state(lib.state)
        tau = lib.step(t, q, v).copy()
        tau_ref = ref.step(t, q, v)
        sig, sig_ref = lib.signals(), ref.signals()
        diffs = {"tau": float(np.max(np.abs(tau - tau_ref))),
                 "signals": max(_rel(sig_ref[key], sig[key]) for key in SIGNALS)}
        stored = ref.state_dict(full=True)
        diffs["state"] = max(_rel(stored[name], getattr(lib.state, name)) for name in names)
        for key, value in diffs.items():
            if value > worst[key]:
                worst[key], where[key] = value, k
        if sig["frozen"]:
            cover["frozen"] += 1
            grows = sig["F_T_hat"] * sig["s_T"] < 0.0
            cover["frozen_rows_held"] += int(grows.sum())
            cover["frozen_rows_advancing"] += int((~grows).sum())
        added = known if 200 <= k < 260 else 0.0
        cover["clipped"] += bool(np.any(np.abs(np.abs(tau - added) - tau_max) <= 1e-12 * tau_max))
        cover["kappa_mid"] += bool(0.0 < sig["kappa"] < 1.0)
        q, v = plant.step(q, v, tau, plant.force(t, q, v), DT)
    return worst, where, cover, s_T0


@pytest.fixture(scope="module", params=[("position", "implicit"), ("pose", "implicit"), ("position", "paper"),
                                        ("pose", "paper")], ids=lambda p: "-".join(p))
def lockstep(request):
    return _lockstep(*request.param)


def test_the_run_has_everything_on(lockstep):
    """What the comparison is worth depends on what the run went through: s_T(t0) != 0 (the
    start off home and moving), steps where a limit froze the task observer with rows both
    frozen (the integration would grow |F_T_hat|) and advancing, steps where a torque was
    clipped, the coupling between 0 and 1 for more than the ramps' 120 steps of the first
    release and engagement, and every live change of k_f and k_p made inside a clutch ramp."""
    _, _, cover, s_T0 = lockstep
    assert np.max(np.abs(s_T0)) > 1e-2, s_T0
    assert cover["frozen"] > 20 and cover["frozen_rows_held"] > 20 and cover["frozen_rows_advancing"] > 20, cover
    assert cover["clipped"] > 5, cover
    assert cover["kappa_mid"] > 120, cover
    assert cover["changes_in_clutch_ramp"] == 5, cover


def test_the_stored_state_is_the_reference_after_every_step(lockstep):
    """After every step, every entry of the library's stored state equals the reference's
    (STATE_TOL, rounding): the integrals of (37) and (64) (anti-windup included), theta_f_hat,
    the target system xi_d, eta_d, Phi, s_T0, the clutch's hold, anchor and coupling ramp,
    the k_p and k_f ramps, the implicit observers' last s_T and F_T_hat."""
    worst, where, _, _ = lockstep
    assert worst["state"] < STATE_TOL, (worst, where)


def test_the_torque_and_signals_are_the_reference_at_every_step(lockstep):
    """At every step, the torque (N m) and every signal the reference computes (the
    estimates, errors, sub-task terms, tool-point forces, the coupling kappa and the k_f and
    k_p in effect) equal the reference's (SIGNAL_TOL, rounding)."""
    worst, where, _, _ = lockstep
    assert worst["tau"] < SIGNAL_TOL and worst["signals"] < SIGNAL_TOL, (worst, where)
