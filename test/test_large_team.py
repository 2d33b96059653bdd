"""Large simulated teams (issue #21): the shipped 32-follower file and the default layout."""

import math

import numpy as np
import pytest
from ros_test_utils import CONFIG
from wmr_formation_ros.bringup.run import prepare, RunOptions
from wmr_formation_ros.bringup.team import (check_participants, default_followers_per_process,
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


@pytest.mark.parametrize('n, per', [(1, 1), (4, 1), (8, 1), (9, 5), (16, 8), (17, 6),
                                    (32, 8), (64, 8)])
def test_a_simulated_team_above_8_followers_runs_in_balanced_follower_team_groups(n, per):
    assert default_followers_per_process(n) == per
    assert default_followers_per_process(n, simulator=False) == 1


def test_the_run_groups_a_32_follower_team_into_4_processes_unless_told(tmp_path):
    team = prepare(RunOptions(str(TEAM_32), output_dir=tmp_path, duration=1.0))
    groups = [s for s in team.specs if s.executable == TEAM]
    assert [len(s.arguments) for s in groups] == [8, 8, 8, 8]
    assert len(team.specs) == 6   # simulator, leader, 4 follower_team
    with pytest.raises(ParticipantLimit, match='35 DDS participants.*at most 32'):
        prepare(RunOptions(str(TEAM_32), output_dir=tmp_path, duration=1.0,
                           followers_per_process=1))


def test_participants_above_the_localhost_discovery_limit_are_refused():
    specs = team_specs(str(TEAM_32), followers_per_process=2)   # 16 + 2 processes
    check_participants(specs)
    check_participants(specs, others=MAX_LOCAL_PARTICIPANTS - len(specs))
    with pytest.raises(ParticipantLimit, match='host the 32 followers in fewer'):
        check_participants(specs, others=MAX_LOCAL_PARTICIPANTS - len(specs) + 1)
