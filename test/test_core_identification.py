"""Identification, parity, run verdicts and the new metrics on offline-simulated records."""

from dataclasses import replace

import numpy as np
import pytest
from wmr_formation_ros.core import identification as ident
from wmr_formation_ros.core.checks import evaluate, parse_thresholds, Verdict
from wmr_formation_ros.core.metrics import min_distances, saturated
from wmr_formation_ros.core.model import RobotParameters
from wmr_formation_ros.core.plant import PlantOptions
from wmr_formation_ros.core.simulation import Scenario, simulate
import yaml

# A plant that differs from the nominal robot (config/paper.yaml + corrections.yaml).
TRUTH = {'robot': {'m_c': 13.0, 'I_c': 4.2, 'K_b': 0.023, 'b': 0.38},
         'plant': {'friction_viscous': 0.8, 'friction_coulomb': 1.1,
                   'disturbance_amplitude': 0.0}}   # identify assumes no (58)
# What identify reports as estimated must be within this relative error of the truth
# (8 s of Scenario 1, 3 mm / 5 mrad pose noise, the true mass given as weighed).
REL_TOL = {'I': 0.05, 'K1': 0.05, 'K_b': 0.05, 'b': 0.05, 'friction_viscous': 0.05,
           'friction_coulomb': 0.05}
STRAIGHT = {'/virtual_leader': {'ros__parameters': {'leader': {
    'type': 'line', 'start': [0.0, 0.0], 'heading': 0.0, 'speed': 0.2}}},
    '/plant_simulator': {'ros__parameters': {'initial_poses': {
        'follower_1': [-1.0606601717798212, 1.0606601717798212, 0.0]}}}}


def _record(tmp_path, scenario, extra_docs, duration):
    files = []
    for i, doc in enumerate([{'/**': {'ros__parameters': {'robots': ['follower_1']}},
                              '/plant_simulator': {'ros__parameters': TRUTH}}] + extra_docs):
        path = tmp_path / f'extra_{i}.yaml'
        path.write_text(yaml.safe_dump(doc))
        files.append(path)
    sc = Scenario.load(scenario, 'corrected', extra=files)
    result = simulate(sc, duration=duration)
    view = sc.follower_params('follower_1')
    truth = sc.simulator_params()
    return (result.series, (RobotParameters.from_params(view), PlantOptions.from_params(view),
                            float(view['voltage_limit'])),
            (RobotParameters.from_params(truth), PlantOptions.from_params(truth)))


@pytest.fixture(scope='module')
def scenario_1(tmp_path_factory):
    return _record(tmp_path_factory.mktemp('id'), '1', [], 8.0)


def _fit(series, model, truth_robot, pose='pose_measured', **kw):
    """Fit a lockstep series with the true (weighed) mass; (6)-(7) with (57) as the plant."""
    robot, options, limit = model
    track = ident.Track('follower_1', series['t'], series[pose][:, 0], series['t'],
                        series['u'][:, 0], lockstep=True)
    nominal = ident.Model.from_parameters(replace(robot, m_c=truth_robot.m_c), options, limit,
                                          'paper')
    return ident.identify(ident.make_segments(track, 1.0), nominal, **kw)


@pytest.mark.slow   # a long offline fit: not in `make test-fast`
def test_identification_recovers_the_package_plant(scenario_1):
    """Scenario 1, 8 s, noisy poses, no (58): what is estimated is near the truth."""
    series, model, truth = scenario_1
    truth_robot, truth_options = truth
    fit = _fit(series, model, truth_robot)
    assert fit.status['delay'].startswith('held: lockstep')
    assert fit.status['m'].startswith('held: scale')
    true = {'I': truth_robot.inertia, 'K1': truth_robot.K1, 'K_b': truth_robot.K_b,
            'b': truth_robot.b, 'friction_viscous': truth_options.friction_viscous,
            'friction_coulomb': truth_options.friction_coulomb}
    for name in ('K1', 'K_b', 'b'):
        assert fit.status[name] == 'estimated', (name, fit.status[name])
    for i, name in enumerate(fit.names):
        if fit.status[name] == 'estimated' and name in true:
            assert abs(fit.estimate[i] / true[name] - 1.0) < REL_TOL[name], name
        if fit.status[name] != 'estimated':
            assert np.isnan(fit.std[i])
    assert fit.rms_position < 0.005 < fit.rms_position_nominal   # m; noise is 3 mm per axis


