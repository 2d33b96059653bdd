"""
Team plant: the true robots, integrated finer than the control period.

The voltages are held constant over a control period (zero-order hold) while the
plant (1), (6)-(7) with friction (57) and disturbance (58) is integrated with a
configurable step (``plant.dt``) and integrator (``rk4`` or the paper's ``euler``).
The substep loop runs in a numba kernel when numba is installed and in numpy
otherwise; the two agree to rounding (tested).
"""

from dataclasses import dataclass
import math

import numpy as np

from .geometry import quaternion_roundtrip_yaw
from .model import force_map_matrix, kinematics, reduced_acceleration, RobotParameters

INTEGRATORS = ('rk4', 'euler')

try:  # optional compiled path for the offline tools and the simulator node
    import numba
except ImportError:  # pragma: no cover - exercised when numba is absent
    numba = None


@dataclass(frozen=True)
class PlantOptions:
    """Integration and uncertainty model of the simulated plant (``plant.*``)."""

    integrator: str
    dt: float
    force_map: str
    friction_viscous: float
    friction_coulomb: float
    disturbance_amplitude: float
    disturbance_frequency: float

    @classmethod
    def from_params(cls, params, prefix='plant.'):
        """Build from dotted parameters; every key is required."""
        try:
            opts = cls(
                integrator=str(params[prefix + 'integrator']),
                dt=float(params[prefix + 'dt']),
                force_map=str(params[prefix + 'force_map']),
                friction_viscous=float(params[prefix + 'friction_viscous']),
                friction_coulomb=float(params[prefix + 'friction_coulomb']),
                disturbance_amplitude=float(params[prefix + 'disturbance_amplitude']),
                disturbance_frequency=float(params[prefix + 'disturbance_frequency']))
        except KeyError as exc:
            raise KeyError(f'missing parameter {exc.args[0]!r}') from None
        if opts.integrator not in INTEGRATORS:
            raise ValueError(f"parameter '{prefix}integrator' must be one of {INTEGRATORS}")
        if not opts.dt > 0.0:
            raise ValueError(f"parameter '{prefix}dt' must be positive")
        return opts


@dataclass(frozen=True)
class SensorOptions:
    """Measurement noise of Section 4.1 (``sensor.*``)."""

    position_noise_std: float
    heading_noise_std: float
    seed: int

    @classmethod
    def from_params(cls, params, prefix='sensor.'):
        """Build from dotted parameters."""
        return cls(float(params[prefix + 'position_noise_std']),
                   float(params[prefix + 'heading_noise_std']),
                   int(params[prefix + 'seed']))


class Sensor:
    """
    Seeded Gaussian pose sensor; the heading is reported as a unit quaternion.

    The measured yaw goes through the same quaternion encoding a ``PoseStamped``
    uses, so offline runs and ROS runs see bit-identical measurements.
    """

    def __init__(self, options):
        self.options = options
        self.rng = np.random.default_rng(options.seed)
        self._scale = np.array([options.position_noise_std, options.position_noise_std,
                                options.heading_noise_std])

    def measure(self, p):
        """Return noisy poses ``(N, 3)``; draws x, y, phi noise per robot in order."""
        measured = self.rng.standard_normal(p.shape)
        measured *= self._scale
        measured += p
        measured[:, 2] = quaternion_roundtrip_yaw(measured[:, 2])
        return measured


def _derivative_numpy(robot, force, options, p, v, u, t):
    F = options.friction_viscous * v + options.friction_coulomb * np.sign(v)
    tau_d = options.disturbance_amplitude * np.sin(options.disturbance_frequency * t)
    generalized = (F + tau_d) @ force.T
    return kinematics(p, v), reduced_acceleration(robot, v, u, generalized)


def _advance_numpy(robot, force, options, p, v, u, t0, nsteps, dt):
    t = t0
    for _ in range(nsteps):
        if options.integrator == 'euler':
            dp, dv = _derivative_numpy(robot, force, options, p, v, u, t)
            p, v = p + dt * dp, v + dt * dv
        else:
            k1p, k1v = _derivative_numpy(robot, force, options, p, v, u, t)
            k2p, k2v = _derivative_numpy(robot, force, options, p + 0.5 * dt * k1p,
                                         v + 0.5 * dt * k1v, u, t + 0.5 * dt)
            k3p, k3v = _derivative_numpy(robot, force, options, p + 0.5 * dt * k2p,
                                         v + 0.5 * dt * k2v, u, t + 0.5 * dt)
            k4p, k4v = _derivative_numpy(robot, force, options, p + dt * k3p,
                                         v + dt * k3v, u, t + dt)
            p = p + dt / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
            v = v + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        t = t0 + (_ + 1) * dt
    return p, v


