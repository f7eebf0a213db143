"""The clutch (``RedundantTeleopController.clutch``, README "Motion scaling and clutch"),
checked against what the README documents and against the literal reference extended to
it (``benchmarks/reference.py``): the coupling kappa follows the C3 ramp
35 s^4 - 84 s^5 + 70 s^6 - 20 s^7 from its present value, over ``clutch_ramp`` to engage and
a fifth of it to release; the slave's reference is r = hold + kappa K_p (x_m - anchor),
re-anchored where it is at each engagement (r does not jump) and moved to the slave at each
release (and held where the slave is when the controller is reset released), with its rate
carrying the ramp's; and the whole law through releases and engagements, also mid-ramp, is
the reference's.

The slave's reference is read off the logged signals, not the controller's state:
e_T's lower half is x_s - r and its rate (s_T - e_T)'s lower half is x_s_dot - r_dot
(``redteleop.law.task_space``)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import redteleop as rt
from benchmarks.reference import ReferenceController
from redteleop.forces import SpringOperator
from redteleop.plants.euler import Plant

DT = 1e-3
RAMP = 0.2          # clutch_ramp (s): 200 steps to engage, 40 to release
KP = 0.8            # motion scale (position rows of K_p)
STEPS = 700
#: step -> engaged from that step on: a release that completes, an engagement, a release
#: during that engagement (kappa mid-ramp) and an engagement during that release.
EVENTS = {100: False, 250: True, 350: False, 370: True}
#: Started released: engaged at 100, released during that engagement, engaged again.
EVENTS_RELEASED = {100: True, 200: False, 320: True}
CASES = [("position", False), ("position", True), ("pose", False)]
IDS = ["position", "position-started-released", "pose"]


def _c3(s: float) -> tuple[float, float]:
    """The README's C3 ramp and its derivative in s, clamped to [0, 1]."""
    if s <= 0.0:
        return 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0
    return 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7, 140 * s**3 - 420 * s**4 + 420 * s**5 - 140 * s**6


def _run(task: str, started_released: bool):
    """A closed loop with the library's numpy step leading (the operator sways the master
    4 cm sideways and 3 cm up and down, so the master's displacement since each switch is
    not small) and a fresh reference stepped free-running on the same (t, q, v), both
    told the same clutch events. Per step: the library's signals and state entries of the
    clutch, the reference's torque and state, the step's q and v."""
    tele = rt.Teleoperator("panda", "panda", task=task)
    lib = rt.RedundantTeleopController(tele, DT, motion_scale=KP, clutch_ramp=RAMP, limits=None, backend="numpy")
    ref = ReferenceController(tele, DT, motion_scale=KP, ramp=RAMP)
    plant = Plant(tele, SpringOperator(tele.master, stiffness=200.0, amplitude=(0.0, 0.04, 0.03),
                                       frequency=(0.0, 1.0, 1.5), ramp=0.05))
    events = EVENTS_RELEASED if started_released else EVENTS
    q = tele.q_home.copy()
    q[tele.slices[1]][[1, 3]] += (-0.04, 0.06)   # the slave starts away from the master
    v = np.zeros(tele.nv)
    if started_released:
        for c in (lib, ref):
            c.clutch(False)
    for c in (lib, ref):
        c.reset(q, v)
    rows = []
    for k in range(STEPS):
        if k in events:
            for c in (lib, ref):
                c.clutch(events[k])
        t = k * DT
        tau = lib.step(t, q, v).copy()
        tau_ref = ref.step(t, q, v)
        sig = {key: np.array(val) for key, val in lib.signals().items()}
        state = {name: getattr(lib.state, name).copy() for name in ("hold", "anchor", "clutch")}
        rows.append(dict(t=t, q=q.copy(), v=v.copy(), tau=tau, tau_ref=tau_ref, sig=sig, state=state,
                         ref_state={name: np.array(val) for name, val in ref.state_dict(full=True).items()}))
        q, v = plant.step(q, v, tau, plant.force(t, q, v), DT)
    return tele, events, rows


