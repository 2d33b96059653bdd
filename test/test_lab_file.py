"""The lab file (docs/lab_file.md): its check, its leaders, and the tools that take it."""

from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from wmr_formation_ros.core.config import load_parameter_files, scenario_files
from wmr_formation_ros.core.lab import check_lab, formation_slots, LabFileError
from wmr_formation_ros.core.leader import build_leader, StoppingLeader, WaypointLeader
from wmr_formation_ros.core.simulation import Scenario, simulate
from wmr_formation_ros.tools import tuning
import yaml

ROOT = Path(__file__).resolve().parents[1]
LABS = [ROOT / 'config' / 'lab_example.yaml', ROOT / 'config' / 'lab_tiny.yaml']
CLI = [sys.executable, '-m', 'wmr_formation_ros.cli']


def _edited(tmp_path, edit, source=LABS[0]):
    doc = yaml.safe_load(source.read_text())
    edit(doc)
    path = tmp_path / 'lab.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def _check(path, simulator=True, duration=None):
    return check_lab(path, load_parameter_files(scenario_files(path)), simulator, duration)


@pytest.mark.parametrize('lab', LABS, ids=lambda p: p.stem)
def test_shipped_lab_files_pass_their_check_and_fit_their_arena(lab):
    info = _check(lab)
    assert info['robots'] and len(info['arena']) == 4
    sc = Scenario(scenario_files(lab))
    rho, _theta = sc.formation()
    assert np.all(rho <= 1.6)
    x0, x1, y0, y1 = info['arena']
    poses = sc.initial_poses()
    inside = (poses[:, 0] > x0) & (poses[:, 0] < x1) & (poses[:, 1] > y0) & (poses[:, 1] < y1)
    assert np.all(inside)


def test_lab_example_is_a_small_robot_in_a_4_by_3_m_arena():
    x0, x1, y0, y1 = _check(LABS[0])['arena']
    assert (x1 - x0, y1 - y0) == (4.0, 3.0)
    view = Scenario(scenario_files(LABS[0])).follower_params('robot_1')
    assert view['robot.m_c'] + 2 * view['robot.m_w'] < 11.0 / 1.2   # lighter than the paper's
    assert view['robot.r'] < 0.25 / 2 and view['robot.b'] < 0.4 / 2
    assert view['voltage_limit'] == 12.0


@pytest.mark.parametrize('edit, key', [
    (lambda d: d['/**']['ros__parameters']['robot'].pop('m_c'), 'robot.m_c'),
    (lambda d: d['/**']['ros__parameters']['robot'].update(r=-0.1), 'robot.r'),
    (lambda d: d['/**']['ros__parameters'].pop('voltage_limit'), 'voltage_limit'),
    (lambda d: d['/**']['ros__parameters']['arena'].update(x=[2.0, -2.0]), 'arena.x'),
    (lambda d: d['/**']['ros__parameters'].update(robots=['robot_1', 'robot_1']), 'robots'),
    (lambda d: d['/robot_3/follower_controller']['ros__parameters'].pop('formation'),
     'formation.rho'),
    (lambda d: d['/plant_simulator']['ros__parameters']['initial_poses'].pop('robot_2'),
     'initial_poses.robot_2'),
    (lambda d: d['/virtual_leader']['ros__parameters']['leader'].pop('amplitude'),
     'leader.amplitude'),
    (lambda d: d['/virtual_leader']['ros__parameters']['leader'].update(amplitude=3.0), 'arena'),
    (lambda d: d['/**']['ros__parameters'].update(lab_file_version=7), 'lab_file_version'),
])
def test_a_missing_or_wrong_key_is_named_in_one_line(tmp_path, edit, key):
    path = _edited(tmp_path, edit)
    with pytest.raises(LabFileError) as info:
        _check(path)
    message = str(info.value)
    assert f': {key}' in message and str(path) in message and '\n' not in message


