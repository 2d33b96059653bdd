"""Large simulated teams (issue #21): the shipped 32-follower file and the default layout."""

import math

import numpy as np
import pytest
from ros_test_utils import CONFIG
from wmr_formation_ros.bringup import team as team_module
from wmr_formation_ros.bringup.run import prepare, RunOptions
from wmr_formation_ros.bringup.team import (check_participants, default_followers_per_process,
                                            default_team_transport,
                                            figure_eight_team, MAX_LOCAL_PARTICIPANTS,
                                            ParticipantLimit, TEAM, team_specs)
from wmr_formation_ros.core.formation import jacobian_condition, output, validate_formation
from wmr_formation_ros.core.leader import build_leader
from wmr_formation_ros.core.simulation import Scenario
import yaml

TEAM_32 = CONFIG / 'team_32_figure_eight.yaml'


def test_the_shipped_32_follower_file_is_the_generator_output():
    shipped = yaml.safe_load(TEAM_32.read_text())
    assert shipped == figure_eight_team(32)


def test_32_followers_fit_behind_the_leader_and_start_1_m_from_their_slots():
    scenario = Scenario.load(TEAM_32)
    assert len(scenario.robots) == 32
    rho, theta = scenario.formation()
    validate_formation(rho, theta)
    assert jacobian_condition(rho, theta).max() < 15.0
    leader = build_leader(scenario.leader_params()).reference(0.0)
    poses = np.asarray(scenario.initial_poses())
    errors = np.linalg.norm(output(poses, rho, theta) - leader.p[:2], axis=1)
    assert np.all(errors <= 1.0 + 1e-5)
    # the slots (initial poses + 1 m along x) are at least 1.5 m apart
    slots = poses[:, :2] + [1.0, 0.0]
    gaps = np.linalg.norm(slots[:, None] - slots[None], axis=2) + np.eye(32) * 1e9
    assert gaps.min() == pytest.approx(1.5, abs=1e-5)
    assert math.isclose(poses[0, 2], math.pi / 4)


@pytest.mark.parametrize('n, per', [(1, 1), (2, 1), (3, 2), (4, 2), (8, 4), (9, 5),
                                    (32, 16), (64, 32)])
def test_a_simulated_team_runs_in_one_follower_team_process_per_core(n, per):
    assert default_followers_per_process(n, cores=2) == per
    assert default_followers_per_process(n, simulator=False, cores=2) == 1
    assert default_followers_per_process(n, cores=1) == n
    assert default_followers_per_process(n, cores=64) == 1


def test_the_run_groups_a_32_follower_team_by_core_unless_told(tmp_path, monkeypatch):
    monkeypatch.setattr(team_module.os, 'cpu_count', lambda: 2)
    team = prepare(RunOptions(str(TEAM_32), output_dir=tmp_path, duration=1.0))
    groups = [s for s in team.specs if s.executable == TEAM]
    assert [len(s.arguments) for s in groups] == [16, 16]
    assert len(team.specs) == 4   # simulator, leader, 2 follower_team
    grouped = prepare(RunOptions(str(TEAM_32), output_dir=tmp_path, duration=1.0,
                                 followers_per_process=8))
    assert len(grouped.specs) == 6
    with pytest.raises(ParticipantLimit, match='35 DDS participants.*at most 32'):
        prepare(RunOptions(str(TEAM_32), output_dir=tmp_path, duration=1.0,
                           followers_per_process=1))


def test_the_team_transport_runs_follower_team_processes_with_the_parameter(tmp_path):
    team = prepare(RunOptions('1', output_dir=tmp_path, duration=1.0,
                              followers_per_process=1, team_transport=True))
    groups = [s for s in team.specs if s.executable == TEAM]
    assert len(groups) == 4   # follower_team processes also for one follower each
    assert all(('team_transport', True) in s.parameters for s in groups)
    plain = prepare(RunOptions('1', output_dir=tmp_path, duration=1.0))
    assert not plain.team_transport   # 4 followers: the per-robot contract
    assert not any(('team_transport', True) in s.parameters for s in plain.specs)
    large = prepare(RunOptions(str(TEAM_32), output_dir=tmp_path, duration=1.0))
    assert large.team_transport   # 32 followers: the team transport unless told
    assert all(('team_transport', True) in s.parameters for s in large.specs
               if s.executable == TEAM)
    told = prepare(RunOptions(str(TEAM_32), output_dir=tmp_path, duration=1.0,
                              team_transport=False))
    assert not told.team_transport
    assert default_team_transport(16) and not default_team_transport(15)
    assert not default_team_transport(32, simulator=False)
    assert not default_team_transport(32, bag=True)
    assert not default_team_transport(32, remaps=('follower_1:pose:=/x',))
    for wrong in ({'simulator': False, 'lockstep': False}, {'record': tmp_path / 'bag'},
                  {'remaps': ('follower_1:pose:=/mocap/one',)}):
        with pytest.raises(ValueError, match='--transport team needs the simulator'):
            RunOptions(str(TEAM_32), output_dir=tmp_path, team_transport=True, **wrong)
    with pytest.raises(ValueError, match='needs the plant simulator'):
        team_specs(str(TEAM_32), simulator=False, team_transport=True)


def test_participants_above_the_localhost_discovery_limit_are_refused():
    specs = team_specs(str(TEAM_32), followers_per_process=2)   # 16 + 2 processes
    check_participants(specs)
    check_participants(specs, others=MAX_LOCAL_PARTICIPANTS - len(specs))
    with pytest.raises(ParticipantLimit, match='host the 32 followers in fewer'):
        check_participants(specs, others=MAX_LOCAL_PARTICIPANTS - len(specs) + 1)