@pytest.fixture(scope="module", params=CASES, ids=IDS)
def run(request):
    return (*request.param, *_run(*request.param))


def _documented_coupling(events, started_released, steps):
    """kappa at each step from the README alone: constant at the commanded state from the
    reset; each change starts the C3 ramp at the step it applies from, from the value the
    coupling has there, toward 1 over RAMP or toward 0 over RAMP / 5. Returns (kappa,
    kappa_dot) per step and the steps where the clutch changed."""
    kappa0 = kappa1 = 0.0 if started_released else 1.0
    t_switch, length = 0.0, RAMP
    out = []
    for k in range(steps):
        t = k * DT
        if k in events:
            target = 1.0 if events[k] else 0.0
            value, _ = _c3((t - t_switch) / length)
            kappa0, kappa1, t_switch = kappa0 + (kappa1 - kappa0) * value, target, t
            length = RAMP if target == 1.0 else RAMP / 5
        value, rate = _c3((t - t_switch) / length)
        out.append((kappa0 + (kappa1 - kappa0) * value, (kappa1 - kappa0) * rate / length))
    return np.array(out)


def test_coupling_follows_its_documented_ramps(run):
    """The logged kappa is the README's ramp at every step (1e-12: the polynomial evaluated
    two ways): it starts at 1, or at 0 when reset released; each release or engagement
    moves it from its present value (also mid-ramp) over a fifth of the clutch ramp
    (release) or the whole of it (engage), from the step after the call; between changes
    it is constant. The run reaches both ends (0 and 1) and passes 20 mid-ramp steps."""
    task, started_released, _, events, rows = run
    want = _documented_coupling(events, started_released, STEPS)[:, 0]
    got = np.array([float(r["sig"]["kappa"]) for r in rows])
    assert np.max(np.abs(got - want)) < 1e-12, int(np.argmax(np.abs(got - want)))
    assert got.min() == 0.0 and got.max() == 1.0 and np.count_nonzero((got > 0) & (got < 1)) > 20
    # the coupling kappa and its ramp are what the state stores after each step
    stored = np.array([r["state"]["clutch"] for r in rows])
    assert np.all(stored[:, 1] == np.array([1.0 if e else 0.0 for e in _commanded(events, started_released)]))


def _commanded(events, started_released):
    engaged = not started_released
    out = []
    for k in range(STEPS):
        engaged = events.get(k, engaged)
        out.append(engaged)
    return out


def _kp(tele):
    K = np.ones(tele.m)
    K[:3] = KP
    return K


def _documented_anchors(x, kappa, K, events, started_released):
    """hold and anchor at each step from the README alone: at reset hold = 0, anchor = 0
    (engaged) or hold = x_s(t0), anchor = x_m(t0) (released: the slave holds where it
    starts); at an engagement hold = r there by the formula in force before it (r does not
    jump); at a release hold = x_s there (r moves to the slave); anchor = x_m at both."""
    m = K.shape[0]
    hold, anchor = (x[0, m:].copy(), x[0, :m].copy()) if started_released else (np.zeros(m), np.zeros(m))
    out = []
    for k in range(STEPS):
        if k in events:
            hold = hold + kappa[k] * K * (x[k, :m] - anchor) if events[k] else x[k, m:].copy()
            anchor = x[k, :m].copy()
        out.append((hold, anchor))
    return out