def _deriv_scalar(c, p0, p1, p2, v0, v1, u0, u1, t, out):
    """
    Scalar right-hand side of (1), (6)-(7), (57)-(58) for one robot (numba kernel).

    ``c = [m, I, K_1, 2 K_2 / r^2, m_c d, b, r, viscous, coulomb, amplitude,
    frequency, map00, map01, map10, map11]``; mirrors :func:`_derivative_numpy`.
    """
    f0 = c[7] * v0 + c[8] * np.sign(v0)
    f1 = c[7] * v1 + c[8] * np.sign(v1)
    td = c[9] * np.sin(c[10] * t)
    g0 = c[11] * (f0 + td) + c[12] * (f1 + td)
    g1 = c[13] * (f0 + td) + c[14] * (f1 + td)
    w = c[4] * v1
    d0 = c[2] * (u0 + u1) / c[6]
    d1 = c[2] * c[5] * (u0 - u1) / c[6]
    out[0] = v0 * np.cos(p2)
    out[1] = v0 * np.sin(p2)
    out[2] = v1
    out[3] = (d0 - (c[3] * v0 + w * v1) - g0) / c[0]
    out[4] = (d1 - (-w * v0 + c[5] * c[5] * c[3] * v1) - g1) / c[1]


def _advance_scalar(c, p, v, u, t0, nsteps, dt, rk4):
    """Integrate every robot ``nsteps`` substeps in place (numba kernel)."""
    k1 = np.empty(5)
    k2 = np.empty(5)
    k3 = np.empty(5)
    k4 = np.empty(5)
    for i in range(p.shape[0]):
        x0, x1, x2, x3, x4 = p[i, 0], p[i, 1], p[i, 2], v[i, 0], v[i, 1]
        u0, u1 = u[i, 0], u[i, 1]
        for s in range(nsteps):
            t = t0 + s * dt
            _deriv_kernel(c, x0, x1, x2, x3, x4, u0, u1, t, k1)
            if not rk4:
                x0 += dt * k1[0]
                x1 += dt * k1[1]
                x2 += dt * k1[2]
                x3 += dt * k1[3]
                x4 += dt * k1[4]
                continue
            h = 0.5 * dt
            _deriv_kernel(c, x0 + h * k1[0], x1 + h * k1[1], x2 + h * k1[2],
                          x3 + h * k1[3], x4 + h * k1[4], u0, u1, t + h, k2)
            _deriv_kernel(c, x0 + h * k2[0], x1 + h * k2[1], x2 + h * k2[2],
                          x3 + h * k2[3], x4 + h * k2[4], u0, u1, t + h, k3)
            _deriv_kernel(c, x0 + dt * k3[0], x1 + dt * k3[1], x2 + dt * k3[2],
                          x3 + dt * k3[3], x4 + dt * k3[4], u0, u1, t + dt, k4)
            e = dt / 6.0
            x0 += e * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            x1 += e * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            x2 += e * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            x3 += e * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            x4 += e * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
        p[i, 0], p[i, 1], p[i, 2], v[i, 0], v[i, 1] = x0, x1, x2, x3, x4


if numba is not None:
    _deriv_kernel = numba.njit(cache=True)(_deriv_scalar)
    _advance_kernel = numba.njit(cache=True)(_advance_scalar)
else:  # pragma: no cover
    _deriv_kernel = _advance_kernel = None


class TeamPlant:
    """True state of N robots with zero-order-hold voltage input."""

    def __init__(self, robot: RobotParameters, options: PlantOptions, initial_poses,
                 voltage_limit, use_compiled=True):
        self.robot = robot
        self.options = options
        self.voltage_limit = float(voltage_limit)
        self.force = force_map_matrix(robot, options.force_map)
        self.p = np.array(initial_poses, dtype=float).reshape(-1, 3)
        self.v = np.zeros((self.p.shape[0], 2))
        self.t = 0.0
        self._kernel = _advance_kernel if use_compiled else None
        self._rk4 = options.integrator == 'rk4'
        r = robot
        self._coeffs = np.array([
            r.m, r.inertia, r.K1, 2.0 * r.K2 / r.r ** 2, r.m_c * r.d, r.b, r.r,
            options.friction_viscous, options.friction_coulomb,
            options.disturbance_amplitude, options.disturbance_frequency,
            self.force[0, 0], self.force[0, 1], self.force[1, 0], self.force[1, 1]])

    @property
    def n_robots(self):
        """Return the number of robots."""
        return self.p.shape[0]

    def saturate(self, u):
        """Per-wheel actuator saturation ``|u_a| <= voltage_limit``."""
        return np.clip(u, -self.voltage_limit, self.voltage_limit)

    def advance(self, u, duration):
        """
        Hold voltages ``u`` (N, 2) for ``duration`` seconds; returns applied voltages.

        The duration is split into ``ceil(duration / plant.dt)`` equal substeps.
        """
        u = np.asarray(u, dtype=float).reshape(self.p.shape[0], 2)
        finite = np.isfinite(u)
        if not finite.all():  # a non-finite command (NaN or inf) brakes the wheel
            u = np.where(finite, u, 0.0)
        lim = self.voltage_limit
        u_applied = np.minimum(np.maximum(u, -lim), lim)  # saturate() without np.clip's wrapper
        if duration <= 0.0:
            return u_applied
        nsteps = max(1, math.ceil(duration / self.options.dt - 1e-9))
        dt = duration / nsteps
        if self._kernel is not None:
            self._kernel(self._coeffs, self.p, self.v, u_applied, self.t, nsteps, dt,
                         self._rk4)
        else:
            self.p, self.v = _advance_numpy(self.robot, self.force, self.options, self.p,
                                            self.v, u_applied, self.t, nsteps, dt)
        self.t += duration
        return u_applied

    def body_twist(self):
        """Return the true (v_1, v_2) of every robot."""
        return self.v.copy()
