"""Beyond the paper: force feedback from the estimates, motion scaling, clutch offset,
torque saturation with anti-windup. Small functions over plain arrays like the paper's
sections; every one of them is the identity (bit for bit) at k_f = 0, k_p = 1, offset 0
and an inactive limit, so the paper's law is the special case.

**Where the environment force enters (derivation).** The joint-space observer (37) gives
F_hat = [F_H_hat; F_E_hat] -> F (Theorem 1). A force f at the tool point of arm i acts in
joint space as J_i^T f and in the task space of (56) as F_T,i = J_f,i J_i^T f = A_i f with
A_i = J_i M_i^-1 J_i^T = J_f,i M_i J_f,i^T (positive definite while sigma_min(J_f) > delta,
Remark 2). Its dynamically consistent inverse recovers the tool-point force from any joint
force:  f_hat_i = A_i^-1 J_f,i F_hat_i  (N at the tool point; f_hat_i = f exactly when
F_i = J_i^T f). The master's target system (52) is the admittance through which the
operator moves the master; its input is the upper half of F_T_hat, the master's own task
force A_1 f_h. Reflection adds the slave's estimated environment force (the force the
environment exerts on the slave), mapped into the master's task space by the master's own
A_1 and scaled by k_f, as if the environment pushed on the master's tool:

    eta_1_dot + B_T eta_1 + C_T lambda_1 = F_T_hat,1 + k_f A_1 f_e_hat          (52')

The lower half of (52) is untouched (it cancels in (58)). Since u_T (58) is formed from
eta_d_dot, the reflected term reaches the master's torque through J_f^+ u_T: the master
pushes back on the hand. Steady state (eta = 0, F_T_hat = F_T_bar, e_T = 0):
C_T xi_1 = A_1 (f_h + k_f f_e), i.e.  f_h = -k_f f_e + A_1^-1 C_T xi_1: the operator
holds k_f times the environment force plus the target system's own spring (rendered as
the stiffness A_1^-1 C_T, in N/m); with a small C_T the ratio |f_e| / |f_h| tends to
1 / k_f.

**Motion scaling and the clutch.** S (43) becomes S = [[I, 0], [K_p, -I]] with
K_p = diag(k_p on the position rows, 1 on orientation rows); it is still its own inverse,
so (58) keeps its form. e_2 = x_s - r with the slave's reference
r = hold + kappa K_p (x_m - anchor) (:func:`slave_reference_into`): a change of the
clutch re-anchors it (hold, anchor in the state) without a torque step, and the
coupling kappa ramps between 1 (engaged) and 0 (released: the slave holds where it stood
while the master follows the operator alone). A live change of k_p
(``RedundantTeleopController.set_motion_scale``) re-anchors the reference the same way
and moves K_p to its new value along the clutch's C3 ramp, so that r, r_dot and the
feedforward stay continuous; a live change of k_f (``set_reflection``) moves k_f along
the same ramp.

**The clutch's release.** A release at t_r moves the slave's reference to the slave:
hold = x_s(t_r), anchor = x_m(t_r), so that on the ramp

    r(t) = x_s(t_r) + kappa(t) K_p (x_m(t) - x_m(t_r)),

the master's motion since the switch fading out with kappa and r = x_s(t_r) exactly once
kappa = 0: the slave holds where it stood, not where its reference was (the reference
r(t_r) = x_s(t_r) - e_2(t_r) would leave it to travel its e_2, 8 mm and 2.5 s after a
watchdog's hold). The reference jumps by e_2(t_r), and s_T = e_2_dot + e_2 with it
(:func:`release_jump`; also by the old ramp's rate term if the release comes mid-ramp),
but e_2 reaches the torque only through s_T - s_T0 and the integrals of (64) and through
e_2_dot in (61); the jump goes into the observer's offset s_T0 (and the implicit
observer's last s_T), so F_T_hat and the torque do not jump, and from there on s_T is the
slave's own motion about where it stood: at rest in contact s_T = 0 and the integrals stop
growing, so the slave keeps the force it had instead of winding it up toward a reference
inside the contact. Keeping r continuous instead (hold = x_s, anchor = x_m - (r - x_s) /
(kappa K_p): r moves from r(t_r) to x_s over the release ramp) moves the reference at up
to 11 e_2 per second over the 0.2 s ramp, and the law follows it: (K_T + 1) times the
swing of s_T pushes the slave off where it stood (on a 2e4 N/m floor with a 14 mm offset
it lifted 3 mm and slid 4 mm). Engaging (and a change of k_p) keeps hold = r, anchor = x_m:
r does not jump and the slave follows the master's displacement since the switch.

The coupling also moves the force the coordination rows of (64) estimate: in
x_bar_2 = C x_m - x_s it is C F_T_1 - F_T_s (the master's task force times C, less the
slave's own), and the slave's command (58) carries F_T_hat_2 - C F_T_hat_1. Engaged in
contact, the slave's compensation of the contact is split between the two; as C falls to
0 over a release, F_T_hat_2 would keep the C F_T_1 it had (the operator's push that held
the slave in contact through the master) until the integrals of (64) unlearn it, and the
slave would press harder by that much. So wherever C moves, F_T_hat_2 moves with it by
F_T_hat_1 dC (:func:`coupling_transfer_into`; explicit Euler with C's rate, through the
s_T integral): the known part of the change, which leaves the estimation error changed by
(F_T_hat_1 - F_T_1) dC only and the slave's compensation F_T_hat_2 - C F_T_hat_1 where it
was. A constant C (the paper's law) moves nothing.

And the reflection (52') fades with the clutch, and the master it no longer holds
accelerates under the operator's push; the slave, coupled by kappa K_p, takes that
acceleration into the contact. With the reflected force weighted by kappa itself the
push that reaches the slave is kappa (1 - kappa) of the reflected force, a quarter of it
mid-ramp (in rigid-contact-feedback the table's force still rose by a third with the two
measures above). Weighted by w = 1 - (1 - kappa)^n (:func:`reflection_weight`) it is
kappa (1 - kappa)^n, at most (n / (n + 1))^n / (n + 1) (at kappa = 1 / (n + 1)): 1.2 % for
n = 31 (4.9 % at n = 7 let the table's force rise by 12 %). The master keeps feeling the
contact until the slave has let go (on a full release w = 1 - s^31 of the release ramp s:
the reflection leaves in the ramp's last third), and on engaging it feels the held contact
early in the ramp (w > 0.95 from kappa = 0.1 on); w is a polynomial in kappa, so it is as
smooth as kappa through every switch, and w = 1 engaged exactly.

**Saturation and anti-windup.** tau is clipped to +-tau_max (the effort limits by
default). The observer (32) must integrate the input the arm actually received, so
theta_f_hat integrates u_applied = u + (tau_out - tau_cmd): F_hat stays an estimate of F,
not of F plus the clipped torque. While a torque is clipped (or the estimated
environment force exceeds the task-force limit), every integral of (64) that would grow
|F_T_hat| is frozen (conditional integration): the estimate, hence the commanded force,
stops growing against an obstacle that the coordination error cannot close.

**What stability still covers.** Theorems 1, 3, 4 are unchanged (the extra input is
known to the observer through u_applied). Theorem 2 shows e_T -> 0 for any bounded,
twice-differentiable xi_d; (52') is the same stable linear filter with one more bounded
input (|f_e_hat| is bounded when F is and A_1 is bounded away from singularity by
Remark 2), so xi_d stays bounded and Theorem 2 still applies. What no theorem covers is
the loop closed through the environment: the reflected force depends on x_s, which tracks
xi_1. Against a spring environment K_e the loop adds the stiffness k_f A_1 K_e to the
target system (stable in continuous time, and under explicit Euler while
|1 + dt lambda| < 1 for its eigenvalues); against a rigid one stability is only measured
(tests/sim/test_contact.py, benchmarks/compare.py), not proved. Saturation and frozen
integrals take the loop outside the theorems' assumptions while they are active.
"""