@pytest.mark.slow   # a long offline fit: not in `make test-fast`
def test_straight_line_is_reported_undetermined(tmp_path):
    """A straight run at constant speed tells nothing about the inertia I."""
    series, model, truth = _record(tmp_path, '1', [STRAIGHT], 4.0)
    fit = _fit(series, model, truth[0])
    i = fit.names.index('I')
    assert fit.status['I'].startswith('held: not determined')
    assert fit.estimate[i] == fit.nominal[i] and np.isnan(fit.std[i])
    assert fit.as_dict()['parameters']['I']['estimated'] is False


def test_parity_with_the_true_model_is_tighter(scenario_1):
    """Re-anchored replay: the plant's own parameters diverge less than the nominal ones."""
    series, model, truth = scenario_1
    robot, options = truth
    args = (series['t'], series['pose'][:, 0], series['u'][:, 0])
    nominal, _ = ident.parity(*args, *model, [0.5, 2.0])
    true, traces = ident.parity(*args, robot, options, model[2], [0.5, 2.0])
    assert nominal['0.5']['windows'] == 15 and nominal['2']['windows'] == 3
    for key in ('0.5', '2'):
        assert true[key]['final_position_error_mean_m'] * 5 < \
            nominal[key]['final_position_error_mean_m']
    assert traces['0.5'].shape == series['t'].shape


def test_min_distances_and_saturation():
    """Closest approach per robot over time; a period is saturated when u differs from u*."""
    pose = np.zeros((3, 3, 3))
    pose[:, 1, 0] = [5.0, 2.0, 4.0]      # robot 1 comes within 2 m of robot 0 at k = 1
    pose[:, 2, 1] = [10.0, 10.0, np.nan]
    np.testing.assert_allclose(min_distances(pose), [2.0, 2.0, 10.0])
    assert np.isnan(min_distances(pose[:, :1])).all()
    u = np.array([[[24.0, 1.0]], [[3.0, -2.0]], [[1.0, 1.0]]])
    cmd = np.array([[[30.0, 1.0]], [[3.0, -2.0]], [[np.nan, 1.0]]])
    np.testing.assert_array_equal(saturated(u, cmd)[:, 0], [1.0, 0.0, np.nan])


def test_thresholds_are_validated_and_judged():
    """Unknown keys and non-numbers are refused by name; the worst follower is judged."""
    for bad, word in (({'formation_eror': {}}, 'formation_eror'),
                      ({'formation_error': {'max': 1.0}}, 'formation_error.max'),
                      ({'saturation_share_max': 'low'}, 'saturation_share_max')):
        with pytest.raises(ValueError, match=word):
            parse_thresholds(bad)
    t = np.arange(4.0)
    e = np.zeros((4, 2, 2))
    e[0] = 9.0                  # the transient, left out by after_s
    e[2:, 1, 0] = 0.3           # follower b: 0.3 m late in the run
    facts = {'t': t, 'e': e, 'saturated_share': [0.0, 0.2], 'min_distance_m': 0.8,
             'failsafe_events': [0, None], 'control_period_misses': [0, 1]}
    th = parse_thresholds({'formation_error': {'after_s': 1.0, 'max_m': 0.25, 'rms_m': 0.3},
                           'saturation_share_max': 0.25, 'min_distance_min_m': 1.0,
                           'failsafe_events_max': 0, 'control_period_misses_max': 1})
    verdicts = {v.name.split(' (')[0]: v for v in evaluate(th, facts, ['a', 'b'])}
    assert not verdicts['formation error max after 1 s'].passed
    assert verdicts['formation error max after 1 s'].where == 'b'
    assert verdicts['formation error rms after 1 s'].passed     # sqrt(0.3^2 * 2/3) < 0.3
    assert verdicts['saturated_share'].passed
    assert not verdicts['min_distance_m'].passed
    assert not verdicts['failsafe_events'].passed                # unknown for b: fails
    assert verdicts['control_period_misses'].passed
    assert Verdict('x', 1.0, 1.0, 'max').line() == 'PASS x: 1 <= 1'