def test_slave_reference_is_reanchored_at_each_change(run):
    """r read off the log (x_s - e_T's lower half) is at every step hold + kappa K_p
    (x_m - anchor), with hold and anchor those the README says each change sets
    (:func:`_documented_anchors`): an engagement does not move r, also when it comes
    mid-ramp; a release moves it to the slave. 1e-12 m: the same additions in another
    order. While released and settled, r is constant although the master moves, and it is
    the slave's position at the release (or at a reset released)."""
    task, started_released, tele, events, rows = run
    m = tele.m
    K = _kp(tele)
    kappa = _documented_coupling(events, started_released, STEPS)[:, 0]
    x = np.array([r["sig"]["x"] for r in rows])
    r_log = x[:, m:] - np.array([r["sig"]["e_T"][m:] for r in rows])
    anchors = _documented_anchors(x, kappa, K, events, started_released)
    worst = 0.0
    for k, (hold, anchor) in enumerate(anchors):
        worst = max(worst, float(np.max(np.abs(r_log[k] - (hold + kappa[k] * K * (x[k, :m] - anchor))))))
    assert worst < 1e-12, worst
    released = np.flatnonzero(kappa == 0.0)
    assert released.size > 50
    for stretch in np.split(released, np.flatnonzero(np.diff(released) > 1) + 1):   # each released stretch
        assert np.max(np.abs(r_log[stretch] - r_log[stretch[0]])) < 1e-12
        start = max([k for k, engaged in events.items() if not engaged and k <= stretch[0]], default=0)
        assert np.max(np.abs(r_log[stretch[0]] - x[start, m:])) < 1e-12   # where the slave stood
    assert np.max(np.abs(x[stretch, :3] - x[stretch[0], :3])) > 5e-3   # the master moved meanwhile


def test_slave_reference_rate_carries_the_ramp(run):
    """r_dot read off the log (x_s_dot - (s_T - e_T)'s lower half, x_dot = J v from
    Pinocchio's frame Jacobians) is d/dt [kappa K_p] (x_m - anchor) + kappa K_p x_m_dot at
    every step (the anchors of :func:`_documented_anchors`), on the position rows (in the
    pose task too; the rotation rows' x_dot would need Jlog3) to 1e-9 m/s (the Jacobians
    computed twice); the ramp's own
    term kappa_dot K_p (x_m - anchor) is more than 1e-3 m/s at some step (an engagement
    while the master is away from where it was at the switch), so leaving it out shows."""
    task, started_released, tele, events, rows = run
    m = tele.m
    K = _kp(tele)[:3]
    coupling = _documented_coupling(events, started_released, STEPS)
    datas = [a.create_data() for a in tele.arms]

    def x_dot(i, q, v):
        arm, s = tele.arms[i], tele.slices[i]
        J = pin.computeFrameJacobian(arm.model, datas[i], q[tele.q_slices[i]], arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        return J[:3] @ v[s]

    x = np.array([r["sig"]["x"] for r in rows])
    anchors = _documented_anchors(x, coupling[:, 0], _kp(tele), events, started_released)
    worst, ramp_term = 0.0, 0.0
    for k, r in enumerate(rows):
        anchor = anchors[k][1][:3]
        kappa, kappa_dot = coupling[k]
        xm_dot, xs_dot = x_dot(0, r["q"], r["v"]), x_dot(1, r["q"], r["v"])
        r_dot_log = xs_dot - (r["sig"]["s_T"][m:m + 3] - r["sig"]["e_T"][m:m + 3])
        term = kappa_dot * K * (x[k, :3] - anchor)
        worst = max(worst, float(np.max(np.abs(r_dot_log - (term + kappa * K * xm_dot)))))
        ramp_term = max(ramp_term, float(np.max(np.abs(term))))
    assert worst < 1e-9, worst
    assert ramp_term > 1e-3, ramp_term


def test_the_law_through_the_clutch_is_the_reference(run):
    """Free-running (no state copied between them: the implicit observer is a continuous
    function of the samples), the library and the reference extended to the clutch give
    the same torque at every step (1e-8 relative: rounding that accumulates over 700 steps)
    and store the same hold, anchor and coupling ramp (1e-10 m, relative), through every
    release and engagement, also mid-ramp and from a reset while released."""
    _, _, _, _, rows = run
    worst_tau = max(float(np.max(np.abs(r["tau"] - r["tau_ref"]))) / (1.0 + float(np.max(np.abs(r["tau"]))))
                    for r in rows)
    worst_state = max(float(np.max(np.abs(r["state"][name] - r["ref_state"][name])))
                      / (1.0 + float(np.max(np.abs(r["state"][name]))))
                      for r in rows for name in ("hold", "anchor", "clutch"))
    assert worst_tau < 1e-8 and worst_state < 1e-10, (worst_tau, worst_state)
