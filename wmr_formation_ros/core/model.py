"""
The wheeled mobile robot model of Section 2.2: eqs. (1)-(7) and (57)-(58).

State of robot i: pose ``p = (x, y, phi)`` of the axle midpoint and pseudo-velocity
``v = (v_1, v_2)`` (linear, angular).  Inputs are the wheel voltages
``u_a = (u_right, u_left)``.  All functions take ``(N, ...)`` arrays.
"""

from dataclasses import dataclass, fields

import numpy as np

FORCE_MAPS = ('derived', 'printed', 'direct')


@dataclass(frozen=True)
class RobotParameters:
    """Physical parameters of Table I (SI units)."""

    b: float
    d: float
    m_c: float
    m_w: float
    I_c: float
    I_m: float
    r: float
    n: float
    R_a: float
    L_a: float
    K_b: float
    K_tau: float

    @classmethod
    def from_params(cls, params, prefix='robot.'):
        """Build from dotted parameters (``robot.b`` ...); every key is required."""
        values = {}
        for f in fields(cls):
            key = prefix + f.name
            if key not in params:
                raise KeyError(f'missing parameter {key!r}')
            value = float(params[key])
            if not np.isfinite(value) or (value <= 0.0 and f.name != 'd'):
                raise ValueError(f'parameter {key!r} must be finite and positive, got {value}')
            values[f.name] = value
        return cls(**values)

    @property
    def m(self):
        """Total mass ``m = m_c + 2 m_w`` (below (3))."""
        return self.m_c + 2.0 * self.m_w

    @property
    def inertia(self):
        """Total inertia ``I = I_c + 2 I_m + m_c d^2 + 2 m_w b^2`` (below (3))."""
        return self.I_c + 2.0 * self.I_m + self.m_c * self.d ** 2 + 2.0 * self.m_w * self.b ** 2

    @property
    def K1(self):
        """Actuator gain ``K_1 = n K_tau / R_a`` of (4), N m/V."""
        return self.n * self.K_tau / self.R_a

    @property
    def K2(self):
        """Back-EMF damping ``K_2 = n K_b K_1`` of (4), N m s/rad."""
        return self.n * self.K_b * self.K1

    @property
    def M_bar(self):
        """Reduced inertia matrix ``M_bar = diag(m, I)`` of (7)."""
        return np.diag([self.m, self.inertia])

    @property
    def B_bar(self):
        """Reduced input matrix ``B_bar = G^T B`` of (7)."""
        r, b = self.r, self.b
        return np.array([[1.0 / r, 1.0 / r], [b / r, -b / r]])

    @property
    def X_T(self):
        """Pseudo-velocity to wheel-velocity transform of (4): ``theta_dot = X_T v``."""
        r, b = self.r, self.b
        return np.array([[1.0 / r, b / r], [1.0 / r, -b / r]])


def G_matrix(p):
    """Kinematic matrix ``G(p)`` of (1), (3); shape (N, 3, 2)."""
    phi = p[..., 2]
    G = np.zeros(p.shape[:-1] + (3, 2))
    G[..., 0, 0] = np.cos(phi)
    G[..., 1, 0] = np.sin(phi)
    G[..., 2, 1] = 1.0
    return G


def kinematics(p, v):
    """Eq. (1): ``p_dot = G(p) v``."""
    phi = p[..., 2]
    out = np.empty(p.shape)
    out[..., 0] = v[..., 0] * np.cos(phi)
    out[..., 1] = v[..., 0] * np.sin(phi)
    out[..., 2] = v[..., 1]
    return out


def friction(v, viscous, coulomb):
    """Eq. (57): ``F = viscous v + coulomb sgn(v)`` (component-wise on v_1, v_2)."""
    return viscous * v + coulomb * np.sign(v)


def disturbance(t, amplitude, frequency, n_robots):
    """Eq. (58): ``tau_d = amplitude sin(frequency t) (1, 1)`` for every robot."""
    return np.full((n_robots, 2), amplitude * np.sin(frequency * t))


