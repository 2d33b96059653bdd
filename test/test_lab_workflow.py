"""
The lab workflow end to end at reduced size (docs/lab_workflow.md): identify -> tune -> verify.

The robot is :mod:`independent_robot` (its own equations, real-time-like timing, mocap
noise; not the package's plant), driven in closed loop by the package's controller
(:func:`core.controllers.build_controller`) from a lab file whose datasheet values are
wrong (inertia x1.3, K_tau x0.8, K_b x1.25, friction x2).  Each step must improve what
it claims to improve:

1. ``identify`` on an excitation run (the lab file's leader with ``leader.speed_excitation``):
   the motor gain, inertia and back-EMF it writes are closer to the truth than the lab
   file's;
2. ``tune LAB --params-file identified.yaml --params-file identified_controllers.yaml``
   (the controllers run the identified model, as they will on the robot): the best
   candidate's objective is below the starting point's (the default gains);
3. verify: the tuned gains with the identified controller model hold the formation on
   the robot better than datasheet values with default gains (final-5-s rms ||e||).
"""

import json
from pathlib import Path

import independent_robot as ir
import numpy as np
import pytest
from wmr_formation_ros.cli import main
from wmr_formation_ros.core.config import scenario_files
from wmr_formation_ros.core.controllers import build_controller
from wmr_formation_ros.core.leader import build_leader
from wmr_formation_ros.core.simulation import Scenario
import yaml

# long offline fits (15-40 s each): not in `make test-fast` (issue #20)
pytestmark = pytest.mark.slow

ROBOT = ir.Robot()     # 6.5 kg, b 0.15 m, r 0.08 m, 12 V
NAME = 'follower_1'
RHO, THETA = 0.7, -np.pi / 3
DURATION = 25.0        # s per run
START = (0.15, 0.1, 0.6)


def _lab_file(tmp_path):
    """Write the independent helper's datasheet file, completed into a lab file."""
    path = ir.lab_file(tmp_path / 'datasheet.yaml', ROBOT, robot_name=NAME)
    doc = yaml.safe_load(path.read_text())
    shared = doc['/**']['ros__parameters']
    shared.update(lab_file_version=1, scenario_duration=DURATION,
                  arena={'x': [-1.5, 2.5], 'y': [-1.5, 1.5]})
    doc['/virtual_leader'] = {'ros__parameters': {'leader': {
        'type': 'figure_eight', 'center': [0.8, 0.0], 'amplitude': 0.8, 'omega': 0.3}}}
    doc[f'/{NAME}/follower_controller'] = {'ros__parameters': {
        'formation': {'rho': RHO, 'theta': THETA}}}
    doc['/plant_simulator'] = {'ros__parameters': {'initial_poses': {NAME: list(START)}}}
    lab = tmp_path / 'lab.yaml'
    lab.write_text(yaml.safe_dump(doc, sort_keys=False))
    return lab


def _drive(files, leader_extra=None, seed=3):
    """Drive the independent robot in closed loop; return poses, commands, final-5-s rms."""
    sc = Scenario(scenario_files(files[0], 'default', files[1:]))
    view = sc.follower_params(NAME)
    leader = build_leader(dict(sc.leader_params(), **(leader_extra or {})))
    ctrl = build_controller(view, [RHO], [THETA])
    last = [None]

    def command(t, pose):
        if pose is None:
            return np.zeros(2)
        ref = leader.reference(t)
        dt = 0.0 if last[0] is None else t - last[0]
        last[0] = t
        out = ctrl.step(np.asarray(pose)[None], ref.p[:2], ref.p_dot[:2], ref.p_ddot[:2], dt)
        return np.nan_to_num(out.u[0])

    poses, commands, trace = ir.run(ROBOT, DURATION, command, seed=seed, start=START)
    t = np.array([row[0] for row in trace[::40]])
    state = np.array([row[1] for row in trace[::40]])
    z = state[:, 0:2] + RHO * np.stack([np.cos(state[:, 2] + THETA),
                                        np.sin(state[:, 2] + THETA)], axis=1)
    plain = build_leader(sc.leader_params())
    z_d = np.array([plain.reference(float(ti)).p[:2] for ti in t])
    err = np.linalg.norm(z - z_d, axis=1)
    last5 = t >= DURATION - 5.0
    return poses, commands, float(np.sqrt(np.mean(err[last5] ** 2)))


@pytest.mark.timeout(600)
def test_identify_tune_verify_each_step_improves(tmp_path, capsys):
    lab = _lab_file(tmp_path)
    # 0. datasheet values and default gains
    _p, _c, rms_datasheet = _drive([lab])
    # 1. an excitation run, recorded as the package's recorder does, then identify
    poses, commands, _rms = _drive([lab], {'leader.speed_excitation': 0.6,
                                           'leader.speed_excitation_band': [0.1, 1.0]}, seed=5)
    bag = tmp_path / 'bag'
    ir.write_bag(bag, NAME, poses, commands, [str(lab)])
    ident = tmp_path / 'id'
    assert main(['identify', str(bag), '--params-file', str(lab), '--output', str(ident),
                 '--no-figures']) == 0
    rows = json.loads((ident / 'identification.json').read_text())['robots'][NAME]['parameters']
    truth = ROBOT.identifiable()
    for name in ('K1', 'I', 'K_b'):
        assert rows[name]['estimated'], (name, rows[name]['status'])
        before = abs(rows[name]['nominal'] / truth[name] - 1.0)
        after = abs(rows[name]['estimate'] / truth[name] - 1.0)
        assert after < 0.05 and after < before / 2, (name, before, after)
    # 2. tune on the identified model, small budget
    space = tmp_path / 'space.yaml'
    template = yaml.safe_load((Path(__file__).resolve().parents[1] / 'config' /
                               'tuning_lab.yaml').read_text())
    template['evaluation']['cases'] = [
        {'scenario': 'LAB', 'duration': DURATION, 'transient': 8.0, 'last_window': 5.0},
        {'scenario': 'LAB', 'duration': DURATION, 'transient': 8.0, 'last_window': 5.0,
         'rest': True}]
    template['evaluation']['plants']['count'] = 2
    space.write_text(yaml.safe_dump(template))
    tuned = tmp_path / 'tune'
    assert main(['tune', str(lab), '--space', str(space), '--params-file',
                 str(ident / 'identified.yaml'), '--params-file',
                 str(ident / 'identified_controllers.yaml'), '--output', str(tuned),
                 '--generations', '12', '--popsize', '10', '--no-figures']) == 0
    history = json.loads((tuned / 'history.json').read_text())
    best = min(r['objective'] for g in history['generations'] for r in g['candidates']
               if r.get('feasible'))
    assert best < history['initial']['objective']
    # 3. verify on the robot: tuned gains + identified controller model
    _p, _c, rms_workflow = _drive([lab, ident / 'identified_controllers.yaml',
                                   tuned / 'tuned.yaml'])
    print(f'final-5-s rms ||e||: datasheet + default gains {rms_datasheet * 1e3:.1f} mm, '
          f'after the workflow {rms_workflow * 1e3:.1f} mm')
    assert rms_workflow < rms_datasheet