from __future__ import annotations


from .algebra import matmul_into, matvec_into, spd_inverse_into
from .jit import jitable


@jitable
def septic(t, t_start, duration):
    """C3 ramp 0 -> 1 over [t_start, t_start + duration], 35 s^4 - 84 s^5 + 70 s^6 - 20 s^7:
    (value, rate, second derivative); a step (1, 0, 0) for duration <= 0. C3 so that the
    torque's rate (which carries the third derivative of the slave's reference) is
    continuous at both ends of a clutch transition."""
    if duration <= 0.0:
        return 1.0, 0.0, 0.0
    s = (t - t_start) / duration
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    u = 1.0 - s
    value = s * s * s * s * (35.0 + s * (-84.0 + s * (70.0 - 20.0 * s)))
    rate = 140.0 * s * s * s * u * u * u / duration
    accel = 420.0 * s * s * u * u * (1.0 - 2.0 * s) / (duration * duration)
    return value, rate, accel


#: A release ramps the coupling down in this fraction of the engaging ramp: released, the
#: slave should come to rest soon (it holds where it stood), engaged, it should blend in.
RELEASE_FRACTION = 0.2


@jitable
def clutch_ramp(ramp, target):
    """The length of the coupling's ramp toward ``target`` (1 engage, 0 release)."""
    return ramp if target > 0.5 else RELEASE_FRACTION * ramp


