"""
Issue #22 over ROS: four followers swap slots in a lockstep run, with and without the filter.

``config/safety_swap.yaml``: Scenario 1's team in formation; at 10 s of leader time
follower_1 (1.5 m, -45 deg) and follower_3 (1.5 m, +45 deg) trade slots
(``formation.changes.*``), and both slots pass (1.5 m, 0 deg) at the same instant.  The
team is what ``wmr-formation run`` starts (:func:`~wmr_formation_ros.bringup.team.team_specs`
with its default layout, two ``follower_team`` processes of two followers on this 2-core
machine; the file lists no ``safety.neighbours``, so the bringup gives every follower the
team), plus a ``team_guard`` watching the poses with ``guard.min_distance`` =
``safety.min_distance``.

* filter on: the least true distance between any two robots (the simulator's record) stays
  at or above ``safety.min_distance``, the guard never stops the team, and the run is the
  offline ``simulate`` of the same file (filter, neighbour trackers and the scheduled
  change are the same code on both sides);
* filter off (``safety.enabled: false`` in a file loaded last): the same swap brings
  follower_1 and follower_3 closer than ``safety.min_distance`` (so this test fails if the
  filter stops acting).
"""

from itertools import combinations
import subprocess
import sys

import numpy as np
import pytest
from ros_test_utils import ProbeNode, ROOT, start_node, stop_nodes
from std_msgs.msg import Bool

from wmr_formation_ros.bringup.team import default_followers_per_process, team_specs
from wmr_formation_ros.core.config import scenario_files
from wmr_formation_ros.core.simulation import Scenario, simulate
from wmr_formation_ros.interface import contract
from wmr_formation_ros.interface.record import read_record
from wmr_formation_ros.ros import qos

CONFIG = 'safety_swap'
DURATION = 20.0   # s: the change runs from 10 s to 16 s (formation.transition_time 6 s)


def _min_distance(poses):
    """Least distance (m) between any two robots over a run, and the pair: poses (T, N, 3)."""
    best = (np.inf, None)
    for i, j in combinations(range(poses.shape[1]), 2):
        d = np.hypot(*(poses[:, i, :2] - poses[:, j, :2]).T)
        if d.min() < best[0]:
            best = (float(d.min()), (i, j))
    return best


def _start(spec, env, log_dir):
    """Start one process of the bringup's team (``start_node`` with its arguments)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    tag = spec.namespace.strip('/') or spec.name
    out = open(log_dir / f'{tag}.log', 'w')
    proc = subprocess.Popen(spec.command(sys.executable), env=env, stdout=out,
                            stderr=subprocess.STDOUT, cwd=str(ROOT), start_new_session=True)
    proc.log_path, proc.log_file = log_dir / f'{tag}.log', out
    return proc


def _run(ros_env, tmp_path, extra=(), guard=None):
    """
    Run the bringup's lockstep team; return the scenario, its record and ``/team/estop``.

    ``guard``: also a ``team_guard`` with this ``guard.min_distance`` (m).
    """
    record = tmp_path / 'record.npz'
    robots = Scenario.load(CONFIG).robots
    specs = team_specs(CONFIG, lockstep=True, duration=DURATION, record_path=record,
                       extra=extra, followers_per_process=default_followers_per_process(
                           len(robots), cores=2))
    teams = [s for s in specs if s.executable == 'follower_team']
    assert len(teams) == 2
    heard = ('safety.neighbours', tuple(robots))
    assert (heard in teams[0].parameters) == (not extra)   # the filter on: the bringup's team
    procs, sim = [], None
    for spec in specs:
        proc = _start(spec, ros_env, tmp_path)
        if spec.executable == 'plant_simulator':
            sim = proc
        else:
            procs.append(proc)
    if guard is not None:
        files = [a for path in scenario_files(CONFIG) for a in ('--params-file', str(path))]
        procs.append(start_node('team_guard', [
            *files, '-p', 'start_stopped:=false', '-p', 'arena.x:=[-50.0, 50.0]',
            '-p', 'arena.y:=[-50.0, 50.0]', '-p', f'guard.min_distance:={guard}',
            '-p', 'guard.pose_timeout:=10.0', '-p', 'guard.command_timeout:=10.0',
            '-p', 'guard.max_speed:=5.0'], ros_env, tmp_path))
    stops = []
    try:
        with ProbeNode(ros_env) as probe:
            probe.node.create_subscription(Bool, contract.TEAM_ESTOP.name,
                                           lambda m: stops.append(m.data),
                                           qos.of(contract.TEAM_ESTOP))
            probe.spin_until(lambda: sim.poll() is not None, 150, 'the end of the run')
        assert sim.returncode == 0, (tmp_path / 'plant_simulator.log').read_text()
    finally:
        stop_nodes(procs + [sim])
    log = (tmp_path / 'plant_simulator.log').read_text()
    assert 'no voltages from' not in log, log   # no step fell back to a timeout
    text = ''.join((tmp_path / f'{s.name}.log').read_text() for s in teams)
    for robot in ('follower_1', 'follower_3'):   # the scheduled swap started
        assert f'[{robot}.follower_controller]: formation change 0' in text, text
    scenario = Scenario(scenario_files(CONFIG, extra=extra))
    rho, theta = scenario.formation()
    return scenario, read_record(record, rho, theta), stops


@pytest.mark.ros
@pytest.mark.timeout(400)
def test_slots_swap_without_collision_with_the_filter_and_collide_without(ros_env, tmp_path):
    min_distance = float(Scenario.load(CONFIG).follower_params('follower_1')[
        'safety.min_distance'])
    scenario, series, stops = _run(ros_env, tmp_path / 'on', guard=min_distance)
    least, pair = _min_distance(series['pose'])
    assert least >= min_distance, (least, pair)
    assert stops and not any(stops), stops   # the guard released and never stopped the team
    offline = simulate(scenario, 'proposed', duration=DURATION)
    assert series['pose'].shape == offline.series['pose'].shape == (1000, 4, 3)
    np.testing.assert_allclose(series['pose'], offline.series['pose'], atol=1e-6)
    np.testing.assert_allclose(series['u'], offline.series['u'], atol=1e-6)
    print(f'filter on: least pairwise distance {least:.3f} m (robots {pair})')

    off = tmp_path / 'filter_off.yaml'
    off.write_text('/**:\n  ros__parameters:\n    safety:\n      enabled: false\n')
    scenario, series, _stops = _run(ros_env, tmp_path / 'off', extra=(str(off),))
    least_off, pair_off = _min_distance(series['pose'])
    assert least_off < min_distance and pair_off == (0, 2), (least_off, pair_off)
    print(f'filter off: least pairwise distance {least_off:.3f} m (robots {pair_off})')
