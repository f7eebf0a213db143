"""The two RISE-type force observers: joint space (37) and task space (64).

Both have the same form, an integral of the robust integral of the sign of the error:

    F_hat = -(K + 1) [e(t) - e(t0) + int e] - (beta_a + beta_b) int sgn(e)

with e = theta_f_tilde, K = K_s, beta = beta_1 + beta_2 for (37), and e = s_T, K = K_T,
beta = beta_3 + beta_4 for (64). The integrals are state that the controller owns.

Two discretisations (``Gains.observer``; the model compiles one kernel per choice):

- ``"paper"``: explicit Euler, the law as written: the integrals advance by dt times the
  values at the sample, sgn(e) included. The sgn then switches at nearly every sample and
  the estimate chatters by about beta dt per step (the error falls roughly like
  sqrt(dt)); a smooth stand-in tanh(e / eps), eps > 0 (``Gains.sign_epsilon``), is
  documented. Explicit integration is stable only for (K + 1) dt < 2
  (``redteleop.law.params.Gains.check``).
- ``"implicit"``: backward Euler of the same law, with sgn read as the set-valued sign of
  Filippov's solutions (the ones the theorems are about), Sgn(0) = [-1, 1], as Acary and
  Brogliato discretise sliding modes ("Implicit Euler numerical scheme and
  chattering-free implementation of sliding mode systems", Systems & Control Letters 59,
  2010). Each component's multiplier sigma in Sgn(e) is solved with the sample's error:
  a generalised equation whose solution is a saturation, sigma = sat(q / (dt^2 beta)).
  Where |q| <= dt^2 beta the error is zero at the sample and sigma in (-1, 1) is the sgn
  term's equivalent value, so nothing switches: no numerical chattering. The
  continuous-time law is unchanged, so are Theorems 1 and 2 and their conditions
  (beta_1 > sup|F_dot| + sup|F_ddot|, beta_3 likewise); what changes is the discrete
  behaviour, below.

**Joint observer (37), implicit.** theta_f_hat_k = theta_f_hat_{k-1} + dt (u_{k-1} +
F_hat_k) (32) with F_hat_k from the integrals advanced to include step k. With
p = theta_f_hat_{k-1} + dt u_{k-1} - theta_f,k (known at the sample), e = theta_f_tilde,k =
p + dt F_hat_k and F_hat_k = -(K + 1)(e - e0 + I + dt e) - beta (Z + dt sigma) are linear in
(e, sigma) per component: c e = q - dt^2 beta sigma with c = 1 + dt (K + 1)(1 + dt),
q = p + dt [(K + 1)(e0 - I) - beta Z], sigma in Sgn(e), whose unique solution is
sigma = sat(q / (dt^2 beta)), e = (q - dt^2 beta sigma) / c. On the sliding set (e = 0,
sigma in (-1, 1)) F_hat_k is the force the last step's momentum change implies, exactly
F_{k-1} for the plant theta_f,k = theta_f,k-1 + dt (u_{k-1} + F_{k-1}), and the set is kept
while the force changes by less than dt beta per step: the discrete form of
beta > sup|F_dot|, which Theorem 1's condition implies. So a constant force is estimated
exactly after finitely many steps and a ramp of slope a < beta with the error a dt. The
linear part is backward Euler as well: stable for any (K + 1) dt.

**Task observer (64), implicit.** s_T,k does not depend on F_T_hat,k (the estimate acts
through the target system (52) and the torque, i.e. on s_T,k+1: (62), s_T_dot = F_T_hat -
F_bar_T), so the multiplier is solved against s_T one step on, predicted by (62) with the
unknown F_bar_T frozen at the value the last step implies, F_bar_T,k-1 = F_T_hat,k-1 -
(s_T,k - s_T,k-1) / dt (the RISE rejects F_bar_T's rates, not its value, so the nominal
model freezes the value): s_T,k+1 = q - dt^2 beta sigma with q = 2 s_T,k - s_T,k-1 +
dt (F^0_k - F_T_hat,k-1), F^0_k the estimate (64) at the integrals before step k, and
sigma in Sgn(s_T,k+1): sigma = sat(q / (dt^2 beta)), F_T_hat,k = F^0_k - dt beta sigma. On
that set s_T,k+1 = -dt (F_bar_T,k - F_bar_T,k-1) and F_T_hat,k - F_bar_T,k is the second
difference of F_bar_T: O(dt^2 F_bar_T_ddot). Kept while the implied force changes by less
than about dt beta per step, as for (37). The linear part stays explicit: (K_T + 1) dt < 2.
"""

from __future__ import annotations


from .algebra import sign_into, tanh_into
from .jit import jitable
from .params import OBSERVERS

#: The codes the kernel is compiled with: the indices of ``Gains.observer``'s choices.
PAPER, IMPLICIT = OBSERVERS.index("paper"), OBSERVERS.index("implicit")


@jitable
def signum_into(out, e, eps):
    """out = sgn(e) (eps = 0, the paper) or its smooth stand-in tanh(e / eps) (eps > 0)."""
    if eps > 0.0:
        tanh_into(out, e, eps)
    else:
        sign_into(out, e)


