"""Tests of the team plant (1), (6)-(7), (57)-(58) and the pose sensor."""

from dataclasses import replace

import numpy as np
import pytest

from wmr_formation_ros.core import kernel
from wmr_formation_ros.core.geometry import wrap_angle
from wmr_formation_ros.core.model import force_map_matrix
from wmr_formation_ros.core.model import kinematics
from wmr_formation_ros.core.model import reduced_acceleration
from wmr_formation_ros.core.model import RobotParameters
from wmr_formation_ros.core.plant import PlantOptions
from wmr_formation_ros.core.plant import Sensor
from wmr_formation_ros.core.plant import SensorOptions
from wmr_formation_ros.core.plant import TeamPlant
from wmr_formation_ros.core.simulation import Scenario

PERIOD = 0.02


@pytest.fixture(scope='module')
def setup():
    """Return robot, plant options and initial poses of Scenario 1 (default variant)."""
    scenario = Scenario.load(1, 'default')
    params = scenario.simulator_params()
    return (RobotParameters.from_params(params), PlantOptions.from_params(params),
            scenario.initial_poses())


def _voltages(seed, steps=50, n=4, scale=30.0):
    """Return random held voltages, partly beyond the 24 V limit."""
    return np.random.default_rng(seed).uniform(-scale, scale, size=(steps, n, 2))


def _run(robot, options, poses, U, compiled):
    """Advance a plant through the held voltages ``U``; return final (p, v)."""
    plant = TeamPlant(robot, options, poses, 24.0, use_compiled=compiled)
    for u in U:
        plant.advance(u, PERIOD)
    return plant


def test_default_options(setup):
    """The default variant integrates with RK4 at 1 ms with friction and disturbance."""
    _, options, _ = setup
    assert options == PlantOptions('rk4', 0.001, 'derived', 0.5, 0.8, 2.0, 0.05)


