"""identify, parity and metrics --check on a bag recorded over ROS 2 from a non-nominal plant."""

import json
from pathlib import Path
import subprocess
import sys

from conftest import make_ros_env, next_domain_id
import pytest
from wmr_formation_ros.cli import main
from wmr_formation_ros.core.config import load_parameter_files, node_parameters
from wmr_formation_ros.core.model import RobotParameters
import yaml

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, '-m', 'wmr_formation_ros.cli']
# The simulator's robot differs from the nominal one the followers use (known truth).
TRUTH = {'robot': {'m_c': 13.0, 'I_c': 4.2, 'K_b': 0.023, 'b': 0.38},
         'plant': {'friction_viscous': 0.8, 'friction_coulomb': 1.1,
                   'disturbance_amplitude': 0.0}}   # identify assumes no (58)
# what identify reports as estimated, within this of the truth (the mass given as weighed)
REL_TOL = {'I': 0.05, 'K_b': 0.05, 'b': 0.05, 'friction_viscous': 0.05,
           'friction_coulomb': 0.05}
TIGHTER = 4.0   # parity with the identified model vs the nominal one, every horizon


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Record an 8 s lockstep run of Scenario 1: one follower, the TRUTH plant."""
    tmp = tmp_path_factory.mktemp('sysid')
    truth = tmp / 'truth.yaml'
    truth.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'robots': ['follower_1']}},
                                     '/plant_simulator': {'ros__parameters': TRUTH}}))
    domain = next_domain_id()
    bag = tmp / 'bag'
    cmd = CLI + ['run', '1', '--params-file', str(truth), '--duration', '8', '--record',
                 str(bag), '--output', str(tmp / 'out'), '--domain-id', str(domain),
                 '--no-progress']
    proc = subprocess.run(cmd, env=make_ros_env(tmp / 'ros_log', domain), capture_output=True,
                          text=True, timeout=90, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return {'tmp': tmp, 'bag': bag, 'truth': truth}


@pytest.fixture(scope='module')
def identified(recorded):
    out = recorded['tmp'] / 'identification'
    weighed = recorded['tmp'] / 'weighed.yaml'   # a lab weighs its robot (--scale mass)
    weighed.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'robot': {'m_c': 13.0}}}}))
    assert main(['identify', str(recorded['bag']), '--params-file', str(weighed),
                 '--output', str(out)]) == 0
    return out


@pytest.mark.ros
@pytest.mark.timeout(150)
def test_identify_recovers_the_simulated_plant(recorded, identified):
    report = json.loads((identified / 'identification.json').read_text())
    fit = report['robots']['follower_1']
    assert fit['friction_model'] == 'paper' and fit['disturbance'] == 'zero'
    assert fit['parameters']['delay']['status'].startswith('held: lockstep')
    files = load_parameter_files([identified / 'identified.yaml'])
    sim = node_parameters(files, '/plant_simulator')
    assert set(sim) == {'robot.m_c', 'robot.I_c', 'robot.d', 'robot.b', 'robot.K_b',
                        'robot.K_tau', 'plant.friction_viscous', 'plant.friction_coulomb'}
    assert '/follower_1/follower_controller' not in files   # the plant only
    controllers = load_parameter_files([identified / 'identified_controllers.yaml'])
    assert set(controllers) == {'/follower_1/follower_controller'}   # one robot: same fit
    base = load_parameter_files([ROOT / 'config' / 'paper.yaml',
                                 ROOT / 'config' / 'corrections.yaml'])['/**']
    truth = RobotParameters.from_params({**base, **{f'robot.{k}': v for k, v in
                                                    TRUTH['robot'].items()}})
    model = RobotParameters.from_params({**base, **sim})   # the nodes accept the file
    true_values = {'I': truth.inertia, 'K_b': truth.K_b, 'b': truth.b,
                   'friction_viscous': 0.8, 'friction_coulomb': 1.1}
    got = {'I': model.inertia, 'K_b': model.K_b, 'b': model.b,
           'friction_viscous': sim['plant.friction_viscous'],
           'friction_coulomb': sim['plant.friction_coulomb']}
    for name in ('K_b', 'b'):
        assert fit['parameters'][name]['estimated'], name
    for name, tol in REL_TOL.items():
        if fit['parameters'][name]['estimated']:
            assert abs(got[name] / true_values[name] - 1.0) < tol, (name, got[name])
    assert (identified / 'identification.png').stat().st_size > 10_000


@pytest.mark.ros
@pytest.mark.timeout(150)
def test_parity_is_tighter_with_the_identified_model(recorded, identified):
    out = recorded['tmp'] / 'parity'
    assert main(['parity', str(recorded['bag']), '--params-file',
                 str(identified / 'identified.yaml'), '--output', str(out)]) == 0
    report = json.loads((out / 'parity.json').read_text())['robots']['follower_1']
    assert set(report['nominal']) == {'0.5', '1', '5'}
    for horizon in ('0.5', '1'):
        nominal = report['nominal'][horizon]['final_position_error_mean_m']
        model = report['model'][horizon]['final_position_error_mean_m']
        assert model * TIGHTER < nominal, (horizon, model, nominal)
    assert (out / 'parity.png').stat().st_size > 10_000


@pytest.mark.ros
@pytest.mark.timeout(150)
def test_metrics_check_exit_status(recorded, capsys):
    bag = str(recorded['bag'])
    assert main(['metrics', bag, '--output', str(recorded['tmp'] / 'm.json')]) == 0
    metrics = json.loads((recorded['tmp'] / 'm.json').read_text())
    assert metrics['team']['min_distance_m'] is None          # a lone follower
    assert metrics['followers'][0]['saturated_share'] == 0.0  # below 24 V throughout
    from wmr_formation_ros.core.checks import formation_error_after
    from wmr_formation_ros.records.bag import read_series
    series, _info = read_series(bag)
    worst, _rms = formation_error_after(series['t'], series['e'], 4.0)

    def check(doc):
        path = recorded['tmp'] / 'check.yaml'
        path.write_text(yaml.safe_dump(doc))
        status = main(['metrics', bag, '--check', str(path)])
        return status, capsys.readouterr().out

    above = {'formation_error': {'after_s': 4.0, 'max_m': worst[0] * 1.01},
             'saturation_share_max': 0.0, 'failsafe_events_max': 0,
             'control_period_misses_max': 0}
    status, out = check(above)
    assert status == 0 and '4 of 4 checks passed' in out, out
    status, out = check({**above, 'formation_error': {'after_s': 4.0,
                                                      'max_m': worst[0] * 0.99}})
    assert status == 1 and 'FAIL formation error max after 4 s' in out, out
    status, out = check({'control_period_misses_max': -1, 'min_distance_min_m': 0.5})
    assert status == 1 and 'FAIL min_distance_m: not in the run' in out, out
    path = recorded['tmp'] / 'bad.yaml'
    path.write_text('formation_eror: {max_m: 1}\n')
    proc = subprocess.run(CLI + ['metrics', bag, '--check', str(path)], capture_output=True,
                          text=True, cwd=ROOT)
    assert proc.returncode == 2 and 'formation_eror: unknown key' in proc.stderr
