"""
Team plant: the true robots, integrated finer than the control period.

The voltages are held constant over a control period (zero-order hold) while the
plant (1), (6)-(7) with friction (57) and disturbance (58) is integrated with a
configurable step (``plant.dt``) and integrator (``rk4`` or the paper's ``euler``).
The substep loop runs in the compiled kernel (:func:`.kernel.plant_advance`) when
numba is installed and in numpy otherwise; the two agree to rounding (tested).
Every robot has its own row of plant coefficients, so perturbed plants (a
robustness study) run in one batch.
"""

from dataclasses import dataclass
import math

import numpy as np

from . import kernel
from .geometry import quaternion_roundtrip_yaw
from .model import force_map_matrix, kinematics, RobotParameters

INTEGRATORS = ('rk4', 'euler')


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


def plant_coefficients(robot, options, n=1):
    """
    Rows of :mod:`.kernel`'s plant coefficient table for ``n`` identical robots.

    ``[m, I, K_1, 2 K_2 / r^2, m_c d, b, r, viscous, coulomb, amplitude, frequency,
    map00, map01, map10, map11]`` of (6)-(7), (57)-(58) and the force map.
    """
    r = robot
    force = force_map_matrix(robot, options.force_map)
    row = np.array([
        r.m, r.inertia, r.K1, 2.0 * r.K2 / r.r ** 2, r.m_c * r.d, r.b, r.r,
        options.friction_viscous, options.friction_coulomb,
        options.disturbance_amplitude, options.disturbance_frequency,
        force[0, 0], force[0, 1], force[1, 0], force[1, 1]])
    return np.tile(row, (n, 1))


def _derivative_numpy(c, p, v, u, t):
    """Vectorized right-hand side of (1), (6)-(7), (57)-(58) (mirrors the kernel)."""
    col = c.T
    f = col[7][:, None] * v + col[8][:, None] * np.sign(v)
    td = (col[9] * np.sin(col[10] * t))[:, None]
    g0 = col[11] * (f[:, 0] + td[:, 0]) + col[12] * (f[:, 1] + td[:, 0])
    g1 = col[13] * (f[:, 0] + td[:, 0]) + col[14] * (f[:, 1] + td[:, 0])
    w = col[4] * v[:, 1]
    d0 = col[2] * (u[:, 0] + u[:, 1]) / col[6]
    d1 = col[2] * col[5] * (u[:, 0] - u[:, 1]) / col[6]
    dv = np.empty_like(v)
    dv[:, 0] = (d0 - (col[3] * v[:, 0] + w * v[:, 1]) - g0) / col[0]
    dv[:, 1] = (d1 - (-w * v[:, 0] + col[5] * col[5] * col[3] * v[:, 1]) - g1) / col[1]
    return kinematics(p, v), dv


def _advance_numpy(c, p, v, u, t0, nsteps, dt, rk4):
    for s in range(nsteps):
        t = t0 + s * dt
        k1p, k1v = _derivative_numpy(c, p, v, u, t)
        if not rk4:
            p, v = p + dt * k1p, v + dt * k1v
            continue
        h = 0.5 * dt
        k2p, k2v = _derivative_numpy(c, p + h * k1p, v + h * k1v, u, t + h)
        k3p, k3v = _derivative_numpy(c, p + h * k2p, v + h * k2v, u, t + h)
        k4p, k4v = _derivative_numpy(c, p + dt * k3p, v + dt * k3v, u, t + dt)
        p = p + dt / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
        v = v + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return p, v


def substeps(duration, plant_dt):
    """``(nsteps, dt)``: ``duration`` split into ``ceil(duration / plant_dt)`` equal substeps."""
    nsteps = max(1, math.ceil(duration / plant_dt - 1e-9))
    return nsteps, duration / nsteps


class TeamPlant:
    """
    True state of N robots with zero-order-hold voltage input.

    Parameters
    ----------
    robot : RobotParameters
        Physical parameters of every robot (unless ``coefficients`` is given).
    options : PlantOptions
    initial_poses : array_like, (N, 3)
        m, m, rad.
    voltage_limit : float
        V, per-wheel saturation.
    use_compiled : bool
        Integrate with the compiled kernel when numba is available.
    coefficients : numpy.ndarray, (N, kernel.N_PLANT), optional
        Per-robot plant coefficients (:func:`plant_coefficients`), e.g. perturbed plants.

    """

    def __init__(self, robot: RobotParameters, options: PlantOptions, initial_poses,
                 voltage_limit, use_compiled=True, coefficients=None):
        self.robot = robot
        self.options = options
        self.voltage_limit = float(voltage_limit)
        self.p = np.array(initial_poses, dtype=float).reshape(-1, 3)
        self.v = np.zeros((self.p.shape[0], 2))
        self.t = 0.0
        self.compiled = bool(use_compiled and kernel.COMPILED)
        self._rk4 = options.integrator == 'rk4'
        n = self.p.shape[0]
        self.coefficients = np.ascontiguousarray(
            plant_coefficients(robot, options, n) if coefficients is None else coefficients,
            dtype=float)
        if self.coefficients.shape != (n, kernel.N_PLANT):
            raise ValueError(f'plant coefficients must be ({n}, {kernel.N_PLANT})')

    @property
    def n_robots(self):
        """Return the number of robots."""
        return self.p.shape[0]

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
        u_applied = np.minimum(np.maximum(u, -lim), lim)
        if duration <= 0.0:
            return u_applied
        nsteps, dt = substeps(duration, self.options.dt)
        if self.compiled:
            kernel.plant_advance(self.coefficients, self.p, self.v, u_applied, self.t, nsteps,
                                 dt, self._rk4)
        else:
            self.p, self.v = _advance_numpy(self.coefficients, self.p, self.v, u_applied,
                                            self.t, nsteps, dt, self._rk4)
        self.t += duration
        return u_applied