@jitable
def clutch_coupling(t, kappa0, kappa1, t_switch, ramp):
    """The coupling kappa(t) in [0, 1] of the slave to the master (1 engaged, 0 declutched),
    moving from kappa0 to kappa1 along a C3 ramp that starts at t_switch, and its first two
    derivatives. Constant (exactly, rates 0) when kappa0 == kappa1."""
    r, rd, rdd = septic(t, t_switch, ramp)
    span = kappa1 - kappa0
    return kappa0 + span * r, span * rd, span * rdd


#: The order n of the reflection's weight 1 - (1 - kappa)^n (:func:`reflection_weight`).
REFLECTION_ORDER = 31


@jitable
def reflection_weight(kappa):
    """The weight w = 1 - (1 - kappa)^n of the reflected force k_f w A_1 f_e at the coupling
    kappa (module docstring, "The clutch's release"): 0 released, 1 engaged, smooth in
    kappa, and near 1 wherever the coupling is not near 0."""
    return 1.0 - (1.0 - kappa) ** REFLECTION_ORDER


@jitable
def release_jump(hold, anchor, x_m, x_s, c, c_dot):
    """One row of a release that moves the slave's reference from r = hold + c (x_m - anchor)
    (rate c_dot (x_m - anchor) + c x_m_dot; c = kappa K_p and its rate at the switch) to the
    slave, hold = x_s, anchor = x_m (rate c x_m_dot, the new ramp starting at rest): returns
    the jump of s_T = e_2_dot + e_2 there, which the observer's offset s_T0 takes (module
    docstring, "The clutch's release")."""
    d = x_m - anchor
    return c_dot * d - (x_s - (hold + c * d))


@jitable
def reanchor_into(hold, anchor, clutch, kp_from, kp_to, kp_switch, s_T0, s_T_prev, t, target, kp, x, ramp, implicit):
    """A change of the clutch's ``target`` (0 released, 1 engaged) or of the commanded
    motion scale ``kp`` (m values) at time t: the slave's reference is re-anchored and the
    coupling kappa, or K_p, ramps from its present value (``clutch`` = kappa0, kappa1,
    t_switch; ``kp_from``, ``kp_to``, ``kp_switch``: K_p's ramp). A release moves the
    reference to the slave, x[m:] (hold = x_s, anchor = x_m), its jump of s_T taken into the
    observer's offset ``s_T0`` (and the implicit observer's ``s_T_prev``: :func:`release_jump`),
    so the slave holds where it stands and the torque does not jump; otherwise r does not
    jump (hold absorbs the coupling's present offset). Nothing changes when neither moved."""
    m = hold.shape[0]
    kp_moved = False
    for i in range(m):
        if kp[i] != kp_to[i]:
            kp_moved = True
    if target == clutch[1] and not kp_moved:
        return
    kap, kap_dot, _ = clutch_coupling(t, clutch[0], clutch[1], clutch[2], clutch_ramp(ramp, clutch[1]))
    rk, rk_dot, _ = septic(t, kp_switch[0], ramp)
    releasing = target != clutch[1] and target < 0.5
    for i in range(m):
        span = kp_to[i] - kp_from[i]
        kp_now = kp_from[i] + span * rk
        if releasing:
            jump = release_jump(hold[i], anchor[i], x[i], x[m + i], kap * kp_now, kap_dot * kp_now + kap * (span * rk_dot))
            s_T0[m + i] += jump
            if implicit:
                s_T_prev[m + i] += jump
            hold[i] = x[m + i]
        else:
            hold[i] += kap * kp_now * (x[i] - anchor[i])
        anchor[i] = x[i]
        if kp_moved:
            kp_from[i] = kp_now
            kp_to[i] = kp[i]
    if kp_moved:
        kp_switch[0] = t
    if target != clutch[1]:
        clutch[0] = kap
        clutch[1] = target
        clutch[2] = t


