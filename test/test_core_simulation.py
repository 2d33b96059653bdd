"""Short closed-loop runs of the offline simulator (Section 4.1) and its metrics schema."""

import numpy as np
import pytest

from wmr_formation_ros.core.formation import output
from wmr_formation_ros.core.metrics import settling_time
from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.core.simulation import simulate

FOLLOWER_KEYS = {'name', 'rms_e1', 'rms_e2', 'rms_u1', 'rms_u2', 'max_abs_u_applied',
                 'max_abs_u_commanded', 'settling_time_s'}
LIMIT = 24.0


@pytest.fixture(scope='module')
def scenario_1_proposed():
    """Scenario 1, default variant, proposed controller, first 10 s."""
    return simulate(Scenario.load(1, 'corrected'), 'proposed', duration=10.0)


@pytest.fixture(scope='module')
def scenario_2_proposed():
    """Scenario 2, default variant, proposed controller, first 20 s."""
    return simulate(Scenario.load(2, 'corrected'), 'proposed', duration=20.0)


def _error_norm(result):
    """Return the true formation error norm ``||e_i(t)||`` (K, N)."""
    return np.linalg.norm(result.series['e'], axis=2)


def _check_bounded(result):
    """Assert every recorded signal is finite and the applied voltages within the limit."""
    for key, value in result.series.items():
        assert np.all(np.isfinite(value)), key
    assert np.abs(result.series['u']).max() <= LIMIT
    for f in result.metrics['followers']:
        assert f['max_abs_u_applied'] <= LIMIT


def test_scenario_loading():
    """Scenario files merge into the formation vectors and initial poses of Section 4.1."""
    scenario = Scenario.load(1, 'default')
    assert scenario.robots == ['follower_1', 'follower_2', 'follower_3', 'follower_4']
    rho, theta = scenario.formation()
    np.testing.assert_allclose(rho, [1.5, 3.0, 1.5, 3.0])
    np.testing.assert_allclose(np.degrees(theta), [-45.0, -60.0, 45.0, 60.0])
    np.testing.assert_allclose(scenario.initial_poses()[:, 0], -4.0)
    assert scenario.duration == pytest.approx(2 * np.pi / 0.05)
    assert scenario.simulator_params()['plant.force_map'] == 'derived'
    assert Scenario.load(1, 'paper').simulator_params()['plant.force_map'] == 'printed'
    with pytest.raises(ValueError):
        Scenario.load(1, 'tuned')


def test_scenario_1_proposed_converges(scenario_1_proposed):
    """Every follower is within 0.2 m of its formation point after 8 s, voltages within 24 V."""
    result = scenario_1_proposed
    t = result.series['t']
    assert len(t) == 500 and t[1] == pytest.approx(0.02)
    err = _error_norm(result)
    assert np.all(err[0] > 0.5)  # starts far from the formation
    assert np.all(err[t >= 8.0].max(axis=0) < 0.2)
    _check_bounded(result)
    w = result.series['w_norm']
    assert np.all(np.isfinite(w)) and w.max() < 1e3
    for f in result.metrics['followers']:
        assert f['settling_time_s'] is not None and f['settling_time_s'] < 8.0


def test_scenario_2_proposed_converges(scenario_2_proposed):
    """
    Scenario 2 (epitrochoid leader): every follower within 0.2 m after 16 s.

    With the default ``Omega = 1.1 I`` (condition (55)) followers 3 and 4 are still
    0.3-0.36 m off at 8 s, so the 8 s bound of Scenario 1 is not used here; the error
    must still have halved between [4 s, 8 s) and [16 s, 20 s).
    """
    result = scenario_2_proposed
    t = result.series['t']
    err = _error_norm(result)
    late = err[t >= 16.0].max(axis=0)
    early = err[(t >= 4.0) & (t < 8.0)].max(axis=0)
    assert np.all(late < 0.2)
    assert np.all(late < 0.5 * early)
    _check_bounded(result)
    assert result.series['w_norm'].max() < 1e3


@pytest.mark.parametrize('scenario', [1, 2])
def test_comparison_controller_runs_finite(scenario):
    """The comparison law (60)-(61) runs with finite signals and saturated voltages."""
    result = simulate(Scenario.load(scenario, 'corrected'), 'comparison', duration=4.0)
    assert result.controller == 'comparison'
    _check_bounded(result)
    assert np.abs(result.series['u']).max() > 1.0


def test_metrics_schema(scenario_1_proposed):
    """``metrics['followers'][i]`` and ``metrics['mean']`` carry the documented keys."""
    metrics = scenario_1_proposed.metrics
    names = [f['name'] for f in metrics['followers']]
    assert names == scenario_1_proposed.robots
    for f in metrics['followers']:
        assert FOLLOWER_KEYS <= set(f)
        for key in FOLLOWER_KEYS - {'name'}:
            assert isinstance(f[key], float), key
    assert FOLLOWER_KEYS - {'name'} <= set(metrics['mean'])
    assert metrics['mean']['rms_e1'] == pytest.approx(
        np.mean([f['rms_e1'] for f in metrics['followers']]))
    assert metrics['samples'] == 500 and metrics['duration_s'] == pytest.approx(10.0)
    series = scenario_1_proposed.series
    err = _error_norm(scenario_1_proposed)
    for i, f in enumerate(metrics['followers']):
        assert f['settling_time_s'] == settling_time(series['t'], err[:, i])
        assert f['rms_e1'] == pytest.approx(np.sqrt(np.mean(series['e'][:, i, 0] ** 2)))
        assert f['max_abs_u_commanded'] >= f['max_abs_u_applied']


def test_series_are_consistent(scenario_1_proposed):
    """Recorded errors are the true output minus the leader, starting from the initial poses."""
    result = scenario_1_proposed
    s = result.series
    scenario = Scenario.load(1, 'default')
    rho, theta = scenario.formation()
    np.testing.assert_allclose(s['pose'][0], scenario.initial_poses())
    np.testing.assert_allclose(s['e'], output(s['pose'], rho, theta) - s['leader'][:, None, :2],
                               atol=1e-12)
    np.testing.assert_array_equal(s['leader'][0], [0.0, 0.0, 0.0])
    # the measured poses differ from the true ones by the sensor noise only
    noise = s['pose_measured'][:, :, :2] - s['pose'][:, :, :2]
    assert 0.002 < noise.std() < 0.004


def test_simulation_is_reproducible():
    """Two runs of the same seeded scenario are bit-identical."""
    a = simulate(Scenario.load(2, 'default'), 'proposed', duration=2.0)
    b = simulate(Scenario.load(2, 'default'), 'proposed', duration=2.0)
    for key in a.series:
        np.testing.assert_array_equal(a.series[key], b.series[key], err_msg=key)