def test_robot_parameters_may_come_from_each_robots_own_section(tmp_path):
    def per_robot(doc):
        robot = doc['/**']['ros__parameters'].pop('robot')
        for name in doc['/**']['ros__parameters']['robots']:
            doc[f'/{name}/follower_controller']['ros__parameters']['robot'] = dict(robot)
    _check(_edited(tmp_path, per_robot))


def test_hardware_runs_need_no_initial_poses(tmp_path):
    path = _edited(tmp_path, lambda d: d.pop('/plant_simulator'))
    _check(path, simulator=False)
    with pytest.raises(LabFileError, match='initial_poses.robot_1'):
        _check(path, simulator=True)


def test_the_cli_refuses_a_bad_lab_file_with_exit_2_and_one_line(tmp_path):
    path = _edited(tmp_path, lambda d: d['/**']['ros__parameters']['robot'].pop('K_tau'))
    proc = subprocess.run(CLI + ['simulate', '--scenario', str(path), '--output',
                                 str(tmp_path / 'out'), '--no-figures'],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and 'robot.K_tau' in lines[0] and 'Traceback' not in proc.stderr


def test_a_lab_file_without_duration_asks_for_one(tmp_path):
    path = _edited(tmp_path, lambda d: d['/**']['ros__parameters'].pop('scenario_duration'))
    proc = subprocess.run(CLI + ['simulate', '--scenario', str(path), '--output',
                                 str(tmp_path / 'out'), '--no-figures'],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and 'scenario_duration' in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_lab_example_simulates_with_the_default_configuration():
    result = simulate(Scenario(scenario_files(LABS[0])), duration=20.0)
    e = np.linalg.norm(result.series['e'], axis=-1)
    assert np.all(np.isfinite(e)) and e[-50:].max() < 0.1
    assert np.abs(result.series['u']).max() <= 12.0 + 1e-9


def test_waypoint_leader_closes_its_loop_through_the_points_smoothly():
    points = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    leader = WaypointLeader(points.ravel().tolist(), speed=0.5)
    for j, knot in enumerate(leader.knots[:-1]):
        np.testing.assert_allclose(leader.derivatives(knot)[0], points[j], atol=1e-12)
    for order in range(3):   # periodic and C2 across the closing knot and every knot
        for knot in leader.knots:
            before = leader.derivatives(knot - 1e-9)[order]
            after = leader.derivatives(knot + 1e-9)[order]
            np.testing.assert_allclose(before, after, atol=1e-6)
    speed = [np.linalg.norm(leader.derivatives(t)[1]) for t in np.linspace(0, leader.period, 50)]
    assert 0.4 < np.mean(speed) < 0.6
    with pytest.raises(ValueError, match='leader.waypoints'):
        WaypointLeader([0.0, 0.0, 1.0, 1.0], 0.5)


def test_stopping_leader_stands_still_facing_along_its_path():
    params = {'leader.type': 'figure_eight', 'leader.center': [0.0, 0.0],
              'leader.amplitude': 0.8, 'leader.omega': 0.3, 'leader.stop_at': 5.0,
              'leader.stop_ramp': 2.0}
    leader = build_leader(params)
    assert isinstance(leader, StoppingLeader)
    times = np.arange(0.0, 12.0, 0.02)
    traj = leader.trajectory(times)
    moving = build_leader(dict(params, **{'leader.stop_at': -1.0})).trajectory(times)
    np.testing.assert_allclose(traj[times <= 5.0], moving[times <= 5.0], atol=1e-12)
    rest = times >= 7.0
    assert np.all(traj[rest, 3:9] == 0.0) and np.ptp(traj[rest, 0:3], axis=0).max() == 0.0
    speed = np.hypot(traj[:, 3], traj[:, 4])
    moving_speed = np.hypot(moving[:, 3], moving[:, 4])
    assert speed.max() <= moving_speed.max() + 1e-12
    assert np.all(np.diff(speed[(times > 6.0) & (times < 7.0)]) <= 1e-9)   # comes to rest
    # the derivatives are those of the position (finite differences)
    v = np.gradient(traj[:, 0:2], times, axis=0)
    np.testing.assert_allclose(v[2:-2], traj[2:-2, 3:5], atol=2e-3)
    a = np.gradient(traj[:, 3:5], times, axis=0)
    np.testing.assert_allclose(a[2:-2], traj[2:-2, 6:8], atol=5e-3)


def test_formation_slots_invert_the_output_eq_9():
    poses = np.array([[1.0, 2.0, 0.3]])
    slots = formation_slots(poses, [0.7], [-1.0])
    phi = 0.3   # follower heading = leader heading in formation
    z = slots[0, 0] + 0.7 * np.array([np.cos(phi - 1.0), np.sin(phi - 1.0)])
    np.testing.assert_allclose(z, poses[0, :2], atol=1e-12)


def test_tune_on_a_lab_file_fills_the_lab_cases_and_judges_rest(tmp_path):
    model = ROOT / 'config' / 'lab_example_plant.yaml'
    space = tuning.load_space(str(LABS[0]), model=[str(model)])
    assert all(Path(c.scenario) == LABS[0] for c in space.cases)
    assert any(c.rest for c in space.cases) and any(not c.rest for c in space.cases)
    ev = tuning.Evaluator(space)
    rest = next(i for i, c in enumerate(space.cases) if c.rest)
    leader = ev.scenarios[rest].leader_params()
    assert leader['leader.stop_at'] == space.cases[rest].stop_at
    sim = ev.scenarios[0].simulator_params()
    assert sim['robot.m_c'] == 9.5     # the model file is the plant ...
    assert ev.scenarios[0].follower_params('robot_1')['robot.m_c'] == 8.0   # ... not the model


def test_tune_penalizes_commands_above_the_lab_voltage_limit(tmp_path):
    small = tmp_path / 'space.yaml'
    small.write_text(yaml.safe_dump({
        'controller': 'proposed', 'variant': 'default',
        'parameters': {'proposed.k_p': {'low': 3.0, 'high': 2000.0, 'log': True}},
        'evaluation': {'cases': [{'scenario': 'LAB', 'duration': 6.0, 'transient': 2.0,
                                  'last_window': 1.0}]}}))
    space = tuning.load_space(str(LABS[0]), lab_space=str(small))
    ev = tuning.Evaluator(space)
    lo, hi = ev.evaluate([np.array([0.3]), np.array([1.0])])
    assert hi['max_u_commanded_late'] > 12.0 > lo['max_u_commanded_late']
    assert not hi['feasible'] and hi['max_u_excess'] > 0.0 and lo['feasible']


def test_speed_excitation_keeps_the_path_and_modulates_the_speed():
    base = {'leader.type': 'figure_eight', 'leader.center': [0.0, 0.0],
            'leader.amplitude': 0.8, 'leader.omega': 0.3}
    excited = build_leader(dict(base, **{'leader.speed_excitation': 0.6,
                                         'leader.speed_excitation_band': [0.1, 1.0]}))
    plain = build_leader(base)
    times = np.arange(0.0, 40.0, 0.01)
    traj, ref = excited.trajectory(times), plain.trajectory(times)
    # the same curve: every excited position lies on the plain path (within the step)
    gaps = np.min(np.linalg.norm(traj[::20, None, 0:2] - ref[None, :, 0:2], axis=-1), axis=1)
    assert gaps.max() < 5e-3
    speed, plain_speed = np.hypot(traj[:, 3], traj[:, 4]), np.hypot(ref[:, 3], ref[:, 4])
    assert speed.min() > 0.0 and speed.max() > 1.2 * plain_speed.max()
    v = np.gradient(traj[:, 0:2], times, axis=0)
    np.testing.assert_allclose(v[2:-2], traj[2:-2, 3:5], atol=1e-3)
    a = np.gradient(traj[:, 3:5], times, axis=0)
    np.testing.assert_allclose(a[2:-2], traj[2:-2, 6:8], atol=1e-3)
    with pytest.raises(ValueError, match='speed_excitation'):
        build_leader(dict(base, **{'leader.speed_excitation': 1.5}))