def force_map_matrix(params, force_map):
    """
    Matrix mapping F and tau_d of (2) into (6) (docs/paper_notes.md, item 3).

    ``derived``: ``G^T B = B_bar``, what projecting (5) with ``G^T`` gives;
    ``printed``: ``B_bar^T``, as written below (6); ``direct``: identity, i.e. (57)
    and (58) read as forces already in the pseudo-velocity coordinates.
    """
    if force_map == 'derived':
        return params.B_bar
    if force_map == 'printed':
        return params.B_bar.T
    if force_map == 'direct':
        return np.eye(2)
    raise ValueError(f'plant.force_map must be one of {FORCE_MAPS}, not {force_map!r}')


def C_bar(params, v):
    """Return the reduced Coriolis and back-EMF matrix of (7); (N, 2, 2)."""
    k = 2.0 * params.K2 / params.r ** 2
    w = params.m_c * params.d * v[..., 1]
    C = np.empty(v.shape[:-1] + (2, 2))
    C[..., 0, 0] = k
    C[..., 0, 1] = w
    C[..., 1, 0] = -w
    C[..., 1, 1] = params.b ** 2 * k
    return C


def reduced_acceleration(params, v, u, generalized_disturbance):
    """
    Solve eq. (6) for ``v_dot``.

    ``M_bar v_dot = K_1 B_bar u - C_bar v - (F_bar + tau_bar_d)``, with the mapped
    friction and disturbance ``F_bar + tau_bar_d`` given as ``generalized_disturbance``.
    """
    k = 2.0 * params.K2 / params.r ** 2
    w = params.m_c * params.d * v[..., 1]
    cv0 = k * v[..., 0] + w * v[..., 1]
    cv1 = -w * v[..., 0] + params.b ** 2 * k * v[..., 1]
    drive = params.K1 * (u @ params.B_bar.T)
    rhs0 = drive[..., 0] - cv0 - generalized_disturbance[..., 0]
    rhs1 = drive[..., 1] - cv1 - generalized_disturbance[..., 1]
    out = np.empty(v.shape)
    out[..., 0] = rhs0 / params.m
    out[..., 1] = rhs1 / params.inertia
    return out


def full_model_acceleration(params, p, p_dot, u, F, tau_d):
    """
    Solve the constrained model (2)-(5) for ``p_ddot`` (for testing (6)-(7)).

    ``M p_ddot + C p_dot + B F + B tau_d = B (K_1 u - K_2 X_T v) - A^T lambda`` with
    ``A p_ddot + A_dot p_dot = 0``, solved jointly for ``(p_ddot, lambda)``.  One
    robot at a time; inputs are 1-D arrays.
    """
    x, y, phi = p
    phid = p_dot[2]
    s, c = np.sin(phi), np.cos(phi)
    mcd = params.m_c * params.d
    M = np.array([[params.m, 0.0, mcd * s], [0.0, params.m, -mcd * c],
                  [mcd * s, -mcd * c, params.inertia]])
    C = np.array([[0.0, 0.0, mcd * phid * c], [0.0, 0.0, mcd * phid * s], [0.0, 0.0, 0.0]])
    B = np.array([[c, c], [s, s], [params.b, -params.b]]) / params.r
    A = np.array([s, -c, 0.0])
    A_dot = np.array([c * phid, s * phid, 0.0])
    v = np.array([c * p_dot[0] + s * p_dot[1], phid])
    tau = params.K1 * np.asarray(u) - params.K2 * params.X_T @ v
    K = np.zeros((4, 4))
    K[:3, :3] = M
    K[:3, 3] = A
    K[3, :3] = A
    rhs = np.concatenate([B @ tau - C @ p_dot - B @ F - B @ tau_d, [-A_dot @ p_dot]])
    return np.linalg.solve(K, rhs)[:3]
