"""
Perturbed plants and evaluation members shared by the tuner and the Monte-Carlo tool.

A perturbation is a dict of relative factors and absolute values applied to the
*simulator's* view only (the controllers keep the nominal ``robot.*`` model, as a
lab's controllers keep the datasheet): ``m_c``, ``I_c``, ``friction`` (viscous and
Coulomb together), ``K_tau``, ``r`` (wheel radius) and ``disturbance`` are factors
on the nominal values.
"""

from dataclasses import replace

import numpy as np

from .model import RobotParameters
from .plant import plant_coefficients, PlantOptions

PLANT_FACTORS = ('m_c', 'I_c', 'friction', 'K_tau', 'r', 'disturbance')


def perturbed_plant(simulator_params, factors, n):
    """
    Plant coefficient rows (n, kernel.N_PLANT) of the simulator's robot scaled by ``factors``.

    Parameters
    ----------
    simulator_params : dict
        The simulator's dotted parameters (``robot.*``, ``plant.*``).
    factors : dict
        Relative factors keyed by :data:`PLANT_FACTORS` (missing = 1).
    n : int
        Number of robots.

    """
    unknown = set(factors) - set(PLANT_FACTORS)
    if unknown:
        raise ValueError(f'unknown plant factors {sorted(unknown)}; known: {PLANT_FACTORS}')
    robot = RobotParameters.from_params(simulator_params)
    options = PlantOptions.from_params(simulator_params)
    f = {k: float(factors.get(k, 1.0)) for k in PLANT_FACTORS}
    robot = replace(robot, m_c=robot.m_c * f['m_c'], I_c=robot.I_c * f['I_c'],
                    K_tau=robot.K_tau * f['K_tau'], r=robot.r * f['r'])
    options = replace(options, friction_viscous=options.friction_viscous * f['friction'],
                      friction_coulomb=options.friction_coulomb * f['friction'],
                      disturbance_amplitude=options.disturbance_amplitude * f['disturbance'])
    return plant_coefficients(robot, options, n)


def sample_factors(rng, spread, count):
    """
    ``count`` factor dicts, each factor uniform in ``1 +- spread[name]``.

    ``spread`` maps :data:`PLANT_FACTORS` names to relative half-widths (0.3 = +-30 %).
    """
    out = []
    for _ in range(count):
        out.append({k: float(1.0 + rng.uniform(-s, s)) for k, s in sorted(spread.items())})
    return out


def stack_views(views, overrides):
    """Return copies of follower parameter views with ``overrides`` applied."""
    return [dict(v, **overrides) for v in views]


def broadcast_value(current, value):
    """Apply a scalar tuned value to a scalar or to every component of a vector."""
    if isinstance(current, (list, tuple, np.ndarray)):
        return [float(value)] * len(current)
    return float(value)
