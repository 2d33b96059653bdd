"""
Leader-follower formation output of Section 2.5: eqs. (9), (10), (12).

The output of follower i is the point its formation vector ``q = (rho, theta)``
places on the leader, ``z = h(p) = (x + rho cos(phi + theta), y + rho sin(phi + theta))``
(9); the formation is reached when ``z = z_d`` (the leader's position).  The
formation vector may vary in time (Assumption 2): ``dq`` and ``ddq`` are its
derivatives, zero for a fixed formation.
"""

import numpy as np


def output(p, rho, theta):
    """Eq. (9): ``z = h(p)``; ``p`` (N, 3), ``rho``/``theta`` (N,) -> (N, 2)."""
    psi = p[..., 2] + theta
    z = np.empty(p.shape[:-1] + (2,))
    z[..., 0] = p[..., 0] + rho * np.cos(psi)
    z[..., 1] = p[..., 1] + rho * np.sin(psi)
    return z


def jacobian(p, rho, theta):
    """Eq. (10): ``J = (dh/dp) G`` so that ``z_dot = J v``; (N, 2, 2), det J = rho cos theta."""
    phi = p[..., 2]
    psi = phi + theta
    J = np.empty(p.shape[:-1] + (2, 2))
    J[..., 0, 0] = np.cos(phi)
    J[..., 0, 1] = -rho * np.sin(psi)
    J[..., 1, 0] = np.sin(phi)
    J[..., 1, 1] = rho * np.cos(psi)
    return J


MAX_JACOBIAN_CONDITION = 100.0


def jacobian_condition(rho, theta):
    """
    Condition number of ``J`` (10); it does not depend on the heading.

    ``J = Rot(phi) [[1, -rho sin theta], [0, rho cos theta]]``, singular at
    ``theta = +-90 deg`` where ``det J = rho cos theta = 0``.
    """
    rho, theta = np.broadcast_arrays(np.asarray(rho, dtype=float),
                                     np.asarray(theta, dtype=float))
    a = np.zeros(rho.shape + (2, 2))
    a[..., 0, 0] = 1.0
    a[..., 0, 1] = -rho * np.sin(theta)
    a[..., 1, 1] = rho * np.cos(theta)
    return np.linalg.cond(a)


def validate_formation(rho, theta, max_condition=MAX_JACOBIAN_CONDITION):
    """Raise ``ValueError`` naming the parameter if a formation vector is unusable."""
    rho = np.atleast_1d(np.asarray(rho, dtype=float))
    theta = np.atleast_1d(np.asarray(theta, dtype=float))
    if not (np.all(np.isfinite(rho)) and np.all(rho > 0.0)):
        raise ValueError(f"parameter 'formation.rho' must be finite and positive, got {rho}")
    if not (np.all(np.isfinite(theta)) and np.all(np.abs(theta) < np.pi / 2)):
        raise ValueError("parameter 'formation.theta' must satisfy |theta| < pi/2 "
                         f'(J of (10) is singular at +-90 deg), got {theta}')
    cond = jacobian_condition(rho, theta)
    if np.any(cond > max_condition):
        raise ValueError(f"parameter 'formation.theta' makes J badly conditioned "
                         f'(cond {np.max(cond):.3g} > {max_condition:g}; '
                         f'rho={rho}, theta={theta})')


def formation_rate_matrix(p, rho, theta):
    """``R = dh/dq``: the output's sensitivity to the formation vector (N, 2, 2)."""
    psi = p[..., 2] + theta
    R = np.empty(p.shape[:-1] + (2, 2))
    R[..., 0, 0] = np.cos(psi)
    R[..., 0, 1] = -rho * np.sin(psi)
    R[..., 1, 0] = np.sin(psi)
    R[..., 1, 1] = rho * np.cos(psi)
    return R


def output_rate(p, v, rho, theta, drho=0.0, dtheta=0.0):
    """``z_dot = J v + R q_dot`` (eq. (10) plus the formation-change term)."""
    J = jacobian(p, rho, theta)
    rate = np.einsum('...ij,...j->...i', J, v)
    if np.any(drho) or np.any(dtheta):
        R = formation_rate_matrix(p, rho, theta)
        dq = np.stack(np.broadcast_arrays(drho, dtheta), -1)
        rate = rate + np.einsum('...ij,...j->...i', R, dq)
    return rate


def drift(p, v, rho, theta, drho=0.0, dtheta=0.0, ddrho=0.0, ddtheta=0.0):
    """
    Velocity-dependent part of ``z_ddot`` (``z_ddot = drift + J v_dot``).

    For a constant formation this is ``L_f^2 h = J_dot v`` of (12):
    ``phi_dot * (-sin(phi) v1 - rho cos(psi) v2, cos(phi) v1 - rho sin(psi) v2)``,
    ``psi = phi + theta``.  With a moving formation vector the terms in ``rho_dot``,
    ``theta_dot`` and their derivatives are added, so Assumption 2's bounded
    ``q_dot``, ``q_ddot`` enter the feedforward exactly.
    """
    phi = p[..., 2]
    psi = phi + theta
    v1, v2 = v[..., 0], v[..., 1]
    s, c = np.sin(psi), np.cos(psi)
    out = np.empty(np.broadcast_shapes(np.shape(phi), np.shape(rho)) + (2,))
    if not (np.any(drho) or np.any(dtheta) or np.any(ddrho) or np.any(ddtheta)):
        # constant formation: L_f^2 h = phi_dot (-sin(phi) v1 - rho cos(psi) v2, ...)
        out[..., 0] = v2 * (-np.sin(phi) * v1 - rho * c * v2)
        out[..., 1] = v2 * (np.cos(phi) * v1 - rho * s * v2)
        return out
    dpsi = v2 + dtheta
    # J_dot v with phi_dot = v2, psi_dot = v2 + theta_dot, rho_dot
    a0 = -np.sin(phi) * v2 * v1 + (-drho * s - rho * c * dpsi) * v2
    a1 = np.cos(phi) * v2 * v1 + (drho * c - rho * s * dpsi) * v2
    # d/dt (R q_dot) = rho_ddot c1 + rho_dot c1_dot + theta_ddot c2 + theta_dot c2_dot
    a0 = (a0 + ddrho * c - drho * s * dpsi - ddtheta * rho * s
          - dtheta * (drho * s + rho * c * dpsi))
    a1 = (a1 + ddrho * s + drho * c * dpsi + ddtheta * rho * c
          + dtheta * (drho * c - rho * s * dpsi))
    out[..., 0] = a0
    out[..., 1] = a1
    return out


def decoupling_matrix(J, robot):
    """Eq. (12): ``D = L_g L_f h = K_1 J M_bar^{-1} B_bar`` from (nominal) parameters."""
    A = robot.K1 * np.linalg.solve(robot.M_bar, robot.B_bar)
    return J @ A