@pytest.mark.skipif(not kernel.COMPILED, reason='numba not installed')
@pytest.mark.parametrize('integrator', ['rk4', 'euler'])
@pytest.mark.parametrize('force_map', ['derived', 'printed', 'direct'])
def test_compiled_kernel_matches_numpy(setup, integrator, force_map):
    """Numba kernel and numpy path agree to 1e-9 over 1 s with friction and disturbance."""
    robot, options, poses = setup
    # a faster disturbance exercises the kernel's time argument
    options = replace(options, integrator=integrator, force_map=force_map,
                      disturbance_frequency=3.0)
    U = _voltages(1)
    a = _run(robot, options, poses, U, True)
    b = _run(robot, options, poses, U, False)
    assert a.compiled and not b.compiled
    np.testing.assert_allclose(a.p, b.p, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(a.v, b.v, rtol=0.0, atol=1e-9)
    assert a.t == pytest.approx(1.0) and b.t == pytest.approx(1.0)
    assert np.abs(a.v).max() > 0.5  # the robots really moved


def test_numpy_path_matches_model(setup):
    """One Euler substep of the numpy path is ``(1)`` and ``(6)`` with (57)-(58) mapped."""
    robot, options, _ = setup
    options = replace(options, integrator='euler', dt=0.001)
    p0 = np.array([[0.5, -0.3, 0.9]])
    plant = TeamPlant(robot, options, p0, 24.0, use_compiled=False)
    plant.v[:] = [[0.4, -0.7]]
    plant.t = 10.0
    u = np.array([[5.0, -2.0]])
    plant.advance(u, 0.001)
    v = np.array([[0.4, -0.7]])
    F = 0.5 * v + 0.8 * np.sign(v)
    tau_d = 2.0 * np.sin(0.05 * 10.0)
    gen = (F + tau_d) @ force_map_matrix(robot, 'derived').T
    np.testing.assert_allclose(plant.p, p0 + 0.001 * kinematics(p0, v), rtol=1e-14)
    np.testing.assert_allclose(plant.v, v + 0.001 * reduced_acceleration(robot, v, u, gen),
                               rtol=1e-14)


@pytest.mark.parametrize('compiled', [True, False])
def test_saturation_per_wheel(setup, compiled):
    """Each wheel is clipped to the limit on its own; NaN and +-inf become 0 V."""
    robot, options, poses = setup
    if compiled and not kernel.COMPILED:
        pytest.skip('numba not installed')
    plant = TeamPlant(robot, options, poses, 24.0, use_compiled=compiled)
    u = np.array([[30.0, -5.0], [-100.0, 100.0], [np.nan, 3.0], [np.inf, -np.inf]])
    applied = plant.advance(u, PERIOD)
    np.testing.assert_array_equal(applied, [[24.0, -5.0], [-24.0, 24.0], [0.0, 3.0],
                                            [0.0, 0.0]])
    ref = TeamPlant(robot, options, poses, 24.0, use_compiled=compiled)
    ref.advance(applied, PERIOD)
    np.testing.assert_array_equal(plant.p, ref.p)
    np.testing.assert_array_equal(plant.v, ref.v)
    assert np.all(np.isfinite(plant.p)) and np.all(np.isfinite(plant.v))


def test_zero_duration_does_not_move(setup):
    """``advance(u, 0)`` returns the saturated voltages and leaves the state alone."""
    robot, options, poses = setup
    plant = TeamPlant(robot, options, poses, 24.0)
    applied = plant.advance(np.full((4, 2), 50.0), 0.0)
    np.testing.assert_array_equal(applied, 24.0)
    np.testing.assert_array_equal(plant.p, poses)
    assert plant.t == 0.0


def test_rk4_and_euler_converge(setup):
    """
    Both integrators converge to a fine reference, RK4 at fourth and Euler at first order.

    Coulomb friction (discontinuous) is switched off so that the orders are visible.
    """
    robot, options, poses = setup
    options = replace(options, friction_coulomb=0.0, disturbance_frequency=2.0)
    U = _voltages(2, scale=20.0)
    compiled = kernel.COMPILED
    ref = _run(robot, replace(options, dt=2.5e-4), poses, U, compiled)
    ref_state = np.concatenate([ref.p, ref.v], axis=1)
    errors = {}
    for integrator in ('rk4', 'euler'):
        errors[integrator] = []
        for dt in (0.01, 0.005, 0.0025):
            run = _run(robot, replace(options, integrator=integrator, dt=dt), poses, U, compiled)
            errors[integrator].append(np.abs(np.concatenate([run.p, run.v], 1)
                                             - ref_state).max())
    rk4, euler = errors['rk4'], errors['euler']
    assert rk4[0] / rk4[1] > 10.0 and rk4[1] / rk4[2] > 10.0
    assert 1.6 < euler[0] / euler[1] < 2.4 and 1.6 < euler[1] / euler[2] < 2.4
    assert rk4[-1] < 1e-5 < euler[-1]


def test_plant_options_validation(setup):
    """Unknown integrator, non-positive step and missing keys are rejected."""
    params = Scenario.load(1, 'default').simulator_params()
    with pytest.raises(ValueError):
        PlantOptions.from_params(dict(params, **{'plant.integrator': 'midpoint'}))
    with pytest.raises(ValueError):
        PlantOptions.from_params(dict(params, **{'plant.dt': 0.0}))
    with pytest.raises(KeyError, match='plant.force_map'):
        PlantOptions.from_params({k: v for k, v in params.items() if k != 'plant.force_map'})


def test_sensor_seeded_and_reproducible():
    """Equal seeds give identical measurements; a different seed gives different ones."""
    params = Scenario.load(1, 'default').simulator_params()
    options = SensorOptions.from_params(params)
    assert options == SensorOptions(0.003, 0.005, 0)
    p = np.array([[0.0, 1.0, 0.2], [3.0, -2.0, -1.0]])
    a, b = Sensor(options), Sensor(options)
    c = Sensor(replace(options, seed=1))
    for _ in range(3):
        ma, mb, mc = a.measure(p), b.measure(p), c.measure(p)
        np.testing.assert_array_equal(ma, mb)
        assert np.abs(ma - mc).max() > 0.0
    np.testing.assert_array_equal(p, [[0.0, 1.0, 0.2], [3.0, -2.0, -1.0]])  # input untouched


def test_sensor_noise_statistics():
    """Zero-mean noise with std 3 mm on x, y and 5 mrad on phi; yaw stays wrapped."""
    params = Scenario.load(1, 'default').simulator_params()
    sensor = Sensor(SensorOptions.from_params(params))
    p = np.tile([[1.0, -2.0, 0.4]], (2000, 1))
    noise = np.concatenate([sensor.measure(p) - p for _ in range(10)])  # 20000 samples
    std = noise.std(axis=0)
    np.testing.assert_allclose(std, [0.003, 0.003, 0.005], rtol=0.03)
    assert np.all(np.abs(noise.mean(axis=0)) < 4.0 * std / np.sqrt(len(noise)))
    assert abs(np.corrcoef(noise[:, 0], noise[:, 1])[0, 1]) < 0.03
    edge = sensor.measure(np.tile([[0.0, 0.0, np.pi]], (1000, 1)))
    assert np.all(np.abs(edge[:, 2]) <= np.pi)
    assert np.abs(wrap_angle(edge[:, 2] - np.pi)).std() == pytest.approx(0.005 * 0.6, rel=0.2)
