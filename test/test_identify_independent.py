"""
``wmr-formation identify`` on real-time bags of robots the package did not simulate.

The robot, its driver, mocap and recorder are :mod:`independent_robot` (its own
equations, real-time-like timing, no (58) disturbance); the bag is written as the
package's recorder writes it, and identify runs on it through the CLI.  Every quantity
identify reports as estimated must be within 5 % of the truth (the truth of what the
data determine: :meth:`independent_robot.Robot.identifiable`).
"""

import json
from pathlib import Path

import independent_robot as ir
import pytest
from wmr_formation_ros.cli import main

# long offline fits (15-40 s each): not in `make test-fast` (issue #20)
pytestmark = pytest.mark.slow

REL_TOL = 0.05
DURATION = 15.0   # s of excitation
# identify's name -> the independent robot's identifiable quantity
REQUIRED = ('I', 'K1', 'K_b', 'b', 'delay')   # must be determined by these records


def _record(tmp, robot, amplitude, seed=1, **bag):
    poses, commands, _trace = ir.run(robot, DURATION,
                                     lambda t, p: ir.excitation(t, *amplitude), seed=seed)
    lab = ir.lab_file(tmp / 'lab.yaml', robot)
    path = tmp / 'bag'
    ir.write_bag(path, 'follower_1', poses, commands, [str(lab)], **bag)
    return path, lab, poses, commands


def _check(report, robot):
    fit = report['robots']['follower_1']
    truth = robot.identifiable()
    rows = fit['parameters']
    assert rows['m']['status'].startswith('held: scale')
    assert rows['friction_viscous']['status'].startswith('held: merged')
    assert 0.0 < rows['delay']['estimate'] < 0.02   # s; actuation 5 ms after the receive
    for name in REQUIRED:
        assert rows[name]['estimated'], (name, rows[name]['status'])
    for name in truth:
        if name in rows and rows[name]['estimated']:
            est = rows[name]['estimate']
            assert abs(est / truth[name] - 1.0) < REL_TOL, (name, est, truth[name])
    for name, row in rows.items():   # consistent: a std only where estimated
        assert (row['std'] is not None) == row['estimated'], name
    if rows['d']['estimated']:
        mcd = fit['derived']['m_c'] * rows['d']['estimate']
        assert abs(mcd / truth['mcd'] - 1.0) < REL_TOL
    assert fit['disturbance'] == 'zero' and fit['friction_model'] == 'wheel'
    assert fit['rms_position_m'] < 0.0045 < fit['rms_position_nominal_m']


@pytest.mark.timeout(120)
def test_identify_a_small_lab_robot(tmp_path, capsys):
    """A 6.5 kg robot, b = 0.15 m, r = 0.08 m, 12 V motors: within 5 % of the truth."""
    robot = ir.Robot()
    bag, _lab, _p, _c = _record(tmp_path, robot, (3.0, 3.0, 3.0))
    out = tmp_path / 'id'
    assert main(['identify', str(bag), '--output', str(out), '--no-figures']) == 0
    text = capsys.readouterr().out
    assert 'none assumed' in text and 'K1 estimated' in text
    _check(json.loads((out / 'identification.json').read_text()), robot)
    assert (out / 'identified.yaml').exists()


@pytest.mark.timeout(120)
def test_identify_the_papers_robot_in_the_independent_simulator(tmp_path):
    """The paper's robot (Table I), friction at the wheels: within 5 % of the truth."""
    robot = ir.PAPER
    bag, _lab, _p, _c = _record(tmp_path, robot, (6.0, 6.0, 6.0))
    out = tmp_path / 'id'
    assert main(['identify', str(bag), '--output', str(out), '--no-figures']) == 0
    _check(json.loads((out / 'identification.json').read_text()), robot)


@pytest.mark.timeout(120)
def test_split_and_remapped_bags(tmp_path, capsys):
    """Poses on a mocap topic in one bag without team info, voltages in another."""
    robot = ir.Robot()
    poses, commands, _trace = ir.run(robot, 6.0, lambda t, p: ir.excitation(t, 3, 3, 3),
                                     seed=2)
    lab = ir.lab_file(tmp_path / 'lab.yaml', robot)
    ir.write_bag(tmp_path / 'mocap', 'follower_1', poses, None, [str(lab)],
                 pose_topic='/vrpn_mocap/rb1/pose', with_info=False)
    ir.write_bag(tmp_path / 'driver', 'follower_1', None, commands, [str(lab)])
    bags = [str(tmp_path / 'mocap'), str(tmp_path / 'driver')]
    assert main(['identify', *bags, '--output', str(tmp_path / 'none'), '--no-figures']) == 1
    assert 'nothing to identify' in capsys.readouterr().err   # the pose topic is unknown
    out = tmp_path / 'id'
    assert main(['identify', *bags, '--pose-topic', 'follower_1:=/vrpn_mocap/rb1/pose',
                 '--params-file', str(lab), '--output', str(out), '--no-figures']) == 0
    report = json.loads((out / 'identification.json').read_text())
    fit = report['robots']['follower_1']
    assert fit['topics']['pose'] == '/vrpn_mocap/rb1/pose'
    assert fit['parameters']['K1']['estimated']
    assert main(['identify', *bags, '--pose-topic', 'follower_1=/x']) == 2


def test_no_traceback_on_a_record_without_motion(tmp_path, capsys):
    """A robot that never moves: nothing determined, a clean exit and a parameter file."""
    robot = ir.Robot()
    poses, commands, _trace = ir.run(robot, 3.0, lambda t, p: [0.0, 0.0], seed=3)
    lab = ir.lab_file(tmp_path / 'lab.yaml', robot)
    ir.write_bag(tmp_path / 'bag', 'follower_1', poses, commands, [str(lab)])
    out = tmp_path / 'id'
    assert main(['identify', str(tmp_path / 'bag'), '--output', str(out),
                 '--no-figures']) == 0
    rows = json.loads((out / 'identification.json').read_text())['robots']['follower_1'][
        'parameters']
    assert not any(r['estimated'] for r in rows.values())
    assert 'not determined by this record' in capsys.readouterr().out
    assert Path(out / 'identified.yaml').exists()
