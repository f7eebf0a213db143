"""A literal second copy of the control law, written straight from SPEC.md, for checking.

Full stacked 2n x 2n and 2m x 2n block-diagonal matrices, explicit
``np.linalg.inv``, J_f^+ = J_f^T (J_f J_f^T)^-1, the torque (30) from Pinocchio's
nonLinearEffects and M_dot theta_dot (not the library's identity g - C^T theta_dot), the
frame Jacobians from ``getFrameJacobian`` / ``getFrameJacobianTimeVariation``, the pose
coordinate from ``pin.log3`` / ``pin.Jlog3``, the joint-limit sub-task from its definition.
It imports nothing of the library's law (``redteleop.law.kernel`` and its parts): only the arms'
Pinocchio models, the gains dataclass and, for gamma = 1, the velocity field object, which
is an input of the law. It is slow on purpose: every line is one equation.

Beyond the paper (README "Contact: force feedback, limits, scaling, clutch"), written from
that text: force reflection k_f, motion scaling K_p, the live changes of both along a C3
ramp, the clutch (the slave's reference r = hold + kappa K_p (x_m - anchor), re-anchored
where it is at each engagement or k_p change and moved to the slave at each release, the
jump of s_T taken by the observer's offset s_T0, kappa ramping over ``ramp`` to engage and a fifth of it to release,
the coordination rows' force estimate moving with kappa K_p, the reflection weighted by
1 - (1 - kappa)^31), the torque and task-force limits with anti-windup, a
known added torque and a given environment force to reflect.

``benchmarks/control_rate.py`` times it as (c); ``tests/backends/test_fast_path.py`` checks the
library's torques against it over closed-loop runs, ``tests/law/test_lockstep.py`` the stored
state after every step.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from redteleop import Gains


def block_diag(A, B):
    """blkdiag(A, B) (scipy.linalg.block_diag does the same, at ten times the call cost)."""
    out = np.zeros((A.shape[0] + B.shape[0], A.shape[1] + B.shape[1]))
    out[:A.shape[0], :A.shape[1]] = A
    out[A.shape[0]:, A.shape[1]:] = B
    return out


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _sgn(e, eps):
    """sgn (eps = 0, the paper) or tanh(e / eps) (Gains.sign_epsilon > 0)."""
    return np.tanh(e / eps) if eps > 0.0 else np.sign(e)


def _set_valued_sgn(p, a, b):
    """The solution (x, sigma) of x = p - a x - b sigma with sigma in Sgn(x) (sgn, and the
    whole of [-1, 1] at x = 0), a > -1, b >= 0, per component, by its cases: x = 0 if
    |p| <= b (sigma = p / b), else sigma = sgn(p) and x = (p - b sigma) / (1 + a). This is
    the backward-Euler step of a sliding mode (Acary and Brogliato, 2010)."""
    p = np.asarray(p, dtype=float)
    b = np.broadcast_to(np.asarray(b, dtype=float), p.shape)
    x, sigma = np.zeros_like(p), np.zeros_like(p)
    for i in range(p.size):
        if b[i] > 0.0 and abs(p[i]) <= b[i]:      # on the sliding set
            sigma[i] = p[i] / b[i]
        else:
            sigma[i] = np.sign(p[i]) if b[i] > 0.0 else 0.0
            x[i] = (p[i] - b[i] * sigma[i]) / (1.0 + a)
    return x, sigma


def _quintic(t, t0, T):
    """C2 ramp of the sub-task over [t0, t0 + T] and its rate (Gains.subtask_ramp)."""
    if T <= 0.0:
        return 1.0, 0.0
    s = (t - t0) / T
    if s <= 0.0:
        return 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0
    return 10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4) / T


def _septic(t, t0, T):
    """C3 ramp over [t0, t0 + T] of the live changes of k_p and k_f (the clutch's ramp):
    35 s^4 - 84 s^5 + 70 s^6 - 20 s^7 and its first two time derivatives."""
    if T <= 0.0:
        return 1.0, 0.0, 0.0
    s = (t - t0) / T
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    value = 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7
    rate = (140 * s**3 - 420 * s**4 + 420 * s**5 - 140 * s**6) / T
    accel = (420 * s**2 - 1680 * s**3 + 2100 * s**4 - 840 * s**5) / T**2
    return value, rate, accel


#: A release ramps the coupling down in this fraction of the engaging ramp (README: "a
#: fifth of it to release").
RELEASE_FRACTION = 1.0 / 5.0
#: The reflected force is weighted by 1 - (1 - kappa)^31 (README: the master feels the
#: contact until the slave has let go).
REFLECTION_ORDER = 31


def _jlog3_rate(w, w_dot):
    """d/dt Jlog3(w) for Jlog3 = I + [w]/2 + c(t) [w]^2, c(t) = 1/t^2 - (1 + cos t)/(2 t sin t),
    t = |w|: d/dt = [w_dot]/2 + c'(t) t_dot [w]^2 + c ([w_dot][w] + [w][w_dot]) with
    c'(t) = -2/t^3 + (1 + cos t)(t + sin t)/(2 t^2 sin^2 t)."""
    t = float(np.linalg.norm(w))
    W, Wd = _skew(w), _skew(w_dot)
    if t < 1e-2:  # Taylor series (the closed forms cancel)
        c = 1 / 12 + t**2 / 720 + t**4 / 30240
        dc = t / 360 + t**3 / 7560 + t**5 / 201600
    else:
        c = 1 / t**2 - (1 + np.cos(t)) / (2 * t * np.sin(t))
        dc = -2 / t**3 + (1 + np.cos(t)) * (t + np.sin(t)) / (2 * t**2 * np.sin(t) ** 2)
    t_dot = float(w @ w_dot) / t if t > 1e-12 else 0.0
    return 0.5 * Wd + dc * t_dot * (W @ W) + c * (Wd @ W + W @ Wd)


class ReferenceController:
    """The paper's controller, literally. Same constructor arguments as
    ``redteleop.RedundantTeleopController`` (``subtask``: None = joint limits on both arms,
    or a pair of objects with ``evaluate(q, v) -> (rho, grad, hess_v)``), same ``reset`` and
    ``step`` semantics, the same signals in ``last``."""

    def __init__(self, tele, dt: float, gains: Gains | None = None, subtask=None, assist=None,
                 reflection: float = 0.0, motion_scale: float = 1.0, tau_max=None, f_max: float = np.inf,
                 ramp: float = 1.0):
        """``reflection`` k_f, ``motion_scale`` k_p, ``tau_max`` (None: no torque limit) and
        ``f_max`` as in ``redteleop.law.feedback``; ``ramp`` (s, the library's
        ``clutch_ramp``): the C3 ramp of a live change of k_f or k_p (``set_reflection``,
        ``set_motion_scale``) and of engaging the clutch (``clutch``; a fifth of it to
        release). Engaged at construction."""
        self.tele = tele
        self.k_f = float(reflection)
        self.ramp = float(ramp)
        self.tau_max = None if tau_max is None else np.asarray(tau_max, dtype=float)
        self.f_max = float(f_max)
        self.dt = float(dt)
        self.gains = Gains() if gains is None else gains
        self.assist = assist
        self.gamma = 0.0 if assist is None else 1.0
        self.subtask = subtask
        self.data = [a.create_data() for a in tele.arms]
        self.last: dict = {}
        self.tau_in = None   # a known torque added to the law's (add_torque)
        self.f_e_in = None   # an environment force to reflect instead of the own estimate (reflect_force)
        self.clutch_target = 1.0   # the clutch's command: 1 engaged, 0 released (clutch)
        m = tele.m
        self.k_p = np.ones(m)
        self.k_p[:3] = motion_scale                                    # position rows scaled
        self.B_T = np.diag(self.gains.diagonal("B_T", m))
        self.C_T = np.diag(self.gains.diagonal("C_T", m))
        # (64)'s sgn gain, one per row of s_T (Gains.beta3, beta4: a scalar, 2m values or
        # the task default)
        self.beta_T = self.gains.diagonal("beta3", m) + self.gains.diagonal("beta4", m)

    # -- the model quantities, stacked ------------------------------------------------
    def _task(self, i, q, v):
        """x_i, J_i, J_dot_i from Pinocchio's frame quantities (4)-(9)."""
        tele, arm, data = self.tele, self.tele.arms[i], self.data[i]
        model = arm.model
        pin.computeJointJacobians(model, data, q)
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.updateFramePlacements(model, data)
        J6 = pin.getFrameJacobian(model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        J6d = pin.getFrameJacobianTimeVariation(model, data, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        oMf = data.oMf[arm.frame_id]
        home = tele.home_placements[i]
        p = oMf.translation - home.translation
        if tele.task == "position":
            return p, J6[:3], J6d[:3]
        R = oMf.rotation
        R_rel = home.rotation.T @ R
        w = pin.log3(R_rel)
        Jw, Jwd = J6[3:], J6d[3:]
        omega = Jw @ v
        L = pin.Jlog3(R_rel)
        J_rot = L @ R.T @ Jw                       # d/dt log3(R_rel) = Jlog3 omega_local
        w_dot = J_rot @ v
        J_rot_dot = _jlog3_rate(w, w_dot) @ R.T @ Jw + L @ (R.T @ (Jwd - _skew(omega) @ Jw))
        return (np.concatenate([p, w]), np.vstack([J6[:3], J_rot]), np.vstack([J6d[:3], J_rot_dot]))

    def _model(self, q, v):
        tele = self.tele
        parts = []
        for i, s in enumerate(tele.slices):
            arm, data = tele.arms[i], self.data[i]
            qi, vi = q[s], v[s]
            M = pin.crba(arm.model, data, qi)   # Pinocchio's Python crba returns M symmetrised
            C = pin.computeCoriolisMatrix(arm.model, data, qi, vi)
            nle = pin.nonLinearEffects(arm.model, data, qi, vi)
            x, J, Jd = self._task(i, qi, vi)
            parts.append((M, C, nle, x, J, Jd))
        (M1, C1, nle1, x1, J1, Jd1), (M2, C2, nle2, x2, J2, Jd2) = parts
        return (block_diag(M1, M2), block_diag(C1, C2), np.concatenate([nle1, nle2]),
                np.concatenate([x1, x2]), block_diag(J1, J2), block_diag(Jd1, Jd2))

    def _subtask_terms(self, q, v):
        """y_a (78), J_s (80) and J_s_dot = (nabla^2 y_a theta_dot)^T, block by arm."""
        tele, g = self.tele, self.gains
        y_a, Js, Js_dot = 0.0, [], []
        for i, (arm, s) in enumerate(zip(tele.arms, tele.slices)):
            qi, vi = q[s], v[s]
            k = g.k[i]
            if self.subtask is None:  # joint limits: rho = (1/n) sum 4 d (1 - d)
                span = arm.upper - arm.lower
                d = (qi - arm.lower) / span
                rho = float(np.sum(4 * d * (1 - d))) / arm.n
                grad = 4 * (1 - 2 * d) / span / arm.n
                hess = np.diag(-8 / span**2 / arm.n)
                hess_v = hess @ vi
            else:
                rho, grad, hess_v = self.subtask[i].evaluate(qi, vi)
            y = np.exp(-k * rho)                                        # (77)
            dy = -k * y * grad                                          # d y / d theta
            # nabla^2 y theta_dot = k^2 y (grad^T theta_dot) grad - k y (nabla^2 rho) theta_dot
            Js_dot.append(k * k * y * (grad @ vi) * grad - k * y * hess_v)
            Js.append(dy)
            y_a += y
        return y_a, np.concatenate(Js)[None, :], np.concatenate(Js_dot)[None, :]

    # -- the controller -----------------------------------------------------------------
    def reset(self, q0, v0=None, t0: float = 0.0, xi_d0=None):
        """theta_f_hat(t0) = theta_f(t0), every integral 0, eta_d = 0, xi_d(t0) = xi_d0
        (None: 0; "current": [x_m(t0); 0]), s_T(t0) such that F_T_hat(t0) = 0."""
        tele, m = self.tele, self.tele.m
        q0 = np.asarray(q0, dtype=float)
        v0 = np.zeros(tele.nv) if v0 is None else np.asarray(v0, dtype=float)
        M, C, nle, x, J, Jd = self._model(q0, v0)
        N, K = tele.nv, 2 * m
        self.t0 = float(t0)
        self.theta_f_hat = M @ v0                 # theta_f_tilde(t0) = 0
        self.theta_f_tilde0 = np.zeros(N)
        self.int_tf = np.zeros(N)
        self.int_sgn_tf = np.zeros(N)
        if xi_d0 is None:
            self.xi_d = np.zeros(K)               # the target system's rest point
        elif isinstance(xi_d0, str) and xi_d0 == "current":
            self.xi_d = np.concatenate([x[:m], np.zeros(m)])
        else:
            self.xi_d = np.array(xi_d0, dtype=float)
        self.eta_d = np.zeros(K)
        self.Phi = np.zeros(m)                    # int phi(xi_1)
        self.int_sT = np.zeros(K)
        self.int_sgn_sT = np.zeros(K)
        # the slave's reference r = hold + K_p(t) (x_m - anchor); K_p(t) and k_f(t) ramp from
        # *_from to *_to from *_switch on after a live change
        self.hold, self.anchor = np.zeros(m), np.zeros(m)
        self.kp_from, self.kp_to, self.kp_switch = self.k_p.copy(), self.k_p.copy(), self.t0
        self.kf_from, self.kf_to, self.kf_switch = self.k_f, self.k_f, self.t0
        # the clutch keeps its command: the coupling kappa starts there, not ramping
        self.kappa_from = self.kappa_to = self.clutch_target
        self.kappa_switch = self.t0
        xi_d_dot = self.eta_d.copy()
        if self.assist is not None:
            xi_d_dot[:m] += self.assist(self.xi_d[:m])[0]
        if self.clutch_target == 1.0:
            S = np.block([[np.eye(m), np.zeros((m, m))], [np.diag(self.k_p), -np.eye(m)]])   # (43), scaled
            x_bar = S @ x + np.concatenate([np.zeros(m), self.xi_d[m:]])
            x_bar_dot = S @ (J @ v0) + np.concatenate([np.zeros(m), xi_d_dot[m:]])
        else:  # released: the slave holds where it starts, r = x_s (anchor x_m), r_dot = 0
            self.hold, self.anchor = x[m:].copy(), x[:m].copy()
            x_dot = J @ v0
            x_bar = np.concatenate([x[:m], self.hold - x[m:] + self.xi_d[m:]])
            x_bar_dot = np.concatenate([x_dot[:m], -x_dot[m:] + xi_d_dot[m:]])
        self.s_T0 = (xi_d_dot - x_bar_dot) + (self.xi_d - x_bar)   # F_T_hat(t0) = 0
        # Gains.observer = "implicit": the last step's s_T and F_T_hat (no force implied
        # before the first step); theta_f_hat then holds theta_f_hat + dt u of the last step
        self.s_T_prev = self.s_T0.copy()
        self.F_T_hat_prev = np.zeros(K)

    def load_state(self, state) -> None:
        """Take the integrators of a library controller (its ``ControllerState``), so that
        one step of both starts from the same state: with the paper's exact sgn, a
        component of theta_f_tilde or s_T that is zero up to rounding (theta_f_tilde(t0) = 0
        by construction) gets its sign from the last bit, and two implementations drift
        apart by beta dt per such step; compared from the same state, their torques agree
        to rounding."""
        self.theta_f_hat = np.array(state.theta_f_hat)
        self.int_tf = np.array(state.int_theta_f_tilde)
        self.int_sgn_tf = np.array(state.int_sgn_theta_f_tilde)
        self.theta_f_tilde0 = np.array(state.theta_f_tilde0)
        self.xi_d = np.array(state.xi_d)
        self.eta_d = np.array(state.eta_d)
        self.Phi = np.array(state.Phi)
        self.int_sT = np.array(state.int_s_T)
        self.int_sgn_sT = np.array(state.int_sgn_s_T)
        self.s_T0 = np.array(state.s_T0)
        self.t0 = float(state.t0[0])
        self.hold, self.anchor = np.array(state.hold), np.array(state.anchor)
        self.kp_from, self.kp_to, self.kp_switch = np.array(state.kp_from), np.array(state.kp_to), float(state.kp_switch[0])
        self.kf_from, self.kf_to, self.kf_switch = (float(e) for e in state.reflect)
        self.kappa_from, self.kappa_to, self.kappa_switch = (float(e) for e in state.clutch)
        self.s_T_prev = np.array(state.s_T_prev)
        self.F_T_hat_prev = np.array(state.F_T_hat_prev)

    def state_dict(self, full: bool = False) -> dict:
        """The integrals under the names of the library's ``ControllerState``; ``full``:
        also the clutch's and the live ramps' (hold, anchor, clutch = (kappa from, kappa to,
        switch time), kp_from, kp_to, kp_switch, reflect = (k_f from, k_f to, switch time))
        and t0, i.e. every entry of the library's state."""
        out = {"theta_f_hat": self.theta_f_hat, "int_theta_f_tilde": self.int_tf,
               "int_sgn_theta_f_tilde": self.int_sgn_tf, "theta_f_tilde0": self.theta_f_tilde0,
               "xi_d": self.xi_d, "eta_d": self.eta_d, "Phi": self.Phi, "int_s_T": self.int_sT,
               "int_sgn_s_T": self.int_sgn_sT, "s_T0": self.s_T0, "s_T_prev": self.s_T_prev,
               "F_T_hat_prev": self.F_T_hat_prev}
        if full:
            out.update(t0=np.array([self.t0]), hold=self.hold, anchor=self.anchor,
                       clutch=np.array([self.kappa_from, self.kappa_to, self.kappa_switch]),
                       kp_from=self.kp_from, kp_to=self.kp_to, kp_switch=np.array([self.kp_switch]),
                       reflect=np.array([self.kf_from, self.kf_to, self.kf_switch]))
        return out

    def clutch(self, engaged: bool) -> None:
        """Release (False) or engage (True) the clutch from the next step on: the slave's
        reference is re-anchored where it is (engage) or moved to the slave, s_T's jump into
        s_T0 (release), and the coupling kappa moves from its
        present value along the C3 ramp (``ramp`` to engage, a fifth of it to release)."""
        self.clutch_target = 1.0 if engaged else 0.0

    def reflect_force(self, f_e=None) -> None:
        """The environment force (m values) reflected from the next step on instead of the
        own estimate f_hat_e (``RedundantTeleopController.reflect_force``); None: the own."""
        self.f_e_in = None if f_e is None else np.array(f_e, dtype=float)

    def _coupling(self, t):
        """kappa(t) and its first two rates: from kappa_from to kappa_to along the C3 ramp
        started at kappa_switch, over ``ramp`` toward engaged, a fifth of it toward released."""
        length = self.ramp if self.kappa_to == 1.0 else RELEASE_FRACTION * self.ramp
        s, s_dot, s_ddot = _septic(t, self.kappa_switch, length)
        span = self.kappa_to - self.kappa_from
        return self.kappa_from + span * s, span * s_dot, span * s_ddot

    def set_reflection(self, k_f: float) -> None:
        """k_f from the next step on, reached along the C3 ramp."""
        self.k_f = float(k_f)

    def set_motion_scale(self, k_p: float) -> None:
        """k_p (position rows) from the next step on: the slave's reference re-anchored
        where the slave stands, K_p reached along the C3 ramp."""
        self.k_p = self.k_p.copy()
        self.k_p[:3] = k_p

    def step(self, t, q, v):
        tele, g, dt = self.tele, self.gains, self.dt
        m, N = tele.m, tele.nv
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        on = 1.0 if g.observers else 0.0
        B_T, C_T = self.B_T, self.C_T

        # Model (10)-(17), derived M_dot and J_f_dot.
        M, C, nle, x, J, J_dot = self._model(q, v)

        # Motion scaling K_p(t), the clutch's coupling kappa(t) and reflection k_f(t): a new
        # k_p or an engagement re-anchors the slave's reference r = hold + kappa K_p (x_m - anchor)
        # where it is now (r does not jump); a release moves it to the slave (hold = x_s,
        # anchor = x_m), the jump of s_T = e_2_dot + e_2 going into the observer's offset s_T0
        # so that F_T_hat does not jump. Then K_p and kappa move along their ramps from their
        # present values.
        x_m = x[:m]
        kp_changed = not np.array_equal(self.k_p, self.kp_to)
        clutch_changed = self.clutch_target != self.kappa_to
        if kp_changed or clutch_changed:
            s_kp_now, s_kp_dot_now, _ = _septic(t, self.kp_switch, self.ramp)
            kp_now = self.kp_from + (self.kp_to - self.kp_from) * s_kp_now
            kappa_now, kappa_dot_now, _ = self._coupling(t)
            d = x_m - self.anchor
            r_before = self.hold + kappa_now * kp_now * d
            if clutch_changed and self.clutch_target == 0.0:
                C_dot_now = kappa_dot_now * kp_now + kappa_now * (self.kp_to - self.kp_from) * s_kp_dot_now
                # r: r_before -> x_s, r_dot: C_dot d + C x_m_dot -> C x_m_dot
                jump = np.concatenate([np.zeros(m), C_dot_now * d - (x[m:] - r_before)])
                self.s_T0 = self.s_T0 + jump
                if g.observer == "implicit":
                    self.s_T_prev = self.s_T_prev + jump
                self.hold = x[m:].copy()
            else:
                self.hold = r_before
            self.anchor = x_m.copy()
            if kp_changed:
                self.kp_from, self.kp_to, self.kp_switch = kp_now, self.k_p.copy(), float(t)
            if clutch_changed:
                self.kappa_from, self.kappa_to, self.kappa_switch = kappa_now, self.clutch_target, float(t)
        if self.k_f != self.kf_to:
            kf_now = self.kf_from + (self.kf_to - self.kf_from) * _septic(t, self.kf_switch, self.ramp)[0]
            self.kf_from, self.kf_to, self.kf_switch = kf_now, self.k_f, float(t)
        s_kp, s_kp_dot, s_kp_ddot = _septic(t, self.kp_switch, self.ramp)
        K_p = np.diag(self.kp_from + (self.kp_to - self.kp_from) * s_kp)
        K_p_dot = np.diag((self.kp_to - self.kp_from) * s_kp_dot)
        K_p_ddot = np.diag((self.kp_to - self.kp_from) * s_kp_ddot)
        k_f = self.kf_from + (self.kf_to - self.kf_from) * _septic(t, self.kf_switch, self.ramp)[0]
        kappa, kappa_dot, kappa_ddot = self._coupling(t)
        # the coupling C = kappa K_p and its rates (product rule): r = hold + C (x_m - anchor)
        C_p = kappa * K_p
        C_p_dot = kappa_dot * K_p + kappa * K_p_dot
        C_p_ddot = kappa_ddot * K_p + 2 * kappa_dot * K_p_dot + kappa * K_p_ddot
        S = np.block([[np.eye(m), np.zeros((m, m))], [C_p, -np.eye(m)]])               # (43), scaled
        S_inv = np.linalg.inv(S)
        M_inv = np.linalg.inv(M)
        M_dot = C + C.T
        theta_f = M @ v                                                 # (16)
        J_f = J @ M_inv                                                 # (17)
        J_f_dot = J_dot @ M_inv - J @ M_inv @ M_dot @ M_inv
        # (20)-(28)
        A_inv = np.linalg.inv(J_f @ J_f.T)
        J_f_pinv = J_f.T @ A_inv                                        # (20)
        P = np.eye(N) - J_f_pinv @ J_f
        J_f_pinv_dot = J_f_dot.T @ A_inv - J_f.T @ A_inv @ (J_f_dot @ J_f.T + J_f @ J_f_dot.T) @ A_inv
        J_phi = J_f_pinv_dot @ J_f + J_f_pinv @ J_f_dot @ J_f_pinv @ J_f  # (28)
        sigma_min = float(np.linalg.svd(J_f, compute_uv=False).min())

        # Joint-space observer (33), (37).
        implicit = g.observer == "implicit"
        K_s1, beta_f = on * (g.Ks + 1), on * (g.beta1 + g.beta2)
        if implicit:
            # Backward Euler of (32), (37): theta_f_hat(t_k) = (theta_f_hat + dt u, of the last
            # step) + dt F_hat(t_k), F_hat(t_k) = -(Ks + 1)[tf - tf(t0) + int_tf + dt tf]
            # - beta (int_sgn + dt sigma), sigma in Sgn(tf), tf = theta_f_hat(t_k) - theta_f:
            # tf = p - dt (Ks + 1)(1 + dt) tf - dt^2 beta sigma, p the rest.
            F_0 = -K_s1 * (-self.theta_f_tilde0 + self.int_tf) - beta_f * self.int_sgn_tf
            p = self.theta_f_hat - theta_f + dt * F_0
            tf_tilde, sigma_f = _set_valued_sgn(p, dt * K_s1 * (1.0 + dt), dt * dt * beta_f)
            self.int_tf = self.int_tf + dt * tf_tilde
            self.int_sgn_tf = self.int_sgn_tf + dt * sigma_f
        else:
            tf_tilde = self.theta_f_hat - theta_f
        F_hat = on * (-(g.Ks + 1) * (tf_tilde - self.theta_f_tilde0 + self.int_tf)
                      - (g.beta1 + g.beta2) * self.int_sgn_tf)

        # Target system (51)-(53), errors (42)-(48), task observer (64).
        if self.assist is not None:
            phi, dphi = self.assist(self.xi_d[:m].copy())
        else:
            phi, dphi = np.zeros(m), np.zeros((m, m))
        gamma = self.gamma
        xi_d_dot = gamma * np.concatenate([phi, np.zeros(m)]) + self.eta_d        # (51)
        lam = self.xi_d - gamma * np.concatenate([self.Phi, np.zeros(m)])          # (53)
        x_dot = J @ v
        x_s, x_m_dot, x_s_dot = x[m:], x_dot[:m], x_dot[m:]
        d = x_m - self.anchor
        r = self.hold + C_p @ d                                                    # the slave's reference
        r_dot = C_p_dot @ d + C_p @ x_m_dot
        a_ff = C_p_ddot @ d + 2 * C_p_dot @ x_m_dot                                # r_ddot - C x_m_ddot
        x_bar = np.concatenate([x_m, r - x_s + self.xi_d[m:]])                     # (42)
        x_bar_dot = np.concatenate([x_m_dot, r_dot - x_s_dot + xi_d_dot[m:]])
        e_T = self.xi_d - x_bar                                                    # (46)
        e_T_dot = xi_d_dot - x_bar_dot
        s_T = e_T_dot + e_T                                                        # (44)
        F_T_hat = on * (-(g.K_T + 1) * (s_T - self.s_T0 + self.int_sT)
                        - self.beta_T * self.int_sgn_sT)                           # (64)
        if implicit:
            # The multiplier sigma in Sgn(s_T one step on), predicted by (62) with F_bar_T
            # at the value the last step implies: s_T' = s_T + dt (F_T_hat - dt beta sigma - F_bar)
            F_bar_last = self.F_T_hat_prev - (s_T - self.s_T_prev) / dt
            _, sigma_T = _set_valued_sgn(s_T + dt * (F_T_hat - F_bar_last), 0.0, dt * dt * on * self.beta_T)
            F_T_hat = F_T_hat - dt * on * self.beta_T * sigma_T
        # Tool-point forces from F_hat (dynamically consistent inverse), reflection (52').
        A = J @ M_inv @ J.T
        f_hat = np.linalg.inv(A) @ J @ M_inv @ F_hat
        f_e = f_hat[m:] if self.f_e_in is None else self.f_e_in
        w = 1.0 - (1.0 - kappa) ** REFLECTION_ORDER                              # the reflection's weight
        reflected = np.concatenate([k_f * w * A[:m, :m] @ f_e, np.zeros(m)])      # k_f w A_1 f_e
        eta_d_dot = F_T_hat + reflected - B_T @ self.eta_d - C_T @ lam            # (52')
        phi_dot = dphi @ xi_d_dot[:m]
        xi2_ddot = eta_d_dot[m:]
        u_T_bar = s_T - e_T                                                        # (61)
        u_T = (-J_f_dot @ theta_f
               + S_inv @ (gamma * np.concatenate([phi_dot, np.zeros(m)]) - B_T @ self.eta_d - C_T @ lam
                          + reflected - np.concatenate([np.zeros(m), xi2_ddot + a_ff]))
               + S_inv @ u_T_bar)                                                  # (58)

        # Sub-task (77)-(83) with its C2 ramp.
        y_a, J_s, J_s_dot = self._subtask_terms(q, v)
        y_a_dot = float((J_s @ v)[0])                                              # (79)
        J_s_bar = J_s @ M_inv                                                      # (81)
        J_s_bar_dot = J_s_dot @ M_inv - J_s @ M_inv @ M_dot @ M_inv
        g_sub = -g.K_g * J_s_bar.T[:, 0] * y_a                                     # (83)
        g_sub_dot = -g.K_g * (J_s_bar_dot.T[:, 0] * y_a + J_s_bar.T[:, 0] * y_a_dot)
        r, r_dot = _quintic(t, self.t0, g.subtask_ramp)
        g_sub, g_sub_dot = r * g_sub, r * g_sub_dot + r_dot * g_sub

        # Null space (71), (75); control (50); torque (30).
        e_N_dot = P @ (g_sub - theta_f)                                            # (71)
        jphi = J_phi if g.jphi_term else np.zeros_like(J_phi)
        u_N = -jphi @ (g_sub - theta_f) + g_sub_dot + g.K_N * e_N_dot - F_hat      # (75)
        u = J_f_pinv @ u_T + P @ u_N                                               # (50)
        tau = u + nle - M_dot @ v                                                  # (30)
        clipped = self.tau_max is not None and bool(np.any(np.abs(tau) > self.tau_max))
        if clipped:  # saturation: the observer integrates what the arms received
            tau_out = np.clip(tau, -self.tau_max, self.tau_max)
            u = u + (tau_out - tau)
            tau = tau_out
        if self.tau_in is not None:  # a known torque on top of the law's: applied, and in (32)
            tau = tau + self.tau_in
            u = u + self.tau_in
        frozen = clipped or float(np.linalg.norm(f_hat[m:])) > self.f_max
        # anti-windup: no row of (64) whose integration grows |F_T_hat| advances
        advance = (F_T_hat * s_T >= 0.0).astype(float) if frozen else np.ones(2 * m)

        self.last = {"F_hat": F_hat, "F_T_hat": F_T_hat, "e_T": e_T, "s_T": s_T, "e_N_dot": e_N_dot,
                     "g": g_sub, "y_a": y_a, "sigma_min": sigma_min, "x": x, "xi_d": self.xi_d.copy(),
                     "f_hat": f_hat, "kappa": np.array(kappa), "k_f": np.array(k_f),
                     "k_p": np.array(K_p[0, 0])}

        # Explicit Euler of every integral, with the plant's step.
        eps = g.sign_epsilon
        if implicit:  # F_hat enters (32) at the next sample; the integrals include this step
            self.theta_f_hat = theta_f + tf_tilde + dt * u
        else:
            self.theta_f_hat = self.theta_f_hat + dt * (u + F_hat)                # (32)
            self.int_tf = self.int_tf + dt * tf_tilde
            self.int_sgn_tf = self.int_sgn_tf + dt * _sgn(tf_tilde, eps)
        self.xi_d = self.xi_d + dt * xi_d_dot
        self.eta_d = self.eta_d + dt * eta_d_dot
        self.Phi = self.Phi + dt * phi
        self.int_sT = self.int_sT + dt * advance * s_T
        self.int_sgn_sT = self.int_sgn_sT + dt * advance * (sigma_T if implicit else _sgn(s_T, eps))
        if implicit:
            self.s_T_prev, self.F_T_hat_prev = s_T, F_T_hat
        # the coordination rows' force of (64) moves with the coupling C = kappa K_p:
        # F_T_hat_2 by F_T_hat_1 dC (explicit Euler), through int s_T (and the last step's
        # estimate, which the implicit multiplier's prediction reads)
        shift = dt * np.diag(C_p_dot) * F_T_hat[:m]
        self.int_sT = self.int_sT - on * np.concatenate([np.zeros(m), shift]) / (g.K_T + 1)
        if implicit:
            self.F_T_hat_prev = self.F_T_hat_prev + on * np.concatenate([np.zeros(m), shift])
        return tau

    def add_torque(self, tau=None) -> None:
        """A torque (2n values) added to (30) from the next step on, known to (32)
        (``RedundantTeleopController.add_torque``); None: none."""
        self.tau_in = None if tau is None else np.array(tau, dtype=float)

    def signals(self) -> dict:
        return self.last