@jitable
def rise_estimate_into(out, e, e0, int_e, int_sgn, K, beta, on):
    """The estimate (37) from the error e, its initial value e0 and the integrals, one
    sgn gain beta (= beta_1 + beta_2) for every row; ``on`` = 1, or 0 for the ablation
    without observers (the estimate is then 0)."""
    c = -(K + 1.0) * on
    b = beta * on
    for i in range(e.shape[0]):
        out[i] = c * (e[i] - e0[i] + int_e[i]) - b * int_sgn[i]


@jitable
def rise_estimate_rows_into(out, e, e0, int_e, int_sgn, K, beta_a, beta_b, on):
    """The estimate (64): as :func:`rise_estimate_into` with the sgn gain beta_a + beta_b
    (beta_3 + beta_4) given per row."""
    c = -(K + 1.0) * on
    for i in range(e.shape[0]):
        out[i] = c * (e[i] - e0[i] + int_e[i]) - ((beta_a[i] + beta_b[i]) * on) * int_sgn[i]


@jitable
def _sat(x):
    """x clipped to [-1, 1]: the solution of the implicit sgn's generalised equation."""
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


@jitable
def rise_implicit_into(e, e0, int_e, int_sgn, K, beta, on, dt):
    """Backward Euler of (32), (37) at one sample (module docstring): ``e`` holds p =
    theta_f_hat_{k-1} + dt u_{k-1} - theta_f,k on entry and theta_f_tilde,k on return;
    the integrals int_e, int_sgn are advanced to include step k (int_sgn by dt sigma), so
    that :func:`rise_estimate_into` then gives F_hat_k. K, beta (= beta_1 + beta_2) and
    ``on`` as there (``on`` = 0: no estimate, e = p, the sgn integral unchanged; int_e
    still advances by dt p, as on the explicit path)."""
    K1 = (K + 1.0) * on
    b = beta * on
    c = 1.0 + dt * K1 * (1.0 + dt)
    hb = dt * dt * b
    for i in range(e.shape[0]):
        q = e[i] + dt * (K1 * (e0[i] - int_e[i]) - b * int_sgn[i])
        sigma = _sat(q / hb) if hb > 0.0 else 0.0
        ei = (q - hb * sigma) / c
        e[i] = ei
        int_e[i] += dt * ei
        int_sgn[i] += dt * sigma


@jitable
def rise_implicit_rows_into(F, sigma, s, s_prev, F_prev, beta_a, beta_b, on, dt):
    """The multiplier of (64), implicit (module docstring): ``F`` holds the estimate
    :func:`rise_estimate_rows_into` gives at the integrals before step k on entry and
    F_T_hat,k on return; ``sigma`` gets the multipliers (the sgn integral advances by
    dt sigma after the step); s_prev, F_prev: s_T and F_T_hat of the last step; the sgn
    gain beta_a + beta_b (beta_3 + beta_4) per row, ``on`` as for (37)."""
    for i in range(s.shape[0]):
        b = (beta_a[i] + beta_b[i]) * on
        hb = dt * dt * b
        q = 2.0 * s[i] - s_prev[i] + dt * (F[i] - F_prev[i])
        x = _sat(q / hb) if hb > 0.0 else 0.0
        sigma[i] = x
        F[i] -= dt * b * x


@jitable
def joint_observer_advance_into(theta_f_hat, int_e, int_sgn, sgn, theta_f, e, u, F_hat, eps, dt, implicit):
    """The joint-space observer's state to the next sample: (32) theta_f_hat += dt (u +
    F_hat) and the integrals of e = theta_f_tilde and sgn(e) (37) by explicit Euler; with
    the ``implicit`` discretisation theta_f_hat = theta_f + e + dt u (F_hat enters at the
    next sample; :func:`rise_implicit_into` advanced the integrals). ``sgn``: scratch."""
    n = e.shape[0]
    if implicit:
        for i in range(n):
            theta_f_hat[i] = theta_f[i] + e[i] + dt * u[i]
        return
    for i in range(n):
        theta_f_hat[i] += dt * (u[i] + F_hat[i])                        # (32)
        int_e[i] += dt * e[i]
    signum_into(sgn, e, eps)
    for i in range(n):
        int_sgn[i] += dt * sgn[i]


@jitable
def task_observer_advance_into(int_s, int_sgn, s_prev, F_prev, sgn, s, F_T_hat, eps, dt, frozen, implicit):
    """The task-space observer's (64) integrals of s = s_T and sgn(s) to the next sample
    (explicit Euler; ``implicit``: ``sgn`` holds the multipliers already, and the sample's s
    and F_T_hat are kept for the next solve). Anti-windup: while ``frozen`` (a limit is
    reached) no row grows |F_T_hat|."""
    K = s.shape[0]
    if not implicit:
        signum_into(sgn, s, eps)
    for i in range(K):
        if frozen and F_T_hat[i] * s[i] < 0.0:
            continue
        int_s[i] += dt * s[i]
        int_sgn[i] += dt * sgn[i]
    if implicit:
        for i in range(K):
            s_prev[i] = s[i]
            F_prev[i] = F_T_hat[i]
