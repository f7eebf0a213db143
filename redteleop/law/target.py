"""The target system (51)-(53) that generates xi_d = [xi_1; xi_2] from the estimated
task-space force, with the optional user-assist velocity field phi (gamma = 1).

It is a unit-mass spring-damper in task space, driven by F_T_hat: B_T and C_T set how the
desired trajectory answers the user's (estimated) push. Its rest point lambda_d = 0 is the
task origin, the arms' home end-effector poses (``redteleop.law.coordinates``).
"""

from __future__ import annotations

from .jit import jitable


@jitable
def target_velocity_into(xi_dot, eta_d, gamma, phi):
    """xi_d_dot = gamma [phi(xi_1); 0] + eta_d (51), into xi_dot."""
    for i in range(eta_d.shape[0]):
        xi_dot[i] = eta_d[i]
    for i in range(phi.shape[0]):
        xi_dot[i] += gamma * phi[i]


@jitable
def target_acceleration_into(eta_dot, lam, xi_d, eta_d, Phi, F_T_hat, B_T, C_T, gamma):
    """eta_d_dot = F_T_hat - B_T eta_d - C_T lambda_d (52) into eta_dot, and lambda_d (53)
    into lam. Phi = int phi(xi_1) dt (m); B_T, C_T are the diagonals (2m)."""
    for i in range(xi_d.shape[0]):
        lam[i] = xi_d[i]
    for i in range(Phi.shape[0]):
        lam[i] -= gamma * Phi[i]
    for i in range(xi_d.shape[0]):
        eta_dot[i] = F_T_hat[i] - B_T[i] * eta_d[i] - C_T[i] * lam[i]


@jitable
def target_advance_into(xi_d, eta_d, Phi, xi_dot, eta_dot, phi, dt):
    """The target system's state to the next sample (explicit Euler): xi_d by (51)'s
    xi_dot, eta_d by (52)'s eta_dot and Phi, the integral of the field phi (53)."""
    for i in range(xi_d.shape[0]):
        xi_d[i] += dt * xi_dot[i]
        eta_d[i] += dt * eta_dot[i]
    for i in range(phi.shape[0]):
        Phi[i] += dt * phi[i]
