"""
Several followers in one ``follower_team`` process: lockstep equals the offline loop.

Also with the team transport (issue #21): ``/team/poses`` in, ``/team/wheel_voltages`` out.
"""

import numpy as np
import pytest
from ros_test_utils import params_files, start_node, stop_nodes
from wmr_formation_ros.core.simulation import Scenario, simulate
from wmr_formation_ros.interface.record import read_record
import yaml

DURATION = 2.0
ROBOTS = ['follower_1', 'follower_2']


@pytest.mark.ros
@pytest.mark.timeout(60)
@pytest.mark.parametrize('team_transport', [False, True], ids=['per-robot', 'team'])
def test_follower_team_lockstep_matches_offline(ros_env, tmp_path, team_transport):
    two = tmp_path / 'two_robots.yaml'
    two.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'robots': ROBOTS}}}))
    files = params_files(1) + ['--params-file', str(two)]
    record = tmp_path / 'team.npz'
    # no robot arguments: the team node reads the 'robots' parameter of the files
    team = start_node('follower_team', [*files, '-p', 'lockstep:=true', '-p',
                                        f'team_transport:={str(team_transport).lower()}'],
                      ros_env, tmp_path)
    leader = start_node('virtual_leader', [*files, '-p', 'lockstep:=true',
                                           '-p', 'use_sim_time:=true'], ros_env, tmp_path)
    sim = start_node('plant_simulator', [*files, '-p', 'mode:=lockstep',
                                         '-p', f'duration:={DURATION}',
                                         '-p', f'record_path:={record}'], ros_env, tmp_path)
    try:
        assert sim.wait(40) == 0, (tmp_path / 'plant_simulator.log').read_text()
    finally:
        codes = stop_nodes([team, leader, sim])
    log = (tmp_path / 'follower_team.log').read_text()
    for robot in ROBOTS:
        assert f'[{robot}.follower_controller]' in log, log   # one node per robot
    assert codes[0] == 0, log
    assert ('team transport for' in log) == team_transport, log
    assert 'no voltages from' not in (tmp_path / 'plant_simulator.log').read_text()
    scenario = Scenario.load(1, overrides={'robots': ROBOTS})
    offline = simulate(scenario, 'proposed', duration=DURATION)
    series = read_record(record, *scenario.formation())
    assert series['t'].shape == offline.series['t'].shape == (100,)
    np.testing.assert_allclose(series['pose'], offline.series['pose'], atol=1e-6)
    np.testing.assert_allclose(series['u'], offline.series['u'], atol=1e-6)