@jitable
def coupling_transfer_into(int_s, F_prev, F_T_hat, kp_from, kp_to, s, s_dot, kappa, kappa_dot, K_T, on, dt,
                           implicit):
    """The coordination rows' estimate (64) moved by F_T_hat_1 d(kappa K_p) over the step
    (module docstring, "The clutch's release"): through their s_T integral ``int_s`` (the
    estimate is -(K_T + 1) on times it) and, for the implicit observer, through the last
    step's estimate ``F_prev`` too, so that the multiplier's prediction sees the same force.
    K_p's ramp s, s_dot and kappa, kappa_dot as for :func:`slave_reference_into`."""
    m = kp_from.shape[0]
    k1 = (K_T + 1.0) * on
    if k1 == 0.0:
        return
    for i in range(m):
        span = kp_to[i] - kp_from[i]
        c_dot = kappa_dot * (kp_from[i] + span * s) + kappa * (span * s_dot)
        if c_dot != 0.0:
            d = dt * c_dot * F_T_hat[i]
            int_s[m + i] -= d / k1
            if implicit:
                F_prev[m + i] += d


@jitable
def tool_force_into(A, Ainv, f, tmp, Jf, J, F_hat_arm):
    """A = J_f J^T = J M^-1 J^T (m x m) and the tool-point force f = A^-1 J_f F_hat of one
    arm (the dynamically consistent inverse); Ainv (m x m) and tmp (m) are scratch."""
    matmul_into(A, Jf, J.T)
    matvec_into(tmp, Jf, F_hat_arm)
    spd_inverse_into(Ainv, A)
    matvec_into(f, Ainv, tmp)


@jitable
def reflect_into(out, tmp, F_T_in, A1, f_e, k_f):
    """The target system's input (52'): F_T_in with k_f A_1 f_e added to its master (upper)
    half, F_T_in itself when k_f = 0; tmp: scratch of m values."""
    for i in range(F_T_in.shape[0]):
        out[i] = F_T_in[i]
    if k_f == 0.0:
        return
    matvec_into(tmp, A1, f_e)
    for i in range(tmp.shape[0]):
        out[i] += k_f * tmp[i]


@jitable
def saturate_into(tau, tau_cmd, tau_max):
    """tau = tau_cmd clipped to +-tau_max (inf: no limit); returns whether any entry was."""
    hit = False
    for j in range(tau_cmd.shape[0]):
        t = tau_cmd[j]
        if abs(t) > tau_max[j]:
            hit = True
            t = tau_max[j] if t > 0.0 else -tau_max[j]
        tau[j] = t
    return hit


@jitable
def slave_reference_into(r, r_dot, a_ff, c, x_m, x_m_dot, hold, anchor, kp_from, kp_to, s, s_dot, s_ddot,
                         kappa, kappa_dot, kappa_ddot):
    """The slave's reference r = hold + kappa K_p (x_m - anchor) of the clutch, its rate
    and the part of its acceleration that is not kappa K_p x_m_ddot (a feedforward), into
    r, r_dot, a_ff, and the coupling c = kappa K_p (the lower-left block of S) into c.
    K_p = kp_from + (kp_to - kp_from) s moves along the ramp s (with its rates s_dot,
    s_ddot) after a live change of k_p, and is constant (kp_from == kp_to) otherwise.
    Engaged at the start (hold = anchor = 0, kappa = 1) it is K_p x_m, the paper's
    coordination target (with K_p = 1, x_m exactly)."""
    for i in range(x_m.shape[0]):
        d = x_m[i] - anchor[i]
        span = kp_to[i] - kp_from[i]
        kp = kp_from[i] + span * s
        kp_dot = span * s_dot
        ci = kappa * kp
        ci_dot = kappa_dot * kp + kappa * kp_dot
        ci_ddot = kappa_ddot * kp + 2.0 * kappa_dot * kp_dot + kappa * (span * s_ddot)
        c[i] = ci
        r[i] = hold[i] + ci * d
        r_dot[i] = ci_dot * d + ci * x_m_dot[i]
        a_ff[i] = ci_ddot * d + 2.0 * ci_dot * x_m_dot[i]
